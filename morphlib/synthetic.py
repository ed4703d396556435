"""Tiny analytic meshes and databases for tests and examples.

All meshes are closed (except the single triangle), consistently oriented with outward normals,
``V (n, 3) float64`` and ``F (m, 3) int64``.
"""

import numpy as np


def single_triangle():
    """One right triangle in the z = 0 plane.

    Returns
    -------
    V : (3, 3) float64
    F : (1, 3) int64
    """
    V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    F = np.array([[0, 1, 2]], dtype=np.int64)
    return V, F


def unit_cube():
    """The cube [0, 1]^3 as 12 outward-oriented triangles.

    Returns
    -------
    V : (8, 3) float64
    F : (12, 3) int64
    """
    V = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    # vertex index = 4x + 2y + z
    quads = [
        (0, 1, 3, 2),  # x = 0
        (4, 6, 7, 5),  # x = 1
        (0, 4, 5, 1),  # y = 0
        (2, 3, 7, 6),  # y = 1
        (0, 2, 6, 4),  # z = 0
        (1, 5, 7, 3),  # z = 1
    ]
    F = []
    for a, b, c, d in quads:
        F += [(a, b, c), (a, c, d)]
    return V, np.array(F, dtype=np.int64)


def icosphere(level=2, radius=1.0):
    """Subdivided icosahedron.

    Parameters
    ----------
    level : int
        Number of 1-to-4 subdivisions (level 0 has 12 vertices, level k has 10·4^k + 2).
    radius : float

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    """
    t = (1.0 + 5.0**0.5) / 2.0
    V = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    F = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    V = [np.array(v, dtype=float) / np.linalg.norm(v) for v in V]
    for _ in range(level):
        midpoint = {}

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in midpoint:
                m = V[a] + V[b]
                V.append(m / np.linalg.norm(m))
                midpoint[key] = len(V) - 1
            return midpoint[key]

        new_faces = []
        for a, b, c in F:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new_faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        F = new_faces
    return radius * np.array(V), np.array(F, dtype=np.int64)


def cylinder(n_around=16, n_along=20, radius=0.15, length=2.0):
    """Closed capped cylinder along the x axis, centred at the origin.

    Returns
    -------
    V : (n_around * n_along + 2, 3) float64
        Ring ``r`` occupies rows ``r * n_around ... (r + 1) * n_around - 1``; the last two rows
        are the cap centres at ``x = -length/2`` and ``x = +length/2``.
    F : (2 * n_around * n_along, 3) int64
    """
    xs = np.linspace(-length / 2, length / 2, n_along)
    angles = 2 * np.pi * np.arange(n_around) / n_around
    ring = np.stack([np.zeros(n_around), radius * np.cos(angles), radius * np.sin(angles)], 1)
    V = np.concatenate([ring + [x, 0, 0] for x in xs] + [[[xs[0], 0, 0], [xs[-1], 0, 0]]])
    F = []
    for r in range(n_along - 1):
        for a in range(n_around):
            i0, i1 = r * n_around + a, r * n_around + (a + 1) % n_around
            j0, j1 = i0 + n_around, i1 + n_around
            F += [(i0, i1, j1), (i0, j1, j0)]
    c0, c1 = len(V) - 2, len(V) - 1
    last = (n_along - 1) * n_around
    for a in range(n_around):
        b = (a + 1) % n_around
        F.append((c0, b, a))
        F.append((c1, last + a, last + b))
    return V.astype(float), np.array(F, dtype=np.int64)


def rotation_matrix(axis, angle):
    """Rotation by ``angle`` radians about ``axis`` (Rodrigues). Returns (3, 3) float64."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def random_rotation(rng):
    """Uniformly random proper rotation (3, 3) from a ``numpy.random.Generator``."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def bend_cylinder(V, angle, axis=(0.0, 0.0, 1.0), softness=0.1):
    """Bend a cylinder from :func:`cylinder` at ``x = 0``: the right half turns by ``angle``.

    Vertices with ``x > 0`` are rotated about ``axis`` through the origin, blended smoothly over
    ``|x| < softness`` (a soft elbow). Returns (n, 3) float64.
    """
    x = V[:, 0]
    weight = np.clip((x + softness) / (2 * softness), 0.0, 1.0)
    weight = weight * weight * (3 - 2 * weight)
    out = V.copy()
    for i in np.nonzero(weight > 0)[0]:
        out[i] = rotation_matrix(axis, weight[i] * angle) @ V[i]
    return out


def bent_cylinder_database(angles=None, twist=None, n_around=12, n_along=16):
    """A tiny same-connectivity database: one cylinder bent at its middle by several angles.

    Parameters
    ----------
    angles : (N,) array_like of float, optional
        Bend angles in radians; defaults to ``linspace(0, pi/2, 7)``.
    twist : (N,) array_like of float, optional
        Extra bend angles about the y axis (out of plane), default zeros.

    Returns
    -------
    vertices : (N, n, 3) float64
    F : (m, 3) int64
    """
    angles = np.linspace(0.0, np.pi / 2, 7) if angles is None else np.asarray(angles, float)
    twist = np.zeros_like(angles) if twist is None else np.asarray(twist, float)
    V, F = cylinder(n_around=n_around, n_along=n_along)
    models = []
    for a, b in zip(angles, twist):
        W = bend_cylinder(V, a, axis=(0.0, 0.0, 1.0))
        if b != 0.0:
            W = bend_cylinder(W, b, axis=(0.0, 1.0, 0.0))
        models.append(W)
    return np.stack(models), F

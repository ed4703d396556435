"""Suggested landmark pairs for a mesh outside the database, for the user to confirm on the picking
page (:mod:`morphlib.output.picker`; ``morphlib landmarks --suggest``).

The template is fitted onto the input globally (:func:`global_fit`): both meshes are sampled
evenly by area; each of the template's poses whose shape distribution is nearest the input's (the
database's models share its vertex indices) is centred, scaled and turned onto the input by each of
the 24 rotations that map its principal axes
onto the input's, signed and in any order (the spread alone cannot tell which way a body faces);
every start takes a few ICP steps on closest points taken both ways, and the best starts are
refined, as a similarity and then as an affine map (a cat's proportions are not a lion's). The
(pose, start) whose fit ends nearest (two-way mean distance) wins. Each chosen template vertex is then paired
with the input vertex nearest to its fitted position (:func:`suggest_landmarks`).

Arrays: ``V (n, 3) float64``, ``F (m, 3) int64``; pairs ``(L, 2) int64`` rows ``[template vertex,
input vertex]``, as :func:`morphlib.foreign.landmarks.read_landmarks` returns them.
"""

from dataclasses import dataclass
from itertools import permutations, product

import numpy as np

from morphlib.errors import LandmarkError

#: surface samples per mesh of the global fit
FIT_SAMPLES = 3000

#: most database models whose shape distributions are compared with the input's (evenly spaced)
MAX_SCREENED = 200


@dataclass
class GlobalFit:
    """Result of :func:`global_fit`.

    Attributes
    ----------
    M : (4, 4) float64
        Affine map taking template points onto the input: ``[x_in, 1]^T ≈ M @ [x_template, 1]^T``.
    distance : float
        Two-way mean closest-sample distance after the fit, in input bounding-box diagonals.
    starts : int
        Starts tried (24 rotations per template pose).
    pose : int
        The template pose fitted (index into the poses given).
    """

    M: np.ndarray
    distance: float
    starts: int
    pose: int = 0


def area_samples(V, F, count, seed=0):
    """``count`` points on the surface, uniform by area (deterministic for ``seed``): (count, 3)."""
    from morphlib.geometry.mesh import face_areas

    rng = np.random.default_rng(seed)
    T = V[F]
    area = face_areas(V, F)
    if not area.sum() > 0:
        raise LandmarkError("mesh has no area to sample")
    face = rng.choice(len(F), size=count, p=area / area.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = T[face]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])


def farthest_point_vertices(V, count):
    """``count`` vertex indices spread over ``V (n, 3)`` by farthest-point sampling, from the vertex
    farthest from the centroid (so extremities come first): (count,) int64."""
    V = np.asarray(V, dtype=np.float64)
    count = min(int(count), len(V))
    chosen = [int(np.argmax(((V - V.mean(0)) ** 2).sum(1)))]
    nearest = ((V - V[chosen[0]]) ** 2).sum(1)
    while len(chosen) < count:
        k = int(np.argmax(nearest))
        chosen.append(k)
        nearest = np.minimum(nearest, ((V - V[k]) ** 2).sum(1))
    return np.asarray(chosen, dtype=np.int64)


def _principal_axes(X):
    """Centroid, RMS radius and principal axes (columns, largest spread first) of ``X (k, 3)``."""
    c = X.mean(0)
    Y = X - c
    _, vectors = np.linalg.eigh(Y.T @ Y)
    return c, float(np.sqrt((Y ** 2).sum(1).mean())), vectors[:, ::-1]


def _signed_permutations(det):
    """The 24 signed permutation matrices (3, 3) of determinant ``det`` (+1 or -1)."""
    out = []
    for order, signs in product(permutations(range(3)), product((1.0, -1.0), repeat=3)):
        S = np.zeros((3, 3))
        S[list(order), range(3)] = signs
        if np.sign(np.linalg.det(S)) == det:
            out.append(S)
    return out


def shape_distribution(X, bins=32):
    """The D2 shape distribution of points ``X (k, 3)`` (Osada et al. 2002): the histogram of their
    pairwise distances over the RMS radius, on [0, 4], normalised to sum 1. Invariant to rigid motion
    and scale: (bins,) float64."""
    from scipy.spatial.distance import pdist

    Y = X - X.mean(0)
    d = pdist(Y) / np.sqrt((Y ** 2).sum(1).mean())
    h, _ = np.histogram(d, bins=bins, range=(0.0, 4.0))
    return h / max(h.sum(), 1)


def _icp(P, Q, tree_Q, M, iterations, affine):
    """ICP from ``M``: closest points both ways, refitted ``iterations`` times (similarity, or
    affine). Returns ``(M, two-way mean distance)``."""
    from scipy.spatial import cKDTree

    from morphlib.foreign.registration import affine_transform
    from morphlib.geometry.align import similarity_transform, transform_points

    fit = affine_transform if affine else similarity_transform
    for _ in range(iterations):
        X = transform_points(P, M)
        _, to_input = tree_Q.query(X)
        _, to_template = cKDTree(X).query(Q)
        M = fit(np.concatenate([P, P[to_template]]), np.concatenate([Q[to_input], Q]))
    X = transform_points(P, M)
    d1, _ = tree_Q.query(X)
    d2, _ = cKDTree(X).query(Q)
    return M, 0.5 * float(d1.mean() + d2.mean())


def global_fit(templates, template_F, input_V, input_F, samples=FIT_SAMPLES, poses=12, keep=3,
               iterations=(4, 16, 16)):
    """The database pose and affine map that best lay the template onto the input (module
    docstring).

    Parameters
    ----------
    templates : (n, 3) or (K, n, 3) float64
        The template, or several poses of it (the database's models: the pose nearest the
        input's fits best, and every pose has the same vertex indices).
    template_F : (m, 3) int64
    input_V, input_F
        The input mesh, in its own frame and scale.
    samples : int
        Area samples per mesh for the refinement (a sixth of them for the starts).
    poses : int
        Poses tried: those whose D2 shape distributions (:func:`shape_distribution`) are nearest
        the input's (of at most :data:`MAX_SCREENED` evenly spaced models).
    keep : int
        (pose, start) pairs refined.
    iterations : (int, int, int)
        ICP steps: similarity steps from each of the 24 starts of every pose tried, then, for the
        ``keep`` best, more similarity steps and affine steps.

    Returns
    -------
    GlobalFit
    """
    from scipy.spatial import cKDTree

    from morphlib.geometry.mesh import bounding_box_diagonal

    templates = np.asarray(templates, dtype=np.float64)
    templates = templates[None] if templates.ndim == 2 else templates
    template_F = np.asarray(template_F, dtype=np.int64)
    input_V, input_F = np.asarray(input_V, dtype=np.float64), np.asarray(input_F, dtype=np.int64)
    few = max(samples // 6, 100)
    Q_few = area_samples(input_V, input_F, few, seed=1)
    Q = area_samples(input_V, input_F, samples, seed=1)
    shape = shape_distribution(Q_few)
    # a large database: its shape distributions screened on evenly spaced models
    count = min(len(templates), MAX_SCREENED)
    screened = np.unique(np.round(np.linspace(0, len(templates) - 1, count)).astype(np.int64))
    P_few = {int(k): area_samples(templates[k], template_F, few) for k in screened}
    order = sorted(P_few, key=lambda k: np.abs(shape_distribution(P_few[k]) - shape).sum())
    tree_few = cKDTree(Q_few)
    cQ, sQ, EQ = _principal_axes(Q_few)
    fits = []  # (M, distance, pose)
    for pose in order[:poses]:
        cP, sP, EP = _principal_axes(P_few[pose])
        for S in _signed_permutations(np.sign(np.linalg.det(EQ) * np.linalg.det(EP))):
            M = np.eye(4)
            M[:3, :3] = (sQ / sP) * (EQ @ S @ EP.T)  # template axis k onto a signed input axis: a rotation
            M[:3, 3] = cQ - M[:3, :3] @ cP
            fits.append((*_icp(P_few[pose], Q_few, tree_few, M, iterations[0], affine=False), int(pose)))
    fits.sort(key=lambda f: f[1])
    tree_Q = cKDTree(Q)
    refined = []
    for M, _, pose in fits[:keep]:
        P = area_samples(templates[pose], template_F, samples)
        M, _ = _icp(P, Q, tree_Q, M, iterations[1], affine=False)
        refined.append((*_icp(P, Q, tree_Q, M, iterations[2], affine=True), pose))
    M, distance, pose = min(refined, key=lambda f: f[1])
    return GlobalFit(M, distance / bounding_box_diagonal(input_V), len(fits), pose)


def suggest_landmarks(templates, template_F, input_V, input_F, template_vertices, fit=None):
    """Pairs for ``template_vertices (L,)``: each with the input vertex nearest to its position in
    the best-fitting template pose under the global fit (:func:`global_fit`, or ``fit``).

    Parameters
    ----------
    templates : (n, 3) or (K, n, 3) float64
        The template, or its poses (the database's models).
    template_F, input_V, input_F, template_vertices, fit
        See above.

    Returns
    -------
    pairs : (L, 2) int64
        ``[template vertex, input vertex]``.
    distances : (L,) float64
        Distance of each fitted template vertex to its input vertex, in input bounding-box diagonals.
    fit : GlobalFit
    """
    from scipy.spatial import cKDTree

    from morphlib.geometry.align import transform_points
    from morphlib.geometry.mesh import bounding_box_diagonal

    templates = np.asarray(templates, dtype=np.float64)
    templates = templates[None] if templates.ndim == 2 else templates
    input_V = np.asarray(input_V, dtype=np.float64)
    idx = np.asarray(template_vertices, dtype=np.int64).ravel()
    if len(idx) == 0 or idx.min() < 0 or idx.max() >= templates.shape[1]:
        raise LandmarkError(f"template vertices to suggest pairs for must lie in 0..{templates.shape[1] - 1}")
    fit = fit or global_fit(templates, template_F, input_V, input_F)
    X = transform_points(templates[fit.pose][idx], fit.M)
    d, nearest = cKDTree(input_V).query(X)
    return np.stack([idx, nearest.astype(np.int64)], axis=1), d / bounding_box_diagonal(input_V), fit

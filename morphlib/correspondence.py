"""Surface correspondences of remeshing (Sec. 3.5): closest points flagged by boundary and normal
agreement, and barycentric correspondences that carry a remeshing to a mesh of the same connectivity.

A *correspondence* of a remeshed template onto a mesh ``(V, F)`` is, per template vertex, a face
``f`` of that mesh, planar barycentric coordinates ``b (3,)`` in it and a signed offset ``h``
along its unit normal, ``x = b @ V[F[f]] + h n_f`` (``h = 0`` for vertices lying on the surface;
template vertices spanning a hole of the mesh lie off it). :func:`carry` evaluates it on other
vertex positions ``V'`` of the same connectivity (another pose of the same mesh): exact for every
similarity transform of ``V``, the offsets scaled with the faces.
"""

from dataclasses import dataclass

import numpy as np

from morphlib.geometry import edge_face_counts, face_areas, face_normals

#: barycentric tolerance: a closest point this close to an edge (in barycentric units) lies on it
ON_EDGE = 1e-7


@dataclass
class Boundary:
    """Boundary of a triangle mesh.

    Attributes
    ----------
    opposite : (m, 3) bool
        ``opposite[f, k]``: the edge of face ``f`` opposite its corner ``k`` is a boundary edge.
    vertex : (n,) bool
        Vertices on a boundary edge.
    n_edges : int
        Number of boundary edges.
    """

    opposite: np.ndarray
    vertex: np.ndarray
    n_edges: int

    @property
    def empty(self):
        return self.n_edges == 0


def mesh_boundary(n_vertices, F):
    """:class:`Boundary` of ``F (m, 3)`` with ``n_vertices`` vertices (edges used by one face)."""
    F = np.asarray(F, dtype=np.int64)
    E, counts, _ = edge_face_counts(F, n_vertices)
    bnd = E[counts == 1]
    vertex = np.zeros(n_vertices, dtype=bool)
    vertex[bnd.ravel()] = True
    opposite = np.zeros(F.shape, dtype=bool)
    if len(bnd):
        key = lambda a, b: np.minimum(a, b) * n_vertices + np.maximum(a, b)  # noqa: E731
        bkeys = np.sort(key(bnd[:, 0], bnd[:, 1]))
        for k in range(3):
            fk = key(F[:, (k + 1) % 3], F[:, (k + 2) % 3])
            pos = np.clip(np.searchsorted(bkeys, fk), 0, len(bkeys) - 1)
            opposite[:, k] = bkeys[pos] == fk
    return Boundary(opposite, vertex, int(len(bnd)))


def barycentric(P, A, B, C, clip=True):
    """Barycentric coordinates (k, 3) of points ``P (k, 3)`` in the planes of triangles
    ``(A, B, C)`` (rows, each (k, 3)); ``clip`` clamps them into the triangle and renormalises."""
    v0, v1, v2 = B - A, C - A, P - A
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    ok = np.abs(den) > 1e-300
    den = np.where(ok, den, 1.0)
    v = np.where(ok, (d11 * d20 - d01 * d21) / den, 1.0 / 3.0)
    w = np.where(ok, (d00 * d21 - d01 * d20) / den, 1.0 / 3.0)
    bary = np.stack([1.0 - v - w, v, w], axis=1)
    if not clip:
        return bary
    bary = np.clip(bary, 0.0, 1.0)
    s = bary.sum(axis=1, keepdims=True)
    return np.divide(bary, s, out=np.full_like(bary, 1.0 / 3.0), where=s > 0)


def on_boundary(face, bary, F, boundary):
    """(k,) bool: closest points (``face (k,)``, clipped ``bary (k, 3)``) lying on a boundary
    edge or boundary vertex of the mesh ``F`` (a point whose closest point is on the border of an
    open surface has no true counterpart there, e.g. across a hole)."""
    if boundary.empty:
        return np.zeros(len(face), dtype=bool)
    on_edge = (bary < ON_EDGE) & boundary.opposite[face]
    at_vertex = (bary > 1.0 - ON_EDGE) & boundary.vertex[F[face]]
    return on_edge.any(axis=1) | at_vertex.any(axis=1)


class CompatibleClosestPoints:
    """Closest points of a surface, flagged where they are no true counterpart of the query.

    The plain closest point of a template vertex can lie on another part of the target that comes
    close (a paw touching the face, the inside of a fold) or on the border of an open target
    (across a hole). The first shows as a normal that disagrees with the query's, the second as a
    closest point on a boundary edge; such points are flagged, so that registration neither
    jumps to the other part nor pulls the template onto a hole's rim. (Searching the nearby
    faces for a compatible point instead was tried on lion -> cat and made 2x more
    self-intersections: a far compatible point pulls the template across the gap just as well.)

    Parameters
    ----------
    V : (p, 3) float64
    F : (q, 3) int64
    cos_normal : float
        Cosine of the largest accepted angle between query normal and face normal.
    """

    def __init__(self, V, F, cos_normal):
        self.V, self.F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
        self.N = face_normals(self.V, self.F)
        self.cos = float(cos_normal)
        self.boundary = mesh_boundary(len(self.V), self.F)

    def query(self, P, N_P, near=0.0):
        """Closest points of ``P (k, 3)`` with unit normals ``N_P (k, 3)``.

        ``near``: a closest point nearer than this counts as agreeing whatever its normal (the
        final projection: a part that close is the surface itself, not another part).

        Returns
        -------
        dist : (k,) float64
        face : (k,) int64
        C : (k, 3) float64
        ok : (k,) bool
            The normal agrees (or the point is nearer than ``near``) and it does not lie on the
            border of the surface.
        """
        import igl

        P = np.ascontiguousarray(P, dtype=np.float64)
        d2, face, C = igl.point_mesh_squared_distance(P, self.V, self.F)
        face = face.astype(np.int64)
        dist = np.sqrt(np.maximum(d2, 0.0))
        agree = (np.einsum("ij,ij->i", N_P, self.N[face]) > self.cos) | (dist < near)
        tri = self.F[face]
        bary = barycentric(C, self.V[tri[:, 0]], self.V[tri[:, 1]], self.V[tri[:, 2]])
        ok = agree & ~on_boundary(face, bary, self.F, self.boundary)
        return dist, face, C, ok


# -------------------------------------------------------------------------------------------
# correspondences carried to another pose of the same connectivity


@dataclass
class Correspondence:
    """Template vertices expressed on a mesh: ``x = bary @ V[F[face]] + offset * n_face``.

    Attributes
    ----------
    face : (n,) int64
    bary : (n, 3) float64
        Planar barycentric coordinates (may leave [0, 1] for vertices off the surface).
    offset : (n,) float64
        Signed distance along the face's unit normal, in units of ``sqrt(2 * area)`` of the face
        (0 on the surface), so that it scales with the mesh.
    """

    face: np.ndarray
    bary: np.ndarray
    offset: np.ndarray


def correspondence(X, V, F, face):
    """:class:`Correspondence` of points ``X (n, 3)`` on the faces ``face (n,)`` of ``(V, F)``."""
    tri = V[F[face]]
    N = face_normals(V, F)[face]
    h = np.einsum("ij,ij->i", X - tri[:, 0], N)
    bary = barycentric(X - h[:, None] * N, tri[:, 0], tri[:, 1], tri[:, 2], clip=False)
    size = np.sqrt(2.0 * np.maximum(face_areas(V, F)[face], 1e-300))
    return Correspondence(np.asarray(face, dtype=np.int64), bary, h / size)


def carry(corr, V, F):
    """Positions (n, 3) of a :class:`Correspondence` on other vertex positions ``V (p, 3)`` of the
    same faces ``F``."""
    V = np.asarray(V, dtype=np.float64)
    tri = V[F[corr.face]]
    X = np.einsum("ik,ikd->id", corr.bary, tri)
    off = corr.offset != 0
    if off.any():
        N = face_normals(V, F)[corr.face[off]]
        size = np.sqrt(2.0 * face_areas(V, F)[corr.face[off]])
        X[off] += (corr.offset[off] * size)[:, None] * N
    return X

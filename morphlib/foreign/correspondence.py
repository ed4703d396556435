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
from functools import cached_property

import numpy as np

from morphlib.geometry.closest import SurfaceTree
from morphlib.geometry.mesh import edge_face_counts, edges, face_areas, face_normals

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


def landmark_geodesics(V, F, landmarks):
    """Geodesic distances (n, L) of every vertex of ``(V, F)`` to the landmark vertices
    ``landmarks (L,)``: shortest paths along the mesh edges (Dijkstra), in units of the median
    geodesic distance between two landmarks (so that two meshes of different size and
    proportions compare). Vertices of a component without a landmark get ``inf``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    V, F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
    E = edges(F)
    length = np.maximum(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1), 1e-300)
    graph = coo_matrix((length, (E[:, 0], E[:, 1])), shape=(len(V), len(V))).tocsr()
    G = dijkstra(graph, directed=False, indices=np.asarray(landmarks, dtype=np.int64)).T
    between = G[np.asarray(landmarks)]
    between = between[np.isfinite(between) & (between > 0)]
    scale = float(np.median(between)) if len(between) else 1.0
    return G / scale


class GeodesicConsistency:
    """Part-aware restriction of closest points by the landmarks (two parts that come close).

    A template point and a target point correspond only when their geodesic distances to the
    landmarks agree (:func:`landmark_geodesics`, each mesh in its own units): for every landmark
    ``|a - b| <= tolerance * max(a, b) + slack``. A point on another part that comes close (a paw
    at the face, an arm at the body) is near in space but far along the surface from the
    landmarks of the part the query lies on, so it fails the test. A landmark reachable from one
    point but not from the other (another component) fails it too; a point of a component
    without any landmark is not restricted (no information).

    Parameters
    ----------
    G_template : (n, L) float64
        :func:`landmark_geodesics` of the template (rest shape, template landmark vertices).
    G_target : (p, L) float64
        The same of the target (target landmark vertices, in the same order).
    tolerance : float
        Relative tolerance (proportions of template and target differ).
    slack : float
        Absolute tolerance, in units of the median landmark-to-landmark geodesic distance.
    """

    def __init__(self, G_template, G_target, tolerance=0.5, slack=0.15):
        self.G_template = np.asarray(G_template, dtype=np.float64)
        self.G_target = np.asarray(G_target, dtype=np.float64)
        self.tolerance, self.slack = float(tolerance), float(slack)

    @classmethod
    def of_meshes(cls, template_V, template_F, target_V, target_F, landmarks, **options):
        """From both meshes and landmark pairs ``(L, 2)`` ``[template vertex, target vertex]``."""
        landmarks = np.asarray(landmarks, dtype=np.int64)
        return cls(landmark_geodesics(template_V, template_F, landmarks[:, 0]),
                   landmark_geodesics(target_V, target_F, landmarks[:, 1]), **options)

    @staticmethod
    def on_faces(G, F, face, bary):
        """Geodesic distances (k, L) of points on faces (``face (k,)``, ``bary (k, 3)``)."""
        return np.einsum("kc,kcl->kl", bary, G[F[face]])

    def agree(self, a, b):
        """(k,) bool: rows of template distances ``a (k, L)`` and target distances ``b (k, L)``
        that are consistent."""
        fa, fb = np.isfinite(a), np.isfinite(b)
        both = fa & fb
        with np.errstate(invalid="ignore"):
            gap = np.abs(np.where(both, a - b, 0.0))
            far = gap > self.tolerance * np.where(both, np.maximum(a, b), 0.0) + self.slack
        bad = (far & both) | (fa != fb)
        uninformed = ~fa.any(axis=1) | ~fb.any(axis=1)  # a component without landmarks
        return uninformed | ~bad.any(axis=1)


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
    geodesic : GeodesicConsistency, optional
        With it, queries that give their landmark geodesic distances (``G_P``) only take points
        of the part they belong to.
    """

    def __init__(self, V, F, cos_normal, geodesic=None):
        self.V, self.F = np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64)
        self.N = face_normals(self.V, self.F)
        self.cos = float(cos_normal)
        self.boundary = mesh_boundary(len(self.V), self.F)
        self.geodesic = geodesic

    @cached_property
    def tree(self):
        """The :class:`~morphlib.geometry.closest.SurfaceTree` of the surface, built on first use."""
        return SurfaceTree(self.V, self.F)

    def query(self, P, N_P, near=0.0, G_P=None):
        """Closest points of ``P (k, 3)`` with unit normals ``N_P (k, 3)``.

        ``near``: a closest point nearer than this counts as agreeing whatever its normal (the
        final projection: a part that close is the surface itself, not another part).
        ``G_P (k, L)``: the queries' landmark geodesic distances (template side of
        :attr:`geodesic`, a :class:`GeodesicConsistency`); a closest point whose own distances
        disagree is not ok, whatever ``near``.

        Returns
        -------
        dist : (k,) float64
        face : (k,) int64
        C : (k, 3) float64
        ok : (k,) bool
            The normal agrees (or the point is nearer than ``near``) and it does not lie on the
            border of the surface.
        """
        dist, face, C = self.tree.closest(P)
        agree = (np.einsum("ij,ij->i", N_P, self.N[face]) > self.cos) | (dist < near)
        tri = self.F[face]
        bary = barycentric(C, self.V[tri[:, 0]], self.V[tri[:, 1]], self.V[tri[:, 2]])
        ok = agree & ~on_boundary(face, bary, self.F, self.boundary)
        if G_P is not None and self.geodesic is not None:
            ok &= self.geodesic.agree(G_P, self.geodesic.on_faces(self.geodesic.G_target, self.F, face, bary))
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

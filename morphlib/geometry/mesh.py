"""Basic triangle-mesh operators: edges, cotangent weights and Laplacian, areas, normals, volume.

All functions take plain arrays ``V (n, 3) float64`` and ``F (m, 3) int64`` and never reorder
vertices.
"""

import numpy as np
import scipy.sparse as sp

from morphlib.errors import MorphlibError

_TINY = 1e-300

#: A face whose doubled area is at most this fraction of its longest squared edge counts as
#: degenerate (zero area) in :func:`corner_cotangents`: its cotangent weights are zero.
DEGENERATE_FACE_TOLERANCE = 1e-12


def as_mesh_arrays(V, F, what=None, error=MorphlibError):
    """``V (n, 3) float64`` and ``F (m, 3) int64`` as C-contiguous arrays; raises on bad shapes or
    out-of-range face indices.

    Parameters
    ----------
    V : (n, 3) array_like
    F : (m, 3) array_like of int
    what : str, optional
        Name of the mesh in the messages ("template", "target rest shape", ...).
    error : type
        The :class:`~morphlib.errors.MorphlibError` subclass raised.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    name = f"{what} " if what else ""
    if V.ndim != 2 or V.shape[1] != 3:
        raise error(f"{name}vertices must have shape (n, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise error(f"{name}faces must have shape (m, 3), got {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise error(f"{name}face index out of range for {len(V)} vertices")
    return V, F


def edges(F):
    """Unique undirected edges of a triangle mesh.

    Parameters
    ----------
    F : (m, 3) int

    Returns
    -------
    E : (e, 2) int64
        Each edge once as ``(i, j)`` with ``i < j``, sorted lexicographically.
    """
    F = np.asarray(F, dtype=np.int64)
    half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    half.sort(axis=1)
    return _unique_pairs(half)[0]


def _unique_pairs(P):
    """``np.unique(P, axis=0, return_inverse=True)`` for non-negative int64 pairs ``P (k, 2)``, on
    one int64 key per row (a tenth of the cost of the row-wise unique): ``(unique (u, 2), inverse
    (k,))``, rows sorted lexicographically."""
    if len(P) == 0:
        return P.reshape(0, 2), np.zeros(0, dtype=np.int64)
    base = int(P.max()) + 1
    keys, inverse = np.unique(P[:, 0] * base + P[:, 1], return_inverse=True)
    return np.stack([keys // base, keys % base], axis=1), inverse.ravel()


def directed_edges(F):
    """All directed half-edges of the faces: (3m, 2) int64, face f contributes rows 3f..3f+2."""
    return np.stack([F, np.roll(F, -1, axis=1)], axis=2).reshape(-1, 2)


def edge_face_counts(F, n_vertices):
    """Undirected edges with how many faces use them and how many use them in each direction.

    Parameters
    ----------
    F : (m, 3) int
    n_vertices : int

    Returns
    -------
    E : (e, 2) int64
        Unique undirected edges ``(i, j)``, ``i < j``, sorted lexicographically (as :func:`edges`).
    counts : (e,) int64
        Number of faces containing each edge.
    forward : (e,) int64
        Number of faces traversing the edge as ``i -> j``.
    """
    half = directed_edges(np.asarray(F, dtype=np.int64))
    lo, hi = half.min(axis=1), half.max(axis=1)
    key = lo * np.int64(n_vertices) + hi
    unique, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    forward = np.bincount(inverse, weights=(half[:, 0] < half[:, 1]),
                          minlength=len(unique)).astype(np.int64)
    return np.stack([unique // n_vertices, unique % n_vertices], axis=1), counts, forward


def corner_cotangents(V, F):
    """Cotangent of the angle at each corner of each face.

    Returns
    -------
    C : (m, 3) float64
        ``C[f, k]`` is the cotangent of the angle at corner ``k`` of face ``f``, i.e. the angle
        opposite the edge ``(F[f, k+1], F[f, k+2])``.

    Notes
    -----
    A face of (relative) zero area, ``|cross| <= DEGENERATE_FACE_TOLERANCE * (longest edge)^2`` (its
    corners collinear or coincident to within rounding), has no defined angles: all three of its
    cotangents are set to **0**, so it contributes nothing to the cotangent weights and the
    Laplacian and ARAP systems stay finite (instead of weights near 1e300). Every other face gets
    exactly ``dot / |cross|``.
    """
    V, F = as_mesh_arrays(V, F)
    P = V[F]  # (m, 3, 3)
    C = np.empty(F.shape)
    longest = np.max([np.einsum("ij,ij->i", d, d) for d in (P[:, 1] - P[:, 0], P[:, 2] - P[:, 1],
                                                              P[:, 0] - P[:, 2])], axis=0)
    double_area = np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    degenerate = ~(double_area > DEGENERATE_FACE_TOLERANCE * longest)
    for k in range(3):
        u = P[:, (k + 1) % 3] - P[:, k]
        v = P[:, (k + 2) % 3] - P[:, k]
        cross = np.linalg.norm(np.cross(u, v), axis=1)
        C[:, k] = np.einsum("ij,ij->i", u, v) / np.maximum(cross, _TINY)
    C[degenerate] = 0.0
    return C


def edge_weights(V, F, clamp=None):
    """Cotangent weight ``w_ij = cot(alpha_ij) + cot(beta_ij)`` of every unique edge.

    See :func:`cotangent_weights` for the handling of negative weights and ``clamp``.

    Returns
    -------
    E : (e, 2) int64
        As :func:`edges`.
    w : (e,) float64
    """
    V, F = as_mesh_arrays(V, F)
    C = corner_cotangents(V, F)
    # corner k is opposite the edge (k+1, k+2)
    half = np.concatenate([F[:, [1, 2]], F[:, [2, 0]], F[:, [0, 1]]])
    half.sort(axis=1)
    E, inverse = _unique_pairs(half)
    w = np.bincount(inverse, weights=C.T.ravel(), minlength=len(E))
    if clamp is not None:
        w = np.maximum(w, float(clamp))
    return E, w


def cotangent_weights(V, F, clamp=None):
    """Symmetric cotangent weight matrix ``w_ij = cot(alpha_ij) + cot(beta_ij)`` [MDSB03].

    Boundary edges get the single cotangent of their one opposite angle. No factor 1/2.

    Negative weights (an edge whose two opposite angles are so obtuse that their cotangents sum
    below zero) are **kept** by default: the cotangent Laplacian built from them is the P1
    finite-element stiffness matrix, which stays positive semi-definite, so every ARAP system in
    morphlib (``2 L + gamma I``, ``2 L + lam I``) remains positive definite. Pass ``clamp=c`` to
    replace every edge weight below ``c`` by ``c`` instead (e.g. ``clamp=1e-3``).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    clamp : float, optional
        Lower bound applied to the weight of every mesh edge.

    Returns
    -------
    W : (n, n) scipy.sparse.csr_matrix
        Symmetric, zero diagonal, stored exactly on the mesh edges (both directions).
    """
    V = np.asarray(V, dtype=np.float64)
    E, w = edge_weights(V, F, clamp=clamp)
    n = len(V)
    return sp.csr_matrix((np.concatenate([w, w]), (np.concatenate([E[:, 0], E[:, 1]]),
                                                   np.concatenate([E[:, 1], E[:, 0]]))),
                         shape=(n, n))


def cotangent_laplacian(V, F, clamp=None):
    """Cotangent Laplacian ``L = diag(W 1) - W`` (positive semi-definite sign convention).

    ``L @ f`` vanishes for constant ``f``; ``x^T L x = sum_edges w_ij ||x_i - x_j||^2``.

    Returns
    -------
    L : (n, n) scipy.sparse.csr_matrix
    """
    W = cotangent_weights(V, F, clamp=clamp)
    d = np.asarray(W.sum(axis=1)).ravel()
    return (sp.diags(d) - W).tocsr()


def face_areas(V, F):
    """Area of each face. Returns (m,) float64."""
    V, F = as_mesh_arrays(V, F)
    P = V[F]
    return 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)


def face_normals(V, F):
    """Unit normal of each face (right-hand rule on the vertex order). Returns (m, 3).

    Degenerate faces get a zero normal.
    """
    V, F = as_mesh_arrays(V, F)
    return _unit_rows(_face_cross_products(V, F))


def vertex_normals(V, F):
    """Area-weighted unit vertex normals. Returns (n, 3); isolated vertices get zero."""
    V, F = as_mesh_arrays(V, F)
    return _vertex_normals_from(_face_cross_products(V, F), F, len(V))


def face_and_vertex_normals(V, F):
    """:func:`face_normals`, :func:`vertex_normals` and the signed volume of :func:`mesh_volume`
    from one cross product per face (a renderer needs all three of every frame).

    Returns
    -------
    face_normals : (m, 3) float64
    vertex_normals : (n, 3) float64
    volume : float
        ``sum_f v1 . ((v2 - v1) x (v3 - v1)) / 6``, the same volume as :func:`mesh_volume` (which
        sums ``v1 . (v2 x v3) / 6``) up to round-off.
    """
    V, F = as_mesh_arrays(V, F)
    N = _face_cross_products(V, F)
    volume = float(np.einsum("ij,ij->i", V[F[:, 0]], N).sum() / 6.0)
    return _unit_rows(N), _vertex_normals_from(N, F, len(V)), volume


def _face_cross_products(V, F):
    """``(v2 - v1) x (v3 - v1)`` per face (twice the area times the unit normal), (m, 3)."""
    v0 = V[F[:, 0]]
    return np.cross(V[F[:, 1]] - v0, V[F[:, 2]] - v0)


def _unit_rows(N):
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    return np.divide(N, norm, out=np.zeros_like(N), where=norm > 0)


def _vertex_normals_from(N, F, n):
    out = np.empty((n, 3))
    # the same additions in the same order as np.add.at over F[:, 0], F[:, 1], F[:, 2]
    corners = F.T.ravel()
    for c in range(3):
        out[:, c] = np.bincount(corners, weights=np.tile(N[:, c], 3), minlength=n)
    return _unit_rows(out)


def mesh_volume(V, F):
    """Signed enclosed volume (positive for a closed, outward-oriented mesh). Returns float."""
    V, F = as_mesh_arrays(V, F)
    P = V[F]
    return float(np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2])).sum() / 6.0)


def bounding_box_diagonal(V):
    """Length of the diagonal of the axis-aligned bounding box of ``V (n, 3)`` (or ``(N,n,3)``)."""
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    if len(V) == 0:
        raise MorphlibError("bounding box of an empty vertex set")
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def edge_difference_operator(E, n):
    """Sparse operator ``D (e, n)`` with ``(D @ V)[k] = V[E[k, 0]] - V[E[k, 1]]``."""
    E = np.asarray(E, dtype=np.int64)
    m = len(E)
    rows = np.repeat(np.arange(m), 2)
    cols = E.ravel()
    vals = np.tile([1.0, -1.0], m)
    return sp.csr_matrix((vals, (rows, cols)), shape=(m, n))

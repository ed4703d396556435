"""Closest-point queries and defect counts of a remeshing on its target surface (Sec. 3.5).

The helpers every remeshing stage shares (:mod:`morphlib.foreign.registration`,
:mod:`morphlib.foreign.surface_fit`, :mod:`morphlib.foreign.untangle`,
:mod:`morphlib.foreign.flip_repair`): closest points near a patch and on the target (the queries
themselves: :mod:`morphlib.geometry.closest`), deterministic surface samples, faces flipped against
the surface they cover (pseudo-normals on edges and vertices) and
self-intersections of the remeshing that are not the target's own.

``target`` is always a :class:`~morphlib.foreign.correspondence.CompatibleClosestPoints` of the
target mesh: its AABB tree, its self-intersecting faces, its pseudo-normal tables and its samples
are built once on first use and cached on it.
"""

import numpy as np

from morphlib.foreign.correspondence import barycentric
from morphlib.geometry.closest import SurfaceTree, closest_points
from morphlib.geometry.mesh import face_normals


def nearby_distances(P, V, F, lo, hi, reach):
    """Distances (k,) of the points ``P (k, 3)``, all inside the box ``[lo, hi]``, to the surface
    ``(V, F)``, searched among the faces whose bounding box comes within ``reach`` of the box.

    Exact: a closest point no farther than ``reach`` lies on such a face, so when every distance
    found is within ``reach`` it is the distance to the whole surface; otherwise the whole surface
    is searched (:func:`closest_points`).
    """
    T = np.asarray(V, dtype=np.float64)[F]
    near = np.flatnonzero(((T.min(1) <= hi + reach) & (T.max(1) >= lo - reach)).all(1))
    if len(near):
        d = SurfaceTree(V, np.asarray(F)[near]).closest(P)[0]
        if d.max() <= reach:
            return d
    return closest_points(P, V, F)[0]


def surface_samples(V, F):
    """Deterministic surface samples: vertices, face centroids and 3 interior points per face.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    (n + 4 m, 3) float64
        The vertices first, then 4 points per face (centroid first).
    """
    W = np.array([[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6],
                  [1 / 6, 1 / 6, 2 / 3]])
    T = V[F]  # (m, 3, 3)
    return np.concatenate([V, np.einsum("sk,mkd->msd", W, T).reshape(-1, 3)])


def target_closest_points(target, P):
    """Closest points of ``P (k, 3)`` on ``target``'s surface (its :attr:`~morphlib.foreign.correspondence.
    CompatibleClosestPoints.tree`, built once).

    Returns
    -------
    dist : (k,) float64
    face : (k,) int64
    C : (k, 3) float64
    """
    return target.tree.closest(P)


def faces_on_target(Vp, target):
    """Faces of the target holding the closest point of each vertex, and whether the vertex
    lies on the target.

    Parameters
    ----------
    Vp : (n, 3) float64
    target : CompatibleClosestPoints

    Returns
    -------
    face : (n,) int64
    on_target : (n,) bool
        False for the unprojected vertices: farther than 1e-9 (diagonals) from the target.
    """
    dist, face, _ = target_closest_points(target, Vp)
    return face, dist < 1e-9


def geodesic_rows(target, which):
    """Template-side landmark geodesic distances of the vertices ``which`` (index array, mask or
    slice) for ``target.query``: ``(k, L)`` float64, or None when the target has no geodesic
    restriction."""
    return None if target.geodesic is None else target.geodesic.G_template[which]


def faces_against_surface(V, F, S_V, S_F, S_N, pseudo=True):
    """(m,) bool: faces of the remeshed ``(V, F)`` whose normal points against the normal of the
    surface ``(S_V, S_F)`` (face normals ``S_N (q, 3)``) at the closest point of their centroid:
    the faces that are flipped on the surface they cover.

    The surface normal at a closest point on an edge or a vertex of the surface is its
    pseudo-normal (the sum of the two faces' normals, the angle-weighted vertex normal;
    Bærentzen & Aanæs 2005), not the normal of whichever incident face the closest-point query
    returns: that choice is arbitrary (tie-breaking of the search), and a centroid above a ridge
    or a crease would be counted flipped or not by it."""
    _, face, C = closest_points(V[F].mean(axis=1), S_V, S_F)
    N = pseudo_normals(S_V, S_F, S_N, face, C) if pseudo else S_N[face]
    return np.einsum("ij,ij->i", face_normals(V, F), N) < 0


def pseudo_normals(S_V, S_F, S_N, face, C, tol=1e-9, cache=None):
    """Normals of the surface ``(S_V (p, 3), S_F (q, 3))`` (face normals ``S_N (q, 3)``) at the
    points ``C (k, 3)`` of the faces ``face (k,)``: the face normal inside a face, the sum of both
    faces' normals on an edge, the angle-weighted vertex normal at a vertex (not normalised: only
    their sign against a direction is used). Returns (k, 3) float64; ``cache`` (a dict) keeps the
    surface's edge table and vertex normals between calls."""
    S_V, S_F = np.asarray(S_V, dtype=np.float64), np.asarray(S_F, dtype=np.int64)
    tri = S_F[face]
    b = barycentric(C, S_V[tri[:, 0]], S_V[tri[:, 1]], S_V[tri[:, 2]])
    N = S_N[face].copy()
    low = b < tol
    k = low.sum(1)
    edge = np.flatnonzero(k == 1)
    if len(edge):
        # the edge opposite the vanishing coordinate; its other face by the sorted edge keys
        opp = np.argmax(low[edge], axis=1)
        a_, b_ = tri[edge, (opp + 1) % 3], tri[edge, (opp + 2) % 3]
        if cache is not None and "edge_keys" in cache:
            key, fof = cache["edge_keys"]
        else:
            E = np.concatenate([S_F[:, [0, 1]], S_F[:, [1, 2]], S_F[:, [2, 0]]])
            key = np.minimum(E[:, 0], E[:, 1]) * len(S_V) + np.maximum(E[:, 0], E[:, 1])
            fof = np.tile(np.arange(len(S_F)), 3)
            order = np.argsort(key, kind="stable")
            key, fof = key[order], fof[order]
            if cache is not None:
                cache["edge_keys"] = (key, fof)
        q = np.minimum(a_, b_) * len(S_V) + np.maximum(a_, b_)
        lo_, hi_ = np.searchsorted(key, q, "left"), np.searchsorted(key, q, "right")
        for i, (l_, h_) in enumerate(zip(lo_, hi_)):
            N[edge[i]] = S_N[fof[l_:h_]].sum(0)
    corner = np.flatnonzero(k >= 2)
    if len(corner):
        VN = None if cache is None else cache.get("vertex_normals")
        if VN is None:
            P = S_V[S_F]
            ang = np.stack([_corner_angle(P[:, j], P[:, (j + 1) % 3], P[:, (j + 2) % 3]) for j in range(3)], axis=1)
            VN = np.zeros_like(S_V)
            for j in range(3):
                np.add.at(VN, S_F[:, j], ang[:, j, None] * S_N)
            if cache is not None:
                cache["vertex_normals"] = VN
        which = np.argmax(b[corner], axis=1)
        N[corner] = VN[tri[corner, which]]
    return N


def _corner_angle(A, B, C):
    """(k,) angles at the corners ``A`` of the triangles ``(A, B, C)`` (rows, each (k, 3))."""
    u, v = B - A, C - A
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))


def flipped_on_target(X, F, target, margin=None, plain=False):
    """:func:`faces_against_surface` of the faces ``F (k, 3)`` of ``X (n, 3)`` on ``target``
    (cached tree and pseudo-normal tables): (k,) bool.

    Parameters
    ----------
    margin : float, optional
        With it, the faces whose unit normal is not at least ``margin`` along the surface's
        (cosine: flipped or standing nearly on edge).
    plain : bool
        Judge by the normal of the face the closest-point search returns instead of the
        pseudo-normal (the untangling's and the coverage's criterion).
    """
    _, face, C = target_closest_points(target, X[F].mean(axis=1))
    if plain:  # the normal of the face the search returns (the untangling's criterion)
        N = target.N[face]
    else:
        cache = getattr(target, "_pseudo_cache", None)
        if cache is None:
            cache = target._pseudo_cache = {}
        N = pseudo_normals(target.V, target.F, target.N, face, C, cache=cache)
    dot = np.einsum("ij,ij->i", face_normals(X, F), N)
    if margin is None:
        return dot < 0
    return dot < margin * np.linalg.norm(N, axis=1)


def own_intersections(X, F, target):
    """(m,) bool: faces of ``(X (n, 3), F (m, 3))`` in a self-intersection that is not the
    target's own (faces lying on a self-intersecting face of the target follow it, e.g. a hand
    through the body)."""
    from morphlib.evaluation.intersections import self_intersecting_faces

    own = getattr(target, "_self_intersecting", None)
    if own is None:
        own = target._self_intersecting = self_intersecting_faces(target.V, target.F)[1]
    mask = self_intersecting_faces(X, F)[1]
    if mask.any() and own.any():
        _, face, _ = target_closest_points(target, X[F[mask]].mean(axis=1))
        mask[np.flatnonzero(mask)[own[face]]] = False
    return mask


def local_distance(X, F, faces, target):
    """Two-way sampled distance (float) between the faces ``faces`` (index array) of
    ``(X (n, 3), F (m, 3))`` and the target near them: their samples to the target, and the
    target's samples within their bounding box (padded by its size) to the whole of ``(X, F)``."""
    S = getattr(target, "_samples", None)
    if S is None:
        S = target._samples = surface_samples(target.V, target.F)
    P = X[F[faces]].reshape(-1, 3)
    lo, hi = P.min(0), P.max(0)
    pad = (hi - lo).max()
    near = S[((S >= lo - pad) & (S <= hi + pad)).all(1)]
    d1 = target_closest_points(target, surface_samples(X, F[faces])[len(X):])[0].max()
    d2 = nearby_distances(near, X, F, lo - pad, hi + pad, pad).max() if len(near) else 0.0
    return max(float(d1), float(d2))


def local_intersections(X, F, faces):
    """Number of intersecting face pairs (not sharing a vertex) of ``(X (n, 3), F (m, 3))`` with
    at least one face among ``faces`` (index array): those faces against every face whose
    bounding box meets theirs."""
    import igl.predicates

    T = X[F]
    lo, hi = T[faces].min(axis=(0, 1)), T[faces].max(axis=(0, 1))
    cand = np.flatnonzero(((T.min(1) <= hi) & (T.max(1) >= lo)).all(1))
    if len(cand) < 2:
        return 0
    _, pairs, _ = igl.predicates.find_self_intersections(np.ascontiguousarray(X, dtype=np.float64),
                                                         np.ascontiguousarray(F[cand]), False)
    pairs = cand[np.asarray(pairs, dtype=np.int64).reshape(-1, 2)]
    if len(pairs) == 0:
        return 0
    A, B = F[pairs[:, 0]], F[pairs[:, 1]]
    pairs = pairs[~(A[:, :, None] == B[:, None, :]).any(axis=(1, 2))]
    inside = np.zeros(len(F), dtype=bool)
    inside[faces] = True
    return int(np.count_nonzero(inside[pairs].any(axis=1)))

"""Local repair of the faces of a remeshing still flipped on its target, and tips (Sec. 3.5, step 5).

:func:`repair_flips` re-solves each patch of flipped faces with its rings by the first of three
local problems whose result makes no new defect: a Tutte re-embedding on the target
(:func:`local_flatten`), a local ARAP toward the template's shape (:func:`local_arap`) or the
untangling's relaxation on the patch (:func:`local_relax`). :func:`reach_tips` pulls single
vertices onto target tips the remeshing does not reach, :func:`pull_outliers` single vertices the
projection held back onto the target. Flips are judged by the pseudo-normal of
the target at the closest point (:func:`~morphlib.foreign.surface_queries.faces_against_surface`).

Arrays: ``Vp (n, 3) float64`` the remeshing, ``F (m, 3) int64`` the template faces, ``rest_V
(n, 3)`` the template's own shape (in the normalised frame of the remeshing or not: ARAP fits its
scale), ``avg (n, n)`` the uniform 1-ring averaging matrix
(:func:`~morphlib.foreign.surface_fit.neighbour_average_matrix`), ``free (n,) bool`` the vertices a
local problem moves, ``faces (k,) int`` the faces around them; ``target`` a
:class:`~morphlib.foreign.correspondence.CompatibleClosestPoints` of the target.
"""

from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from morphlib.foreign.correspondence import barycentric, on_boundary
from morphlib.geometry.closest import closest_points, SurfaceTree
from morphlib.foreign.surface_queries import (faces_against_surface, flipped_on_target, geodesic_rows,
                                              local_distance, local_intersections, surface_samples,
                                              target_closest_points)
from morphlib.geometry.mesh import edges, face_areas, vertex_normals


def _vertex_face_incidence(F, n):
    """(n, m) csr matrix: 1 where vertex i is a corner of face f."""
    return sp.csr_matrix((np.ones(3 * len(F)), (F.ravel(), np.repeat(np.arange(len(F)), 3))),
                         shape=(n, len(F)))


def repair_flips(Vp, F, rest_V, avg, target, tolerance, rings=(1, 2, 3, 4, 6), rounds=3, arap_iterations=6,
                 data_weight=0.1, margin=0.05, snap_distance=0.0):
    """Local repair of the faces still flipped against the target surface
    (:func:`~morphlib.foreign.surface_queries.faces_against_surface`).

    For each connected patch of flipped faces (sharing a vertex), its vertices dilated by
    ``r - 1`` vertex rings (r in ``rings``, smallest first) are solved for with their next ring
    fixed, by the first of these local problems whose result is accepted: :func:`local_flatten`
    (Tutte embedding on the plane of the target under the ring, lifted onto the target faces
    facing that way), :func:`local_arap` (ARAP toward the template's shape with a soft pull
    ``data_weight`` to the target, then compatible projection; again with plain closest-point
    projection), :func:`local_relax` (3, 10, 30 rounds of the untangling's 1-ring averaging on
    the patch). A result is accepted when the patch's faces have no more flipped faces, fewer
    flipped-or-nearly-on-edge ones (flipped counting twice; normal within ``margin`` cosine of
    the surface's tangent plane counting once), no more intersecting face pairs involving them
    (checked locally against the faces near them), and their two-way distance to the target near
    them stays within ``max(before, tolerance)``. ``rounds`` passes over the remaining flipped
    faces. Deterministic (patches in order of their smallest face index).

    Parameters
    ----------
    Vp : (n, 3) float64
    F : (m, 3) int64
    rest_V : (n, 3) float64
        The template's own shape (ARAP's rest shape).
    avg : (n, n) sparse
    target : CompatibleClosestPoints
    tolerance : float
        Distance to the target (bounding-box diagonals) a repair may lose coverage up to.
    rings : sequence of int
    rounds : int
    arap_iterations : int
    data_weight : float
    margin : float
    snap_distance : float
        For :func:`local_relax`'s projection.

    Returns
    -------
    (n, 3) float64
        ``Vp`` itself when no face is flipped, else a repaired copy.
    """
    flipped = faces_against_surface(Vp, F, target.V, target.F, target.N)
    if not flipped.any():
        return Vp
    Vp = Vp.copy()
    n = len(Vp)
    adj = avg.copy()
    adj.data[:] = 1.0
    VF = _vertex_face_incidence(F, n)
    for _ in range(rounds):
        idx = np.flatnonzero(flipped)
        if len(idx) == 0:
            break
        # patches: flipped faces sharing a vertex
        FF = (VF[:, idx].T @ VF[:, idx]).tocsr()
        _, label = connected_components(FF, directed=False)
        changed = False
        for c in range(label.max() + 1):
            patch = idx[label == c]
            if not flipped[patch].any():
                continue
            region = {}  # per ring count: the free vertices, their faces and the figures of Vp on them
            for r, method in ((r, m) for r in rings for m in ("flatten", "arap", "project", 3, 10, 30)):
                if r not in region:
                    free = np.zeros(n, dtype=bool)
                    free[F[patch].ravel()] = True
                    for _ in range(r - 1):
                        free |= (adj @ free.astype(np.float64)) > 0
                    faces = np.flatnonzero((VF[free].sum(0).A1) > 0)
                    region[r] = (free, faces, _Figures(Vp, F, faces, target, margin))
                free, faces, now = region[r]
                if method == "flatten":
                    X = local_flatten(Vp, F, free, faces, target)
                elif not isinstance(method, str):
                    X = local_relax(Vp, F, avg, free, faces, target, method, snap_distance)
                elif method == "arap":
                    X = local_arap(Vp, F, rest_V, free, faces, target, arap_iterations, data_weight)
                else:
                    X = local_arap(Vp, F, rest_V, free, faces, target, arap_iterations, data_weight,
                                   compatible=False)
                if X is None:
                    continue
                # flipped faces count twice, faces standing nearly on edge once (a repair
                # that leaves them barely turned over would not survive small changes)
                new_fl = flipped_on_target(X, F[faces], target)
                if new_fl.sum() > now.flipped or (
                        int(new_fl.sum()) + int(flipped_on_target(X, F[faces], target, margin).sum())
                        >= now.flipped + now.on_edge):
                    continue
                if local_intersections(X, F, faces) > now.intersections:
                    continue
                if local_distance(X, F, faces, target) > max(now.distance, tolerance):
                    continue
                Vp = X
                flipped[faces] = new_fl
                changed = True
                break
        if not changed:
            break
    return Vp


class _Figures:
    """The figures a local repair of ``faces`` is judged against, of the positions ``Vp`` before
    it, each computed once on first use: ``flipped`` and ``on_edge`` (flipped or within
    ``margin`` of the tangent plane) faces, ``intersections`` and ``distance`` (:func:`repair_flips`)."""

    def __init__(self, Vp, F, faces, target, margin):
        self.Vp, self.F, self.faces, self.target, self.margin = Vp, F, faces, target, margin

    @cached_property
    def flipped(self):
        return int(flipped_on_target(self.Vp, self.F[self.faces], self.target).sum())

    @cached_property
    def on_edge(self):
        return int(flipped_on_target(self.Vp, self.F[self.faces], self.target, self.margin).sum())

    @cached_property
    def intersections(self):
        return local_intersections(self.Vp, self.F, self.faces)

    @cached_property
    def distance(self):
        return local_distance(self.Vp, self.F, self.faces, self.target)


def local_flatten(Vp, F, free, faces, target):
    """Positions (n, 3) with the ``free`` vertices of ``faces`` re-placed (see
    :func:`repair_flips`): the patch is flattened onto the plane of the target's mean normal
    under it, the free vertices placed by a uniform Tutte embedding with the others fixed, and
    lifted onto the target faces under them (the target faces near the patch facing that way, as
    a height field over the plane). None when the plane is undefined or a free vertex has no
    target face under it."""
    from scipy.sparse.linalg import splu

    sub = F[faces]
    verts = np.unique(sub)
    fi = verts[free[verts]]
    if len(fi) == 0:
        return None
    # the plane: the target's normal under the fixed ring (the free vertices may lie on the
    # wrong side of a thin part)
    ring = verts[~free[verts]]
    _, tf, _ = target_closest_points(target, Vp[ring if len(ring) else verts])
    nrm = target.N[tf].sum(0)
    length = np.linalg.norm(nrm)
    if length < 1e-12:
        return None
    nrm = nrm / length
    u = np.cross(nrm, [1.0, 0.0, 0.0] if abs(nrm[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(nrm, u)
    origin = Vp[verts].mean(0)
    E = edges(sub)
    E = E[free[E[:, 0]] | free[E[:, 1]]]
    loc = -np.ones(len(Vp), dtype=np.int64)
    loc[fi] = np.arange(len(fi))
    uv = np.stack([(Vp - origin) @ u, (Vp - origin) @ v], axis=1)
    nf = len(fi)
    # uniform Laplacian rows of the free vertices
    i_, j_ = np.concatenate([E[:, 0], E[:, 1]]), np.concatenate([E[:, 1], E[:, 0]])
    keep = loc[i_] >= 0
    i_, j_ = i_[keep], j_[keep]
    deg = np.bincount(loc[i_], minlength=nf).astype(np.float64)
    inner = loc[j_] >= 0
    L = sp.csr_matrix((np.r_[deg, -np.ones(inner.sum())],
                       (np.r_[np.arange(nf), loc[i_][inner]], np.r_[np.arange(nf), loc[j_][inner]])),
                      shape=(nf, nf))
    rhs = np.zeros((nf, 2))
    np.add.at(rhs, loc[i_][~inner], uv[j_[~inner]])
    try:
        lu = splu(L.tocsc())
    except RuntimeError:
        return None
    P2 = np.stack([lu.solve(rhs[:, 0]), lu.solve(rhs[:, 1])], axis=1)
    # target faces under the patch: near it, facing along the plane normal
    T = target.V[target.F]
    lo, hi = Vp[verts].min(0), Vp[verts].max(0)
    pad = 0.5 * (hi - lo).max()
    cand = np.flatnonzero(((T.min(1) <= hi + pad) & (T.max(1) >= lo - pad)).all(1)
                          & (target.N @ nrm > 0.1))
    if len(cand) == 0:
        return None
    T2 = np.stack([(T[cand] - origin) @ u, (T[cand] - origin) @ v], axis=2)  # (c, 3, 2)
    a, b, c = T2[:, 0], T2[:, 1], T2[:, 2]
    d00 = ((b - a) * (b - a)).sum(1)
    d01 = ((b - a) * (c - a)).sum(1)
    d11 = ((c - a) * (c - a)).sum(1)
    den = d00 * d11 - d01 * d01
    ok_face = np.abs(den) > 1e-30
    Q = P2[:, None, :] - a[None]  # (nf, c, 2)
    d20 = (Q * (b - a)[None]).sum(2)
    d21 = (Q * (c - a)[None]).sum(2)
    with np.errstate(divide="ignore", invalid="ignore"):
        wb = (d11 * d20 - d01 * d21) / den
        wc = (d00 * d21 - d01 * d20) / den
    wa = 1 - wb - wc
    inside = (wa >= -1e-9) & (wb >= -1e-9) & (wc >= -1e-9) & ok_face[None]
    if not inside.any(axis=1).all():
        return None
    lift = (wa[..., None] * T[cand][None, :, 0] + wb[..., None] * T[cand][None, :, 1]
            + wc[..., None] * T[cand][None, :, 2])  # (nf, c, 3)
    dist = np.where(inside, np.linalg.norm(lift - Vp[fi][:, None], axis=2), np.inf)
    pick = dist.argmin(1)
    X = Vp.copy()
    X[fi] = lift[np.arange(nf), pick]
    return X


def local_relax(Vp, F, avg, free, faces, target, iterations, snap_distance=0.0):
    """Positions (n, 3) after ``iterations`` rounds of moving the ``free`` vertices (of
    ``faces``, all faces around them) to their 1-ring average and onto the target where
    compatible (the untangling's step, on the patch)."""
    X = Vp.copy()
    idx = np.flatnonzero(free)
    G = geodesic_rows(target, idx)
    A = avg[idx]
    sub = F[faces]
    for _ in range(iterations):
        P = A @ X
        Nf = np.cross(X[sub[:, 1]] - X[sub[:, 0]], X[sub[:, 2]] - X[sub[:, 0]])
        Nv = np.zeros_like(X)
        for k in range(3):
            np.add.at(Nv, sub[:, k], Nf)
        Nv = Nv[idx]
        Nv /= np.maximum(np.linalg.norm(Nv, axis=1, keepdims=True), 1e-300)
        _, _, C, ok = target.query(P, Nv, near=snap_distance, G_P=G)
        X[idx] = np.where(ok[:, None], C, P)
    return X


def local_arap(Vp, F, rest_V, free, faces, target, iterations, data_weight, compatible=True):
    """Positions (n, 3) with the ``free`` vertices of ``faces`` re-solved (see
    :func:`repair_flips`): ``iterations`` rounds of local ARAP toward the template patch of
    ``rest_V`` (scaled and rotated onto the current one) with a soft pull ``data_weight`` to the
    closest target points, then the free vertices onto their compatible closest points
    (``compatible``) or onto their plain closest points. None when the local problem is
    degenerate."""
    from scipy.sparse.linalg import factorized

    sub = F[faces]
    E = edges(sub)
    verts = np.unique(sub)
    fi = np.flatnonzero(free[verts])
    if len(fi) == 0:
        return None
    loc = -np.ones(len(free), dtype=np.int64)
    loc[verts[fi]] = np.arange(len(fi))
    rest, cur = rest_V[verts], Vp[verts]
    pos = -np.ones(len(free), dtype=np.int64)
    pos[verts] = np.arange(len(verts))
    a, b = pos[E[:, 0]], pos[E[:, 1]]
    # scale and rotation of the template patch onto the current one
    rc, cc = rest - rest.mean(0), cur - cur.mean(0)
    s = np.sqrt((cc ** 2).sum() / max((rc ** 2).sum(), 1e-300))
    U, _, Wt = np.linalg.svd(cc.T @ rc)
    R0 = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Wt))]) @ Wt
    R = np.repeat(R0[None], len(verts), axis=0)
    nf = len(fi)
    # edges with at least one free end: (x_a - x_b) = s R (t_a - t_b) (R the mean of both ends)
    use = free[E[:, 0]] | free[E[:, 1]]
    a, b = a[use], b[use]
    la, lb = loc[verts[a]], loc[verts[b]]
    rows = np.arange(len(a))
    Am = []
    for l_, sign in ((la, 1.0), (lb, -1.0)):
        m = l_ >= 0
        Am.append((rows[m], l_[m], np.full(m.sum(), sign)))
    A = sp.csr_matrix((np.concatenate([d[2] for d in Am]), (np.concatenate([d[0] for d in Am]),
                                                           np.concatenate([d[1] for d in Am]))),
                      shape=(len(a), nf))
    W = sp.eye(nf, format="csr") * data_weight
    M = (A.T @ A + W.T @ W).tocsc()
    try:
        solve = factorized(M)
    except RuntimeError:
        return None
    X = Vp.copy()
    fixed_a, fixed_b = la < 0, lb < 0
    for k in range(iterations + 1):
        xv = X[verts]
        if k > 0:  # per-vertex rotations of the template's edges onto the current ones
            S = np.zeros((len(verts), 3, 3))
            er, ec = rest[a] - rest[b], xv[a] - xv[b]
            outer = np.einsum("ei,ej->eij", ec, er)
            np.add.at(S, a, outer)
            np.add.at(S, b, outer)
            U, _, Wt = np.linalg.svd(S)
            d = np.sign(np.linalg.det(U @ Wt))
            U[:, :, 2] *= d[:, None]
            R = U @ Wt
        Re = 0.5 * (R[a] + R[b])
        rhs = s * np.einsum("eij,ej->ei", Re, rest[a] - rest[b])
        rhs[fixed_a] -= xv[a][fixed_a]
        rhs[fixed_b] += xv[b][fixed_b]
        _, _, C = target_closest_points(target, xv[fi])
        B = A.T @ rhs + data_weight ** 2 * C
        Y = np.stack([solve(np.ascontiguousarray(B[:, j])) for j in range(3)], axis=1)
        if not np.isfinite(Y).all():
            return None
        X[verts[fi]] = Y
    Pf = X[verts[fi]]
    Nv = vertex_normals(X, F)[verts[fi]]
    if compatible:
        _, _, C, ok = target.query(Pf, Nv)
    else:  # every free vertex onto its closest point, whatever the normal there
        _, _, C = target_closest_points(target, Pf)
        ok = np.ones(len(Pf), dtype=bool)
    X[verts[fi]] = np.where(ok[:, None], C, Pf)
    return X


def reach_tips(Vp, F, boundary, target, tolerance, rounds=3):
    """Moves single vertices onto the target samples (vertices, face points) still farther than
    ``tolerance`` from the remeshed surface (tips the template does not reach).

    Per such sample, farthest first, the vertex of the nearest remeshed face nearest to it goes
    to the sample (or half-way, projected) when it is no farther than twice the sample's distance
    from it (the sample lies beyond it, not beside it) and that makes no new flipped face and no
    new intersecting face pair among its faces and keeps their samples within ``tolerance`` of
    the target (or no farther than before). Samples whose closest point lies on the template's
    border (a hole the template has, the target has not) are left out; each vertex moves once.

    Parameters
    ----------
    Vp : (n, 3) float64
    F : (m, 3) int64
    boundary : morphlib.foreign.correspondence.Boundary
        Of the template.
    target : CompatibleClosestPoints
    tolerance : float
        Bounding-box diagonals.
    rounds : int
        Passes over the far samples (stops early when one moves nothing).

    Returns
    -------
    (n, 3) float64
        A copy of ``Vp`` with the moved vertices.
    """
    n = len(Vp)
    VF = _vertex_face_incidence(F, n)
    S = surface_samples(target.V, target.F)
    Vp = Vp.copy()
    moved = np.zeros(n, dtype=bool)
    for _ in range(rounds):
        d2, face, C = closest_points(S, Vp, F)
        tri = F[face]
        # not across a border of the template (a hole it has, the target has not)
        border = on_boundary(face, barycentric(C, Vp[tri[:, 0]], Vp[tri[:, 1]], Vp[tri[:, 2]]), F, boundary)
        far = np.flatnonzero((d2 > tolerance) & ~border)
        if len(far) == 0:
            break
        changed = False
        tree = SurfaceTree(Vp, F)
        for s in far[np.argsort(-d2[far], kind="stable")]:
            dist, _, _ = tree.closest(S[s:s + 1])
            if dist[0] <= tolerance:
                continue
            tri = F[face[s]]
            gap = np.linalg.norm(Vp[tri] - S[s], axis=1)
            v = tri[np.argmin(gap)]
            # a tip lies beyond its nearest vertex (about as far from it as from the surface);
            # a sample beside the vertices (the chord of a coarse mesh) is no tip
            if moved[v] or gap.min() > 2.0 * dist[0]:
                continue
            faces = VF[v].indices
            fl0 = int(flipped_on_target(Vp, F[faces], target).sum())
            si0 = local_intersections(Vp, F, faces)
            e0 = local_distance(Vp, F, faces, target)
            for goal in (S[s], None):
                X = Vp.copy()
                if goal is None:
                    X[v] = target_closest_points(target, 0.5 * (Vp[v] + S[s])[None])[2][0]
                else:
                    X[v] = goal
                if flipped_on_target(X, F[faces], target).sum() > fl0:
                    continue
                if local_distance(X, F, faces, target) > max(e0, tolerance):
                    continue
                if local_intersections(X, F, faces) > si0:
                    continue
                Vp, moved[v], changed = X, True, True
                tree = SurfaceTree(Vp, F)
                break
        if not changed:
            break
    return Vp


def pull_outliers(Vp, F, target, tolerance, degenerate_area=0.0, rounds=2):
    """Moves single vertices still farther than ``tolerance`` from the target onto their closest
    point (or half-way there): the other direction of :func:`reach_tips`.

    The final projection holds a vertex back where the normal at its closest point disagrees (a
    face turned away, beside a tip or a thin part), and one such vertex can decide the remeshing's
    Hausdorff distance. Per vertex, farthest first, the move is taken when it makes no new flipped
    face, no new intersecting face pair and no new degenerate face (area below
    ``degenerate_area``) among its faces and leaves their two-way distance to the target no
    larger. Closest points on the target's border (a hole's rim) are left out.

    Parameters
    ----------
    Vp : (n, 3) float64
    F : (m, 3) int64
    target : CompatibleClosestPoints
    tolerance : float
        Bounding-box diagonals.
    degenerate_area : float
        Diagonal² units.
    rounds : int
        Passes (stops early when one moves nothing).

    Returns
    -------
    (n, 3) float64
        A copy of ``Vp`` with the moved vertices.
    """
    VF = _vertex_face_incidence(F, len(Vp))
    Vp = Vp.copy()
    for _ in range(rounds):
        # every normal agrees within ``near=inf``: ``off_rim`` is the query's border test alone
        d, _, C, off_rim = target.query(Vp, np.zeros_like(Vp), near=np.inf)
        far = np.flatnonzero((d > tolerance) & off_rim)
        changed = False
        for v in far[np.argsort(-d[far], kind="stable")]:
            faces = VF[v].indices
            flipped = int(flipped_on_target(Vp, F[faces], target).sum())
            crossing = local_intersections(Vp, F, faces)
            spread = local_distance(Vp, F, faces, target)
            thin = int(np.count_nonzero(face_areas(Vp, F[faces]) < degenerate_area))
            start = Vp[v].copy()
            for step in (1.0, 0.5):
                Vp[v] = start + step * (C[v] - start)
                if not (flipped_on_target(Vp, F[faces], target).sum() > flipped
                        or np.count_nonzero(face_areas(Vp, F[faces]) < degenerate_area) > thin
                        or local_intersections(Vp, F, faces) > crossing
                        or local_distance(Vp, F, faces, target) > spread):
                    changed = True
                    break
            else:
                Vp[v] = start
        if not changed:
            break
    return Vp

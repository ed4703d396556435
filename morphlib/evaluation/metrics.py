"""Morph quality metrics: self-intersections, distortion, volume, smoothness, plausibility.

Every distance is in units of the source's bounding-box diagonal (``scale``), so meshes of
different size compare. Per-frame quantities come from :func:`frame_metrics` (a pandas table),
per-morph summaries from :func:`morph_metrics` (a dict); :class:`MorphMetrics` prepares both once
for many morphs of one source.
"""

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.geometry.mesh import as_mesh_arrays


# --------------------------------------------------------------------------- small helpers
def _check_stack(X, name):
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 3 or X.shape[2] != 3:
        raise MorphlibError(f"{name} must have shape (K, n, 3), got {X.shape}")
    return X


def _diag(V):
    from morphlib.geometry.mesh import bounding_box_diagonal

    d = bounding_box_diagonal(V)
    if not d > 0:
        raise MorphlibError("bounding box diagonal is zero (all vertices coincide)")
    return d


# --------------------------------------------------------------------------- self-intersections
def self_intersecting_faces(V, F, adjacent=False):
    """Intersecting face pairs of a mesh, with exact predicates (libigl, AABB tree).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    adjacent : bool
        Also count pairs that share a vertex or an edge. libigl reports such a pair only when the
        two triangles meet beyond their shared simplex (e.g. an edge-sharing pair folded flat onto
        each other); by default every pair sharing a vertex is ignored, so two triangles sharing
        an edge count none.

    Returns
    -------
    count : int
        Number of intersecting face pairs.
    mask : (m,) bool
        Faces taking part in at least one counted intersection.
    """
    import igl.predicates

    V, F = as_mesh_arrays(V, F)
    mask = np.zeros(len(F), dtype=bool)
    if len(F) < 2:
        return 0, mask
    faces = None if adjacent else _intersection_candidates(V, F)
    if faces is None:
        _, pairs, _ = igl.predicates.find_self_intersections(V, F, False)
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    elif len(faces) < 2:
        return 0, mask
    else:  # the exact search among the faces a floating-point filter could not clear
        _, pairs, _ = igl.predicates.find_self_intersections(V, np.ascontiguousarray(F[faces]), False)
        pairs = faces[np.asarray(pairs, dtype=np.int64).reshape(-1, 2)]
    if not adjacent and len(pairs):
        A, B = F[pairs[:, 0]], F[pairs[:, 1]]
        shares = (A[:, :, None] == B[:, None, :]).any(axis=(1, 2))
        pairs = pairs[~shares]
    mask[pairs.ravel()] = True
    return int(len(pairs)), mask


#: relative margin of the floating-point plane tests of :func:`_intersection_candidates` (their
#: round-off is below 1e-15 of the same bound)
INTERSECTION_FILTER_RTOL = 1e-10


def _intersection_candidates(V, F):
    """Faces (ascending int64) of every pair sharing no vertex that the compiled filter
    :func:`morphlib.solvers.kernels.intersection_candidates` cannot prove apart; every intersecting
    pair sharing no vertex has both faces among them. None where the filter does not apply
    (no numba, non-finite coordinates, or very uneven face sizes)."""
    from morphlib.solvers import kernels

    if not kernels.AVAILABLE or not np.isfinite(V).all():
        return None
    marked = np.zeros(len(F), dtype=bool)
    # about the centroid, so that the tests' round-off scales with the mesh, not its position
    centred = np.ascontiguousarray(V - V.mean(axis=0))
    if kernels.intersection_candidates(centred, F, INTERSECTION_FILTER_RTOL, marked) < 0:
        return None
    return np.flatnonzero(marked)


def self_intersections(V, F, adjacent=False):
    """Number of intersecting face pairs (see :func:`self_intersecting_faces`). Returns int."""
    return self_intersecting_faces(V, F, adjacent=adjacent)[0]


# --------------------------------------------------------------------------- distortion
class DistortionMetrics:
    """Distortion of deformed shapes against one reference mesh (precomputed once).

    Parameters
    ----------
    V_ref : (n, 3) float64
        Reference (rest) shape, normally the morph source.
    F : (m, 3) int64
    clamp : float
        Lower bound of the cotangent weights of the rigidity energy (0 keeps it non-negative).
    """

    def __init__(self, V_ref, F, clamp=0.0):
        from morphlib.geometry.mesh import face_areas, mesh_volume

        self.V_ref, self.F = as_mesh_arrays(V_ref, F)
        self.scale = _diag(self.V_ref)
        self.clamp = clamp
        self.a_ref = face_areas(self.V_ref, self.F)
        self.vol_ref = mesh_volume(self.V_ref - self.V_ref.mean(0), self.F)
        self._face_areas, self._mesh_volume = face_areas, mesh_volume

    def _prepare_edges(self):
        """The edges, their cotangent weights and rest vectors (on the first edge metric)."""
        from morphlib.geometry.mesh import edge_weights
        from morphlib.solvers import kernels

        if hasattr(self, "E"):
            return
        self.E, w = edge_weights(self.V_ref, self.F, clamp=self.clamp)
        # Directed edges i -> j and j -> i, each weighted by w_ij (Eq. 8 rigidity term).
        self._i = np.concatenate([self.E[:, 0], self.E[:, 1]])
        self._j = np.concatenate([self.E[:, 1], self.E[:, 0]])
        self._w = np.concatenate([w, w])
        self._wsum = float(np.abs(self._w).sum())
        self._e_ref = self.V_ref[self._i] - self.V_ref[self._j]
        self.l_ref = np.linalg.norm(self.V_ref[self.E[:, 0]] - self.V_ref[self.E[:, 1]], axis=1)
        self._ring = None
        if kernels.AVAILABLE:  # the directed one-rings of the compiled energy
            indptr, indices, weights = kernels.one_ring_csr(self.E, w, len(self.V_ref))
            self._ring = (indptr, indices, weights, kernels.weighted_rest_edges(indptr, indices, weights, self.V_ref))

    def _as_mesh(self, V):
        V = np.asarray(V, dtype=np.float64)
        if V.shape != self.V_ref.shape:
            raise MorphlibError(f"shape {V.shape} differs from reference shape {self.V_ref.shape}")
        return V

    def arap_energy(self, V):
        """Rigidity energy ``sum_i sum_j w_ij ||e'_ij - R_i e_ij||^2`` with optimal ``R_i``.

        Normalised by ``scale^2 * sum |w_ij|`` (a mean squared edge misfit in bounding-box units).
        Returns float (0 for a rigid motion).
        """
        from morphlib.solvers.rotations import best_rotations

        V = self._as_mesh(V)
        self._prepare_edges()
        if self._ring is not None:
            E = self._compiled_arap_energy(V)
            return max(E, 0.0) / (self.scale**2 * max(self._wsum, 1e-300))
        e_def = V[self._i] - V[self._j]
        C = (self._w[:, None, None] * self._e_ref[:, :, None] * e_def[:, None, :]).reshape(-1, 9)
        # per-vertex sums in edge order: the additions of np.add.at, at a tenth of its cost
        P = np.stack([np.bincount(self._i, weights=C[:, k], minlength=len(V)) for k in range(9)],
                     axis=1).reshape(-1, 3, 3)
        R = best_rotations(P)
        r = e_def - np.einsum("kab,kb->ka", R[self._i], self._e_ref)
        E = float(np.dot(self._w, np.einsum("ka,ka->k", r, r)))
        return max(E, 0.0) / (self.scale**2 * max(self._wsum, 1e-300))

    def _compiled_arap_energy(self, V):
        """The unnormalised energy of :meth:`arap_energy` by the compiled one-ring kernels (the
        same covariances, rotations and residuals, summed per vertex)."""
        from morphlib.solvers import kernels
        from morphlib.solvers.rotations import best_rotations_stacked

        indptr, indices, weights, wE = self._ring
        X = np.ascontiguousarray(V)
        P = np.empty((3, len(X), 3))
        kernels.covariances(indptr, indices, wE, X, P)
        R = np.ascontiguousarray(best_rotations_stacked(P))
        return float(kernels.arap_residual(indptr, indices, weights, self.V_ref, X, R))

    def edge_length_distortion(self, V):
        """Mean over edges of ``|l / l_ref - 1|`` (edges of zero rest length skipped). Float."""
        V = self._as_mesh(V)
        self._prepare_edges()
        l = np.linalg.norm(V[self.E[:, 0]] - V[self.E[:, 1]], axis=1)
        ok = self.l_ref > 0
        return float(np.mean(np.abs(l[ok] / self.l_ref[ok] - 1.0))) if ok.any() else 0.0

    def area_distortion(self, V):
        """Mean over faces of ``|A / A_ref - 1|`` (faces of zero rest area skipped). Float."""
        A = self._face_areas(self._as_mesh(V), self.F)
        ok = self.a_ref > 0
        return float(np.mean(np.abs(A[ok] / self.a_ref[ok] - 1.0))) if ok.any() else 0.0

    def volume_change(self, V):
        """Signed relative volume change ``vol / vol_ref - 1`` (divergence theorem). Float.

        Volumes are taken about each shape's vertex centroid (this matters only for open meshes).
        """
        V = self._as_mesh(V)
        if self.vol_ref == 0:
            raise MorphlibError("reference mesh encloses zero volume")
        return float(self._mesh_volume(V - V.mean(0), self.F) / self.vol_ref - 1.0)

    def volume_change_symmetric(self, V):
        """``r + 1/r - 2``, ``r = vol / vol_ref`` (see :func:`volume_change_symmetric`). Float."""
        V = self._as_mesh(V)
        return _symmetric_volume_ratio(self._mesh_volume(V - V.mean(0), self.F), self.vol_ref,
                                       self.scale)

    def conformal_distortion_mean(self, V, clamp=10.0):
        """Reference-area-weighted mean of :func:`conformal_distortion` over the faces. Float.

        Faces of (near) zero rest area are left out (nan if every face is).
        """
        if not hasattr(self, "_rest_grams"):
            self._rest_grams, self._rest_normals, ok = _rest_edge_grams(self.V_ref, self.F, self.scale)
            self._conformal_ok = ok
            self._conformal_faces = np.flatnonzero(ok)
            self._conformal_w = self.a_ref[self._conformal_faces]
        c = _conformal_from_grams(self._as_mesh(V), self.F, self._rest_grams, self._rest_normals,
                                  self._conformal_ok, clamp)
        w = self._conformal_w
        return float(np.dot(w, c.take(self._conformal_faces)) / w.sum()) if w.sum() > 0 else float("nan")


def arap_energy(V, V_ref, F, clamp=0.0):
    """Normalised rigidity energy of ``V`` against ``V_ref`` (see :class:`DistortionMetrics`)."""
    return DistortionMetrics(V_ref, F, clamp=clamp).arap_energy(V)


def edge_length_distortion(V, V_ref, F):
    """Mean ``|l / l_ref - 1|`` over the edges. Returns float."""
    return DistortionMetrics(V_ref, F).edge_length_distortion(V)


def area_distortion(V, V_ref, F):
    """Mean ``|A / A_ref - 1|`` over the faces. Returns float."""
    return DistortionMetrics(V_ref, F).area_distortion(V)


def volume_change(V, V_ref, F):
    """Relative signed volume change ``vol(V) / vol(V_ref) - 1``. Returns float."""
    return DistortionMetrics(V_ref, F).volume_change(V)


def _symmetric_volume_ratio(vol, vol_ref, scale, rtol=1e-12):
    """``r + 1/r - 2`` for ``r = vol / vol_ref``; nan if ``|vol_ref| <= rtol * scale**3``, inf if
    ``r <= 0`` (collapsed or inverted volume)."""
    if not abs(vol_ref) > rtol * scale**3:
        return float("nan")
    r = vol / vol_ref
    return float(r + 1.0 / r - 2.0) if r > 0 else float("inf")


def volume_change_symmetric(V, V_ref, F):
    """Symmetric volume change ``V_t / V_0 + V_0 / V_t - 2`` of ``V`` against ``V_ref``.

    Unlike :func:`volume_change` (``V_t / V_0 - 1``, which lies in ``[-1, inf)``), shrinking and
    growing by the same factor score the same: with ``r = V_t / V_0``, ``f(r) = f(1 / r)``;
    ``f >= 0`` with equality iff ``r = 1``, and a uniform scale by ``s`` gives ``s^3 + s^-3 - 2``.

    Parameters
    ----------
    V : (n, 3) float64
        Deformed shape.
    V_ref : (n, 3) float64
        Reference shape (normally the morph source).
    F : (m, 3) int64

    Returns
    -------
    float
        Signed volumes (:func:`morphlib.geometry.mesh.mesh_volume`, about each shape's vertex
        centroid, as :func:`volume_change`). nan if the reference encloses (nearly) zero volume
        (``|V_0| <= 1e-12 diag^3``, e.g. an open surface); inf if ``V_t / V_0 <= 0`` (the volume
        collapsed or turned inside out).
    """
    from morphlib.geometry.mesh import bounding_box_diagonal, mesh_volume

    V_ref, F = as_mesh_arrays(V_ref, F)
    V = np.asarray(V, dtype=np.float64)
    if V.shape != V_ref.shape:
        raise MorphlibError(f"shape {V.shape} differs from reference shape {V_ref.shape}")
    return _symmetric_volume_ratio(mesh_volume(V - V.mean(0), F),
                                   mesh_volume(V_ref - V_ref.mean(0), F),
                                   bounding_box_diagonal(V_ref))


def _rest_edge_grams(V_ref, F, scale, rtol=1e-12):
    """Per face of the rest shape: the Gram entries ``(h11, h12, h22)`` of its edges
    ``e1 = v2 - v1``, ``e2 = v3 - v1`` as an (m, 3) array, the normal length ``|e1 x e2|`` (m,),
    and the (m,) mask of faces with ``|n| > rtol * scale**2``."""
    e1, e2, n = _edges_and_normal_length(V_ref, F)
    grams = np.stack([np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e1, e2),
                      np.einsum("ij,ij->i", e2, e2)], axis=1)
    return grams, n, n > rtol * scale**2


def _edges_and_normal_length(V, F):
    v0 = V[F[:, 0]]
    e1, e2 = V[F[:, 1]] - v0, V[F[:, 2]] - v0
    return e1, e2, np.linalg.norm(np.cross(e1, e2), axis=1)


def _conformal_from_grams(V, F, grams, n_ref, ok, clamp):
    # With L the in-plane map of a face (see conformal_distortion), tr(A^T A) / det(A)^(2/3) - 3
    # = |L|_F^2 / det L - 2, and with the rest Gram H, the deformed Gram G and the normal lengths
    # |n|, |n'|: |L|_F^2 = tr(G H^-1) = (g11 h22 - 2 g12 h12 + g22 h11) / |n|^2 and
    # det L = |n'| / |n|.
    e1, e2, n = _edges_and_normal_length(V, F)
    cross_trace = (np.einsum("ij,ij->i", e1, e1) * grams[:, 2]
                   - 2.0 * np.einsum("ij,ij->i", e1, e2) * grams[:, 1]
                   + np.einsum("ij,ij->i", e2, e2) * grams[:, 0])
    out = np.full(len(F), float(clamp))
    pos = (n > 0) & ok
    out[pos] = cross_trace[pos] / (n_ref[pos] * n[pos]) - 2.0
    out = np.clip(out, 0.0, clamp)
    out[~ok] = np.nan
    return out


def conformal_distortion(V, V_ref, F, clamp=10.0):
    """Per-face conformal (angle) distortion of ``V`` against ``V_ref``.

    With the 3x3 deformation gradient ``A = frames(V) @ inv(frames(V_ref))`` of Sumner & Popović
    2004 (:func:`morphlib.geometry.gradients.face_frames`: columns ``e1, e2, n / sqrt|n|``,
    ``n = e1 x e2``), the value is ``tr(A^T A) / det(A)^(2/3) - 3``, clamped to ``[0, clamp]``.

    Why this is the in-plane conformal distortion: let ``L`` be the 2x2 in-plane map taking the
    rest edges to the deformed ones, in orthonormal bases ``(t1, t2)`` of the rest plane and
    ``(t1', t2')`` of the deformed plane with ``t1 x t2 = n / |n|``, ``t1' x t2' = n' / |n'|``;
    its singular values are ``s1 >= s2 > 0`` and ``det L = s1 s2 = |n'| / |n|``. ``A`` maps the
    rest unit normal ``u`` to ``sqrt(|n'| / |n|) u' = sqrt(s1 s2) u'``, so in the bases
    ``(t1, t2, u)`` and ``(t1', t2', u')`` it is ``diag(L, sqrt(s1 s2))``. Hence
    ``tr(A^T A) = s1^2 + s2^2 + s1 s2`` and ``det A = (s1 s2)^(3/2)``, and

        tr(A^T A) / det(A)^(2/3) - 3 = (s1^2 + s2^2) / (s1 s2) + 1 - 3 = s1/s2 + s2/s1 - 2.

    This is 0 iff ``s1 = s2``, i.e. the face moves by a similarity (rotation, translation and
    uniform scale), so the measure sees angle distortion only, not size: it is scale invariant.
    Because the SP04 normal follows the deformed face, ``det A > 0`` for every non-degenerate
    deformed face and a face that flips over is scored by its in-plane shape only; ``det A <= 0``
    (a collapsed face) gets ``clamp``.

    Parameters
    ----------
    V : (n, 3) float64
        Deformed shape.
    V_ref : (n, 3) float64
        Reference (rest) shape, normally the morph source.
    F : (m, 3) int64
    clamp : float
        Upper bound of the per-face value (near-degenerate faces would otherwise dominate).

    Returns
    -------
    (m,) float64
        Per-face distortion in ``[0, clamp]``; nan for faces of (near) zero rest area
        (``|n| <= 1e-12 diag^2``).
    """
    from morphlib.geometry.mesh import bounding_box_diagonal

    V_ref, F = as_mesh_arrays(V_ref, F)
    V = np.asarray(V, dtype=np.float64)
    if V.shape != V_ref.shape:
        raise MorphlibError(f"shape {V.shape} differs from reference shape {V_ref.shape}")
    grams, n_ref, ok = _rest_edge_grams(V_ref, F, bounding_box_diagonal(V_ref))
    return _conformal_from_grams(V, F, grams, n_ref, ok, clamp)


# --------------------------------------------------------------------------- trajectories
def trajectory_smoothness(frames, scale=None):
    """Mean norm of the second differences of the vertex trajectories.

    Parameters
    ----------
    frames : (K, n, 3) float64
    scale : float, optional
        Length unit (default: bounding-box diagonal of ``frames[0]``).

    Returns
    -------
    float
        ``mean_{k, i} ||x_i(k+1) - 2 x_i(k) + x_i(k-1)|| / scale`` (0 for fewer than 3 frames or
        constant-velocity trajectories).
    """
    frames = _check_stack(frames, "frames")
    scale = _diag(frames[0]) if scale is None else float(scale)
    if len(frames) < 3:
        return 0.0
    acc = frames[2:] - 2.0 * frames[1:-1] + frames[:-2]
    return float(np.linalg.norm(acc, axis=2).mean() / scale)


def align_consecutive(frames):
    """Each frame moved rigidly (Kabsch, no scale, no reflection) onto the previous *aligned*
    frame: ``Y_0 = X_0``, ``Y_k = R_k X_k + t_k`` (:func:`morphlib.geometry.align.procrustes`).

    Parameters
    ----------
    frames : (K, n, 3) float64

    Returns
    -------
    (K, n, 3) float64
    """
    from morphlib.geometry.align import procrustes

    Y = np.empty_like(frames)
    Y[0] = frames[0]
    for k in range(1, len(frames)):
        R, t = procrustes(frames[k], Y[k - 1])
        Y[k] = frames[k] @ R.T + t
    return Y


def normalised_roughness(frames, rtol=1e-9):
    """Roughness of a morph after removing rigid motion, per unit path length.

    Each frame is first moved rigidly onto the previous *aligned* frame
    (:func:`align_consecutive`), so that whole-body rotation and translation do not count. Then

        roughness = sum_k ||Y_{k+1} - 2 Y_k + Y_{k-1}|| / sum_k ||Y_{k+1} - Y_k||

    with Frobenius norms over all vertices: the acceleration of the aligned path per unit of its
    length.

    Properties: dimensionless and scale invariant (``s * frames`` gives the same value);
    invariant to one rigid motion of all frames and to a different rigid motion of each frame.
    Any path whose aligned frames move at constant velocity gives 0: the straight line between
    the end shapes at constant speed (when its increments carry no rotation, e.g. a linear
    stretch of the shape; the blend of a shape and its rotated copy is not straight once
    aligned), but equally any other constant-velocity motion, so 0 says nothing about whether the
    in-between shapes are plausible; only about kinks and changes of speed (a kink or
    stop-and-go timing gives > 0). It depends on the frame spacing (it is a per-step measure).

    Parameters
    ----------
    frames : (K, n, 3) float64
    rtol : float
        A path shorter than ``rtol * (K - 1) * ||Y_0 - centroid||`` (a purely rigid motion, up
        to rounding) has roughness 0.

    Returns
    -------
    float
        ``>= 0``; 0 for fewer than 3 frames.
    """
    frames = _check_stack(frames, "frames")
    K = len(frames)
    if K < 3:
        return 0.0
    Y = align_consecutive(frames)
    length = np.linalg.norm(np.diff(Y, axis=0).reshape(K - 1, -1), axis=1).sum()
    acc = np.linalg.norm((Y[2:] - 2.0 * Y[1:-1] + Y[:-2]).reshape(K - 2, -1), axis=1).sum()
    size = np.linalg.norm(Y[0] - Y[0].mean(axis=0))
    if not length > rtol * (K - 1) * size:
        return 0.0
    return float(acc / length)


def excess_beyond_ends(vals):
    """``max(0, max(vals) - max(vals[0], vals[-1]))``; nan if any value is nan."""
    vals = np.asarray(vals, dtype=np.float64)
    if np.isnan(vals).any():
        return float("nan")
    top, ends = vals.max(), max(vals[0], vals[-1])
    return 0.0 if top <= ends else float(top - ends)


class ShapePool:
    """Shapes that frames are measured against by :func:`nearest_distance`, prepared once.

    The pool's centred shapes, their squared norms and their vertex-major layout for the Kabsch
    cross-covariances; pass it instead of the array when several stacks of frames are measured
    against the same pool (the realism protocol's held-out poses).

    Parameters
    ----------
    shapes : (P, n, 3) float64
    """

    def __init__(self, shapes):
        self.shapes = _check_stack(shapes, "pool")
        P, n, _ = self.shapes.shape
        centred = self.shapes - self.shapes.mean(axis=1, keepdims=True)
        self.norms = np.einsum("kia,kia->k", centred, centred)
        self.flat = np.ascontiguousarray(np.transpose(centred, (1, 0, 2)).reshape(n, 3 * P))  # (n, 3P)

    def __len__(self):
        return len(self.shapes)


def _aligned_sq_residuals(A, B, chunk=64):
    """Kabsch residual ``min_R,t sum ||a - (R b + t)||^2`` for every pair: (len(A), len(B)).
    ``B`` may be a :class:`ShapePool`."""
    pool = B if isinstance(B, ShapePool) else ShapePool(B)
    Ac = A - A.mean(axis=1, keepdims=True)
    K, n, _ = A.shape
    na = np.einsum("kia,kia->k", Ac, Ac)
    nb = pool.norms
    Af = np.transpose(Ac, (0, 2, 1)).reshape(3 * K, n)
    out = np.empty((K, len(pool)))
    for lo in range(0, len(pool), chunk):
        P = min(chunk, len(pool) - lo)
        Bf = pool.flat[:, 3 * lo:3 * (lo + P)]
        H = (Af @ Bf).reshape(K, 3, P, 3).transpose(0, 2, 1, 3)  # H[k,p] = sum_i a_i b_i^T
        sigma = np.linalg.svd(H, compute_uv=False)
        d = np.sign(np.linalg.det(H))
        trace = sigma[..., 0] + sigma[..., 1] + np.where(d < 0, -1.0, 1.0) * sigma[..., 2]
        out[:, lo:lo + P] = na[:, None] + nb[None, lo:lo + P] - 2.0 * trace
    return np.maximum(out, 0.0)


def nearest_distance(frames, pool, align=True, scale=None, return_index=False):
    """Eq.-1 distance of each frame to its nearest pool shape.

    Parameters
    ----------
    frames : (K, n, 3) float64
    pool : (P, n, 3) float64 or ShapePool
        Database or held-out shapes (a :class:`ShapePool` when measured against repeatedly).
    align : bool
        Align each pool shape rigidly onto each frame first (Kabsch, no scale, no reflection).
    scale : float, optional
        Length unit (default: bounding-box diagonal of ``frames[0]``).
    return_index : bool
        Also return the index of the nearest pool shape.

    Returns
    -------
    dist : (K,) float64
        ``min_p dbar(frame_k, pool_p) / scale`` with ``dbar = sqrt(sum_i ||.||^2 / n)``.
    index : (K,) int64
        Only with ``return_index``.
    """
    from morphlib.geometry.align import procrustes_batch

    frames = _check_stack(frames, "frames")
    prepared = pool if isinstance(pool, ShapePool) else None
    pool = prepared.shapes if prepared is not None else _check_stack(pool, "pool")
    if frames.shape[1] != pool.shape[1]:
        raise MorphlibError(
            f"frames have {frames.shape[1]} vertices but the pool has {pool.shape[1]}")
    if len(pool) == 0:
        raise MorphlibError("empty pool of shapes")
    scale = _diag(frames[0]) if scale is None else float(scale)
    if align:
        sq = _aligned_sq_residuals(frames, prepared if prepared is not None else pool)
    else:
        from morphlib.offline.distance import pairwise_sq_distance

        sq = pairwise_sq_distance(frames, pool)
    index = np.argmin(sq, axis=1)
    # The closed forms above lose precision near zero: recompute the winners explicitly.
    best = pool[index]
    if align:
        R, t = procrustes_batch(best, frames)
        best = np.einsum("kni,kji->knj", best, R) + t[:, None, :]
    dist = np.sqrt(np.mean(np.sum((frames - best) ** 2, axis=2), axis=1)) / scale
    return (dist, index) if return_index else dist


def sequence_distance(frames_a, frames_b, align=True, scale=None, ab=None):
    """Symmetric mean nearest-frame distance between two sequences (fidelity protocol).

    ``0.5 * (mean_k nearest(a_k, b) + mean_l nearest(b_l, a))`` in units of ``scale`` (default:
    bounding-box diagonal of ``frames_a[0]``). ``ab (len(frames_a),)``, optional: the first
    nearest distances, when already measured (:func:`nearest_distance` with the same ``align``
    and ``scale``). Returns float.
    """
    frames_a = _check_stack(frames_a, "frames_a")
    frames_b = _check_stack(frames_b, "frames_b")
    scale = _diag(frames_a[0]) if scale is None else float(scale)
    if ab is None:
        ab = nearest_distance(frames_a, frames_b, align=align, scale=scale)
    elif np.shape(ab) != (len(frames_a),):
        raise MorphlibError(f"{np.shape(ab)} nearest distances given for {len(frames_a)} frames")
    ba = nearest_distance(frames_b, frames_a, align=align, scale=scale)
    return float(0.5 * (ab.mean() + ba.mean()))


# --------------------------------------------------------------------------- tables
class MorphMetrics:
    """Metrics of morphs from one source shape, against the same pools, prepared once.

    The distortion references of the source, the pools of :class:`ShapePool` and the
    self-intersection counts of shapes already seen (every morph of one experiment starts at the
    source and usually ends at the target) are shared by every morph measured.

    Parameters
    ----------
    F : (m, 3) int64
    source, database, heldout, adjacent, align
        As in :func:`frame_metrics`.
    """

    def __init__(self, F, source, database=None, heldout=None, adjacent=False, align=True):
        self.distortion = DistortionMetrics(source, F)
        self.F, self.source, self.scale = self.distortion.F, self.distortion.V_ref, self.distortion.scale
        self.database = None if database is None else ShapePool(database)
        self.heldout = None if heldout is None else ShapePool(heldout)
        self.adjacent, self.align = adjacent, align
        self._intersections = {}

    def self_intersections(self, V):
        """:func:`self_intersections` of ``V (n, 3)``, counted once per distinct shape. Returns int."""
        import hashlib

        V = np.ascontiguousarray(V, dtype=np.float64)
        key = hashlib.blake2b(V.tobytes(), digest_size=16).digest()
        if key not in self._intersections:
            self._intersections[key] = self_intersections(V, self.F, adjacent=self.adjacent)
        return self._intersections[key]

    def frame_table(self, frames, times=None):
        """Per-frame metrics of one morph: see :func:`frame_metrics`. Returns pandas.DataFrame."""
        import pandas as pd

        frames = _check_stack(frames, "frames")
        D = self.distortion
        if frames.shape[1:] != D.V_ref.shape:
            raise MorphlibError(
                f"frames of shape {frames.shape[1:]} do not match source {D.V_ref.shape}")
        K = len(frames)
        times = np.linspace(0.0, 1.0, K) if times is None else np.asarray(times, dtype=np.float64)
        if times.shape != (K,):
            raise MorphlibError(f"{len(times)} times given for {K} frames")
        table = {
            "frame": np.arange(K),
            "t": times,
            "self_intersections": [self.self_intersections(X) for X in frames],
            "arap_energy": [D.arap_energy(X) for X in frames],
            "edge_distortion": [D.edge_length_distortion(X) for X in frames],
            "area_distortion": [D.area_distortion(X) for X in frames],
            "volume_change": [D.volume_change(X) for X in frames],
            "volume_change_sym": [D.volume_change_symmetric(X) for X in frames],
            "conformal_distortion": [D.conformal_distortion_mean(X) for X in frames],
        }
        if self.database is not None:
            table["db_distance"] = nearest_distance(frames, self.database, align=self.align, scale=D.scale)
        if self.heldout is not None:
            table["heldout_distance"] = nearest_distance(frames, self.heldout, align=self.align, scale=D.scale)
        return pd.DataFrame(table)

    def summary(self, frames, table=None, times=None):
        """Per-morph summary of one morph: see :func:`morph_metrics`. ``table``: its
        :meth:`frame_table`, when already computed. Returns dict."""
        frames = _check_stack(frames, "frames")
        if len(frames) == 0:
            raise MorphlibError("a morph needs at least one frame")
        if table is None:
            table = self.frame_table(frames, times=times)
        si = table["self_intersections"].to_numpy()
        source_si = int(self.self_intersections(self.source))
        ends = max(source_si, int(si[-1]))
        out = {
            "n_frames": int(len(frames)),
            "source_self_intersections": source_si,
            "target_self_intersections": int(si[-1]),
            "frames_with_self_intersections": int((si > 0).sum()),
            "self_intersections_total": int(si.sum()),
            "self_intersections_max": int(si.max()),
            "self_intersections_excess_max": int(max(si.max() - ends, 0)),
        }
        for col in ("arap_energy", "edge_distortion", "area_distortion"):
            vals = table[col].to_numpy()
            out[f"{col}_max"] = float(vals.max())
            out[f"{col}_mean"] = float(vals.mean())
            out[f"{col}_excess_max"] = float(max(vals.max() - max(vals[0], vals[-1]), 0.0))
        vol = np.abs(table["volume_change"].to_numpy())
        out["volume_change_max_abs"] = float(vol.max())
        out["volume_change_mean_abs"] = float(vol.mean())
        out["volume_change_excess_max_abs"] = float(max(vol.max() - max(vol[0], vol[-1]), 0.0))
        out["smoothness"] = trajectory_smoothness(frames, scale=self.scale)
        out["roughness"] = normalised_roughness(frames)
        for col in ("volume_change_sym", "conformal_distortion"):
            if col in table:
                vals = table[col].to_numpy(dtype=np.float64)
                out[f"{col}_max"] = float(vals.max())
                out[f"{col}_excess_max"] = excess_beyond_ends(vals)
        for col in ("db_distance", "heldout_distance"):
            if col in table:
                vals = table[col].to_numpy()
                out[f"{col}_max"] = float(vals.max())
                out[f"{col}_mean"] = float(vals.mean())
        if self.heldout is not None:
            # the table's heldout_distance is the first half (same alignment and unit)
            out["heldout_sequence_distance"] = sequence_distance(
                frames, self.heldout.shapes, align=self.align, scale=self.scale,
                ab=table["heldout_distance"].to_numpy() if "heldout_distance" in table else None)
        return out


def frame_metrics(frames, F, source, database=None, heldout=None, times=None,
                  adjacent=False, align=True):
    """Per-frame metrics of a morph (one call of :meth:`MorphMetrics.frame_table`).

    Parameters
    ----------
    frames : (K, n, 3) float64
    F : (m, 3) int64
    source : (n, 3) float64
        Reference shape of the distortion metrics and of the length unit (its bbox diagonal).
    database : (N, n, 3) float64, optional
        Plausibility pool: adds ``db_distance`` (nearest database shape, Eq. 1, aligned).
    heldout : (H, n, 3) float64, optional
        Ground-truth pool: adds ``heldout_distance`` (nearest held-out shape).
    times : (K,) float64, optional
        Frame times (default ``linspace(0, 1, K)``).
    adjacent, align : bool
        As in :func:`self_intersecting_faces` and :func:`nearest_distance`.

    Returns
    -------
    pandas.DataFrame
        One row per frame: ``frame``, ``t``, ``self_intersections``, ``arap_energy``,
        ``edge_distortion``, ``area_distortion``, ``volume_change``, ``volume_change_sym``
        (:func:`volume_change_symmetric`), ``conformal_distortion`` (source-area-weighted mean of
        :func:`conformal_distortion`, clamp 10) [, ``db_distance``] [, ``heldout_distance``].
    """
    return MorphMetrics(F, source, database=database, heldout=heldout, adjacent=adjacent,
                        align=align).frame_table(frames, times=times)


def morph_metrics(frames, F, source, database=None, heldout=None, times=None,
                  adjacent=False, align=True, table=None):
    """Per-morph summary of :func:`frame_metrics` (one call of :meth:`MorphMetrics.summary`).

    Parameters
    ----------
    As :func:`frame_metrics`; ``table`` may pass an already computed per-frame table.

    Returns
    -------
    dict of str -> float or int
        ``n_frames``; ``source_self_intersections``, ``target_self_intersections`` (last
        frame); ``frames_with_self_intersections``, ``self_intersections_total`` / ``_max`` (over
        all frames) and ``self_intersections_excess_max`` (the max beyond what the end shapes
        already have); ``arap_energy_max`` / ``_mean``,
        ``edge_distortion_max`` / ``_mean``, ``area_distortion_max`` / ``_mean``,
        ``volume_change_max_abs`` / ``_mean_abs``, and for each of these four the ``_excess``
        max (how far the worst frame exceeds the worse of the two end frames, >= 0);
        ``smoothness`` (:func:`trajectory_smoothness`); ``roughness``
        (:func:`normalised_roughness`); ``volume_change_sym_max`` / ``_excess_max`` and
        ``conformal_distortion_max`` / ``_excess_max`` (the excess beyond the larger of the first
        and last frames' values, i.e. of 0 and the target's when the first frame is the source;
        nan propagates);
        with a database ``db_distance_max`` / ``_mean``; with held-out shapes
        ``heldout_distance_max`` / ``_mean`` and ``heldout_sequence_distance``
        (:func:`sequence_distance`).
    """
    return MorphMetrics(F, source, database=database, heldout=heldout, adjacent=adjacent,
                        align=align).summary(frames, table=table, times=times)

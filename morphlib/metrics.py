"""Morph quality metrics: self-intersections, distortion, volume, smoothness, plausibility.

Every distance is in units of the source's bounding-box diagonal (``scale``), so meshes of
different size compare. Per-frame quantities come from :func:`frame_metrics` (a pandas table),
per-morph summaries from :func:`morph_metrics` (a dict).
"""

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.geometry import as_mesh_arrays


# --------------------------------------------------------------------------- small helpers
def _check_stack(X, name):
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 3 or X.shape[2] != 3:
        raise MorphlibError(f"{name} must have shape (K, n, 3), got {X.shape}")
    return X


def _diag(V):
    from morphlib.geometry import bounding_box_diagonal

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
    _, pairs, _ = igl.predicates.find_self_intersections(V, F, False)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if not adjacent and len(pairs):
        A, B = F[pairs[:, 0]], F[pairs[:, 1]]
        shares = (A[:, :, None] == B[:, None, :]).any(axis=(1, 2))
        pairs = pairs[~shares]
    mask[pairs.ravel()] = True
    return int(len(pairs)), mask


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
        from morphlib.geometry import edge_weights, face_areas, mesh_volume

        self.V_ref, self.F = as_mesh_arrays(V_ref, F)
        self.scale = _diag(self.V_ref)
        self.E, w = edge_weights(self.V_ref, self.F, clamp=clamp)
        # Directed edges i -> j and j -> i, each weighted by w_ij (Eq. 8 rigidity term).
        self._i = np.concatenate([self.E[:, 0], self.E[:, 1]])
        self._j = np.concatenate([self.E[:, 1], self.E[:, 0]])
        self._w = np.concatenate([w, w])
        self._wsum = float(np.abs(self._w).sum())
        self._e_ref = self.V_ref[self._i] - self.V_ref[self._j]
        self.l_ref = np.linalg.norm(self.V_ref[self.E[:, 0]] - self.V_ref[self.E[:, 1]], axis=1)
        self.a_ref = face_areas(self.V_ref, self.F)
        self.vol_ref = mesh_volume(self.V_ref - self.V_ref.mean(0), self.F)
        self._face_areas, self._mesh_volume = face_areas, mesh_volume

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
        from morphlib.rotations import best_rotations

        V = self._as_mesh(V)
        e_def = V[self._i] - V[self._j]
        P = np.zeros((len(V), 3, 3))
        np.add.at(P, self._i, self._w[:, None, None] * self._e_ref[:, :, None] * e_def[:, None, :])
        R = best_rotations(P)
        r = e_def - np.einsum("kab,kb->ka", R[self._i], self._e_ref)
        E = float(np.dot(self._w, np.einsum("ka,ka->k", r, r)))
        return max(E, 0.0) / (self.scale**2 * max(self._wsum, 1e-300))

    def edge_length_distortion(self, V):
        """Mean over edges of ``|l / l_ref - 1|`` (edges of zero rest length skipped). Float."""
        V = self._as_mesh(V)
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


def _aligned_sq_residuals(A, B, chunk=64):
    """Kabsch residual ``min_R,t sum ||a - (R b + t)||^2`` for every pair: (len(A), len(B))."""
    Ac = A - A.mean(axis=1, keepdims=True)
    Bc = B - B.mean(axis=1, keepdims=True)
    K, n, _ = A.shape
    na = np.einsum("kia,kia->k", Ac, Ac)
    nb = np.einsum("kia,kia->k", Bc, Bc)
    Af = np.transpose(Ac, (0, 2, 1)).reshape(3 * K, n)
    out = np.empty((K, len(B)))
    for lo in range(0, len(B), chunk):
        blk = Bc[lo:lo + chunk]
        P = len(blk)
        Bf = np.transpose(blk, (1, 0, 2)).reshape(n, 3 * P)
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
    pool : (P, n, 3) float64
        Database or held-out shapes.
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
    from morphlib.align import procrustes_batch

    frames = _check_stack(frames, "frames")
    pool = _check_stack(pool, "pool")
    if frames.shape[1] != pool.shape[1]:
        raise MorphlibError(
            f"frames have {frames.shape[1]} vertices but the pool has {pool.shape[1]}")
    if len(pool) == 0:
        raise MorphlibError("empty pool of shapes")
    scale = _diag(frames[0]) if scale is None else float(scale)
    if align:
        sq = _aligned_sq_residuals(frames, pool)
    else:
        from morphlib.distance import pairwise_sq_distance

        sq = pairwise_sq_distance(frames, pool)
    index = np.argmin(sq, axis=1)
    # The closed forms above lose precision near zero: recompute the winners explicitly.
    best = pool[index]
    if align:
        R, t = procrustes_batch(best, frames)
        best = np.einsum("kni,kji->knj", best, R) + t[:, None, :]
    dist = np.sqrt(np.mean(np.sum((frames - best) ** 2, axis=2), axis=1)) / scale
    return (dist, index) if return_index else dist


def sequence_distance(frames_a, frames_b, align=True, scale=None):
    """Symmetric mean nearest-frame distance between two sequences (fidelity protocol).

    ``0.5 * (mean_k nearest(a_k, b) + mean_l nearest(b_l, a))`` in units of ``scale`` (default:
    bounding-box diagonal of ``frames_a[0]``). Returns float.
    """
    frames_a = _check_stack(frames_a, "frames_a")
    frames_b = _check_stack(frames_b, "frames_b")
    scale = _diag(frames_a[0]) if scale is None else float(scale)
    ab = nearest_distance(frames_a, frames_b, align=align, scale=scale)
    ba = nearest_distance(frames_b, frames_a, align=align, scale=scale)
    return float(0.5 * (ab.mean() + ba.mean()))


# --------------------------------------------------------------------------- tables
def frame_metrics(frames, F, source, database=None, heldout=None, times=None,
                  adjacent=False, align=True):
    """Per-frame metrics of a morph.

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
        ``edge_distortion``, ``area_distortion``, ``volume_change`` [, ``db_distance``]
        [, ``heldout_distance``].
    """
    import pandas as pd

    frames = _check_stack(frames, "frames")
    D = DistortionMetrics(source, F)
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
        "self_intersections": [self_intersections(X, D.F, adjacent=adjacent) for X in frames],
        "arap_energy": [D.arap_energy(X) for X in frames],
        "edge_distortion": [D.edge_length_distortion(X) for X in frames],
        "area_distortion": [D.area_distortion(X) for X in frames],
        "volume_change": [D.volume_change(X) for X in frames],
    }
    if database is not None:
        table["db_distance"] = nearest_distance(frames, database, align=align, scale=D.scale)
    if heldout is not None:
        table["heldout_distance"] = nearest_distance(frames, heldout, align=align, scale=D.scale)
    return pd.DataFrame(table)


def morph_metrics(frames, F, source, database=None, heldout=None, times=None,
                  adjacent=False, align=True, table=None):
    """Per-morph summary of :func:`frame_metrics`.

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
        ``smoothness`` (:func:`trajectory_smoothness`);
        with a database ``db_distance_max`` / ``_mean``; with held-out shapes
        ``heldout_distance_max`` / ``_mean`` and ``heldout_sequence_distance``
        (:func:`sequence_distance`).
    """
    frames = _check_stack(frames, "frames")
    if len(frames) == 0:
        raise MorphlibError("a morph needs at least one frame")
    if table is None:
        table = frame_metrics(frames, F, source, database=database, heldout=heldout,
                              times=times, adjacent=adjacent, align=align)
    scale = _diag(np.asarray(source, dtype=np.float64))
    si = table["self_intersections"].to_numpy()
    ends = max(int(self_intersections(source, F, adjacent=adjacent)), int(si[-1]))
    out = {
        "n_frames": int(len(frames)),
        "source_self_intersections": int(self_intersections(source, F, adjacent=adjacent)),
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
    out["smoothness"] = trajectory_smoothness(frames, scale=scale)
    for col in ("db_distance", "heldout_distance"):
        if col in table:
            vals = table[col].to_numpy()
            out[f"{col}_max"] = float(vals.max())
            out[f"{col}_mean"] = float(vals.mean())
    if heldout is not None:
        out["heldout_sequence_distance"] = sequence_distance(frames, heldout, align=align,
                                                             scale=scale)
    return out

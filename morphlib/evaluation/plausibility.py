"""Plausibility: distance of frames to the nearest shape of a pool (Eq. 1, rigidly aligned), between sequences."""

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.evaluation._common import _check_stack, _diag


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

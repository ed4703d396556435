"""Smoothness along a morph: second differences of the trajectories, roughness after rigid alignment."""

import numpy as np

from morphlib.evaluation._common import _check_stack, _diag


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

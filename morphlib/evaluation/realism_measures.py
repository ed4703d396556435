"""Measures of one morph in the realism protocols: nearest held-out poses, the real motion, shape, order."""

import numpy as np


def shape_quality(frames, F):
    """Roughness (:func:`morphlib.evaluation.trajectories.normalised_roughness`) and, beyond the end shapes, the
    worst symmetric volume change and mean conformal distortion of a morph's frames (K, n, 3)."""
    from morphlib.evaluation.distortion import DistortionMetrics
    from morphlib.evaluation.trajectories import excess_beyond_ends, normalised_roughness

    D = DistortionMetrics(frames[0], F)
    volume = [D.volume_change_symmetric(X) for X in frames]
    conformal = [D.conformal_distortion_mean(X) for X in frames]
    return {"roughness": normalised_roughness(frames), "volume_change": excess_beyond_ends(volume),
            "conformal": excess_beyond_ends(conformal)}


def frame_realism(frames, heldout, scale):
    """Distances of the in-between frames of ``frames (K, n, 3)`` to the nearest of
    ``heldout (H, n, 3)`` (or its :class:`morphlib.evaluation.plausibility.ShapePool`): ``(mean, worst)`` in
    units of ``scale``."""
    from morphlib.evaluation.plausibility import nearest_distance

    d = nearest_distance(frames[1:-1], heldout, scale=scale)
    return float(d.mean()), float(d.max())


def timed_distance(frames, captured, scale):
    """Mean Eq.-1 distance of the in-between frames to the captured motion at the same times,
    each aligned rigidly onto it (Kabsch), in units of ``scale``."""
    from morphlib.geometry.align import procrustes_batch

    X, Y = np.asarray(frames[1:-1], dtype=np.float64), np.asarray(captured[1:-1], dtype=np.float64)
    R, t = procrustes_batch(X, Y)
    moved = np.einsum("kni,kji->knj", X, R) + t[:, None, :]
    return float(np.sqrt(((moved - Y) ** 2).sum(-1).mean(-1)).mean() / scale)


def motion_measures(frames, truth, captured, scale):
    """The measures of the motion protocols for one morph.

    Parameters
    ----------
    frames : (K, n, 3) float64
        The morph, source first and target last.
    truth : (T, n, 3) float64
        The real frames from the source to the target.
    captured : (K, n, 3) float64
        The real motion at the morph's frame times (:func:`morphlib.evaluation.realism.captured_frames`).
    scale : float

    Returns
    -------
    dict
        ``set``: the symmetric pose-set distance between the in-between frames and the real ones
        (``truth[1:-1]``; :func:`morphlib.evaluation.plausibility.sequence_distance`, after rigid alignment); ``timed``:
        :func:`timed_distance`; ``roughness`` and ``captured_roughness``
        (:func:`morphlib.evaluation.trajectories.normalised_roughness`).
    """
    from morphlib.evaluation.plausibility import sequence_distance
    from morphlib.evaluation.trajectories import normalised_roughness

    return {"set": sequence_distance(np.asarray(frames[1:-1]), np.asarray(truth[1:-1]), scale=scale),
            "timed": timed_distance(frames, captured, scale),
            "roughness": normalised_roughness(np.asarray(frames)),
            "captured_roughness": normalised_roughness(np.asarray(captured))}


def reversed_references(order):
    """Whether the sequence positions of a path's references run backwards: at least two
    references and a negative rank correlation with their order on the path."""
    order = np.asarray(order, dtype=np.float64)
    if len(order) < 2:
        return False
    ranks = np.argsort(np.argsort(order, kind="stable"), kind="stable").astype(np.float64)
    steps = np.arange(len(order), dtype=np.float64)
    return bool(np.corrcoef(ranks, steps)[0, 1] < 0) if np.ptp(ranks) > 0 else False

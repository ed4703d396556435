"""Shared input checks, rigid pre-alignment and the frame-stack interface of the baselines."""

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.geometry.mesh import as_mesh_arrays


def check_pair(source, target, F):
    """Validate a source/target pair with shared connectivity.

    Returns
    -------
    source, target : (n, 3) float64
    F : (m, 3) int64
    """
    source, F = as_mesh_arrays(source, F, what="source")
    target = np.asarray(target, dtype=np.float64)
    if target.shape != source.shape:
        raise MorphlibError(f"target shape {target.shape} differs from source shape {source.shape}")
    if len(F) == 0:
        raise MorphlibError("a source/target pair needs at least one face")
    if not (np.isfinite(source).all() and np.isfinite(target).all()):
        raise MorphlibError("source or target has non-finite coordinates")
    return source, target, F


def align_to_source(source, target):
    """``target`` moved rigidly onto ``source`` (Procrustes, no scale, no reflection): (n, 3)."""
    from morphlib.geometry.align import procrustes

    R, t = procrustes(target, source)
    return target @ R.T + t


class PairInterpolator:
    """Base class: an interpolator between two shapes with ``.frame(t)`` and ``.frames(ts)``.

    Parameters
    ----------
    source, target : (n, 3) float64
    F : (m, 3) int64
    align : bool
        Move the target rigidly onto the source first (Procrustes: rotation + translation, no
        scale, no reflection), so every frame is in the source's position and orientation.

    Subclasses implement :meth:`frame`; ``target`` is the target as used (aligned when ``align``).
    """

    def __init__(self, source, target, F, align=True):
        self.source, target, self.F = check_pair(source, target, F)
        self.target = align_to_source(self.source, target) if align else target

    def frame(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def frames(self, ts):
        """Frames at the times ``ts``.

        Parameters
        ----------
        ts : (T,) array_like of float

        Returns
        -------
        (T, n, 3) float64
        """
        ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
        if ts.ndim != 1:
            raise MorphlibError(f"times must be a 1-D sequence, got shape {ts.shape}")
        if len(ts) == 0:
            return np.empty((0,) + self.source.shape)
        return np.stack([self.frame(float(t)) for t in ts])


class MemoizedFrames(PairInterpolator):
    """An interpolator whose frames are computed once per time and then reused.

    Several baselines that start from the same rotation-aware frames (ARAP and space-time start
    from Poisson's) share one of these, so the start frames of a pair are solved once.

    Parameters
    ----------
    interpolator : PairInterpolator
        Its ``source``, ``target`` and ``F`` are exposed unchanged.

    Attributes
    ----------
    seconds : float
        Time spent computing frames so far (the shared cost a user of the frames depends on).
    """

    def __init__(self, interpolator):  # the pair is the interpolator's, already checked
        self.interpolator = interpolator
        self.source, self.target, self.F = interpolator.source, interpolator.target, interpolator.F
        self.seconds = 0.0
        self._frames = {}

    def frame(self, t):
        """Frame at time ``t``: (n, 3) float64 (a copy of the stored one)."""
        import time

        t = float(t)
        if t not in self._frames:
            start = time.perf_counter()
            self._frames[t] = np.asarray(self.interpolator.frame(t), dtype=np.float64)
            self.seconds += time.perf_counter() - start
        return self._frames[t].copy()

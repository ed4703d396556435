"""Shared input checks, rigid pre-alignment and the frame-stack interface of the baselines."""

import numpy as np

from morphlib.errors import MorphlibError


def check_pair(source, target, F):
    """Validate a source/target pair with shared connectivity.

    Returns
    -------
    source, target : (n, 3) float64
    F : (m, 3) int64
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if source.ndim != 2 or source.shape[1] != 3:
        raise MorphlibError(f"source must have shape (n, 3), got {source.shape}")
    if target.shape != source.shape:
        raise MorphlibError(f"target shape {target.shape} differs from source shape {source.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise MorphlibError(f"faces must have shape (m, 3) with m > 0, got {F.shape}")
    if F.min() < 0 or F.max() >= len(source):
        raise MorphlibError(f"face index out of range for {len(source)} vertices")
    if not (np.isfinite(source).all() and np.isfinite(target).all()):
        raise MorphlibError("source or target has non-finite coordinates")
    return source, target, F


def align_to_source(source, target):
    """``target`` moved rigidly onto ``source`` (Procrustes, no scale, no reflection): (n, 3)."""
    from morphlib.align import procrustes

    R, t = procrustes(target, source)
    return target @ R.T + t


class PairInterpolator:
    """Base class: an interpolator between two shapes with ``.frame(t)`` and ``.frames(ts)``.

    Subclasses set ``source``, ``target`` (the target as used, i.e. aligned onto the source when
    ``align`` is true) and ``F``, and implement :meth:`frame`.
    """

    source: np.ndarray
    target: np.ndarray
    F: np.ndarray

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

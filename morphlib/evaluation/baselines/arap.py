"""Geometric as-rigid-as-possible interpolation with the source and target as the only references.

A thin wrapper around :class:`morphlib.online.interpolate.ReferenceGuidedInterpolator` (Sec. 3.4 of the
paper without a database): the purely geometric baseline in the spirit of [HAWG08].
"""

import numpy as np

from morphlib.evaluation.baselines._common import PairInterpolator
from morphlib.evaluation.baselines.poisson import start_interpolator


class ARAPInterpolator(PairInterpolator):
    """ARAP interpolation between two shapes (two references at times 0 and 1).

    Parameters
    ----------
    source, target, F, align
        As :class:`~morphlib.evaluation.baselines._common.PairInterpolator`.
    start : {"poisson", "linear"} or interpolator
        Initial positions of every frame's iterations: the rotation-aware
        :class:`~morphlib.evaluation.baselines.poisson.PoissonInterpolator` frame at the same time (default;
        it does not shrink under large rotations), the linear blend of source and target (as
        :func:`morphlib.online.interpolate.arap_interpolate_pair`), or the frames of a given interpolator
        of the same (aligned) pair, e.g. a shared
        :class:`~morphlib.evaluation.baselines._common.MemoizedFrames` of Poisson's.
    **options
        Passed to :class:`morphlib.online.interpolate.ReferenceGuidedInterpolator` (``gamma``,
        ``iterations``, ``weights``, ...). As in :func:`morphlib.online.interpolate.arap_interpolate_pair`
        the two references get the linear weights ``1 - t`` and ``t`` unless ``weights`` says
        otherwise.
    """

    def __init__(self, source, target, F, align=True, start="poisson", **options):
        from morphlib.online.interpolate import ReferenceGuidedInterpolator  # lazy: optional dependency

        super().__init__(source, target, F, align)
        self._poisson = start_interpolator(start, self.source, self.target, self.F)
        self.start = start if isinstance(start, str) else "given"
        options.setdefault("weights", "linear")
        self._solver = ReferenceGuidedInterpolator(
            np.stack([self.source, self.target]), self.F, times=np.array([0.0, 1.0]), **options)

    def frame(self, t):
        """Frame at time ``t``: (n, 3) float64."""
        start = None if self._poisson is None else self._poisson.frame(float(t))
        return np.asarray(self._solver.frame(float(t), start=start), dtype=np.float64)

    def frames(self, ts):
        ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
        if self._poisson is not None:
            return np.stack([self.frame(t) for t in ts]) if len(ts) else \
                np.zeros((0,) + self.source.shape)
        return np.asarray(self._solver.frames(ts), dtype=np.float64)


def arap_interpolate(source, target, F, ts, align=True, **options):
    """One call: (T, n, 3) frames of :class:`ARAPInterpolator` at times ``ts``."""
    return ARAPInterpolator(source, target, F, align=align, **options).frames(ts)

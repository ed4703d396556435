"""Geometric as-rigid-as-possible interpolation with the source and target as the only references.

A thin wrapper around :class:`morphlib.interpolate.ReferenceGuidedInterpolator` (Sec. 3.4 of the
paper without a database): the purely geometric baseline in the spirit of [HAWG08].
"""

import numpy as np

from morphlib.baselines._common import PairInterpolator


class ARAPInterpolator(PairInterpolator):
    """ARAP interpolation between two shapes (two references at times 0 and 1).

    Parameters
    ----------
    source, target, F, align
        As :class:`~morphlib.baselines._common.PairInterpolator`.
    **options
        Passed to :class:`morphlib.interpolate.ReferenceGuidedInterpolator` (``gamma``,
        ``iterations``, ``weights``, ...). As in :func:`morphlib.interpolate.arap_interpolate_pair`
        the two references get the linear weights ``1 - t`` and ``t`` unless ``weights`` says
        otherwise.
    """

    def __init__(self, source, target, F, align=True, **options):
        from morphlib.interpolate import ReferenceGuidedInterpolator  # lazy: optional dependency

        super().__init__(source, target, F, align)
        options.setdefault("weights", "linear")
        self._solver = ReferenceGuidedInterpolator(
            np.stack([self.source, self.target]), self.F, times=np.array([0.0, 1.0]), **options)

    def frame(self, t):
        """Frame at time ``t``: (n, 3) float64."""
        return np.asarray(self._solver.frame(float(t)), dtype=np.float64)

    def frames(self, ts):
        ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
        return np.asarray(self._solver.frames(ts), dtype=np.float64)


def arap_interpolate(source, target, F, ts, align=True, **options):
    """One call: (T, n, 3) frames of :class:`ARAPInterpolator` at times ``ts``."""
    return ARAPInterpolator(source, target, F, align=align, **options).frames(ts)

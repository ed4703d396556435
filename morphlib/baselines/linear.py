"""Linear vertex interpolation after rigid alignment: V(t) = (1 - t) V_S + t V_T'."""

import numpy as np

from morphlib.baselines._common import PairInterpolator, align_to_source, check_pair


class LinearInterpolator(PairInterpolator):
    """Straight-line vertex trajectories between the source and the aligned target.

    Parameters
    ----------
    source, target : (n, 3) float64
    F : (m, 3) int64
        Shared connectivity (checked, not used by the interpolation itself).
    align : bool
        Move the target rigidly onto the source first (Procrustes: rotation + translation, no
        scale, no reflection), so every frame is in the source's position and orientation.
    """

    def __init__(self, source, target, F, align=True):
        self.source, target, self.F = check_pair(source, target, F)
        self.target = align_to_source(self.source, target) if align else target

    def frame(self, t):
        """Frame at time ``t``: (n, 3) float64 (``t = 0`` source, ``t = 1`` aligned target)."""
        t = float(t)
        return (1.0 - t) * self.source + t * self.target

    def frames(self, ts):
        ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))[:, None, None]
        return (1.0 - ts) * self.source + ts * self.target


def linear_interpolate(source, target, F, ts, align=True):
    """One call: (T, n, 3) frames of :class:`LinearInterpolator` at times ``ts``."""
    return LinearInterpolator(source, target, F, align=align).frames(ts)

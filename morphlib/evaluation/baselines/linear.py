"""Linear vertex interpolation after rigid alignment: V(t) = (1 - t) V_S + t V_T'."""

import numpy as np

from morphlib.evaluation.baselines._common import PairInterpolator


class LinearInterpolator(PairInterpolator):
    """Straight-line vertex trajectories between the source and the aligned target.

    Parameters as :class:`~morphlib.evaluation.baselines._common.PairInterpolator`; ``F`` is checked but not
    used by the interpolation itself.
    """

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

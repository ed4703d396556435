"""Baseline two-shape interpolators behind one interface.

>>> interp = make_interpolator("poisson", source, target, F)
>>> frames = interp.frames(np.linspace(0, 1, 9))   # (9, n, 3)

Every interpolator precomputes once and exposes ``.frame(t) -> (n, 3)`` and
``.frames(ts) -> (T, n, 3)``; with ``align=True`` (default) the target is first moved rigidly
onto the source, so every frame is in the source's position and orientation, ``frame(0)`` is the
source and ``frame(1)`` the aligned target (``.target``).
"""

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.evaluation.baselines.arap import ARAPInterpolator, arap_interpolate
from morphlib.evaluation.baselines.linear import LinearInterpolator, linear_interpolate
from morphlib.evaluation.baselines.poisson import PoissonInterpolator, poisson_interpolate
from morphlib.evaluation.baselines.spacetime import SpacetimeInterpolator, spacetime_interpolate

METHODS = {
    "linear": LinearInterpolator,
    "poisson": PoissonInterpolator,
    "arap": ARAPInterpolator,
    "spacetime": SpacetimeInterpolator,
}


def make_interpolator(method, source, target, F, **options):
    """Build the baseline interpolator ``method`` ("linear", "poisson", "arap" or "spacetime").

    Parameters
    ----------
    method : str
    source, target : (n, 3) float64
    F : (m, 3) int64
    **options
        Keyword arguments of the interpolator class (``align``, ...).
    """
    try:
        cls = METHODS[str(method).lower()]
    except KeyError:
        raise MorphlibError(
            f"unknown baseline {method!r} (expected one of {', '.join(METHODS)})") from None
    return cls(source, target, F, **options)


def interpolate_pair(method, source, target, F, ts, **options):
    """One call: frames (T, n, 3) of baseline ``method`` at the times ``ts``."""
    return make_interpolator(method, source, target, F, **options).frames(np.asarray(ts))


__all__ = [
    "METHODS", "make_interpolator", "interpolate_pair",
    "LinearInterpolator", "PoissonInterpolator", "ARAPInterpolator", "SpacetimeInterpolator",
    "linear_interpolate", "poisson_interpolate", "arap_interpolate", "spacetime_interpolate",
]

"""The geometric baselines and the peer libraries' morphs as :class:`~morphlib.online.result.MorphResult`,
several methods of one pair sharing their Poisson frames (:func:`baselines`).
"""

import time

import numpy as np

from morphlib import defaults
from morphlib.online.result import MorphResult, PEER_METHODS, check_frames


def baseline(method, source, target, F, n_frames=defaults.N_FRAMES):
    """A geometric baseline ("arap", "poisson", "linear", "spacetime") or a peer library's
    ("morphomatics-dcm", "morphomatics-fcm": needs the ``[peers]`` extra) between two shapes
    already in one frame.

    Returns
    -------
    MorphResult
    """
    return baselines([method], source, target, F, n_frames)[method]


def baselines(methods, source, target, F, n_frames=defaults.N_FRAMES):
    """:func:`baseline` of several methods between one pair. ``poisson``, ``arap`` and
    ``spacetime`` share one set of Poisson frames (the start frames of the other two), so each
    is solved once; the ``timings`` of ARAP and space-time still include the Poisson setup and
    frames they start from, as when each runs alone.

    Returns
    -------
    dict of str -> MorphResult, in the order of ``methods``
    """
    from morphlib.evaluation.baselines import make_interpolator
    from morphlib.evaluation.baselines._common import MemoizedFrames

    check_frames(n_frames)
    times = np.linspace(0.0, 1.0, int(n_frames))
    poisson, poisson_setup_s = None, 0.0
    if len({"poisson", "arap", "spacetime"} & set(methods)) > 1:
        start = time.perf_counter()
        poisson = MemoizedFrames(make_interpolator("poisson", source, target, F, align=False))
        poisson_setup_s = time.perf_counter() - start
    shared = ("poisson", "arap", "spacetime") if poisson is not None else ()
    out = {}
    for method in methods:
        start = time.perf_counter()
        before = poisson.seconds if poisson is not None else 0.0
        if method in PEER_METHODS:
            from morphlib.evaluation.baselines.morphomatics import MorphomaticsInterpolator

            interpolator = MorphomaticsInterpolator(source, target, F, method=method, align=False)
        elif method == "poisson" and shared:
            interpolator = poisson
        elif method in shared:
            interpolator = make_interpolator(method, source, target, F, align=False, start=poisson)
        else:
            interpolator = make_interpolator(method, source, target, F, align=False)
        setup_s = time.perf_counter() - start
        frames = interpolator.frames(times)
        total_s = time.perf_counter() - start
        if method in shared:  # the method's own time, without the Poisson frames computed meanwhile
            total_s -= poisson.seconds - before
        out[method] = MorphResult(frames=frames, times=times, method=method,
                                  timings={"setup_s": setup_s, "total_s": total_s})
    if shared:  # every shared method is charged the whole Poisson setup and frames it used
        poisson_s = poisson_setup_s + poisson.seconds
        for method in set(shared) & set(methods):
            out[method].timings["setup_s"] += poisson_setup_s
            out[method].timings["total_s"] += poisson_s
    return out

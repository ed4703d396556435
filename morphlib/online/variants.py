"""The path variants: which offline spaces each searches, how its references are used, and the
interpolation options each defaults to (the config's ``path`` and ``interpolation`` entries).
"""

from morphlib import defaults
from morphlib.errors import MorphlibError
from morphlib.online.follow import FOLLOW_DEFAULTS


#: interpolation of Sec. 3.4 as published (Gaussian weights, uniform t_k, three iterations)
PAPER_INTERPOLATION = {"weights": "gaussian", "time_spacing": "uniform", "start": "linear", "iterations": 3}


#: interpolation measured best on the visible plausibility protocol (C² B-spline weights, t_k by
#: distance along the path, start from the weighted blend, iterate to a tolerance)
REALISM_INTERPOLATION = {"weights": "bspline", "time_spacing": "distance", "start": "blend", "iterations": 30,
                         "tol": 1e-4, "relative_tol": True}


#: path variants: which offline spaces (Sec. 3.2), whether the path blends inside them (Sec. 3.3),
#: whether blended references are made rigid (:func:`~morphlib.online.plan.rigid_references`) and placed with the least
#: rigid motion between neighbours (:func:`morphlib.geometry.align.place_chain`), and the interpolation
#: options they default to (the config's ``interpolation`` entries override them)
PATH_VARIANTS = {
    # Sec. 3.2-3.4 as published: upsampled database, Affinity Propagation spaces
    "paper": {"spaces": "upsampled", "local_spaces": True, "rigid": False, "place": False,
              "interpolation": PAPER_INTERPOLATION},
    # the original models only, one Dijkstra over them
    "discrete": {"spaces": "originals", "local_spaces": False, "rigid": False, "place": True,
                 "interpolation": REALISM_INTERPOLATION},
    # small spaces of mutually near originals (no upsampling): blends stay next to real poses
    "neighbourhood": {"spaces": "neighbourhoods", "local_spaces": True, "rigid": True, "place": True,
                      "interpolation": REALISM_INTERPOLATION},
    # the original models, edges costing d̄⁴ instead of d̄²: the path walks through chains of near
    # real poses instead of jumping across gaps that no real pose fills. The references, real poses,
    # get the paper's uniform t_k (Sec. 3.4, the knots of the Eq. 6 weights), not times by
    # distance: frames then linger where consecutive references lie close (the database is dense
    # in real poses there) and cross the long steps quickly (protocol medians of the mean ratio:
    # default 0.615 -> 0.566, samba 0.322 -> 0.218, pjump 0.291 -> 0.204, horse 0.646 unchanged)
    "chain": {"spaces": "originals", "local_spaces": False, "edge_power": 2.0, "rigid": False, "place": True,
              "interpolation": {**REALISM_INTERPOLATION, "time_spacing": "uniform"}},
    # chain's route where the database covers the motion (data at both ends and along the
    # geometric ARAP morph), else the geometric morph's route with its frames pulled to the real
    # poses right next to it, in its order and at its times (morphlib.online.follow): no detour through
    # unrelated poses, no cycle run backwards, the geometric morph where no pose lies near it
    "follow": {"spaces": "originals", "local_spaces": False, "follow": FOLLOW_DEFAULTS,
               "rigid": False, "place": False, "interpolation": {**REALISM_INTERPOLATION, "time_spacing": "uniform"}},
}


def pair_interpolation(interpolation):
    """The options of the ARAP pair interpolation of upsampling (Sec. 3.2): ``eps``, ``gamma``,
    ``iterations`` of ``interpolation`` (two references: weights and times do not matter)."""
    return {k: v for k, v in (interpolation or {}).items() if k in ("eps", "gamma", "iterations")}


def variant_spec(variant):
    if variant not in PATH_VARIANTS:
        raise MorphlibError(f"unknown path variant {variant!r} (expected one of {', '.join(PATH_VARIANTS)})")
    return PATH_VARIANTS[variant]


def variant_options(variant, path_options=None, interpolation=None):
    """``(path_options, interpolation)`` of a variant: its ``local_spaces`` (and ``edge_power``)
    and interpolation defaults, overridden by the explicit options."""
    spec = variant_spec(variant)
    own = {k: spec[k] for k in ("local_spaces", "edge_power") if k in spec}
    path_options = {**own, **(path_options or {})}
    interpolation = {**spec["interpolation"], **(interpolation or {})}
    return path_options, interpolation


def split_path_config(path_config):
    """``(variant, path_options)`` of the config's ``path`` entry."""
    options = dict(path_config or {})
    return options.pop("variant", defaults.PATH_VARIANT), options


#: path options of morphs on scalable spaces: intermediate models kept along a path through
#: thousands of near-identical models (:meth:`~morphlib.online.path.SparseReferencePathFinder.find`)
SCALABLE_PATH_OPTIONS = {"max_references": 20}

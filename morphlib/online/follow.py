"""The ``follow`` path variant: the data's route where the data covers the motion, else the
geometric morph's route pulled to the real poses right next to it.

The shortest path through the database (Sec. 3.3, here the ``chain`` variant's) puts every frame
next to a real pose, but when the real in-between motion is not in the database the cheapest route
may detour through unrelated poses or run a cycle backwards. Whether the data covers the motion
is judged on the geometric as-rigid-as-possible morph ``G(t)`` between the ends
(:class:`morphlib.evaluation.baselines.arap.ARAPInterpolator`), sampled at ``samples`` times: the data route
is trusted (:func:`data_covers_route`) when

1. its first and last steps are at most ``trust`` times the database's own spacing
   (:func:`database_spacing`: the median distance of a model to its nearest other model), so the
   data reaches both ends; and
2. the in-between samples of ``G`` lie on average within ``coverage`` spacings of a real pose and
   within ``relative`` times the ends' distance ``d̄(S, T)`` (Eq. 1): the region the motion
   passes through is sampled by the database, absolutely and compared with the size of the motion.

Otherwise (:func:`follow_references`) the references are ``G``'s in-between samples that have a
real pose within ``radius`` spacings and ``relative`` times ``d̄(S, T)``, replaced by that pose
rigidly placed onto the sample, at the sample's time, when it lies between the ends (nearer to
each than they are to each other); a pose is used once, at its first sample, so the references run forward along the
morph. The frames then start from ``G`` (Sec. 3.4 with a geometric start), and with no pose near
``G`` the morph is the geometric one.

Thresholds measured on the realism protocols (dense, sparse, gap, cross) of the procedural
database and the samba sequence, checked on the horse gallop and pjump (docs/REALISM.md).
"""

from dataclasses import dataclass

import numpy as np

#: thresholds of the ``follow`` variant (module docstring), in database spacings or relative to
#: the ends' distance
FOLLOW_DEFAULTS = {"trust": 3.0, "coverage": 2.0, "relative": 0.3, "radius": 1.0, "samples": 9}


@dataclass
class GeometricRoute:
    """The geometric morph between the ends and its distances to the database.

    Attributes
    ----------
    frames : (samples, n, 3) float64
        ``G`` at ``times`` (the ends included).
    times : (samples,) float64
    distances : (samples - 2,) float64
        Eq. 1 distance of each in-between sample to its nearest database model, after rigid
        alignment.
    nearest : (samples - 2,) int64
        That model's index.
    """

    frames: np.ndarray
    times: np.ndarray
    distances: np.ndarray
    nearest: np.ndarray


@dataclass
class FollowedReferences:
    """Result of :func:`follow_references`.

    Attributes
    ----------
    references : (R, n, 3) float64
        Source, the chosen database models (each placed onto its sample), target.
    times : (R,) float64
        Their times, 0 and 1 at the ends.
    members : (R - 2,) int64
        Database index of each intermediate reference.
    """

    references: np.ndarray
    times: np.ndarray
    members: np.ndarray


def database_spacing(dbar, tol=1e-3):
    """The database's own resolution: the median over models of the Eq. 1 distance to the nearest
    other model, copies (closer than ``tol`` times the largest distance) not counted.

    Parameters
    ----------
    dbar : (N, N) float64

    Returns
    -------
    float
        ``inf`` for fewer than two distinct models.
    """
    D = np.array(dbar, dtype=np.float64)
    if len(D) < 2:
        return float("inf")
    D[D <= tol * D.max()] = np.inf
    nearest = D.min(axis=1)
    nearest = nearest[np.isfinite(nearest)]
    return float(np.median(nearest)) if len(nearest) else float("inf")


def geometric_morph(source, target, F):
    """The geometric ARAP morph between the ends ((n, 3) each, in one frame), each frame solved
    once: a :class:`morphlib.evaluation.baselines._common.MemoizedFrames` of
    :class:`morphlib.evaluation.baselines.arap.ARAPInterpolator`, shared by the route test and the
    frames' start (Sec. 3.4 with a geometric start)."""
    from morphlib.evaluation.baselines._common import MemoizedFrames
    from morphlib.evaluation.baselines.arap import ARAPInterpolator

    return MemoizedFrames(ARAPInterpolator(np.asarray(source, dtype=np.float64), np.asarray(target, dtype=np.float64),
                                           F, align=False))


def geometric_route(pool, source, target, F, samples=FOLLOW_DEFAULTS["samples"], geometric=None):
    """:class:`GeometricRoute` of the ARAP morph from ``source`` to ``target`` ((n, 3) each) against
    the database ``pool`` (:class:`morphlib.evaluation.plausibility.ShapePool` of (N, n, 3) models).

    ``geometric``: the morph to sample (default a new :func:`geometric_morph`), at ``samples``
    evenly spaced times; the ends are the given shapes."""
    from morphlib.evaluation.plausibility import nearest_distance

    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    times = np.linspace(0.0, 1.0, max(int(samples), 3))
    geometric = geometric_morph(source, target, F) if geometric is None else geometric
    G = np.stack([source] + [geometric.frame(t) for t in times[1:-1]] + [target])
    distances, nearest = nearest_distance(G[1:-1], pool, scale=1.0, return_index=True)
    return GeometricRoute(G, times, distances, nearest)


def data_covers_route(steps, route, spacing, trust=FOLLOW_DEFAULTS["trust"], coverage=FOLLOW_DEFAULTS["coverage"],
                      relative=FOLLOW_DEFAULTS["relative"]):
    """Whether the data route is trusted (module docstring, tests 1 and 2).

    Parameters
    ----------
    steps : (R - 1,) float64
        Eq. 1 lengths of the data route's steps, from the source to the target.
    route : GeometricRoute
    spacing : float
        :func:`database_spacing` of the database.
    """
    if not np.isfinite(spacing) or len(steps) == 0:
        return False
    ends = np.sqrt(((route.frames[0] - route.frames[-1]) ** 2).sum(-1).mean())
    gap = float(route.distances.mean()) if len(route.distances) else 0.0
    return bool(max(steps[0], steps[-1]) <= trust * spacing and gap <= coverage * spacing
                and gap <= relative * max(ends, 1e-300))


def follow_references(route, pool, spacing, source, target, radius=FOLLOW_DEFAULTS["radius"],
                      relative=FOLLOW_DEFAULTS["relative"]):
    """References along the geometric morph (module docstring).

    Parameters
    ----------
    route : GeometricRoute
    source, target : (n, 3) float64
        The ends (the first and last references, as given).
    pool : morphlib.evaluation.plausibility.ShapePool
        The database the route was measured against.
    spacing : float
        :func:`database_spacing` of the database.
    radius, relative : float
        Largest distance of a used model to its sample: ``radius`` spacings and ``relative`` times
        the ends' distance ``d̄(S, T)`` (a sparse database's nearest pose may be farther from the
        route than the ends are from each other).

    Returns
    -------
    FollowedReferences
    """
    from morphlib.evaluation.plausibility import nearest_distance
    from morphlib.geometry.align import procrustes

    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    ends = np.sqrt(((source - target) ** 2).sum(-1).mean())
    limit = min(radius * spacing, relative * ends)
    apart = float(nearest_distance(source[None], target[None], scale=1.0)[0])  # after alignment, as below
    chosen, seen = [], set()
    for k in np.flatnonzero(route.distances <= limit):
        j = int(route.nearest[k])
        if j in seen:
            continue
        seen.add(j)
        # a pose between the ends only: nearer to each end than the ends are to each other (a pose
        # past the target, or before the source, would pull the frames out of the motion)
        if nearest_distance(np.stack([source, target]), pool.shapes[j][None], scale=1.0).max() < apart:
            chosen.append((k, j))
    refs, times = [np.asarray(source, dtype=np.float64)], [0.0]
    for k, j in chosen:
        X = pool.shapes[j]
        R, t = procrustes(X, route.frames[k + 1])
        refs.append(X @ R.T + t)
        times.append(float(route.times[k + 1]))
    refs.append(np.asarray(target, dtype=np.float64))
    times.append(1.0)
    return FollowedReferences(np.stack(refs), np.asarray(times), np.asarray([j for _, j in chosen], dtype=np.int64))

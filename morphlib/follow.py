"""References that follow the geometric morph: the real poses next to it, in its order and time.

The shortest-path variants (Sec. 3.3) choose the route through the database; when the real motion
between the ends is not in it, the cheapest route may detour through unrelated poses or run a cycle
backwards. Here the route is the geometric as-rigid-as-possible morph's, and the database only
corrects it:

1. the geometric morph ``G(t)`` between the ends (:class:`morphlib.baselines.arap.ARAPInterpolator`)
   at ``samples`` times;
2. for each in-between sample, the nearest database model after rigid alignment (Eq. 1);
3. it becomes a reference at the sample's time, rigidly placed onto the sample, when it lies within
   ``radius`` of the sample, in units of the larger of the two ends' distances to the sample
   (``d̄(G(t), S)`` and ``d̄(G(t), T)``... its smaller one: how far the morph has come from the
   nearer end), so that a pose is used only where it is close to the route compared with how far
   the route has gone;
4. a model chosen at several samples keeps its first (and the following ones its last) time only:
   the references run forward along the morph.

The references then guide the interpolation of Sec. 3.4 (Eq. 5-6) at their own times. With no
pose near the route the morph is the geometric one.
"""

from dataclasses import dataclass

import numpy as np


@dataclass
class FollowedReferences:
    """Result of :func:`follow_references`.

    Attributes
    ----------
    references : (R, n, 3) float64
        Source, the chosen database models (each placed onto its sample), target.
    times : (R,) float64
        Their times, 0 and 1 at the ends.
    members : (R-2,) int64
        Database index of each intermediate reference.
    distances : (samples-2,) float64
        Each in-between sample's distance to its nearest model, relative (see module docstring).
    geometric : (samples, n, 3) float64
        The geometric morph at the sample times.
    """

    references: np.ndarray
    times: np.ndarray
    members: np.ndarray
    distances: np.ndarray
    geometric: np.ndarray


def database_spacing(dbar, tol=1e-3):
    """The database's own resolution: the median over models of the Eq. 1 distance to the nearest
    other model, copies (closer than ``tol`` times the largest distance) not counted.

    Parameters
    ----------
    dbar : (N, N) float64

    Returns
    -------
    float
    """
    D = np.array(dbar, dtype=np.float64)
    if len(D) < 2:
        return float("inf")
    D[D <= tol * D.max()] = np.inf
    nearest = D.min(axis=1)
    nearest = nearest[np.isfinite(nearest)]
    return float(np.median(nearest)) if len(nearest) else float("inf")


def follow_references(database, source, target, F, samples=9, radius=0.35, pool=None, spacing=None):
    """The references of the module docstring.

    Parameters
    ----------
    database : (N, n, 3) float64
        Models, in the frame of ``source``/``target`` up to a rigid motion each.
    source, target : (n, 3) float64
    F : (m, 3) int64
    samples : int
        Times of the geometric morph examined (ends included).
    radius : float
        Largest distance of a used model to its sample, relative to the sample's distance from
        the nearer end.
    pool : morphlib.metrics.ShapePool, optional
        ``database`` prepared for nearest-shape queries (reused between calls).

    Returns
    -------
    FollowedReferences
    """
    from morphlib.align import procrustes
    from morphlib.baselines.arap import ARAPInterpolator
    from morphlib.metrics import ShapePool, nearest_distance

    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    times = np.linspace(0.0, 1.0, int(samples))
    G = ARAPInterpolator(source, target, F, align=False).frames(times)
    inner = G[1:-1]
    pool = pool if pool is not None else ShapePool(np.asarray(database, dtype=np.float64))
    dist, index = nearest_distance(inner, pool, scale=1.0, return_index=True)

    def rms(A, B):
        return np.sqrt(((A - B) ** 2).sum(-1).mean(-1))

    if spacing is None:
        progress = np.minimum(rms(inner, source[None]), rms(inner, target[None]))
        relative = dist / np.maximum(progress, 1e-300)
    else:
        relative = dist / max(float(spacing), 1e-300)
    chosen, seen = [], set()
    for k in np.flatnonzero(relative <= radius):
        j = int(index[k])
        if j in seen:
            continue
        seen.add(j)
        chosen.append((k, j))
    refs, ref_times = [source], [0.0]
    for k, j in chosen:
        X = pool.shapes[j]
        R, t = procrustes(X, inner[k])
        refs.append(X @ R.T + t)
        ref_times.append(times[k + 1])
    refs.append(target)
    ref_times.append(1.0)
    return FollowedReferences(np.stack(refs), np.asarray(ref_times), np.asarray([j for _, j in chosen], dtype=np.int64),
                              relative, G)

"""Sec. 3.3 as a path variant does it: the shortest path of references between two shapes
(:func:`find_path`) and the references the variant interpolates (:func:`plan_path`).
"""

import time
from dataclasses import dataclass, field

import numpy as np

from morphlib import defaults
from morphlib.online.variants import variant_options, variant_spec


def variant_references(path, space_db, F, variant=defaults.PATH_VARIANT):
    """The references of ``path`` as the variant uses them (made rigid and placed, when it says
    so): (R, n, 3) float64, source first and target last, both unchanged."""
    from morphlib.geometry.align import place_chain

    spec = variant_spec(variant)
    refs = rigid_references(path, space_db, F) if spec["rigid"] else np.asarray(path.references)
    if spec["place"]:
        refs = place_chain(refs)[0]
    return refs


def find_path(space_db, source, target, **path_options):
    """Sec. 3.3: the shortest path of references from ``source`` to ``target``.

    Parameters
    ----------
    space_db : ShapeSpaceDatabase
    source, target : (n, 3) float64
        In the aligned database frame.
    **path_options
        ``solver``, ``local_spaces``, ``max_iterations``, ``tol`` of
        :meth:`morphlib.online.path.ReferencePathFinder.find`.

    Returns
    -------
    morphlib.online.path.PathResult
    """
    options = {"solver": defaults.PATH_SOLVER, "max_iterations": defaults.PATH_MAX_ITERATIONS,
               "tol": defaults.PATH_TOL, **path_options}
    return space_db.finder.find(source, target, **options)


def rigid_references(path, space_db, F, lam=defaults.FIT_LAMBDA):
    """References of ``path`` that blend several models, projected by ARAP (Eq. 8) onto their main
    member: the blend's pose with the member's edge lengths (a convex blend of vertex positions
    shrinks every part that turns between members). Returns (R, n, 3); the ends are unchanged."""
    from morphlib.solvers.fit import arap_fit

    refs = np.array(path.references, dtype=np.float64)
    for k, (members, weights) in enumerate(zip(path.members, path.weights)):
        weights = np.asarray(weights)
        if np.count_nonzero(weights > 1e-9) > 1:
            main = space_db.vertices[int(np.asarray(members)[np.argmax(weights)])]
            refs[k + 1] = arap_fit(main, F, refs[k + 1], lam=lam, V_init=refs[k + 1])
    return refs


@dataclass
class PlannedPath:
    """The references of a path variant between two shapes (:func:`plan_path`).

    Attributes
    ----------
    path : morphlib.online.path.PathResult
    references : (R, n, 3) float64
        Source first and target last.
    times : (R,) float64 or None
        Their times, when the variant sets them (None: the interpolation's ``time_spacing``).
    interpolation : dict
        Interpolation options the plan sets over the variant's (``start="geometric"``: every frame
        starts from the geometric ARAP morph between the ends).
    followed : bool
        The references follow the geometric morph (``follow`` variant, route not covered by data).
    geometric : morphlib.evaluation.baselines._common.MemoizedFrames or None
        That geometric morph, with the frames the route test solved (``follow``; reused by
        :func:`morphlib.online.morph.interpolate`).
    """

    path: object
    references: np.ndarray
    times: object = None
    interpolation: dict = field(default_factory=dict)
    followed: bool = False
    geometric: object = None


def plan_path(space_db, source, target, F, variant=defaults.PATH_VARIANT, path_options=None,
              n_frames=defaults.N_FRAMES):
    """Sec. 3.3 as the path variant does it: :func:`find_path` and :func:`variant_references`, or,
    for ``follow`` (:mod:`morphlib.online.follow`), the ``chain`` path where the data covers the route
    (:func:`morphlib.online.follow.data_covers_route`), else the references along the geometric morph
    (:func:`morphlib.online.follow.follow_references`) with frames started from it.

    Returns
    -------
    PlannedPath
    """
    spec = variant_spec(variant)
    options, _ = variant_options(variant, path_options)
    if "follow" in spec and space_db.graph is not None:
        # scalable spaces (10^5 models): the data covers the route by construction of the kNN
        # graph's use, and a nearest-shape pool of every model would not fit: the chain path
        variant, spec = "chain", variant_spec("chain")
        options, _ = variant_options("chain", {k: v for k, v in (path_options or {}).items() if k != "follow"})
    if "follow" not in spec:
        path = find_path(space_db, source, target, **options)
        return PlannedPath(path, variant_references(path, space_db, F, variant))
    from morphlib.online.follow import data_covers_route, follow_references, geometric_morph, geometric_route
    from morphlib.online.path import PathResult

    follow = {**spec["follow"], **options.pop("follow", {})}
    options.pop("local_spaces", None)
    chain_options, _ = variant_options("chain", options)
    path = find_path(space_db, source, target, **chain_options)
    start = time.perf_counter()
    steps = np.sqrt(((path.references[1:] - path.references[:-1]) ** 2).sum(-1).mean(-1))
    spacing = space_db.spacing
    geometric = geometric_morph(source, target, F)
    route = geometric_route(space_db.pool, source, target, F, follow["samples"], geometric=geometric)
    if data_covers_route(steps, route, spacing, follow["trust"], follow["coverage"], follow["relative"]):
        path.time_s += time.perf_counter() - start  # the route's test is part of the search
        return PlannedPath(path, variant_references(path, space_db, F, "chain"))
    followed = follow_references(route, space_db.pool, spacing, source, target, follow["radius"], follow["relative"])
    members = followed.members
    path = PathResult(references=followed.references, clusters=np.asarray(space_db.labels)[members],
                      members=[np.array([m]) for m in members], weights=[np.ones(1) for _ in members],
                      lengths=np.zeros(1), paths=[tuple(members.tolist())], iterations=0, converged=True,
                      time_s=path.time_s + time.perf_counter() - start, solver="follow", local_spaces=False)
    return PlannedPath(path, followed.references, followed.times, {"start": "geometric"}, followed=True,
                       geometric=geometric)

"""The online stage (Sec. 3.3-3.4) and the one-call morph of two database models.

The command line, the Python API and the workflow stages all call these functions::

    database -> align_database -> prepare (offline.prepare: upsample, cluster)  offline, Sec. 3.1-3.2
             -> plan_path (online.plan: find_path, variant_references)        online,  Sec. 3.3
             -> [remesh_inputs -> fit_inputs -> transfer_references]          inputs outside, Sec. 3.5
             -> interpolate (or baseline)                                     Sec. 3.4
             -> place_result (online.placement)

Every step works in the aligned database frame (:mod:`morphlib.online.placement`).
"""

import time

import numpy as np

from morphlib import defaults
from morphlib.evaluation.baselines.run import baseline
from morphlib.offline.prepare import kept_models, variant_spaces
from morphlib.online.placement import check_placement, place_in_source_frame, place_result
from morphlib.online.plan import plan_path
from morphlib.online.result import MorphResult, check_frames, check_method
from morphlib.online.variants import variant_options


def interpolate(references, F, n_frames=defaults.N_FRAMES, interpolation=None, path=None, show_progress=False,
                times=None, geometric=None):
    """Sec. 3.4: frames guided by ``references (R, n, 3)`` (source first, target last).

    ``times (R,)``: the references' times (default: the interpolation's ``time_spacing``). With
    ``interpolation["start"] == "geometric"`` every frame starts from the geometric ARAP morph
    between the ends (:class:`morphlib.evaluation.baselines.arap.ARAPInterpolator`) at its time; with no
    intermediate reference the frames are that morph's. ``geometric``: that morph, when already
    made (:func:`morphlib.online.follow.geometric_morph`, its solved frames reused); the ends are
    then the references as given, not solved.

    Returns
    -------
    MorphResult
        With ``timings`` ``factor_s``, ``iteration_s``, ``interpolation_s`` (and ``path_s`` when
        ``path`` is given).
    """
    from morphlib.online.interpolate import ReferenceGuidedInterpolator
    from morphlib.progress import progress

    check_frames(n_frames)
    start = time.perf_counter()
    options = dict(interpolation or {})
    if options.get("start") != "geometric":  # another start ("blend", "linear", ...) is the solver's option
        geometric = None
    else:
        del options["start"]
        if geometric is None:
            from morphlib.online.follow import geometric_morph

            geometric = geometric_morph(references[0], references[-1], F)
    frame_times = np.linspace(0.0, 1.0, int(n_frames))
    steps = progress(frame_times, desc="interpolating frames") if show_progress else frame_times
    interpolator = None
    if geometric is not None and len(references) == 2:
        frames = np.stack([references[0]] + [geometric.frame(t) for t in frame_times[1:-1]] + [references[-1]])
        reference_times = np.array([0.0, 1.0])
    else:
        if times is not None:
            options["times"] = np.asarray(times, dtype=np.float64)
        interpolator = ReferenceGuidedInterpolator(references, F, **options)
        last = len(frame_times) - 1

        def solve(k, t):
            if geometric is None:
                return interpolator.frame(t)
            if k in (0, last):  # the ends exactly as given
                return references[0 if k == 0 else -1]
            return interpolator.frame(t, start=geometric.frame(t))

        frames = np.stack([solve(k, t) for k, t in enumerate(steps)])
        reference_times = np.asarray(interpolator.times, dtype=np.float64)
    timings = {"factor_s": float(interpolator.factor_s) if interpolator else 0.0,
               "iteration_s": interpolator.mean_iteration_s if interpolator else 0.0,
               "interpolation_s": time.perf_counter() - start}
    if path is not None:
        timings = {"path_s": float(path.time_s), **timings}
    return MorphResult(frames=frames, times=frame_times, method="datadriven", references=np.asarray(references),
                       reference_times=reference_times, path=path,
                       displacement=[list(r.displacement) for r in interpolator.history] if interpolator else [],
                       timings=timings, iterations=interpolator.iterations_used if interpolator else [])


def guided_morph(space_db, source, target, F, n_frames=defaults.N_FRAMES, variant=defaults.PATH_VARIANT,
                 path_options=None, interpolation=None, show_progress=False):
    """The data-driven morph of a path variant: :func:`~morphlib.online.plan.plan_path` in the variant's spaces, then
    :func:`interpolate`. ``space_db`` holds the variant's spaces (:func:`~morphlib.offline.prepare.variant_spaces` or
    :func:`~morphlib.offline.prepare.variant_space_db`). Returns a MorphResult."""
    plan = plan_path(space_db, source, target, F, variant, path_options, n_frames)
    interp = {**variant_options(variant, None, interpolation)[1], **plan.interpolation}
    return interpolate(plan.references, F, n_frames, interp, path=plan.path, show_progress=show_progress,
                       times=plan.times, geometric=plan.geometric)


def morph_pair(method, space_db, source, target, F, n_frames=defaults.N_FRAMES, path_options=None,
               interpolation=None, show_progress=False, variant=defaults.PATH_VARIANT):
    """``method`` between two shapes of the aligned frame: the path variant's guided morph
    (``"datadriven"``) or a baseline. Returns a MorphResult."""
    check_method(method)
    if method != "datadriven":
        return baseline(method, source, target, F, n_frames)
    start = time.perf_counter()
    result = guided_morph(space_db, source, target, F, n_frames, variant, path_options, interpolation,
                          show_progress)
    result.timings["total_s"] = time.perf_counter() - start
    return result


def morph(database, source, target, n_frames=defaults.N_FRAMES, method="datadriven", exclude=None,
          max_size=defaults.UPSAMPLE_MAX_SIZE, preference=None, seed=defaults.SEED, path_options=None,
          interpolation=None, reference=defaults.ALIGN_REFERENCE, show_progress=True,
          variant=defaults.PATH_VARIANT, prepared=None, placement="keyframes"):
    """One call: morph model ``source`` of ``database`` into model ``target``.

    Parameters
    ----------
    database : MeshDatabase
    source, target : int or str
        Model indices or names.
    n_frames : int
        Frames in all; the first equals the source, the last the target.
    method : {"datadriven", "arap", "poisson", "linear"}
    exclude : sequence of int, optional
        Models removed from the database before the offline stage (never the source or target).
    max_size, preference, seed, path_options, interpolation
        See :func:`~morphlib.offline.prepare.build_shape_spaces`, :func:`~morphlib.online.plan.find_path`
        and :func:`interpolate`.
    reference : int
        Model the database is rigidly aligned to.
    variant : str
        Path variant (:data:`~morphlib.online.variants.PATH_VARIANTS`).
    prepared : PreparedSpaces, optional
        The offline stage of ``database``, done before (:func:`~morphlib.offline.prepare.prepare`); ``exclude``,
        ``max_size``, ``preference``, ``seed`` and ``reference`` are then those it was prepared with.
    placement : {"keyframes", "source"}
        ``"keyframes"``: the first frame is the source and the last the target, each where the
        database has it, the rigid motion between them interpolated along the morph
        (:func:`~morphlib.online.placement.place_keyframes`); ``"source"``: every frame (and reference) in the source's
        position and orientation.

    Returns
    -------
    result : MorphResult
        Frames and references placed; ``result.placement`` holds each frame's rigid motion out of
        the aligned frame.
    space_db : ShapeSpaceDatabase or None
    """
    from morphlib.geometry.align import align_database, inverse_rigid

    check_method(method)
    check_frames(n_frames)
    check_placement(placement)
    i, j = database.index(source), database.index(target)
    space_db = None
    if prepared is not None:
        aligned = prepared.aligned.vertices
        rotations = prepared.aligned.extras["align_rotations"]
        translations = prepared.aligned.extras["align_translations"]
        if method == "datadriven":
            space_db = prepared.spaces_for(variant)
            path_options = {**prepared.meta.get("path_options", {}), **(path_options or {})}
    else:
        aligned, rotations, translations = align_database(database.vertices, reference=reference)
    if method == "datadriven" and space_db is None:
        keep = kept_models(database, exclude, protected=(i, j))
        space_db = variant_spaces(aligned[keep], database.faces, variant, max_size=max_size, preference=preference,
                                  seed=seed, interpolation=interpolation, show_progress=show_progress)
    result = morph_pair(method, space_db, aligned[i], aligned[j], database.faces, n_frames, path_options,
                        interpolation, show_progress=show_progress, variant=variant)
    # the morph ends at aligned[j] itself (no alignment onto the source): its own alignment, undone
    place_result(result, inverse_rigid(rotations[i], translations[i]), inverse_rigid(rotations[j], translations[j]),
                 placement, source=lambda X: place_in_source_frame(X, rotations[i], translations[i]))
    return result, space_db

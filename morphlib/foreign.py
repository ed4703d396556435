"""Morphing shapes that are not in the database (Sec. 3.5).

1. The new source and target N_S, N_T are remeshed to the database connectivity (N̂_S, N̂_T) by
   landmark-guided non-rigid registration of a database model (:mod:`morphlib.remesh`).
2. The closest database models are deformed towards them by Eq. 8 (Ŝ_S, Ŝ_T).
3. The reference path is found between Ŝ_S and Ŝ_T in the local shape spaces (Sec. 3.3).
4. The deformation from Ŝ_S (or Ŝ_T, whichever is closer) to every reference S̄_k is transferred
   onto N̂_S (or N̂_T) [SP04], giving the references Ŝ_k of the actual input.
5. N̂_S, Ŝ_k ..., N̂_T guide the interpolation of Sec. 3.4.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from morphlib.errors import MorphlibError


@dataclass
class ForeignMorph:
    """Everything a foreign morph produced.

    Attributes
    ----------
    result : morphlib.morph.MorphResult
        Frames (database connectivity, input geometry) and timings.
    remeshed : (2, n, 3) float64
        N̂_S and N̂_T, aligned to the database.
    closest : (2,) int64
        Indices of the closest database models S_S, S_T.
    fitted : (2, n, 3) float64
        Ŝ_S and Ŝ_T (Eq. 8).
    database_references : (R, n, 3) float64
        The path's references in the database (Ŝ_S first, Ŝ_T last).
    transferred : (R, n, 3) float64
        The references transferred onto the input (N̂_S first, N̂_T last).
    transfer_from : list of str
        For every intermediate reference, "source" or "target": which end it was transferred from.
    quality : dict
        Remeshing quality of source and target.
    """

    result: object
    remeshed: np.ndarray = field(repr=False)
    closest: np.ndarray = None
    fitted: np.ndarray = field(default=None, repr=False)
    database_references: np.ndarray = field(default=None, repr=False)
    transferred: np.ndarray = field(default=None, repr=False)
    transfer_from: list = field(default_factory=list)
    quality: dict = field(default_factory=dict)


def closest_pose_by_landmarks(models, V, pairs):
    """Index of the model whose landmarks best match the input's after a similarity alignment.

    Parameters
    ----------
    models : (N, n, 3) float64
        Candidate templates (database models, one connectivity).
    V : (p, 3) float64
        The input mesh's vertices.
    pairs : (L, 2) int64
        Landmark pairs (template vertex, input vertex).

    Returns
    -------
    index : int
    rms : (N,) float64
        Landmark RMS residual of each model after the best similarity transform, in units of the
        input's landmark spread.
    """
    from morphlib.remesh import similarity_transform

    Q = np.asarray(V, dtype=np.float64)[pairs[:, 1]]
    spread = np.sqrt(((Q - Q.mean(0)) ** 2).sum(1).mean())
    rms = np.empty(len(models))
    for i, model in enumerate(models):
        P = model[pairs[:, 0]]
        M = similarity_transform(P, Q, scale=True)
        rms[i] = np.sqrt((((P @ M[:3, :3].T + M[:3, 3]) - Q) ** 2).sum(1).mean()) / max(spread, 1e-300)
    return int(np.argmin(rms)), rms


def remesh_inputs(template_V, F, inputs, landmarks, say=print, templates=None, **remesh_options):
    """Remesh each input mesh to the template connectivity.

    Parameters
    ----------
    template_V : (n, 3) float64
        A database model (its connectivity ``F`` is the database's).
    F : (m, 3) int64
    inputs : list of (V (p, 3), F_in (q, 3))
    landmarks : list of (L, 2) int64
        Per input, pairs (template vertex, input vertex).
    templates : (N, n, 3) float64, optional
        Database models to register from: each input starts from the one closest to it in pose
        (:func:`closest_pose_by_landmarks`), so that the non-rigid registration only has to
        bridge the change of proportions, not a large change of pose as well. Default: always
        ``template_V``.

    Returns
    -------
    remeshed : (len(inputs), n, 3) float64
    quality : list of dict
        Includes ``template``, the index in ``templates`` that was used (or None).
    """
    from morphlib.remesh import CorrespondenceRemesher

    remeshers = {}
    out, quality = [], []
    for k, ((V, F_in), pairs) in enumerate(zip(inputs, landmarks)):
        start = time.perf_counter()
        choice = None if templates is None else closest_pose_by_landmarks(templates, V, pairs)[0]
        if choice not in remeshers:
            base = template_V if choice is None else templates[choice]
            remeshers[choice] = CorrespondenceRemesher(base, F, **remesh_options)
        result = remeshers[choice].remesh(V, F_in, pairs)
        out.append(result.V)
        quality.append({
            "template": choice,
            "mean_distance": float(result.mean_template_to_target),
            "max_distance": float(result.max_template_to_target),
            "mean_distance_back": float(result.mean_target_to_template),
            "max_distance_back": float(result.max_target_to_template),
            "flipped_faces": int(result.n_flipped),
            "degenerate_faces": int(result.n_degenerate),
            "landmark_error": float(result.landmark_error),
            "seconds": time.perf_counter() - start,
        })
        say(f"remeshed input {k + 1}/{len(inputs)}: {result.summary()}")
    return np.stack(out), quality


def morph_remeshed(space_db, F, database_vertices, remeshed_source, remeshed_target, n_frames=22, lam=0.5,
                   path_options=None, interpolation=None, transfer_method="poisson"):
    """Steps 2-5 of the module docstring for inputs already remeshed to the database connectivity.

    Parameters
    ----------
    space_db : morphlib.morph.ShapeSpaceDatabase
    F : (m, 3) int64
    database_vertices : (N, n, 3) float64
        The aligned database models searched for the closest models.
    remeshed_source, remeshed_target : (n, 3) float64
        N̂_S, N̂_T, rigidly aligned to the database.
    lam : float
        Eq. 8 closeness weight.

    Returns
    -------
    ForeignMorph
    """
    from morphlib.align import rigid_align
    from morphlib.distance import pairwise_sq_distance
    from morphlib.morph import DataDrivenMorpher
    from morphlib.transfer import DeformationTransfer, fit_closest_model

    start = time.perf_counter()
    i_s, fitted_s = fit_closest_model(remeshed_source, database_vertices, F, lam=lam)
    i_t, fitted_t = fit_closest_model(remeshed_target, database_vertices, F, lam=lam)
    # Ŝ_T in the frame of Ŝ_S so the path starts and ends in one coordinate system.
    fitted_t = rigid_align(fitted_t, fitted_s)
    remeshed_target = rigid_align(remeshed_target, remeshed_source)
    fit_s = time.perf_counter() - start

    morpher = DataDrivenMorpher(space_db, F, path_options, interpolation)
    path = morpher.find_path(fitted_s, fitted_t)
    refs = path.references
    transfers = {"source": DeformationTransfer(fitted_s, remeshed_source, F, method=transfer_method),
                 "target": DeformationTransfer(fitted_t, remeshed_target, F, method=transfer_method)}
    inner = refs[1:-1]
    d = pairwise_sq_distance(inner, np.stack([fitted_s, fitted_t])) if len(inner) else np.zeros((0, 2))
    transfer_from = ["source" if ds <= dt else "target" for ds, dt in d]
    transferred = [remeshed_source]
    for ref, side in zip(inner, transfer_from):
        transferred.append(transfers[side].transfer(ref))
    transferred.append(remeshed_target)
    transferred = np.stack(transferred)

    from morphlib.interpolate import ReferenceGuidedInterpolator
    from morphlib.morph import MorphResult

    tic = time.perf_counter()
    interpolator = ReferenceGuidedInterpolator(transferred, F, **dict(interpolation or {}))
    times = np.linspace(0.0, 1.0, int(n_frames))
    frames = interpolator.frames(times)
    result = MorphResult(
        frames=frames, times=times, method="datadriven", references=transferred,
        reference_times=np.asarray(interpolator.times), path=path,
        displacement=[list(r.displacement) for r in interpolator.history],
        timings={"fit_s": fit_s, "path_s": float(path.time_s), "factor_s": float(interpolator.factor_s),
                 "iteration_s": interpolator.mean_iteration_s, "interpolation_s": time.perf_counter() - tic,
                 "total_s": time.perf_counter() - start})
    return ForeignMorph(result=result, remeshed=np.stack([remeshed_source, remeshed_target]),
                        closest=np.array([i_s, i_t]), fitted=np.stack([fitted_s, fitted_t]),
                        database_references=refs, transferred=transferred, transfer_from=transfer_from)


def morph_foreign(database, source, target, landmarks=None, target_landmarks=None, n_frames=22,
                  method="datadriven", exclude=None, max_size=200, preference=None, seed=0, path_options=None,
                  interpolation=None, lam=0.5, reference=0, say=print, show_progress=True):
    """Command-line entry: morph mesh files ``source`` and ``target`` (or database models) guided
    by ``database``. Frames come back in the source's position, with the database connectivity.

    Returns
    -------
    result : morphlib.morph.MorphResult
    summary : dict
        JSON-ready description (closest models, remeshing quality, transfer sides) and ``faces``.
    """
    from morphlib.align import align_database, procrustes, rigid_align
    from morphlib.io import read_mesh
    from morphlib.landmarks import read_landmarks
    from morphlib.morph import baseline_morph, build_shape_spaces

    aligned, _, _ = align_database(database.vertices, reference=reference)
    F = database.faces
    template = aligned[reference]
    ends, files, inputs, pairs = {}, {}, [], []
    for role, item, lm in (("source", source, landmarks), ("target", target, target_landmarks or landmarks)):
        if str(item).lower().endswith((".obj", ".off", ".ply")):
            V, F_in = read_mesh(item)
            if lm is None:
                raise MorphlibError(f"{item}: a mesh outside the database needs --landmarks "
                                    "(pairs of database template vertex and input vertex)")
            files[role] = (V, F_in)
            inputs.append((V, F_in))
            pairs.append(read_landmarks(lm, len(template), len(V)))
        else:
            ends[role] = aligned[database.index(item)]
    remeshed, quality = (remesh_inputs(template, F, inputs, pairs, say=say, templates=aligned) if inputs
                         else (np.zeros((0,)), []))
    k = 0
    for role in ("source", "target"):
        if role in files:
            ends[role] = rigid_align(remeshed[k], template)
            k += 1
    source_V, target_V = ends["source"], ends["target"]
    # Output in the source's own frame: the source mesh as given (or its database model).
    original = files["source"][0] if "source" in files else database.vertices[database.index(source)]
    summary = {"source": str(source), "target": str(target), "remeshing": quality, "faces": F}
    if method == "datadriven":
        keep = np.ones(database.n_models, dtype=bool)
        if exclude:
            keep[[database.index(int(e)) for e in exclude]] = False
        space_db = build_shape_spaces(aligned[keep], F, max_size=max_size, preference=preference, seed=seed,
                                      interpolation=interpolation, show_progress=show_progress)
        foreign = morph_remeshed(space_db, F, aligned[keep], source_V, target_V, n_frames=n_frames, lam=lam,
                                 path_options=path_options, interpolation=interpolation)
        result = foreign.result
        kept = np.flatnonzero(keep)
        summary.update(closest_models=[database.names[kept[i]].item() for i in foreign.closest],
                       transfer_from=foreign.transfer_from, models=database.n_models,
                       models_after_interp=space_db.n_models)
    else:
        result = baseline_morph(method, source_V, rigid_align(target_V, source_V), F, n_frames=n_frames, align=False)
    if "source" in files:
        # the remeshed source has the database connectivity: move it onto the input by its landmarks
        lm = pairs[0]
        R, t = procrustes(result.frames[0][lm[:, 0]], original[lm[:, 1]])
    else:
        R, t = procrustes(result.frames[0], original)
    result.frames = result.frames @ R.T + t
    return result, summary

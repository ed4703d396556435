"""The morph of inputs outside the database (Sec. 3.5): the path between the Eq. 8 fits of the ends,
each reference transferred onto the input [SP04], then the guided interpolation.
"""

from dataclasses import dataclass, field

import numpy as np

from morphlib import defaults
from morphlib.errors import MorphlibError
from morphlib.evaluation.baselines.run import baseline
from morphlib.foreign.inputs import fit_inputs, remesh_inputs
from morphlib.offline.prepare import kept_models, variant_spaces
from morphlib.online.morph import interpolate
from morphlib.online.placement import check_placement, place_in_source_frame, place_result
from morphlib.online.plan import plan_path
from morphlib.online.result import check_frames, check_method
from morphlib.online.variants import variant_options


@dataclass
class TransferredReferences:
    """References of an input outside the database (Sec. 3.5).

    Attributes
    ----------
    path : morphlib.online.path.PathResult
        The path between Ŝ_S and Ŝ_T in the database.
    transferred : (R, n, 3) float64
        N̂_S, the references transferred onto the input, N̂_T (aligned onto N̂_S).
    transfer_from : list of str
        Per intermediate reference, "source" or "target": the end it was transferred from.
    times : (R,) float64 or None
        The references' times, when the path variant sets them (:class:`~morphlib.online.plan.PlannedPath`).
    interpolation : dict
        Interpolation options of the plan (:class:`~morphlib.online.plan.PlannedPath`).
    """

    path: object = field(repr=False)
    transferred: np.ndarray = field(repr=False)
    transfer_from: list = field(default_factory=list)
    times: object = None
    interpolation: dict = field(default_factory=dict)


def transfer_references(space_db, remeshed, fitted, F, path_options=None, transfer_method=defaults.TRANSFER_METHOD,
                        variant=defaults.PATH_VARIANT, n_frames=defaults.N_FRAMES):
    """The path between the Eq. 8 fits Ŝ_S, Ŝ_T (Sec. 3.3), each reference transferred [SP04] from
    the closer end onto the input.

    Parameters
    ----------
    space_db : ShapeSpaceDatabase
    remeshed, fitted : (2, n, 3) float64
        N̂_S, N̂_T and Ŝ_S, Ŝ_T; the target ends are aligned onto the source ends here.

    Returns
    -------
    TransferredReferences
    """
    from morphlib.foreign.transfer import DeformationTransfer
    from morphlib.geometry.align import rigid_align
    from morphlib.offline.distance import pairwise_sq_distance

    N_s, N_t = remeshed
    S_s, S_t = fitted
    S_t, N_t = rigid_align(S_t, S_s), rigid_align(N_t, N_s)
    plan = plan_path(space_db, S_s, S_t, F, variant, path_options, n_frames)
    path, inner = plan.path, plan.references[1:-1]
    sides, transferred = [], [N_s]
    if len(inner):
        closer = pairwise_sq_distance(inner, np.stack([S_s, S_t]))
        transfer = {"source": DeformationTransfer(S_s, N_s, F, method=transfer_method),
                    "target": DeformationTransfer(S_t, N_t, F, method=transfer_method)}
        for ref, (ds, dt) in zip(inner, closer):
            side = "source" if ds <= dt else "target"
            sides.append(side)
            transferred.append(transfer[side].transfer(ref))
    transferred.append(N_t)
    return TransferredReferences(path, np.stack(transferred), sides, plan.times, plan.interpolation)


def morph_transferred(method, references, F, n_frames=defaults.N_FRAMES, interpolation=None, path=None,
                      show_progress=False, variant=defaults.PATH_VARIANT, times=None, plan_interpolation=None):
    """Frames of an input outside the database: guided by its transferred ``references (R, n, 3)``
    (at ``times``, with the plan's options ``plan_interpolation`` over the variant's
    interpolation: :class:`TransferredReferences`), or a baseline between its ends. Returns a
    MorphResult."""
    check_method(method)
    if method == "datadriven":
        interp = {**variant_options(variant, interpolation=interpolation)[1], **(plan_interpolation or {})}
        return interpolate(references, F, n_frames, interp, path=path, show_progress=show_progress, times=times)
    return baseline(method, references[0], references[-1], F, n_frames)


def morph_foreign(database, source, target, landmarks=None, target_landmarks=None, n_frames=defaults.N_FRAMES,
                  method="datadriven", exclude=None, max_size=defaults.UPSAMPLE_MAX_SIZE, preference=None,
                  seed=defaults.SEED, path_options=None, interpolation=None, lam=defaults.FIT_LAMBDA,
                  reference=defaults.ALIGN_REFERENCE, transfer_method=defaults.TRANSFER_METHOD, say=print,
                  show_progress=True, variant=defaults.PATH_VARIANT, prepared=None, placement="keyframes"):
    """Morph mesh files ``source`` and ``target`` (or database models) guided by ``database``
    (with ``prepared`` spaces, as :func:`~morphlib.online.morph.morph`).

    Mesh files may be open (holes, borders) and of any scale and placement: each is brought to the database by
    the similarity transform of its landmarks (:func:`~morphlib.foreign.inputs.remesh_inputs`) and every step
    runs in the database's frame. With ``placement="keyframes"`` (default) the first frame is the remeshed
    source in the source's own scale and placement and the last the remeshed target in the target's (each
    moved by its own ``to_input``), the similarity between them interpolated along the morph
    (:func:`~morphlib.online.placement.place_keyframes`); with ``"source"`` every frame comes back in the
    source's scale and placement. Either way a similarity transform of both inputs moves the frames by just
    that transform. Frames have the database connectivity.

    Returns
    -------
    result : MorphResult
    summary : dict
        JSON-ready description (closest models, remeshing quality, transfer sides) and ``faces``.
    """
    from morphlib.errors import LandmarkError
    from morphlib.foreign.landmarks import read_landmarks
    from morphlib.geometry.align import align_database, inverse_rigid, procrustes, rigid_align
    from morphlib.io.meshfiles import MESH_SUFFIXES, read_mesh

    check_method(method)
    check_frames(n_frames)
    check_placement(placement)
    if prepared is not None:
        aligned = prepared.aligned.vertices
        rotations = prepared.aligned.extras["align_rotations"]
        translations = prepared.aligned.extras["align_translations"]
        reference = prepared.meta["config"]["reference"]
    else:
        aligned, rotations, translations = align_database(database.vertices, reference=reference)
    F = database.faces
    ends, files, inputs, pairs, names = {}, {}, [], [], []
    for role, item, lm in (("source", source, landmarks), ("target", target, target_landmarks or landmarks)):
        if str(item).lower().endswith(MESH_SUFFIXES):
            V, F_in = read_mesh(item)
            if lm is None:
                raise MorphlibError(f"{item}: the {role} mesh is outside the database and needs --landmarks "
                                    "(pairs of database template vertex and input vertex)")
            files[role] = (V, F_in)
            inputs.append((V, F_in))
            names.append(f"{role} mesh {item}")
            try:
                pairs.append(read_landmarks(lm, aligned.shape[1], len(V)))
            except LandmarkError as error:
                raise LandmarkError(f"{error} (landmarks of the {role} mesh {item}: columns database template "
                                    "vertex, input vertex; give --target-landmarks when the target mesh's "
                                    "connectivity differs from the source's)") from None
        else:
            ends[role] = aligned[database.index(item)]
    if inputs:
        remeshed, quality = remesh_inputs(aligned, F, inputs, pairs, template=reference, say=say, names=names,
                                          verbose=show_progress)
    else:
        remeshed, quality = np.zeros((0,)), []
    for k, role in enumerate(role for role in ("source", "target") if role in files):
        ends[role] = remeshed[k]
    summary = {"source": str(source), "target": str(target), "remeshing": quality, "faces": F}
    if method == "datadriven":
        if prepared is not None:
            keep = np.zeros(len(aligned), dtype=bool)
            keep[prepared.kept] = True
            space_db = prepared.spaces_for(variant)
        else:
            keep = kept_models(database, exclude)
            space_db = variant_spaces(aligned[keep], F, variant, max_size=max_size, preference=preference,
                                      seed=seed, interpolation=interpolation, show_progress=show_progress)
        ends_V = np.stack([ends["source"], ends["target"]])
        fits = fit_inputs(ends_V, aligned[keep], F, lam=lam)
        refs = transfer_references(space_db, ends_V, fits.fitted, F, path_options, transfer_method, variant, n_frames)
        result = morph_transferred(method, refs.transferred, F, n_frames, interpolation, path=refs.path,
                                   times=refs.times, plan_interpolation=refs.interpolation,
                                   show_progress=show_progress, variant=variant)
        kept = np.flatnonzero(keep)
        summary.update(closest_models=[database.names[kept[i]].item() for i in fits.closest],
                       transfer_from=refs.transfer_from, models=database.n_models,
                       models_after_interp=space_db.n_models)
    else:
        ends_V = np.stack([ends["source"], rigid_align(ends["target"], ends["source"])])
        result = morph_transferred(method, ends_V, F, n_frames)
    # every step ran in the database's frame: each end's motion out of it, the similarity that
    # brought a mesh file there inverted, or a database model's alignment undone
    out_of_aligned = {}
    for role, item in (("source", source), ("target", target)):
        if role in files:
            out_of_aligned[role] = np.asarray(quality[list(files).index(role)]["to_input"], dtype=np.float64)
        else:
            i = database.index(item)
            out_of_aligned[role] = inverse_rigid(rotations[i], translations[i])
    # the morph ends at the target end rigidly aligned onto the source end: that motion, undone
    R, t = procrustes(ends["target"], ends["source"])
    end = out_of_aligned["target"] @ inverse_rigid(R, t)
    source_motion = None  # placement="source", mesh file: its to_input (transform_points)
    if "source" not in files:
        i = database.index(source)
        source_motion = lambda X: place_in_source_frame(X, rotations[i], translations[i])
    place_result(result, out_of_aligned["source"], end, placement, source=source_motion)
    return result, summary

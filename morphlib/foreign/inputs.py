"""Inputs outside the database brought to its connectivity (Sec. 3.5): the similarity of their
landmarks, correspondence remeshing (:mod:`morphlib.foreign.remesh`) and the Eq. 8 fit of the closest
database models.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from morphlib import defaults


@dataclass
class FittedInputs:
    """Eq. 8 fits of the remeshed ends (Sec. 3.5).

    Attributes
    ----------
    closest : (2,) int64
        Indices (into the searched models) of the closest models S_S, S_T.
    fitted : (2, n, 3) float64
        Ŝ_S, Ŝ_T: the closest models deformed as rigidly as possible towards the inputs.
    """

    closest: np.ndarray
    fitted: np.ndarray = field(repr=False)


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
    from morphlib.geometry.align import similarity_transform

    Q = np.asarray(V, dtype=np.float64)[pairs[:, 1]]
    spread = np.sqrt(((Q - Q.mean(0)) ** 2).sum(1).mean())
    rms = np.empty(len(models))
    for i, model in enumerate(models):
        P = model[pairs[:, 0]]
        M = similarity_transform(P, Q, scale=True)
        rms[i] = np.sqrt((((P @ M[:3, :3].T + M[:3, 3]) - Q) ** 2).sum(1).mean()) / max(spread, 1e-300)
    return int(np.argmin(rms)), rms


#: grid of :func:`snap_to_grid`: 2**-SNAP_BITS of the template's bounding-box diagonal
SNAP_BITS = 20


def snap_to_grid(V, template):
    """``V (p, 3)`` rounded to a grid of the database frame, ``2**-SNAP_BITS`` (about 1e-6) of the
    template's bounding-box diagonal, rounded down to a power of two (so the rounding is exact).

    Registration is a discontinuous function of its input (closest-point and inlier decisions):
    the rounding differences (1e-16) of the similarity transforms of two copies of an input at
    different scales could move its result by 1e-3. On the grid both copies are the same numbers
    (unless a coordinate straddles a grid boundary, chance about 1e-9 per coordinate), so the
    whole morph is the same in the database frame; the geometry moves by at most 1e-6 diagonals.
    """
    from morphlib.geometry.mesh import bounding_box_diagonal

    q = 2.0 ** (np.floor(np.log2(bounding_box_diagonal(template))) - SNAP_BITS)
    return np.round(np.asarray(V, dtype=np.float64) / q) * q


def remesh_inputs(templates, F, inputs, landmarks, template=0, say=print, names=None, **remesh_options):
    """Remesh each input mesh to the database connectivity in the database's frame.

    Each input is first brought to the database by the similarity transform (scale, rotation,
    translation; Umeyama) that takes its landmarks onto those of the database model closest to it
    in pose (:func:`closest_pose_by_landmarks`); every input after the first gets the first's
    scale (one morph, one size). Then:

    * the first input is registered from that closest model (:class:`~morphlib.foreign.remesh.
      CorrespondenceRemesher`);
    * a later input with the first's connectivity is not registered again: the first's
      barycentric correspondence is carried to it (:meth:`~morphlib.foreign.remesh.
      CorrespondenceRemesher.carry`);
    * a later input of another connectivity is registered starting from the first's remeshing,
      carried into its pose by deformation transfer of the pose change between the two closest
      database models.

    Finally each remeshed input is moved rigidly onto ``templates[template]``.

    Parameters
    ----------
    templates : (N, n, 3) float64
        Aligned database models (connectivity ``F``).
    F : (m, 3) int64
    inputs : list of (V (p, 3), F_in (q, 3))
    landmarks : list of (L, 2) int64
        Per input, pairs (template vertex, input vertex).
    template : int
        The model the remeshed inputs are aligned onto (the database's alignment reference).
    names : list of str, optional
        Per input, its role and file for messages (``"source mesh lion0.obj"``).

    Returns
    -------
    remeshed : (len(inputs), n, 3) float64
        In the aligned database frame.
    quality : list of dict
        Per input: registration distances, the figures of :func:`morphlib.foreign.remesh.
        remeshing_quality` (self-intersections of input, template and remeshed input, flipped
        faces, Hausdorff distance in bbox diagonals, uncovered share of the input's area),
        degenerate faces, unprojected vertices, ``registration_attempts`` (flipped faces of each
        registration run: :attr:`~morphlib.foreign.remesh.RemeshResult.attempts`), landmark error,
        ``scale`` (of the similarity),
        ``seconds`` and ``timings`` (per stage: :attr:`~morphlib.foreign.remesh.RemeshResult.
        timings`), ``template`` (the model
        registered from, or -1 when carried), ``mode`` (``"registered"``, ``"carried"``, ``"registered_from_source"``)
        and ``to_input`` (4, 4): the similarity taking the remeshed input back onto the input's
        own scale and placement, ``[V_input, 1]^T ≈ to_input @ [remeshed, 1]^T``.
    """
    from morphlib.foreign.remesh import CorrespondenceRemesher, remeshing_quality
    from morphlib.foreign.transfer import DeformationTransfer
    from morphlib.geometry.align import procrustes, similarity_transform

    names = names or [f"input mesh {k + 1}" for k in range(len(inputs))]
    remeshers = {}
    out, quality = [], []
    first, first_choice = None, None  # (remesher, result, (V, F_in), to_db) of the first input, its model
    scale = None
    for k, ((V, F_in), pairs) in enumerate(zip(inputs, landmarks)):
        start = time.perf_counter()
        V, F_in = np.asarray(V, dtype=np.float64), np.asarray(F_in, dtype=np.int64)
        choice = closest_pose_by_landmarks(templates, V, pairs)[0]
        P, Q = V[pairs[:, 1]], templates[choice][pairs[:, 0]]
        if scale is None:
            to_db = similarity_transform(P, Q)
            scale = float(np.cbrt(np.linalg.det(to_db[:3, :3])))
        else:
            to_db = similarity_transform(scale * P, Q, scale=False) @ np.diag([scale, scale, scale, 1.0])
        V_db = snap_to_grid(V @ to_db[:3, :3].T + to_db[:3, 3], templates[choice])
        same = first is not None and len(V) == len(first[2][0]) and np.array_equal(F_in, first[2][1])
        mode = "carried" if same else "registered" if first is None else "registered_from_source"
        say(f"remeshing {names[k]} ({mode}, {len(V)} vertices) ...")
        if same:
            result = first[0].carry(first[1], V_db, F_in, pairs, name=names[k])
            choice = -1
        elif first is not None:
            # start from the source's remeshing, carried into this input's pose: the deformation
            # from the source's closest database pose to this input's, transferred onto it [SP04]
            start_shape = DeformationTransfer(templates[first_choice], first[1].V, F).transfer(templates[choice])
            result = CorrespondenceRemesher(start_shape, F, **remesh_options).remesh(V_db, F_in, pairs, name=names[k])
        else:
            if choice not in remeshers:
                remeshers[choice] = CorrespondenceRemesher(templates[choice], F, **remesh_options)
            result = remeshers[choice].remesh(V_db, F_in, pairs, name=names[k])
        if first is None:
            first, first_choice = (remeshers[choice], result, (V, F_in), to_db), choice
        R, t = procrustes(result.V, templates[template])
        placed = result.V @ R.T + t
        rigid = np.eye(4)
        rigid[:3, :3], rigid[:3, 3] = R, t
        out.append(placed)
        to_input = np.linalg.inv(rigid @ to_db)
        figures = remeshing_quality(V, F_in, placed @ to_input[:3, :3].T + to_input[:3, 3], F,
                                    templates[first_choice if choice < 0 else choice])
        quality.append({
            "template": int(choice),
            "mode": mode,
            **{key: figures[key] for key in ("self_intersections_input", "self_intersections_template",
                                             "self_intersections_remeshed", "self_intersection_excess")},
            "mean_distance": float(result.mean_template_to_target),
            "max_distance": float(result.max_template_to_target),
            "mean_distance_back": float(result.mean_target_to_template),
            "max_distance_back": float(result.max_target_to_template),
            "hausdorff": figures["hausdorff"],
            "uncovered_area": figures["uncovered_area"],
            "flipped_faces": figures["flipped_faces"],
            "degenerate_faces": int(result.n_degenerate),
            "unprojected_vertices": int(result.n_unprojected),
            "registration_attempts": [int(f) for f in result.attempts],
            "landmark_error": float(result.landmark_error),
            "scale": scale,
            "to_input": to_input.tolist(),
            "seconds": time.perf_counter() - start,
            "timings": dict(result.timings),
        })
        say(f"remeshed {names[k]} ({mode}): {result.summary()}")
    return np.stack(out), quality


def fit_inputs(remeshed, database_vertices, F, lam=defaults.FIT_LAMBDA):
    """Closest database models of the remeshed ends, deformed towards them by Eq. 8.

    Parameters
    ----------
    remeshed : (2, n, 3) float64
        N̂_S, N̂_T.
    database_vertices : (N, n, 3) float64
        The aligned models searched.

    Returns
    -------
    FittedInputs
    """
    from morphlib.foreign.transfer import fit_closest_model

    fits = [fit_closest_model(V, database_vertices, F, lam=lam) for V in remeshed]
    return FittedInputs(np.array([int(i) for i, _ in fits]), np.stack([f for _, f in fits]))

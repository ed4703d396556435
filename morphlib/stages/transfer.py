"""Stages for inputs outside the database (Sec. 3.5): remeshing, Eq. 8 fit, transfer, morph."""

import json

import numpy as np

from morphlib import defaults
from morphlib.foreign import inputs as foreign_inputs
from morphlib.foreign import morph as foreign_morph
from morphlib.foreign.inputs import fit_inputs
from morphlib.foreign.morph import morph_transferred
from morphlib.io import results
from morphlib.offline.prepare import variant_space_db
from morphlib.online.variants import split_path_config
from morphlib.stages.common import log


def input_landmarks(spec, input_npz, template_n, input_n):
    """Landmark pairs (template vertex, input vertex) of a transfer experiment: a JSON/CSV file,
    or ``procedural`` for the generator's own anatomical landmarks between its characters."""
    from morphlib.foreign.landmarks import read_landmarks, validate_landmarks

    if spec["landmarks"] == "procedural":
        from morphlib.procedural import character_landmarks

        with np.load(input_npz) as data:
            character = str(data["character"])
        pairs = character_landmarks("default", character)
        landmarks = np.array(list(pairs.values()), dtype=np.int64)
        validate_landmarks(landmarks, template_n, input_n, path="procedural landmarks", names=list(pairs))
        return landmarks, list(pairs)
    landmarks, names = read_landmarks(spec["landmarks"], template_n, input_n, return_names=True)
    return landmarks, list(names) if names is not None else None


def resolve_input_pose(data, key, path):
    """Index of a pose of the input collection: an int, a name, or a stored experiment's end."""
    from morphlib.errors import MorphlibError

    names = [str(x) for x in data["names"]]
    if isinstance(key, int) or str(key).lstrip("-").isdigit():
        return int(key)
    if key in names:
        return names.index(key)
    if ":" in str(key) and "experiments" in data:
        experiment, end = str(key).rsplit(":", 1)
        for e in json.loads(str(data["experiments"])):
            if e["name"] == experiment and end in ("source", "target"):
                return int(e[end])
    raise MorphlibError(f"{path}: no pose {key!r} (give an index, a name, or EXPERIMENT:source|target)")


def remesh_inputs(aligned, input_npz, name, spec, output, summary):
    """Remesh the input's source and target poses to the guiding database's connectivity."""
    from morphlib.io.database import load_database

    database = load_database(aligned, validate=False)
    template = database.vertices[0]
    with np.load(input_npz) as data:
        arrays = {key: data[key] for key in data.files}
    source = resolve_input_pose(arrays, spec["source"], input_npz)
    target = resolve_input_pose(arrays, spec["target"], input_npz)
    V_in, F_in = arrays["vertices"].astype(np.float64), arrays["faces"].astype(np.int64)
    landmarks, names = input_landmarks(spec, input_npz, len(template), V_in.shape[1])
    remeshed, quality = foreign_inputs.remesh_inputs(database.vertices, database.faces,
                                                     [(V_in[source], F_in), (V_in[target], F_in)], [landmarks, landmarks],
                                                     template=0, say=log,
                                                     names=[f"source mesh (pose {source} of {input_npz})",
                                                            f"target mesh (pose {target} of {input_npz})"])
    results.save_remeshed(output, remeshed, database.faces, V_in[source], V_in[target], F_in, landmarks)
    results.save_json(summary, {"experiment": name, "source": source, "target": target,
                                "input_vertices": int(V_in.shape[1]), "template_vertices": int(len(template)),
                                "landmarks": len(landmarks), "landmark_names": names,
                                "quality": {"source": quality[0], "target": quality[1]}})


def fit_closest_models(aligned, remeshed, name, output, summary, lam=defaults.FIT_LAMBDA):
    """Closest database models of the remeshed source and target, deformed by Eq. 8."""
    from morphlib.io.database import load_database

    database = load_database(aligned, validate=False)
    R = results.load_remeshed(remeshed)
    fits = fit_inputs(R, database.vertices, database.faces, lam=lam)
    indices = fits.closest.tolist()
    rms = np.sqrt(((fits.fitted - R) ** 2).sum(-1).mean(-1))
    log(f"closest models {database.names[indices].tolist()}; Eq. 8 fit (lambda {lam}) RMS to the input "
        f"{rms.round(5).tolist()}")
    results.save_fitted(output, fits)
    results.save_json(summary, {"experiment": name, "closest": indices, "closest_names": database.names[indices].tolist(),
                                "lambda": lam, "fit_rms": rms.tolist()})


def transfer_references(spaces, remeshed, fitted, name, output, summary, path_options=None,
                        transfer_method=defaults.TRANSFER_METHOD):
    """Path between the fitted models (Sec. 3.3), references transferred onto the input [SP04]."""
    prepared = results.load_spaces(spaces)
    space_db, faces = prepared.space_db, prepared.aligned.faces
    variant, options = split_path_config(path_options)
    refs = foreign_morph.transfer_references(variant_space_db(space_db, variant), results.load_remeshed(remeshed),
                                             results.load_fitted(fitted), faces, options, transfer_method, variant)
    path = refs.path
    log(f"{len(refs.transfer_from)} references in the database, transferred from {refs.transfer_from}; "
        f"path length {path.length:.5g}")
    results.save_transferred(output, refs, faces)
    results.save_json(summary, {"experiment": name, "n_references": int(len(refs.transfer_from)),
                                "transfer_from": refs.transfer_from, "database_models": int(len(prepared.kept)),
                                "database_models_after_interp": int(space_db.n_models),
                                "local_spaces": int(space_db.labels.max()) + 1 if len(space_db.labels) else 0,
                                "path_length_per_iteration": path.lengths.tolist(), "finding_path_s": path.time_s,
                                "references": [{"cluster": int(c), "members": np.asarray(m).tolist(),
                                                "weights": np.asarray(w).tolist()}
                                               for c, m, w in zip(path.clusters, path.members, path.weights)]})


def morph_foreign(references, name, method, output, summary, n_frames=defaults.N_FRAMES, interpolation=None,
                  variant=defaults.PATH_VARIANT):
    """Morph the remeshed input: guided by the transferred references, or a baseline."""
    import time

    from morphlib.evaluation.metrics import morph_metrics

    data = results.load_transferred(references)
    transferred, F = data["transferred"], data["faces"]
    start = time.perf_counter()
    result = morph_transferred(method, transferred, F, n_frames, interpolation, variant=variant,
                               times=data["reference_times"], plan_interpolation=data["interpolation"])
    seconds = time.perf_counter() - start
    metrics = morph_metrics(result.frames, F, transferred[0])
    log(f"{method}: {len(result.frames)} frames in {seconds:.2f} s; worst excess self-intersections "
        f"{metrics['self_intersections_excess_max']}")
    results.save_morph(output, result.frames, F, result.times)
    results.save_json(summary, {"experiment": name, "method": method, "frames": int(len(result.frames)),
                                "n_references": int(len(transferred)) - 2 if method == "datadriven" else 0,
                                "seconds": seconds, **metrics})


def plot_transfer(references, morphs, methods, figure, gifs, title, up="y", azimuth=30.0, elevation=15.0):
    """Figure 9/10 analogue: database references on the first row, the transferred morph on the
    second, the baselines below; one camera. Plus one GIF per method."""
    from morphlib.output.figures import column_indices, plot_method_comparison, save_morph_gif
    from morphlib.output.render import Camera

    data = results.load_transferred(references)
    database_refs, F = data["database_references"], data["faces"]
    rows = {method: results.load_morph(path)[0] for method, path in zip(methods, morphs)}
    K = len(next(iter(rows.values())))
    columns = column_indices(K, 8)
    # the references on the first row, placed at their (uniform) times
    ref_row = np.full((K,) + database_refs.shape[1:], np.nan)
    ref_times = np.linspace(0, 1, len(database_refs))
    for r, t in zip(database_refs, ref_times):
        ref_row[columns[np.argmin(np.abs(np.linspace(0, 1, K)[columns] - t))]] = r
    all_rows = {"database references": ref_row, **rows}
    shown = [f for frames in all_rows.values() for f in frames[columns] if np.isfinite(f).all()]
    camera = Camera.fit(shown, azimuth=azimuth, elevation=elevation, up=up)
    plot_method_comparison(all_rows, F, figure, columns=columns, camera=camera, title=title)
    for (method, frames), gif in zip(rows.items(), gifs):
        save_morph_gif(frames, F, gif, camera=camera, size=(240, 240))
    log(f"wrote {figure}")


def transfer_table(summaries):
    """Rows for the report: one per transfer experiment, from the remeshing, fit and reference
    summaries (a flat list in any order; each names its experiment)."""
    by_kind = {}
    for path in summaries:
        data = results.load_json(path)
        kind = "remesh" if "quality" in data else "fit" if "closest_names" in data else "refs"
        by_kind.setdefault(data["experiment"], {})[kind] = data
    rows = []
    for name, parts in by_kind.items():
        remesh, fit, refs = parts["remesh"], parts["fit"], parts["refs"]
        q = remesh["quality"]
        rows.append({"experiment": name, "input_vertices": remesh["input_vertices"],
                     "template_vertices": remesh["template_vertices"], "landmarks": remesh["landmarks"],
                     "remesh_mean_dist": max(q["source"]["mean_distance"], q["target"]["mean_distance"]),
                     "remesh_max_dist": max(q["source"]["max_distance"], q["target"]["max_distance"]),
                     "flipped_faces": q["source"]["flipped_faces"] + q["target"]["flipped_faces"],
                     "closest_models": " / ".join(fit["closest_names"]),
                     "database_models": refs.get("database_models"), "local_spaces": refs.get("local_spaces"),
                     "n_references": refs["n_references"], "transfer_from": ",".join(refs["transfer_from"])})
    return rows


#: a guiding database with fewer models than this is called small in the report
SMALL_DATABASE = 30


def guidance_sentences(rows):
    """Plain-words statements of what the guiding database contributed to each transfer experiment."""
    lines = []
    for row in rows:
        name, k, models = row["experiment"], row["n_references"], row.get("database_models")
        size = f"{models} models, {row.get('local_spaces')} local shape spaces" if models is not None else "its models"
        if k == 0:
            text = (f"`{name}`: the guiding database ({size}) gave no guidance: the shortest path went straight "
                    "from the source's closest model to the target's, so no reference was transferred and the "
                    "morph equals plain ARAP interpolation between the remeshed inputs.")
        else:
            text = (f"`{name}`: the path through the guiding database ({size}) passed {k} reference "
                    f"model{'s' if k != 1 else ''}, transferred onto the input and used as guidance.")
        if models is not None and models < SMALL_DATABASE:
            text += (f" With only {models} models the local shape spaces are few and far apart, so the path "
                     "has little to choose from: the in-between poses can only be as natural as the few "
                     "database poses that lie between source and target.")
        lines.append("- " + text)
    return lines


#: the remeshing-quality targets of the report: excess self-intersections (over the input's own),
#: flipped faces, Hausdorff distance (input bounding-box diagonals)
REMESH_TARGETS = {"self_intersection_excess": 2.0, "flipped_faces": 10, "hausdorff": 0.006, "uncovered_area": 0.01}


def remeshing_quality_table(summaries):
    """Rows for the report: one per remeshed input (experiment, source/target), from the
    remeshing summaries among ``summaries`` (other summaries are skipped): self-intersecting face
    pairs of the input, the template and the remeshed input, the excess ratio
    ``(remeshed - template) / input``, flipped faces, Hausdorff distance, the uncovered share of
    the input's area, how it was remeshed, and
    whether each figure meets :data:`REMESH_TARGETS`."""
    rows = []
    for path in summaries:
        data = results.load_json(path)
        if "quality" not in data:
            continue
        for role in ("source", "target"):
            q = data["quality"][role]
            if "self_intersections_remeshed" not in q:
                continue
            rows.append({"experiment": data["experiment"], "input": role, "mode": q.get("mode", "registered"),
                         "si_input": q["self_intersections_input"], "si_template": q["self_intersections_template"],
                         "si_remeshed": q["self_intersections_remeshed"],
                         "si_excess_ratio": round(q["self_intersection_excess"], 3),
                         "flipped_faces": q["flipped_faces"], "hausdorff": round(q["hausdorff"], 5),
                         "uncovered_area": round(q["uncovered_area"], 5) if "uncovered_area" in q else np.nan,
                         "seconds": round(q["seconds"], 1),
                         "meets_targets": all(q.get(key, 0.0) <= limit for key, limit in REMESH_TARGETS.items())})
    return rows

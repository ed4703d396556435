"""Evaluation stages: metrics of every morph, comparison figures and animations."""

import numpy as np

from morphlib.io import results
from morphlib.io.results import load_experiment, load_morph as load_frames
from morphlib.stages.common import log


def plausible_pool(database, experiment):
    """Held-out plausible poses of an experiment: sequence frames it held out, or the database's
    own held-out set (procedural), or None."""
    if experiment.heldout:
        return database.vertices[experiment.heldout]
    if "heldout_vertices" in database.extras and len(database.extras["heldout_vertices"]):
        return np.asarray(database.extras["heldout_vertices"], dtype=np.float64)
    return None


def evaluate_morphs(morphs, methods, aligned, upsampled, experiments_json, dataset, experiment, outputs,
                    frame_tables):
    """Every metric (see :mod:`morphlib.evaluation.metrics`) of the morphs of one experiment, one per method:
    per morph (JSON, ``outputs``) and per frame (TSV, ``frame_tables``), in the order of
    ``methods``. The source, the pools and the end shapes' self-intersections are prepared once
    for all of them (:class:`morphlib.evaluation.metrics.MorphMetrics`)."""
    from morphlib.evaluation.metrics import MorphMetrics
    from morphlib.evaluation.plausibility import sequence_distance
    from morphlib.io.database import load_database

    if not len(morphs) == len(methods) == len(outputs) == len(frame_tables):
        raise ValueError(f"{len(morphs)} morphs, {len(methods)} methods, {len(outputs)} metric files and "
                         f"{len(frame_tables)} frame tables: one of each per method")
    e = load_experiment(experiments_json, experiment)
    database = load_database(aligned, validate=False)
    kept = results.load_kept(upsampled)
    measure = MorphMetrics(database.faces, database.vertices[e.source], database=database.vertices[kept],
                           heldout=plausible_pool(database, e))
    for morph, method, output, frame_table in zip(morphs, methods, outputs, frame_tables):
        frames, _ = load_frames(morph)
        table = measure.frame_table(frames)
        metrics = measure.summary(frames, table=table)
        if e.truth:
            truth = database.vertices[[e.source, *e.truth, e.target]]
            metrics["fidelity_distance"] = sequence_distance(frames, truth)
        interior = table.iloc[1:-1] if len(table) > 2 else table
        if "heldout_distance" in table:
            metrics["heldout_distance_interior_mean"] = float(interior["heldout_distance"].mean())
            metrics["heldout_distance_interior_max"] = float(interior["heldout_distance"].max())
        log(f"{experiment} / {method}: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                                     for k, v in metrics.items()))
        results.save_json(output, {"dataset": dataset, "experiment": experiment, "protocol": e.protocol,
                                   "method": method, "source": e.source, "target": e.target,
                                   "variant": e.variant, "n_references": results.n_references(morph), **metrics})
        results.save_table(frame_table, table)


def evaluate_morph(morph, aligned, upsampled, experiments_json, dataset, experiment, method, output, frame_table):
    """:func:`evaluate_morphs` of one morph."""
    evaluate_morphs([morph], [method], aligned, upsampled, experiments_json, dataset, experiment, [output],
                    [frame_table])


def plot_experiment(morphs, methods, experiments_json, experiment, figure, gifs, strip, up="y", azimuth=30.0,
                    elevation=15.0, n_columns=8, frame_tables=None):
    """Figures 4/6-9 analogue (one row per method, self-intersecting faces in red), a strip of the
    first method's morph (every frame) and one GIF for each of the first ``len(gifs)`` methods
    (the workflow's peer methods, listed last, get none).

    ``frame_tables`` (optional, in the order of ``methods``): the metrics' ``.frames.tsv`` of each
    morph, whose ``self_intersections`` counts spare the exact search in frames without any."""
    from morphlib.evaluation.intersections import self_intersecting_faces
    from morphlib.output.figures import column_indices, plot_method_comparison, plot_morph_strip, save_morph_gif
    from morphlib.output.render import Camera

    e = load_experiment(experiments_json, experiment)
    rows, highlight, counts, F = {}, {}, {}, None
    for k, (method, path) in enumerate(zip(methods, morphs)):
        frames, F = load_frames(path)
        rows[method] = frames
        counts[method] = (results.load_table_column(frame_tables[k], "self_intersections", dtype=np.int64)
                          if frame_tables else np.ones(len(frames), dtype=np.int64))
    columns = column_indices(len(next(iter(rows.values()))), n_columns)
    for method, frames in rows.items():
        # masks only for the frames shown; the figure takes one per frame of the sequence
        masks = [np.zeros(len(F), dtype=bool)] * len(frames)
        for c in columns:
            if counts[method][c] > 0:
                masks[c] = self_intersecting_faces(frames[c], F)[1]
        highlight[method] = masks
    camera = Camera.fit([f for frames in rows.values() for f in frames[columns]], azimuth=azimuth,
                        elevation=elevation, up=up)
    title = f"{experiment}: model {e.source} -> {e.target} ({e.protocol}); red = self-intersecting faces"
    plot_method_comparison(rows, F, figure, columns=columns, face_highlight=highlight, camera=camera, title=title)
    if len(gifs) > len(rows):
        raise ValueError(f"{len(gifs)} GIFs asked for {len(rows)} methods")
    for (method, frames), gif in zip(rows.items(), gifs):
        save_morph_gif(frames, F, gif, camera=camera, size=(240, 240))
    first = next(iter(rows))
    plot_morph_strip(rows[first], F, strip, title=f"{experiment} ({first}), every frame", n_columns=len(rows[first]),
                     camera=camera, tile=(120, 150))
    log(f"wrote {figure}, {strip} and {len(gifs)} GIFs")


def plot_upsampling_cluster(upsampled, figure, up="y", azimuth=30.0, elevation=15.0, max_models=5):
    """Figure 2: the upsampling cluster with most members (at most ``max_models`` corners) and the
    models interpolated between them."""
    from morphlib.output.figures import plot_cluster

    data = results.load_upsampled(upsampled)
    vertices, provenance, F = data.vertices, data.provenance, data.faces
    upsample_labels, kept = data.upsample_labels, data.kept
    if (upsample_labels >= 0).any():
        sizes = np.bincount(upsample_labels[upsample_labels >= 0])
        members = np.flatnonzero(upsample_labels == np.argmax(sizes))[:max_models]
    else:
        members = np.arange(min(3, len(kept)))
    member_set = set(members.tolist())
    rows = [k for k in range(len(provenance))
            if provenance[k, 1] >= 0 and {int(provenance[k, 0]), int(provenance[k, 1])} <= member_set]
    local = {int(m): i for i, m in enumerate(members)}
    pairs = [(local[int(provenance[k, 0])], local[int(provenance[k, 1])]) for k in rows]
    interpolated = vertices[rows] if rows else np.zeros((0,) + vertices.shape[1:])
    plot_cluster(vertices[members], interpolated, pairs, F, figure, names=[f"model {kept[m]}" for m in members],
                 up=up, azimuth=azimuth, elevation=elevation,
                 title=f"an upsampling cluster: {len(members)} models, {len(rows)} interpolated between them")
    log(f"wrote {figure}")


def plot_path_figures(path_npz, morph_summary, faces_from, experiment, references_figure, displacement_figure,
                      up="y", azimuth=30.0, elevation=15.0):
    """Figure 3 (references without and with local shape spaces) and Figure 5 (average vertex
    displacement per iteration) for one experiment."""
    from morphlib.output.figures import plot_displacement, plot_references
    from morphlib.output.render import Camera

    path = results.load_path(path_npz)
    references, discrete = path["references"], path["discrete_references"]
    F = results.load_faces(faces_from)
    camera = Camera.fit(list(references) + list(discrete), azimuth=azimuth, elevation=elevation, up=up)
    plot_references({f"without local spaces ({len(discrete) - 2} refs)": discrete,
                     f"with local spaces ({len(references) - 2} refs)": references}, F, references_figure,
                    camera=camera, title=f"{experiment}: reference models (source first, target last)")
    history = results.load_json(morph_summary)["displacement_per_iteration"]
    plot_displacement({f"frame {k}": h for k, h in enumerate(history) if 0 < k < len(history) - 1},
                      displacement_figure)
    log(f"wrote {references_figure}, {displacement_figure}")

"""Workflow stages of the interactive viewer page and the animated glTF export."""

from pathlib import Path

import numpy as np

from morphlib.io import results
from morphlib.io.results import load_experiment, load_json
from morphlib.stages.common import log


def render_viewer(morphs, methods, frame_tables, experiments_json, dataset, experiment, output, up="y",
                  azimuth=30.0, elevation=15.0, fps=8.0):
    """One viewer page (:func:`morphlib.output.viewer.write_viewer`) of an experiment: every method, the
    references of the data-driven path, the self-intersecting faces of every frame.

    Parameters
    ----------
    morphs : list of str
        ``results/morph/{dataset}/{experiment}/{method}.npz``, in the order of ``methods``.
    methods : list of str
    frame_tables : list of str
        ``results/metrics/{dataset}/{experiment}/{method}.frames.tsv`` (their ``self_intersections``
        column: only frames with a pair are searched for the faces again).
    experiments_json : str
        ``results/experiments/{dataset}.json`` (the title names the models).
    output : str
        ``results/viewer/{dataset}/{experiment}.html``.
    """
    from morphlib.output.viewer import intersection_masks, write_viewer

    e = load_experiment(experiments_json, experiment)
    names = load_json(experiments_json)["names"]
    stacks, intersections, references, reference_times, times, F = {}, {}, None, None, None, None
    for method, path, table in zip(methods, morphs, frame_tables):
        frames, F = results.load_morph(path)
        counts = results.load_table_column(table, "self_intersections", dtype=np.int64)
        stacks[method] = frames
        intersections[method] = intersection_masks(frames, F, counts=counts)
        with np.load(path, allow_pickle=False) as data:
            times = data["times"] if times is None and "times" in data.files else times
            if references is None and "references" in data.files:
                references, reference_times = data["references"], data["reference_times"]
    title = (f"{dataset} / <b>{experiment}</b> ({e.protocol}): {names[e.source]} → {names[e.target]} · "
             f"drag any view to orbit all")
    write_viewer(output, stacks, F, references=references, reference_times=reference_times, title=title, times=times,
                 fps=fps, up=up, azimuth=azimuth, elevation=elevation, intersections=intersections)
    log(f"wrote {output} ({Path(output).stat().st_size / 1e6:.2f} MB: {len(stacks)} methods, "
        f"{len(next(iter(stacks.values())))} frames, {F.max() + 1} vertices, "
        f"{0 if references is None else len(references)} references)")


def export_glb(morph, output, fps=24.0):
    """The animated glTF binary (:func:`morphlib.output.gltf.write_morph_glb`) of a morph artifact."""
    from morphlib.output.gltf import write_morph_glb

    frames, F = results.load_morph(morph)
    write_morph_glb(output, frames, F, fps=fps, name=Path(morph).parent.name)
    log(f"wrote {output} ({Path(output).stat().st_size / 1e6:.2f} MB: {len(frames)} morph targets, "
        f"{frames.shape[1]} vertices)")

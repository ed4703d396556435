"""Morph stages: experiments, upsampling, local shape spaces, path, interpolation, baselines."""

import json
import time

import numpy as np

from morphlib.stages.common import log, save_json, save_npz


def load_experiment(experiments_json, name):
    """The :class:`~morphlib.experiments.Experiment` called ``name`` from a resolved JSON file."""
    from morphlib.errors import MorphlibError
    from morphlib.experiments import Experiment

    with open(experiments_json) as handle:
        experiments = json.load(handle)["experiments"]
    if name not in experiments:
        raise MorphlibError(f"{experiments_json}: no experiment {name!r} (has: {', '.join(experiments)})")
    return Experiment(**experiments[name])


def resolve_experiments(aligned, distances, output, spec, evaluation):
    """Resolve every experiment of a dataset to model indices; write them as JSON."""
    from morphlib.database import load_database
    from morphlib.experiments import resolve_experiments as resolve

    database = load_database(aligned, validate=False)
    with np.load(distances) as data:
        dbar = data["dbar"]
    experiments = resolve(database, spec, evaluation, dbar=dbar)
    for e in experiments.values():
        log(f"{e.name:16s} {e.protocol:12s} {database.names[e.source]} -> {database.names[e.target]} "
            f"(variant {e.variant}, {len(e.exclude)} excluded)")
    save_json(output, {"experiments": {name: e.to_dict() for name, e in experiments.items()},
                       "names": database.names.tolist()})


def variant_database(aligned, experiments_json, variant):
    """The aligned database with the models ``variant`` leaves out removed.

    Returns
    -------
    database : MeshDatabase
    kept : (N',) int64
        Indices into the full database of the kept models.
    """
    from morphlib.database import load_database
    from morphlib.experiments import Experiment, variant_exclusion

    database = load_database(aligned, validate=False)
    with open(experiments_json) as handle:
        experiments = {k: Experiment(**v) for k, v in json.load(handle)["experiments"].items()}
    keep = np.ones(database.n_models, dtype=bool)
    keep[variant_exclusion(experiments, variant)] = False
    kept = np.flatnonzero(keep)
    return database.subset(kept), kept


def upsample_database(aligned, experiments_json, variant, output, summary, max_size=200, preference=None,
                      seed=0, interpolation=None):
    """Sec. 3.2 step 1 on one database variant."""
    from morphlib.morph import upsample

    database, kept = variant_database(aligned, experiments_json, variant)
    start = time.perf_counter()
    result = upsample(database.vertices, database.faces, max_size=max_size, preference=preference, seed=seed,
                      interpolation=interpolation)
    seconds = time.perf_counter() - start
    labels = result.labels if result.labels is not None else np.full(len(kept), -1)
    sizes = np.bincount(labels[labels >= 0]) if (labels >= 0).any() else np.array([], dtype=np.int64)
    log(f"variant {variant}: {len(kept)} models -> {len(result.vertices)} after upsampling "
        f"({len(sizes)} clusters, {seconds:.1f} s)")
    save_npz(output, vertices=result.vertices, faces=database.faces, provenance=result.provenance,
             kept=kept, upsample_labels=labels)
    save_json(summary, {"variant": variant, "models": int(len(kept)), "models_after_interp": int(len(result.vertices)),
                        "upsampled": bool(result.upsampled), "clusters": int(len(sizes)),
                        "cluster_sizes": sizes.tolist(), "seconds": seconds, "max_size": max_size})


def build_shape_spaces(upsampled, output, summary, preference=None, seed=0):
    """Sec. 3.2 step 2: Affinity Propagation clustering of the upsampled database."""
    from morphlib.shape_space import cluster_shapes

    with np.load(upsampled) as data:
        vertices = data["vertices"]
    start = time.perf_counter()
    spaces = cluster_shapes(vertices, preference=preference, random_state=seed)
    seconds = time.perf_counter() - start
    log(f"{len(vertices)} models -> {spaces.n_clusters} local shape spaces (sizes {spaces.sizes.tolist()})")
    save_npz(output, labels=spaces.labels, exemplars=spaces.exemplars)
    save_json(summary, {"models": int(len(vertices)), "local_spaces": int(spaces.n_clusters),
                        "sizes": spaces.sizes.tolist(), "exemplars": spaces.exemplars.tolist(),
                        "preference": spaces.preference, "seconds": seconds})


def find_path(aligned, upsampled, spaces, experiments_json, experiment, output, summary, path_options=None):
    """Sec. 3.3 for one experiment, with and without local shape spaces (Figure 3)."""
    from morphlib.database import load_database
    from morphlib.path import ReferencePathFinder

    e = load_experiment(experiments_json, experiment)
    database = load_database(aligned, validate=False)
    with np.load(upsampled) as data:
        vertices, provenance, kept = data["vertices"], data["provenance"], data["kept"]
    with np.load(spaces) as data:
        labels = data["labels"]
    source, target = database.vertices[e.source], database.vertices[e.target]
    options = dict(path_options or {})
    finder = ReferencePathFinder(vertices, labels)
    result = finder.find(source, target, local_spaces=True, **options)
    discrete = finder.find(source, target, local_spaces=False,
                           **{k: v for k, v in options.items() if k != "max_iterations"})
    log(f"{experiment}: {result.n_references} references, length {result.lengths[0]:.5g} -> {result.length:.5g} "
        f"in {result.iterations} iterations ({result.time_s:.3f} s); without local spaces "
        f"{discrete.n_references} references, length {discrete.length:.5g}")

    def describe(path):
        refs = []
        for cluster, members, weights in zip(path.clusters, path.members, path.weights):
            members, weights = np.asarray(members), np.asarray(weights)
            order = np.argsort(-weights)
            order = order[weights[order] > 1e-9]
            refs.append({"cluster": int(cluster), "members": members[order].tolist(),
                         "weights": weights[order].tolist(),
                         "provenance": [provenance[m].tolist() for m in members[order]],
                         "database_models": sorted({int(kept[p]) for m in members[order] for p in provenance[m]
                                                    if p >= 0})})
        return refs

    save_npz(output, references=result.references, discrete_references=discrete.references,
             lengths=result.lengths, source=np.int64(e.source), target=np.int64(e.target))
    save_json(summary, {
        "experiment": experiment, "source": e.source, "target": e.target, "variant": e.variant,
        "n_references": result.n_references, "references": describe(result),
        "path_length_per_iteration": result.lengths.tolist(), "iterations": result.iterations,
        "converged": bool(result.converged), "finding_path_s": result.time_s, "solver": result.solver,
        "without_local_spaces": {"n_references": discrete.n_references, "length": discrete.length,
                                 "references": describe(discrete)},
    })


def interpolate_morph(path, output, summary, n_frames=22, interpolation=None, faces_from=None):
    """Sec. 3.4: reference-guided ARAP interpolation along the found path."""
    from morphlib.interpolate import ReferenceGuidedInterpolator

    with np.load(path) as data:
        references = data["references"]
    with np.load(faces_from) as data:
        F = data["faces"]
    start = time.perf_counter()
    interpolator = ReferenceGuidedInterpolator(references, F, **(interpolation or {}))
    times = np.linspace(0.0, 1.0, int(n_frames))
    frames = interpolator.frames(times)
    total_s = time.perf_counter() - start
    history = [list(record.displacement) for record in interpolator.history]
    log(f"{len(frames)} frames from {len(references)} references: factorisation {interpolator.factor_s:.3f} s, "
        f"{interpolator.mean_iteration_s:.3f} s per iteration")
    save_npz(output, frames=frames, faces=F, times=times, references=references,
             reference_times=np.asarray(interpolator.times))
    save_json(summary, {"method": "datadriven", "frames": int(len(frames)), "references": int(len(references)),
                        "reference_times": np.asarray(interpolator.times).tolist(),
                        "cholesky_s": interpolator.factor_s, "iteration_s": interpolator.mean_iteration_s,
                        "total_s": total_s, "displacement_per_iteration": history})


def morph_baseline(aligned, experiments_json, experiment, method, output, summary, n_frames=22):
    """A geometric baseline (linear, Poisson, ARAP) for one experiment."""
    from morphlib.database import load_database
    from morphlib.morph import baseline_morph

    e = load_experiment(experiments_json, experiment)
    database = load_database(aligned, validate=False)
    # align=False: the database is already aligned, so every method shares the same coordinates.
    result = baseline_morph(method, database.vertices[e.source], database.vertices[e.target], database.faces,
                            n_frames=n_frames, align=False)
    log(f"{experiment}: {method} morph of {len(result.frames)} frames in {result.timings['total_s']:.3f} s")
    save_npz(output, frames=result.frames, faces=database.faces, times=result.times)
    save_json(summary, {"method": method, "frames": int(len(result.frames)), **result.timings})

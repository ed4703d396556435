"""Morph stages: experiments, upsampling, local shape spaces, path, interpolation, baselines.

Each function reads its inputs through :mod:`morphlib.io.results`, runs one step of
the method (:mod:`morphlib.offline.prepare`, :mod:`morphlib.online.plan`,
:mod:`morphlib.online.morph`) and writes its outputs through :mod:`morphlib.io.results`.
"""

import time

import numpy as np

from morphlib import defaults
from morphlib.errors import MorphlibError
from morphlib.evaluation.baselines.run import baselines
from morphlib.io import results
from morphlib.offline.prepare import PreparedSpaces, ap_settings, cluster, spaces_meta, upsample, variant_space_db
from morphlib.online import plan as online_plan
from morphlib.online.morph import interpolate
from morphlib.online.plan import plan_path
from morphlib.online.result import describe_references
from morphlib.online.variants import pair_interpolation, split_path_config, variant_options
from morphlib.stages.common import log


def resolve_experiments(aligned, distances, output, spec, evaluation, realism=None):
    """Resolve every experiment of a dataset to model indices (and, when ``realism`` options are
    given and the dataset lists the protocol, the realism pairs); write them as JSON."""
    from morphlib.evaluation.experiments import resolve_experiments as resolve
    from morphlib.evaluation.realism import protocol
    from morphlib.io.database import load_database

    database = load_database(aligned, validate=False)
    dbar = results.load_distances(distances)
    experiments = resolve(database, spec, evaluation, dbar=dbar)
    for e in experiments.values():
        log(f"{e.name:16s} {e.protocol:12s} {database.names[e.source]} -> {database.names[e.target]} "
            f"(variant {e.variant}, {len(e.exclude)} excluded)")
    setup = None
    if realism is not None and "realism" in spec.get("protocols", []):
        setup = protocol(database, spec, dbar, realism["pairs_per_class"])
        log(f"realism: {len(setup['pairs'])} pairs, {database.n_models - len(setup['exclude'])} database models")
    results.save_experiments(output, experiments, database.names.tolist(), realism=setup)


def variant_database(aligned, experiments_json, variant):
    """The aligned database with the models ``variant`` leaves out removed.

    Returns
    -------
    database : MeshDatabase
    kept : (N',) int64
        Indices into the full database of the kept models.
    """
    from morphlib.io.database import load_database

    database = load_database(aligned, validate=False)
    keep = np.ones(database.n_models, dtype=bool)
    keep[results.variant_exclusion(experiments_json, variant)] = False
    kept = np.flatnonzero(keep)
    return database.subset(kept), kept


def upsample_database(aligned, experiments_json, dataset, variant, output, summary,
                      max_size=defaults.UPSAMPLE_MAX_SIZE, preference=None, seed=defaults.SEED, interpolation=None,
                      workers=1, prior=None, similarity=None, damping=None):
    """Sec. 3.2 step 1 on one database variant (pairs interpolated by ``workers`` processes).
    ``prior``: the upsampled full database (same settings), whose clusters shared with this
    variant are copied instead of interpolated again. ``preference``, ``similarity``, ``damping``:
    the Affinity Propagation settings (:func:`morphlib.offline.prepare.upsample`)."""
    database, kept = variant_database(aligned, experiments_json, variant)
    settings = {"pair_interpolation": pair_interpolation(interpolation), "t": 0.5}
    start = time.perf_counter()
    previous = None
    if prior:
        previous = results.load_prior_upsampling(prior, kept, settings)
        if previous is not None and (previous.index < 0).any():
            previous = None
        if previous is not None and not np.array_equal(previous.vertices[previous.index], database.vertices):
            raise MorphlibError(f"{prior}: its models differ from those of variant {variant} (stale file?)")
    result = upsample(database.vertices, database.faces, max_size=max_size, preference=preference,
                      seed=seed, interpolation=interpolation, workers=workers, prior=previous,
                      similarity=similarity, damping=damping)
    seconds = time.perf_counter() - start
    if previous is not None and result.clusters is not None:
        shared = previous.shared_pairs(result.clusters)
        log(f"variant {variant}: {sum(map(len, shared.values()))} of {len(result.vertices) - len(kept)} pair models "
            f"({len(shared)} of {result.clusters.n_clusters} clusters) copied from {prior}")
    labels = result.labels if result.labels is not None else np.full(len(kept), -1)
    sizes = np.bincount(labels[labels >= 0]) if (labels >= 0).any() else np.array([], dtype=np.int64)
    log(f"variant {variant}: {len(kept)} models -> {len(result.vertices)} after upsampling "
        f"({len(sizes)} clusters, {seconds:.1f} s)")
    results.save_upsampled(output, result, database.faces, kept, settings)
    results.save_json(summary, {"dataset": dataset, "variant": variant, "vertices": database.n_vertices,
                                "models": int(len(kept)),
                                "models_after_interp": int(len(result.vertices)), "upsampled": bool(result.upsampled),
                                "clusters": int(len(sizes)), "cluster_sizes": sizes.tolist(), "seconds": seconds,
                                "max_size": max_size, "workers": int(workers),
                                "affinity_propagation": ap_settings(preference, similarity, damping)})


def build_shape_spaces(database_npz, aligned, upsampled, dataset, variant, output, summary, preference=None,
                       seed=defaults.SEED, max_size=defaults.UPSAMPLE_MAX_SIZE, interpolation=None,
                       reference=defaults.ALIGN_REFERENCE, similarity=None, damping=None):
    """Sec. 3.2 step 2: Affinity Propagation clustering of the upsampled database (``preference``,
    ``similarity``, ``damping``: as the upsampling's), written with the aligned database as
    prepared spaces (:func:`morphlib.io.results.save_spaces`, the file ``morphlib prepare`` writes)."""
    from morphlib.io.database import load_database

    up = results.load_upsampled(upsampled)
    space_db = cluster(up, preference=preference, seed=seed, similarity=similarity, damping=damping)
    sizes = np.bincount(space_db.labels)
    log(f"{space_db.n_models} models -> {len(space_db.exemplars)} local shape spaces (sizes {sizes.tolist()})")
    database = load_database(database_npz, validate=False)
    aligned_db = load_database(aligned, validate=False)
    aligned_db.extras = {k: aligned_db.extras[k] for k in ("align_rotations", "align_translations")}
    ap = ap_settings(preference, similarity, damping)
    config = {"max_size": max_size, **ap, "seed": seed, "reference": reference, "interpolation": interpolation}
    meta = spaces_meta(database, "paper", space_db, up.kept, config, {"cluster_s": space_db.cluster_s},
                       dataset=dataset, database_variant=variant)
    results.save_spaces(output, PreparedSpaces(aligned_db, up.kept, space_db, meta))
    results.save_json(summary, {"dataset": dataset, "variant": variant, "models": int(space_db.n_models),
                                "local_spaces": int(len(space_db.exemplars)), "sizes": sizes.tolist(),
                                "exemplars": space_db.exemplars.tolist(), "affinity_propagation": ap,
                                "seconds": space_db.cluster_s})


def find_path(aligned, spaces, experiments_json, dataset, experiment, output, summary, path_options=None,
              n_frames=defaults.N_FRAMES):
    """Sec. 3.3 for one experiment, with and without local shape spaces (Figure 3)."""
    from morphlib.io.database import load_database

    e = results.load_experiment(experiments_json, experiment)
    database = load_database(aligned, validate=False)
    prepared = results.load_spaces(spaces)
    kept, paper_spaces = prepared.kept, prepared.space_db
    source, target = database.vertices[e.source], database.vertices[e.target]
    variant, options = split_path_config(path_options)
    space_db = variant_space_db(paper_spaces, variant)
    plan = plan_path(space_db, source, target, database.faces, variant, options, n_frames)
    result, references = plan.path, plan.references
    # Figure 3: the references of the paper's upsampled database without local spaces
    discrete = online_plan.find_path(paper_spaces, source, target, local_spaces=False,
                                     **{k: v for k, v in options.items() if k != "max_iterations"})
    log(f"{experiment} ({variant}): {result.n_references} references, length {result.lengths[0]:.5g} -> {result.length:.5g} "
        f"in {result.iterations} iterations ({result.time_s:.3f} s); without local spaces "
        f"{discrete.n_references} references, length {discrete.length:.5g}")

    def describe(path, spaces):
        refs = describe_references(path, spaces.provenance)
        for entry in refs:
            entry["database_models"] = sorted({int(kept[p]) for prov in entry["provenance"] for p in prov if p >= 0})
        return refs

    results.save_path(output, references, result.lengths, discrete.references, e.source, e.target,
                      reference_times=plan.times, geometric_start=plan.interpolation.get("start") == "geometric")
    results.save_json(summary, {
        "dataset": dataset, "experiment": experiment, "source": e.source, "target": e.target, "variant": e.variant,
        "path_variant": variant, "follows_geometric_morph": plan.followed,
        "n_references": result.n_references, "references": describe(result, space_db),
        "path_length_per_iteration": result.lengths.tolist(), "iterations": result.iterations,
        "converged": bool(result.converged), "finding_path_s": result.time_s, "solver": result.solver,
        "without_local_spaces": {"n_references": discrete.n_references, "length": discrete.length,
                                 "references": describe(discrete, paper_spaces)},
    })


def interpolate_morph(path, faces_from, dataset, experiment, output, summary, n_frames=defaults.N_FRAMES,
                      interpolation=None, variant=defaults.PATH_VARIANT):
    """Sec. 3.4: reference-guided ARAP interpolation along the found path (with the path
    variant's interpolation options, overridden by ``interpolation``)."""
    stored = results.load_path(path)
    references = stored["references"]
    F = results.load_faces(faces_from)
    start = time.perf_counter()
    interp = variant_options(variant, None, interpolation)[1]
    if stored["geometric_start"]:
        interp["start"] = "geometric"
    result = interpolate(references, F, n_frames, interp, times=stored["reference_times"])
    total_s = time.perf_counter() - start
    log(f"{len(result.frames)} frames from {len(references)} references: factorisation "
        f"{result.timings['factor_s']:.3f} s, {result.timings['iteration_s']:.3f} s per iteration")
    results.save_morph(output, result.frames, F, result.times, references=references,
                       reference_times=result.reference_times)
    results.save_json(summary, {"dataset": dataset, "experiment": experiment, "method": "datadriven",
                                "frames": int(len(result.frames)), "references": int(len(references)),
                                "n_references": int(len(references)) - 2,
                                "reference_times": result.reference_times.tolist(),
                                "cholesky_s": result.timings["factor_s"], "iteration_s": result.timings["iteration_s"],
                                "total_s": total_s, "displacement_per_iteration": result.displacement,
                                "iterations_per_frame": result.iterations, "path_variant": variant})


def morph_baselines(aligned, experiments_json, dataset, experiment, methods, outputs, summaries,
                    n_frames=defaults.N_FRAMES):
    """Geometric baselines (linear, Poisson, ARAP, ...) for one experiment, one morph per method
    (``outputs`` and ``summaries`` in the order of ``methods``)."""
    from morphlib.io.database import load_database

    if not len(methods) == len(outputs) == len(summaries):
        raise ValueError(f"{len(methods)} methods, {len(outputs)} morph files and {len(summaries)} summaries: "
                         "one of each per method")
    e = results.load_experiment(experiments_json, experiment)
    database = load_database(aligned, validate=False)
    morphs = baselines(methods, database.vertices[e.source], database.vertices[e.target], database.faces,
                       n_frames)
    for method, output, summary in zip(methods, outputs, summaries):
        result = morphs[method]
        log(f"{experiment}: {method} morph of {len(result.frames)} frames in {result.timings['total_s']:.3f} s")
        results.save_morph(output, result.frames, database.faces, result.times)
        results.save_json(summary, {"dataset": dataset, "experiment": experiment, "method": method,
                                    "frames": int(len(result.frames)), **result.timings})


def morph_baseline(aligned, experiments_json, dataset, experiment, method, output, summary,
                   n_frames=defaults.N_FRAMES):
    """:func:`morph_baselines` of one method."""
    morph_baselines(aligned, experiments_json, dataset, experiment, [method], [output], [summary],
                    n_frames=n_frames)

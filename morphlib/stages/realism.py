"""The visible plausibility protocol as a workflow stage (:mod:`morphlib.evaluation.realism`)."""

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.evaluation import protocol_summary, protocols, realism
from morphlib.io import results
from morphlib.offline.prepare import variant_space_db
from morphlib.online.variants import PATH_VARIANTS, split_path_config
from morphlib.stages.common import log


def evaluate_realism(aligned, experiments_json, spaces, dataset, method, output, n_frames=9,
                     interpolation=None, path_options=None):
    """One method (a path variant or a geometric baseline) on every pair of the dataset's
    protocol: rows of :func:`morphlib.evaluation.realism.run_pairs` without the ratios."""
    evaluate_realism_methods(aligned, experiments_json, spaces, dataset, [method], [output], n_frames,
                             interpolation, path_options)


def evaluate_realism_methods(aligned, experiments_json, spaces, dataset, methods, outputs, n_frames=9,
                             interpolation=None, path_options=None):
    """:func:`evaluate_realism` of several methods in one pass over the pairs, one table per
    method (``outputs`` in the order of ``methods``): the pools are prepared once, and the
    geometric baselines of a pair share their Poisson frames (:func:`morphlib.evaluation.baselines.run.baselines`)."""
    from morphlib.io.database import load_database

    if len(methods) != len(outputs):
        raise ValueError(f"{len(methods)} methods and {len(outputs)} tables: one of each per method")
    database = load_database(aligned, validate=False)
    setup = results.load_realism(experiments_json)
    heldout = (np.asarray(database.extras["heldout_vertices"], dtype=np.float64) if setup["heldout"] is None
               else database.vertices[setup["heldout"]])
    variants = [m for m in methods if m in PATH_VARIANTS]
    space_dbs = {}
    if variants:
        space_db = results.load_spaces(spaces).space_db
        for variant in variants:
            space_dbs[variant] = variant_space_db(space_db, variant)
            log(f"{variant}: {space_dbs[variant].n_models} models in {len(space_dbs[variant].exemplars)} spaces")
    protocol = realism.protocol_methods(database.vertices, database.faces, space_dbs, variants,
                                        [m for m in methods if m not in variants], n_frames, interpolation,
                                        split_path_config(path_options)[1], setup.get("sequence"))
    if realism.CAPTURED in methods and realism.CAPTURED not in protocol:
        log(f"{dataset}: no captured motion (the held-out poses are not a sequence): its table has no rows")
    table = realism.run_pairs(database.vertices, database.faces, [tuple(p) for p in setup["pairs"]], heldout,
                              {m: protocol[m] for m in methods if m in protocol}, n_frames=n_frames, say=log,
                              ratios=False)
    table.insert(0, "dataset", dataset)
    for method, output in zip(methods, outputs):
        results.save_table(output, table[table["method"] == method].reset_index(drop=True), sep=",")


def summarise_realism(tables, dataset, output, summary):
    """The protocol table of one dataset: every method's rows with the ratios to the best
    geometric method of each pair, and the medians."""
    table = realism.add_ratios(realism.read_tables(tables))
    medians = realism.summarise(table)
    log(medians.to_string(index=False))
    results.save_table(output, table, sep=",")
    results.save_json(summary, {"dataset": dataset, "pairs": int(len(table[["source", "target"]].drop_duplicates())),
                                "medians": medians.to_dict(orient="records")})


def plot_realism(tables, figure):
    """Box plots of the per-pair ratios to the best geometric baseline, per method and dataset."""
    from morphlib.output.figures import plot_realism_boxes

    plot_realism_boxes(realism.read_tables(tables), figure)
    log(f"wrote {figure}")


def evaluate_protocol(aligned, dataset, spec, protocol, output, variants, baselines, other=None, n_frames=9,
                      count=21, per_class=7, interpolation=None, path_options=None):
    """One motion-aware protocol (``sparse``, ``gap``, ``cross``:
    :class:`morphlib.evaluation.protocols.ProtocolRunner`) of a dataset, every path variant and geometric
    baseline: rows without the ratios."""
    runner = protocols.ProtocolRunner.from_files(dataset, aligned, spec, other=other, n_frames=n_frames,
                                                 per_class=per_class, count=count, say=log,
                                                 interpolation=interpolation,
                                                 path_options=split_path_config(path_options)[1])
    try:
        runner.setup(protocol)
    except MorphlibError as error:  # e.g. a sequence too short for the protocol's pairs
        log(f"{dataset}: no {protocol} protocol ({error}); its table has no rows")
        import pandas as pd

        results.save_table(output, pd.DataFrame(columns=["dataset", "protocol", "source", "target", "method"]),
                           sep=",")
        return
    table = runner.run(protocol, list(variants), [b for b in baselines if b in realism.GEOMETRIC])
    log(f"{dataset} {protocol}: {len(table)} rows")
    results.save_table(output, table, sep=",")


def summarise_protocols(dense_tables, protocol_tables, output, markdown, default_variant):
    """The table of every path variant x every protocol (medians of the ratios to the best
    geometric method), with the baselines' rows: ``results/realism/protocols.csv`` and the
    report's ``protocols.md``."""
    import pandas as pd

    parts = []
    for path in dense_tables:  # the dense protocol's tables of rule summarise_realism
        table = pd.read_csv(path)
        table = table[table["method"] != realism.CAPTURED].drop(columns=["mean_ratio", "worst_ratio"],
                                                                 errors="ignore")
        parts.append(table.assign(protocol="dense", reversed=False))
    parts += [t for t in (pd.read_csv(p) for p in protocol_tables) if len(t)]
    table = protocol_summary.add_protocol_ratios(pd.concat(parts, ignore_index=True))
    summary = protocol_summary.summarise_protocols(table)
    results.save_table(output, summary, sep=",")
    results.save_text(markdown, protocol_summary.protocols_markdown(summary, default_variant))
    log(summary.to_string(index=False))

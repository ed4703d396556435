"""The visible plausibility protocol as a workflow stage (:mod:`morphlib.realism`)."""

import numpy as np

from morphlib import pipeline, realism, results
from morphlib.stages.common import log


def evaluate_realism(aligned, experiments_json, upsampled, spaces, dataset, output, summary, variants, baselines,
                     n_frames=9, interpolation=None, path_options=None):
    """Every pair of the dataset's protocol with every path variant and geometric baseline."""
    from morphlib.database import load_database

    database = load_database(aligned, validate=False)
    setup = results.load_realism(experiments_json)
    heldout = (np.asarray(database.extras["heldout_vertices"], dtype=np.float64) if setup["heldout"] is None
               else database.vertices[setup["heldout"]])
    kept = results.load_upsampled(upsampled).kept
    paper_spaces = results.load_shape_spaces(upsampled, spaces)
    space_dbs = {}
    for variant in variants:
        space_dbs[variant] = pipeline.variant_space_db(paper_spaces, variant)
        log(f"{variant}: {space_dbs[variant].n_models} models in {len(space_dbs[variant].exemplars)} spaces")
    methods = realism.protocol_methods(database.vertices, database.faces, space_dbs, variants, baselines, n_frames,
                                       interpolation, pipeline.split_path_config(path_options)[1])
    table = realism.run_pairs(database.vertices, database.faces, [tuple(p) for p in setup["pairs"]], heldout,
                              methods, n_frames=n_frames, say=log)
    table.insert(0, "dataset", dataset)
    medians = realism.summarise(table)
    log(medians.to_string(index=False))
    results.save_table(output, table, sep=",")
    results.save_json(summary, {"dataset": dataset, "pairs": len(setup["pairs"]), "database_models": int(len(kept)),
                                "heldout": int(len(heldout)), "frames": n_frames,
                                "medians": medians.to_dict(orient="records")})


def plot_realism(tables, figure):
    """Box plots of the per-pair ratios to the best geometric baseline, per method and dataset."""
    import pandas as pd

    from morphlib.figures import plot_realism_boxes

    plot_realism_boxes(pd.concat([pd.read_csv(t) for t in tables], ignore_index=True), figure)
    log(f"wrote {figure}")

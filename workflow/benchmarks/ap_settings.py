"""Affinity Propagation settings against Table 1's "models after interpolation" (issue 29).

Upsampling (Sec. 3.2 step 1) adds one model per pair inside each cluster, so the upsampled size
``N + sum_k s_k (s_k - 1) / 2`` follows from the cluster sizes ``s_k`` alone: the candidate table
needs no ARAP interpolation. ``--interpolate`` then upsamples for real with the defaults
(:mod:`morphlib.defaults`, the ``paper`` variant's settings), clusters the upsampled database into
its local shape spaces (step 2) and checks the count::

    python workflow/benchmarks/ap_settings.py sumner_horse_gallop scape_convmesh_2161 vlasic_samba \\
        vlasic_samba:149 --out results/benchmarks/ap_settings.csv
    python workflow/benchmarks/ap_settings.py sumner_horse_gallop scape_convmesh_2161 --interpolate

A dataset is a catalogue name under ``--root`` (``NAME/NAME.npz``) or a path to an ``.npz``;
``NAME:K`` keeps its first ``K`` models (the paper's Dancer: the first 149 of the samba's 175).
"""

import argparse
import sys
import time
from itertools import product
from pathlib import Path


def load(spec, root):
    """``(name, first, aligned (N, n, 3) float64, faces (m, 3))`` of ``NAME[:K]``."""
    from morphlib.geometry.align import align_database
    from morphlib.io.database import load_database

    name, _, first = spec.partition(":")
    path = Path(name) if name.endswith(".npz") else Path(root) / name / f"{name}.npz"
    database = load_database(str(path), validate=False)
    vertices = database.vertices[:int(first)] if first else database.vertices
    aligned, _, _ = align_database(vertices)
    return Path(name).stem, int(first) if first else None, aligned, database.faces


def candidates(d, similarities, preferences, dampings, seed=0):
    """One row per setting: clusters, their sizes and the upsampled size.

    Parameters
    ----------
    d : (N, N) float64
        The paper's d = d̄² of the aligned models.

    Returns
    -------
    list of dict
    """
    from morphlib.errors import MorphlibError
    from morphlib.offline.shape_space import affinity_propagation
    from morphlib.offline.upsample import upsampled_count

    rows = []
    for similarity, preference, damping in product(similarities, preferences, dampings):
        row = {"similarity": similarity, "preference": preference, "damping": damping}
        try:
            spaces = affinity_propagation(d, preference=preference, damping=damping, similarity=similarity,
                                          random_state=seed)
        except MorphlibError as error:
            rows.append({**row, "clusters": None, "sizes": str(error), "after": None, "iterations": None})
            continue
        sizes = sorted(spaces.sizes.tolist(), reverse=True)
        rows.append({**row, "clusters": len(sizes), "sizes": " ".join(map(str, sizes)),
                     "after": upsampled_count(sizes), "iterations": spaces.n_iter})
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", nargs="+", help="NAME, NAME:FIRST_K or a .npz path")
    parser.add_argument("--root", default=str(Path(__file__).resolve().parents[2] / ".." / "shared" / "datasets"),
                        help="folder of the catalogue datasets (default: the config's dataset_root, ../shared/datasets)")
    parser.add_argument("--similarities", default="squared,distance")
    parser.add_argument("--preferences", default="median,minimum")
    parser.add_argument("--dampings", default="0.5,0.9")
    parser.add_argument("--interpolate", action="store_true",
                        help="also upsample for real with the defaults and build the local spaces (step 2)")
    parser.add_argument("--workers", type=int, default=1, help="processes of the real upsampling")
    parser.add_argument("--out", help="CSV of the candidate table")
    args = parser.parse_args(argv)

    import numpy as np
    import pandas as pd

    from morphlib import defaults
    from morphlib.offline.distance import distance_matrix
    from morphlib.offline.prepare import cluster, upsample
    from morphlib.offline.upsample import upsampled_count
    from morphlib.stages.report import PAPER_TABLE1

    rows, real = [], []
    for spec in args.datasets:
        name, first, aligned, faces = load(spec, args.root)
        paper = PAPER_TABLE1.get(name, {}).get("paper_models_after_interp")
        d = distance_matrix(aligned, squared=True)
        for row in candidates(d, args.similarities.split(","), args.preferences.split(","),
                              [float(x) for x in args.dampings.split(",")]):
            ratio = row["after"] / paper if paper and row["after"] else np.nan
            rows.append({"dataset": name, "models": len(aligned), **row, "paper_after": paper, "ratio": ratio})
        if args.interpolate:
            start = time.perf_counter()
            up = upsample(aligned, faces, show_progress=False, workers=args.workers)
            upsample_s = time.perf_counter() - start
            space_db = cluster(up, upsample_s=upsample_s)
            sizes = up.clusters.sizes
            if len(up.vertices) != upsampled_count(sizes):
                raise SystemExit(f"{name}: {len(up.vertices)} upsampled models, sum s(s-1)/2 gives "
                                 f"{upsampled_count(sizes)}")
            real.append({"dataset": name, "models": len(aligned), "similarity": defaults.AP_SIMILARITY,
                         "preference": defaults.AP_PREFERENCE, "damping": defaults.AP_DAMPING,
                         "clusters": len(sizes), "after": len(up.vertices), "paper_after": paper,
                         "local_spaces": len(space_db.exemplars), "upsample_s": round(upsample_s, 1),
                         "cluster_s": round(space_db.cluster_s, 2)})
    table = pd.DataFrame(rows).astype({"clusters": "Int64", "after": "Int64", "iterations": "Int64"})
    with pd.option_context("display.width", 200, "display.max_columns", 20, "display.max_colwidth", 60):
        print(table.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
        if real:
            print("\nreal upsampling (defaults) and local shape spaces (step 2):")
            print(pd.DataFrame(real).to_string(index=False))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        table.to_csv(args.out, index=False)
        print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()

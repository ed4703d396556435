"""Realism against roughness: the default path variant's frames smoothed in time, on the protocol.

    python workflow/benchmarks/roughness_tradeoff.py DATASET.npz --first 0 --last 174 \
        --tables results/realism/vlasic_samba.csv --out samba_tradeoff.csv

For every pair of the visible plausibility protocol (:mod:`morphlib.evaluation.realism`) the frames of a path
variant (default ``chain``) are aligned one onto the previous, as the roughness metric does
(:func:`morphlib.evaluation.trajectories.align_consecutive`), and smoothed with a weight ``lam``::

    min_Y  sum_k ||Y_k - X_k||^2 + lam * sum_k ||Y_{k+1} - 2 Y_k + Y_{k-1}||^2,   ends fixed

``lam = 0`` is the variant itself; a large ``lam`` pulls the frames onto a path of constant
velocity. Each smoothed morph is scored as the protocol scores a method: its distance to the
nearest held-out pose over the best geometric method's (mean and worst frame) and its roughness
over the smoothest rotation-aware method's (Poisson, ARAP, space-time). The geometric methods'
rows come from ``--tables`` (a realism table of the workflow, ``results/realism/<dataset>.csv``)
or are computed here. The smoothing is a measurement of the trade-off, not a method of the
library: it works on vertex positions and does not keep the frames rigid.
"""

import argparse


def smooth_in_time(Y, lam):
    """Frames ``Y (K, n, 3)`` with the inner ones replaced by the minimiser above (``lam >= 0``)."""
    import numpy as np

    K = len(Y)
    D2 = np.zeros((K - 2, K))
    for i in range(K - 2):
        D2[i, i:i + 3] = (1.0, -2.0, 1.0)
    A = np.eye(K) + lam * D2.T @ D2
    flat = Y.reshape(K, -1)
    inner, ends = np.arange(1, K - 1), [0, K - 1]
    rhs = flat[inner] - A[np.ix_(inner, ends)] @ flat[ends]
    out = flat.copy()
    out[inner] = np.linalg.solve(A[np.ix_(inner, inner)], rhs)
    return out.reshape(Y.shape)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("database")
    parser.add_argument("--first", type=int, required=True, help="first frame of the sequence")
    parser.add_argument("--last", type=int, required=True, help="last frame of the sequence")
    parser.add_argument("--variant", default="chain")
    parser.add_argument("--weights", default="0,0.1,0.3,1,3,10,30,100", help="values of lam")
    parser.add_argument("--frames", type=int, default=9)
    parser.add_argument("--per-class", type=int, default=7)
    parser.add_argument("--tables", help="realism table with the geometric methods' rows of the same protocol")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)

    import numpy as np
    import pandas as pd

    from morphlib.evaluation import realism, realism_measures
    from morphlib.evaluation.plausibility import ShapePool
    from morphlib.evaluation.trajectories import align_consecutive, normalised_roughness
    from morphlib.geometry.align import align_database
    from morphlib.geometry.mesh import bounding_box_diagonal
    from morphlib.io import results
    from morphlib.io.database import load_database
    from morphlib.offline.distance import distance_matrix
    from morphlib.offline.prepare import variant_space_db, variant_spaces
    from morphlib.progress import say

    database = load_database(args.database)
    V, _, _ = align_database(database.vertices)
    F = database.faces
    setup = realism.protocol(database, {"sequence": [args.first, args.last]}, distance_matrix(V), args.per_class)
    pairs = [tuple(p) for p in setup["pairs"]]
    keep = np.setdiff1d(np.arange(len(V)), setup["exclude"])
    spaces = variant_spaces(V[keep], F, args.variant, show_progress=False)
    methods = realism.protocol_methods(V, F, {args.variant: variant_space_db(spaces, args.variant)},
                                       [args.variant], [], args.frames)
    pool = ShapePool(V[setup["heldout"]])
    if args.tables:
        geometric = pd.read_csv(args.tables)
        geometric = geometric[geometric["method"].isin(realism.GEOMETRIC)]
    else:
        geometric = realism.run_pairs(V, F, pairs, pool, realism.protocol_methods(V, F, {}, [], realism.GEOMETRIC,
                                                                                  args.frames),
                                      n_frames=args.frames, say=say, ratios=False)
    best = geometric.groupby(["source", "target"]).agg(mean=("mean", "min"), worst=("worst", "min"))
    smoothest = geometric[geometric["method"] != "linear"].groupby(["source", "target"])["roughness"].min()
    rows = []
    for a, b, kind in pairs:
        if (a, b) not in best.index:
            raise SystemExit(f"{args.tables}: no geometric rows for the pair {a}->{b}")
        frames, n_refs = methods[args.variant](a, b)
        Y = align_consecutive(frames)
        scale = bounding_box_diagonal(V[a])
        for lam in (float(w) for w in args.weights.split(",")):
            Z = smooth_in_time(Y, lam)
            mean, worst = realism_measures.frame_realism(Z, pool, scale)
            rows.append({"source": a, "target": b, "distance_class": kind, "lam": lam, "n_references": n_refs,
                         "mean_ratio": mean / best.loc[(a, b), "mean"], "worst_ratio": worst / best.loc[(a, b), "worst"],
                         "roughness_ratio_rot": normalised_roughness(Z) / smoothest.loc[(a, b)]})
        say(f"pair {a}->{b} ({kind}): {n_refs} references")
    table = pd.DataFrame(rows)
    results.save_table(args.out, table, sep=",")
    say(table.groupby("lam")[["mean_ratio", "worst_ratio", "roughness_ratio_rot"]].median().to_string())


if __name__ == "__main__":
    main()

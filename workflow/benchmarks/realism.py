"""The visible plausibility protocol on one dataset, outside the workflow (for tuning).

    python workflow/benchmarks/realism.py DATASET.npz --first 0 --last 174 --out samba.csv
    python workflow/benchmarks/realism.py procedural:default --out default.csv

The workflow runs the same protocol (rule ``evaluate_realism``, :mod:`morphlib.evaluation.realism`); this
script adds switches to try other interpolation options or path variants on it. ``--scalable``
takes the spaces from the scalable preparation (:func:`morphlib.offline.prepare.scalable_spaces`, as
``morphlib prepare --scalable``) instead of the dense one (:func:`morphlib.offline.prepare.variant_spaces`);
``--scalable both`` runs both, the scalable variants named ``<variant>_scalable``::

    python workflow/benchmarks/realism.py DATASET.npz --first 0 --last 174 --variants paper,chain \
        --baselines linear,poisson,arap --scalable both --out samba.csv
"""

import argparse
import json
import time


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("database")
    parser.add_argument("--first", type=int, help="first frame of the sequence")
    parser.add_argument("--last", type=int, help="last frame of the sequence")
    parser.add_argument("--frames", type=int, default=9)
    parser.add_argument("--per-class", type=int, default=7)
    parser.add_argument("--variants", default="paper,discrete,neighbourhood")
    parser.add_argument("--baselines", default="linear,poisson,arap,spacetime,captured",
                        help="captured: the recorded motion itself, on sequences")
    parser.add_argument("--interpolation", default="{}", help="JSON options of the interpolator (all variants)")
    parser.add_argument("--suffix", default="", help="appended to the variant names in the table")
    parser.add_argument("--scalable", nargs="?", const="only", choices=("only", "both"), default=None,
                        help="spaces of the scalable preparation (only), or dense and scalable side by side (both)")
    parser.add_argument("--max-size", type=int, default=None, help="upsample databases of fewer models (default 200)")
    parser.add_argument("--complete-max", type=int, default=None,
                        help="scalable spaces: largest stack clustered on the complete graph (0: the kNN graph)")
    parser.add_argument("--name", default=None)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)

    import numpy as np

    from morphlib.evaluation import realism
    from morphlib.geometry.align import align_database
    from morphlib.io import results
    from morphlib.io.database import load_database
    from morphlib.offline.distance import distance_matrix
    from morphlib.offline.prepare import scalable_spaces, variant_spaces
    from morphlib.progress import say

    database = load_database(args.database)
    aligned, _, _ = align_database(database.vertices)
    database = database.__class__(aligned, database.faces, database.names, database.extras, database.path)
    spec = {"sequence": [args.first, args.last]} if args.first is not None else {}
    if "heldout_vertices" in database.extras:
        from morphlib.geometry.align import align_to

        database.extras["heldout_vertices"] = align_to(database.extras["heldout_vertices"], aligned[0])
    setup = realism.protocol(database, spec, distance_matrix(aligned), args.per_class)
    heldout = (database.extras["heldout_vertices"] if setup["heldout"] is None
               else aligned[setup["heldout"]])
    keep = np.setdiff1d(np.arange(database.n_models), setup["exclude"])
    variants = [v for v in args.variants.split(",") if v]
    kinds = {None: ["dense"], "only": ["scalable"], "both": ["dense", "scalable"]}[args.scalable]
    baselines = [b for b in args.baselines.split(",") if b]
    methods = {}
    for kind in kinds:
        spaces = {}
        for variant in variants:
            start = time.perf_counter()
            sizes = {} if args.max_size is None else {"max_size": args.max_size}
            if kind == "dense":
                spaces[variant] = variant_spaces(aligned[keep], database.faces, variant, show_progress=False,
                                                 **sizes)
            else:
                spaces[variant] = scalable_spaces(aligned[keep], variant, F=database.faces,
                                                  show_progress=False, complete_max=args.complete_max,
                                                  **sizes)
            space_db = spaces[variant]
            say(f"{kind} variant {variant}: {space_db.n_models} models, {len(space_db.exemplars)} spaces "
                f"({time.perf_counter() - start:.1f} s: upsampling {space_db.upsample_s:.1f} s, "
                f"clusters {space_db.cluster_s:.1f} s)")
        own = realism.protocol_methods(aligned, database.faces, spaces, variants, baselines if not methods else (),
                                       args.frames, json.loads(args.interpolation), sequence=setup.get("sequence"))
        tag = "_scalable" if kind == "scalable" and args.scalable == "both" else ""
        methods.update({name + (tag + args.suffix if name in variants else ""): m for name, m in own.items()})
    table = realism.run_pairs(aligned, database.faces, [tuple(p) for p in setup["pairs"]], heldout, methods,
                              n_frames=args.frames, say=say)
    table.insert(0, "dataset", args.name or str(args.database))
    results.save_table(args.out, table, sep=",")
    say(realism.summarise(table).to_string(index=False))


if __name__ == "__main__":
    main()

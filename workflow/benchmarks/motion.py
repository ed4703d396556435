"""The four realism protocols (dense, sparse, gap, cross) on one dataset, outside the workflow.

    python workflow/benchmarks/motion.py sumner_horse_gallop --variants chain,follow --out horse.csv
    python workflow/benchmarks/motion.py procedural:default --protocols gap,cross --out default.csv

The dataset is a catalogue name of ``config/config.yaml`` (its realism sequence and cross
recording are taken from there) or ``procedural:NAME``. The geometric baselines of every pair are
cached under ``--cache`` (they do not depend on the database), so that variants can be compared
quickly; every pair's rows give the measures of :mod:`morphlib.evaluation.realism_measures` and the ratios to
the best geometric method of the pair.
"""

import argparse
import time
from pathlib import Path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--protocols", default="dense,sparse,gap,cross")
    parser.add_argument("--variants", default="chain")
    parser.add_argument("--baselines", default="linear,poisson,arap,spacetime")
    parser.add_argument("--frames", type=int, default=9)
    parser.add_argument("--pairs", type=int, default=21, help="pairs of the gap and cross protocols")
    parser.add_argument("--per-class", type=int, default=7)
    parser.add_argument("--config", default="config/config.yaml")
    parser.add_argument("--cache", default="results/benchmarks/motion_cache")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)

    import pandas as pd

    from morphlib.evaluation import protocol_summary, protocols
    from morphlib.io import results
    from morphlib.progress import say

    runner = protocols.ProtocolRunner.from_catalogue(args.dataset, args.config, n_frames=args.frames,
                                                     per_class=args.per_class, count=args.pairs,
                                                     cache=Path(args.cache), say=say)
    tables = []
    for kind in args.protocols.split(","):
        if not runner.applies(kind):
            say(f"{args.dataset}: no {kind} protocol")
            continue
        start = time.perf_counter()
        table = runner.run(kind, args.variants.split(","), args.baselines.split(","))
        say(f"{args.dataset} {kind}: {len(table)} rows in {time.perf_counter() - start:.1f} s")
        tables.append(table)
    table = pd.concat(tables, ignore_index=True)
    results.save_table(args.out, table, sep=",")
    say(protocol_summary.summarise_protocols(table).to_string(index=False))


if __name__ == "__main__":
    main()

"""Prepare once, morph many times: command-line morphs from prepared spaces against a full call,
and the shared-factorisation upsampling against one factorisation per pair.

Run ``python workflow/benchmarks/prepared.py --database DB.npz [--source I --target J]
[--compare-upsampling] --out results/benchmarks/prepared.csv``. Rows (``speed.py`` columns):

* ``cli_morph_{frames}_frames_from_spaces[{variant}]``: wall-clock seconds of
  ``python -m morphlib morph --spaces SPACES ...``, process start included (median of
  ``repeats``), against the same command with ``--database`` (the offline stage on every call);
* ``prepare[{variant}]``: ``morphlib prepare`` (one run);
* ``upsampling``: :func:`morphlib.offline.upsample.upsample_database` with one factorisation per cluster
  and ``--cores`` workers, against one ARAP interpolation (own factorisation) per pair, the
  implementation before (``--compare-upsampling``; one run each).

The workflow's ``benchmark_speed`` rule adds the first rows for its benchmark dataset
(:func:`cli_rows`).
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from speed import COLUMNS, make_row  # noqa: E402


def _wall(command):
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return time.perf_counter() - start


def cli_rows(spaces, database, source, target, variant, mesh, vertices, frames=22, repeats=5, peer_repeats=1):
    """Rows: ``morphlib morph --spaces`` against ``morphlib morph --database`` (same morph), wall
    clock with process start, medians."""
    morph = [sys.executable, "-m", "morphlib", "morph", "--source", str(source), "--target", str(target),
             "--frames", str(frames), "--path-variant", variant, "--quiet"]
    with tempfile.TemporaryDirectory() as tmp:
        ours = [_wall(morph + ["--spaces", str(spaces), "--out", f"{tmp}/a{k}"]) for k in range(repeats)]
        peer = [_wall(morph + ["--database", str(database), "--out", f"{tmp}/b{k}"]) for k in range(peer_repeats)]
    return [make_row(f"cli_morph_{frames}_frames_from_spaces[{variant}]", mesh, vertices, float(np.median(ours)),
                     "morphlib morph --database (offline stage on every call)", float(np.median(peer)))]


def upsampling_rows(database, mesh, workers):
    """Rows: the shared-factorisation upsampling (``workers`` processes) against one ARAP
    interpolation with its own factorisation per pair."""
    from morphlib.geometry.align import align_database
    from morphlib.io.database import load_database
    from morphlib.offline.upsample import upsample_database
    from morphlib.online.interpolate import arap_interpolate_pair

    db = load_database(database)
    aligned = align_database(db.vertices)[0]
    start = time.perf_counter()
    new = upsample_database(aligned, db.faces, show_progress=False, workers=workers)
    ours = time.perf_counter() - start
    start = time.perf_counter()
    old = upsample_database(aligned, db.faces, interpolate=arap_interpolate_pair, show_progress=False)
    peer = time.perf_counter() - start
    diag = np.linalg.norm(aligned[0].max(0) - aligned[0].min(0))
    gap = np.sqrt(((new.vertices - old.vertices) ** 2).sum(-1).mean(-1)).max() / diag
    print(f"upsampling: {len(new.vertices) - db.n_models} pairs; largest RMS difference between the two "
          f"{gap:.2e} bounding-box diagonals", file=sys.stderr)
    return [make_row(f"upsampling[{workers} workers]", mesh, db.n_vertices, ours,
                     "one factorisation per pair, 1 process", peer)]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--database", required=True, help="database .npz, folder or procedural:NAME")
    parser.add_argument("--source", default="0")
    parser.add_argument("--target", default="1")
    parser.add_argument("--frames", type=int, default=22)
    parser.add_argument("--variants", default="chain,paper")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--cores", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--compare-upsampling", action="store_true")
    parser.add_argument("--out", default="results/benchmarks/prepared.csv")
    args = parser.parse_args(argv)
    from morphlib.io.database import load_database

    db = load_database(args.database)
    mesh = Path(str(args.database)).stem
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for variant in args.variants.split(","):
            spaces = Path(tmp) / f"{variant}.npz"
            seconds = _wall([sys.executable, "-m", "morphlib", "prepare", "--database", str(args.database), "--out",
                             str(spaces), "--path-variant", variant, "--cores", str(args.cores), "--quiet"])
            rows.append(make_row(f"prepare[{variant}]", mesh, db.n_vertices, seconds, "-", float("nan")))
            rows += cli_rows(spaces, args.database, args.source, args.target, variant, mesh, db.n_vertices,
                             args.frames, args.repeats)
    if args.compare_upsampling:
        rows += upsampling_rows(args.database, mesh, args.cores)
    import pandas as pd

    table = pd.DataFrame(rows, columns=COLUMNS)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    table.to_csv(args.out, index=False, float_format="%.6g")
    print(table.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Speed of the space-time ARAP baseline (:class:`morphlib.evaluation.baselines.SpacetimeInterpolator`).

Times the joint solve the realism protocol runs (``baseline("spacetime", ...)`` of :mod:`morphlib.evaluation.baselines.run` with
``n_frames`` 9) on source/target pairs of one database, and prints seconds, iterations and the
final Eq. ST energy per pair. ``--compare MODULE_PATH`` also runs another copy of the module (e.g.
the previous implementation saved to a file), alternating the two on every repeat so that a busy
machine slows both alike, and adds the ratio of the medians, the relative energy difference and
the largest vertex difference of the frames over the source's bounding-box diagonal.

Examples::

    python workflow/benchmarks/spacetime.py ../shared/datasets/vlasic_samba/vlasic_samba.npz \\
        --sequence 0 174 --pairs 4
    python workflow/benchmarks/spacetime.py procedural:default --pair 0 20 --compare /tmp/old.py
"""

import argparse
import importlib.util
import statistics
import sys
import time

import numpy as np

from morphlib.evaluation.baselines.spacetime import SpacetimeInterpolator
from morphlib.evaluation.realism import sequence_pairs
from morphlib.geometry.align import align_database
from morphlib.io.database import load_database


def load_module(path):
    """The module at ``path`` (a copy of ``morphlib/baselines/spacetime.py``)."""
    spec = importlib.util.spec_from_file_location("spacetime_compare", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_once(cls, source, target, F, n_frames, **options):
    """One joint solve: ``(seconds, interpolator)``."""
    start = time.perf_counter()
    interp = cls(source, target, F, align=False, n_frames=n_frames, **options)
    return time.perf_counter() - start, interp


def benchmark_spacetime(vertices, F, pairs, n_frames=9, repeats=1, compare=None, say=print, **options):
    """Time the space-time solve on ``pairs``; with ``compare`` (a module with its own
    ``SpacetimeInterpolator``) time that too, alternating.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        The aligned database.
    F : (m, 3) int64
    pairs : list of (int, int)
    n_frames : int
    repeats : int
        Timed runs per pair and implementation (medians reported).
    compare : module, optional
    **options
        Passed to both interpolators.

    Returns
    -------
    list of dict
        ``source, target, seconds, iterations, energy`` and, with ``compare``,
        ``compare_seconds, compare_iterations, compare_energy, ratio`` (compare over current
        seconds), ``energy_rel`` (current over compare energy, minus 1) and ``max_diff``
        (largest vertex difference of the frames over the bounding-box diagonal).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    # compile or load the numba kernels before timing
    run_once(SpacetimeInterpolator, vertices[pairs[0][0]], vertices[pairs[0][1]], F, 3, max_iterations=2)
    if compare is not None:
        run_once(compare.SpacetimeInterpolator, vertices[pairs[0][0]], vertices[pairs[0][1]], F, 3,
                 max_iterations=2)
    rows = []
    for a, b in pairs:
        times = {"current": [], "compare": []}
        result = {}
        for r in range(max(1, repeats)):
            order = ["current", "compare"] if r % 2 == 0 else ["compare", "current"]
            for which in order:
                if which == "compare" and compare is None:
                    continue
                cls = SpacetimeInterpolator if which == "current" else compare.SpacetimeInterpolator
                seconds, interp = run_once(cls, vertices[a], vertices[b], F, n_frames, **options)
                times[which].append(seconds)
                result[which] = interp
        cur = result["current"]
        row = {"source": a, "target": b, "seconds": statistics.median(times["current"]),
               "iterations": cur.iterations, "energy": cur.energies[-1]}
        line = (f"{a:5d} {b:5d}  {row['seconds']:8.2f} s  {row['iterations']:4d} it  "
                f"E {row['energy']:.10e}")
        if compare is not None:
            old = result["compare"]
            diag = float(np.linalg.norm(np.ptp(vertices[a], axis=0)))
            row.update(compare_seconds=statistics.median(times["compare"]), compare_iterations=old.iterations,
                       compare_energy=old.energies[-1])
            row["ratio"] = row["compare_seconds"] / row["seconds"]
            row["energy_rel"] = row["energy"] / row["compare_energy"] - 1.0
            row["max_diff"] = float(np.abs(cur._grid_frames - old._grid_frames).max()) / diag
            line += (f"  | compare {row['compare_seconds']:8.2f} s {row['compare_iterations']:4d} it"
                     f"  ratio {row['ratio']:5.2f}  E rel {row['energy_rel']:+.2e}"
                     f"  max diff {row['max_diff']:.2e}")
        say(line)
        rows.append(row)
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("database", help=".npz, folder or procedural:NAME")
    parser.add_argument("--sequence", nargs=2, type=int, metavar=("FIRST", "LAST"),
                        help="pairs of realism.sequence_pairs on this frame range (default: all models)")
    parser.add_argument("--per-class", type=int, default=7, help="pairs per distance class")
    parser.add_argument("--pairs", type=int, default=4, help="how many of those pairs (spread evenly)")
    parser.add_argument("--pair", nargs=2, type=int, action="append", metavar=("SOURCE", "TARGET"),
                        help="explicit pair (repeatable; overrides --sequence)")
    parser.add_argument("--frames", type=int, default=9)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--compare", help="path of another copy of morphlib/baselines/spacetime.py")
    parser.add_argument("--tol", type=float, default=None)
    args = parser.parse_args(argv)

    db = load_database(args.database, **({"n_heldout": 0} if args.database.startswith("procedural:") else {}))
    vertices = align_database(np.asarray(db.vertices))[0]
    F = np.asarray(db.faces)
    if args.pair:
        pairs = [tuple(p) for p in args.pair]
    else:
        first, last = args.sequence if args.sequence else (0, len(vertices) - 1)
        every = sequence_pairs(first, last, args.per_class)
        pick = np.unique(np.linspace(0, len(every) - 1, max(1, args.pairs)).round().astype(int))
        pairs = [every[k][:2] for k in pick]
    options = {} if args.tol is None else {"tol": args.tol}
    compare = load_module(args.compare) if args.compare else None
    print(f"{args.database}: {vertices.shape[1]} vertices, {len(pairs)} pairs, n_frames {args.frames}")
    rows = benchmark_spacetime(vertices, F, pairs, args.frames, args.repeats, compare, **options)
    print(f"median {statistics.median(r['seconds'] for r in rows):.2f} s", end="")
    if compare is not None:
        print(f", compare {statistics.median(r['compare_seconds'] for r in rows):.2f} s,"
              f" median ratio {statistics.median(r['ratio'] for r in rows):.2f}")
    else:
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())

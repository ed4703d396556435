"""Speed of the path optimisation (Sec. 3.3): fast Gram/active-set solver against cvxpy.

Run ``python workflow/benchmarks/path_solvers.py DATABASE.npz`` (e.g. the horse gallop under the
config's ``dataset_root``) for one database's numbers (upsampled with a linear stand-in unless
``--arap``). The workflow's rule ``benchmark_speed`` calls :func:`benchmark_path` on the upsampled
database of the benchmark dataset (``speed_stage.py``).
"""

import argparse
import statistics
import sys
import time

import numpy as np

from morphlib.online.path import ReferencePathFinder


def benchmark_path(vertices, labels, pairs, repeats=5, peer_repeats=1, mesh="", **find_kwargs):
    """Time ``solver="fast"`` against ``solver="cvxpy"`` on source/target pairs.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        The (upsampled) database.
    labels : (N,) int
        Local shape space of each model.
    pairs : list of (int, int)
        Source and target indices into ``vertices``.
    repeats : int
        Timed runs of the fast solver per pair (median reported).
    peer_repeats : int
        Timed runs of the cvxpy solver per pair (median reported; it takes seconds to minutes).
    mesh : str
        Name for the ``mesh`` column.
    **find_kwargs
        Passed to :meth:`ReferencePathFinder.find` (``max_iterations``, ``tol``).

    Returns
    -------
    list of dict
        One row per pair: ``step, mesh, vertices, ours_s, peer, peer_s, ratio`` plus ``source,
        target, gram_s`` (one-off Gram matrix, excluded from ``ours_s``), ``ours_with_gram_s``, ``ratio_per_iteration``,
        ``iterations_ours, iterations_peer, n_references, same_path`` (final cluster sequence
        identical), ``length_ours, length_peer, length_rel_diff, length_ok`` (within 1e-6).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    t0 = time.perf_counter()
    finder = ReferencePathFinder(vertices, labels)
    finder.K  # noqa: B018 - one-off Gram matrix (offline stage)
    finder.blocks  # noqa: B018
    gram_s = time.perf_counter() - t0
    rows = []
    for s, t in pairs:
        ours_times, peer_times = [], []
        for _ in range(max(1, repeats)):
            start = time.perf_counter()
            ours = finder.find(vertices[s], vertices[t], solver="fast", **find_kwargs)
            ours_times.append(time.perf_counter() - start)
        for _ in range(max(1, peer_repeats)):
            start = time.perf_counter()
            peer = finder.find(vertices[s], vertices[t], solver="cvxpy", **find_kwargs)
            peer_times.append(time.perf_counter() - start)
        ours_s, peer_s = statistics.median(ours_times), statistics.median(peer_times)
        rel = abs(ours.length - peer.length) / max(abs(peer.length), 1e-300)
        rows.append({
            "step": "path", "mesh": mesh, "vertices": int(vertices.shape[1]),
            "ours_s": ours_s, "peer": "cvxpy", "peer_s": peer_s, "ratio": peer_s / ours_s,
            "source": int(s), "target": int(t), "database_size": int(len(vertices)),
            "clusters": int(finder.n_clusters), "gram_s": gram_s,
            "ours_with_gram_s": ours_s + gram_s,
            "ratio_per_iteration": (peer_s / max(peer.iterations, 1))
            / (ours_s / max(ours.iterations, 1)),
            "iterations_ours": ours.iterations, "iterations_peer": peer.iterations,
            "n_references": ours.n_references,
            "same_path": ours.clusters.tolist() == peer.clusters.tolist(),
            "length_ours": ours.length, "length_peer": peer.length,
            "length_rel_diff": rel, "length_ok": bool(rel <= 1e-6),
        })
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("database", help="database .npz (vertices, faces), e.g. "
                        "<dataset_root>/sumner_horse_gallop/sumner_horse_gallop.npz")
    parser.add_argument("--pairs", default="0:24,5:40")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--peer-repeats", type=int, default=1)
    parser.add_argument("--arap", action="store_true", help="upsample with ARAP interpolation")
    args = parser.parse_args(argv)

    from morphlib.offline.shape_space import cluster_shapes
    from morphlib.offline.upsample import upsample_database

    data = np.load(args.database)
    V = data["vertices"].astype(np.float64)
    F = data["faces"].astype(np.int64)
    interpolate = None if args.arap else (lambda a, b, F_, t: (1.0 - t) * a + t * b)
    up = upsample_database(V, F, interpolate=interpolate)
    labels = cluster_shapes(up.vertices).labels
    pairs = [tuple(int(x) for x in p.split(":")) for p in args.pairs.split(",")]
    rows = benchmark_path(up.vertices, labels, pairs, repeats=args.repeats,
                          peer_repeats=args.peer_repeats, mesh=args.database)
    for row in rows:
        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in row.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())

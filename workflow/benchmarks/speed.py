"""Speed benchmark of the ARAP machinery against peers, measured side by side in one run.

Run ``python workflow/benchmarks/speed.py --out results/benchmarks/speed.csv [--quick]
[--database DATABASE.npz]`` (the workflow runs it as rule ``benchmark_speed``, see
``speed_stage.py``). Each row is the median wall-clock time of ``repeats`` (>= 5) runs of our
step and of the peer step on the same mesh and matrix:

* ``factorisation``: :class:`morphlib.solvers.factorization.SparseCholesky` of ``2 L + gamma I`` vs
  ``scipy.sparse.linalg.splu`` of the same matrix;
* ``iteration_5refs``: one local/global iteration of reference-guided interpolation with 5
  references of non-negligible weight vs one iteration of libigl's ARAP
  (``igl.arap_precomputation`` once, then ``igl.arap_solve`` with ``max_iter = 1``): medians
  over the iterations of the morphs below (ours: those where all 5 references are active);
* ``morph_20_frames``: a whole 20-frame morph (5 references, 3 iterations per frame, including
  the factorisation) vs 20 frames of libigl ARAP (precomputation once, 3 single-iteration
  solves per frame, handles at 2% of the vertices following the linear interpolation).

The three rows run on a synthetic twisted icosphere and, unless ``quick``, on 5 models of a
database file (``--database``; the workflow passes the benchmark dataset's
``results/database/<dataset>.npz``, read from the config's ``dataset_root``). Extra rows (e.g.
path optimisation, ``path_solvers.py``) are added by the ``hooks`` of :func:`run`: callables
``hook(rows, quick)`` that append rows built with :func:`make_row`.
"""

import argparse
import csv
import os
import sys
import time

import numpy as np
import scipy.sparse as sp

from morphlib import synthetic
from morphlib.online.interpolate import ReferenceGuidedInterpolator
from morphlib.solvers.arap import ARAPSystem
from morphlib.solvers.factorization import SparseCholesky

COLUMNS = ["step", "mesh", "vertices", "ours_s", "peer", "peer_s", "ratio"]


def make_row(step, mesh, vertices, ours_s, peer, peer_s):
    """One CSV row as a dict with ``ratio = ours_s / peer_s``."""
    return {"step": step, "mesh": mesh, "vertices": int(vertices), "ours_s": float(ours_s),
            "peer": peer, "peer_s": float(peer_s),
            "ratio": float(ours_s) / float(peer_s) if peer_s > 0 else float("nan")}


def side_by_side(ours, peer, repeats=5):
    """Alternate our step and the peer step ``repeats`` times; return both medians."""
    a, b = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        ours()
        a.append(time.perf_counter() - start)
        start = time.perf_counter()
        peer()
        b.append(time.perf_counter() - start)
    return float(np.median(a)), float(np.median(b))


def twisted_sphere_references(level=5, K=5, max_twist=np.pi / 2, bend=0.6):
    """K progressively twisted and bent icospheres: (K, n, 3) and faces."""
    V, F = synthetic.icosphere(level)
    V = V * np.array([0.6, 0.6, 1.5])  # an elongated body so twist and bend matter
    refs = []
    for s in np.linspace(0.0, 1.0, K):
        z = V[:, 2]
        a = s * max_twist * z / 1.5
        c, si = np.cos(a), np.sin(a)
        W = np.stack([c * V[:, 0] - si * V[:, 1], si * V[:, 0] + c * V[:, 1], z], 1)
        b = s * bend * np.clip(z, 0, None) / 1.5
        cb, sb = np.cos(b), np.sin(b)
        W = np.stack([cb * W[:, 0] + sb * W[:, 2], W[:, 1], -sb * W[:, 0] + cb * W[:, 2]], 1)
        refs.append(W)
    return np.stack(refs), F


def database_references(path, K=5):
    """K models of the database file ``path`` (``vertices``, ``faces``): every 5th model from model
    1 (for the horse gallop, whose cycle is 24 frames long, one cycle: frame 25 would repeat 1)."""
    with np.load(path) as data:
        V = data["vertices"].astype(np.float64)
        F = data["faces"].astype(np.int64)
    idx = np.linspace(1, min(len(V) - 1, 1 + 5 * (K - 1)), K).astype(int)
    return V[idx], F


def bench_mesh(name, refs, F, rows, repeats=5, frames=20, iterations=3):
    """Append the three built-in rows for one mesh."""
    import igl
    import scipy.sparse.linalg as sla

    n = refs.shape[1]
    gamma = 1e-3

    # (a) factorisation of the same matrix
    system = ARAPSystem(refs[0], F, gamma)
    A = (2.0 * system.L + gamma * sp.identity(n, format="csr")).tocsr()
    A_csc = A.tocsc()
    ours, peer = side_by_side(lambda: SparseCholesky(A), lambda: sla.splu(A_csc), repeats)
    backend = SparseCholesky(A).backend
    rows.append(make_row(f"factorisation[{backend}]", name, n, ours, "scipy.splu", peer))

    # (b) and (c): whole morphs of `frames` frames (construction included), alternating ours and
    # the peer; (b) is the median time of one local/global iteration inside those morphs, ours
    # over the iterations where all 5 references carry weight (warm-started rotations, as in
    # real use), the peer's over all its single-iteration solves.
    ts = np.linspace(0.0, 1.0, frames)
    rng = np.random.default_rng(0)
    b = np.sort(rng.choice(n, size=max(3, n // 50), replace=False)).astype(np.int32)
    probe = ReferenceGuidedInterpolator(refs, F, gamma=gamma, iterations=1)
    active, _ = probe.weights_at(0.5)
    assert len(active) == len(refs), "all references must carry weight at t = 0.5"
    ours_iter, peer_iter = [], []

    def ours_morph():
        interp = ReferenceGuidedInterpolator(refs, F, gamma=gamma, iterations=iterations)
        interp.frames(ts)
        ours_iter.extend(x for r in interp.history if len(r.active) == len(refs)
                         for x in r.iteration_s)

    def peer_morph():
        d = igl.ARAPData()
        d.max_iter = 1
        igl.arap_precomputation(refs[0], F, 3, b, d)
        U = np.ascontiguousarray(refs[0])
        for t in ts:
            lin = (1 - t) * refs[0] + t * refs[-1]
            bc = np.ascontiguousarray(lin[b])
            U = np.ascontiguousarray(lin)
            for _ in range(iterations):
                tic = time.perf_counter()
                U = igl.arap_solve(bc, d, U)
                peer_iter.append(time.perf_counter() - tic)

    ours_morph()  # warm-up: compiles the numba kernels (cached on disk afterwards)
    ours_iter.clear()
    morph_repeats = max(5, repeats // 2)
    ours, peer = side_by_side(ours_morph, peer_morph, morph_repeats)
    rows.append(make_row("iteration_5refs", name, n, float(np.median(ours_iter)),
                         "igl.arap_solve(max_iter=1)", float(np.median(peer_iter))))
    rows.append(make_row(f"morph_{frames}_frames", name, n, ours,
                         f"igl ARAP {frames} frames x {iterations} iter", peer))

    # (d) the same morph with the default path variant's interpolation (C² weights, started from
    # the weighted blend and iterated to its tolerance): what `morphlib morph` runs
    from morphlib import defaults
    from morphlib.online.morph import interpolate
    from morphlib.online.variants import variant_options

    options = variant_options(defaults.PATH_VARIANT)[1]
    ours, peer = side_by_side(lambda: interpolate(refs, F, frames, options), peer_morph, morph_repeats)
    rows.append(make_row(f"morph_{frames}_frames[{defaults.PATH_VARIANT}]", name, n, ours,
                         f"igl ARAP {frames} frames x {iterations} iter", peer))


def run(out=None, quick=False, repeats=5, hooks=None, database=None, mesh=None):
    """Run every benchmark, write the CSV to ``out`` (if given) and return the rows.

    ``database``: a database .npz whose models 1, 6, 11, 16, 21 are benchmarked too (not when
    ``quick``), under the name ``mesh`` (default: the file's stem).
    """
    rows = []
    level = 4 if quick else 5
    refs, F = twisted_sphere_references(level)
    bench_mesh(f"icosphere({level}) twisted", refs, F, rows, repeats)
    if database is not None and not quick:
        refs, F = database_references(database)
        bench_mesh(mesh or os.path.splitext(os.path.basename(database))[0], refs, F, rows, repeats)
    elif database is None:
        print("speed benchmark: no database given, only the synthetic icosphere rows", file=sys.stderr)
    for hook in hooks or []:
        hook(rows, quick)
    if out is not None:
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        with open(out, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=COLUMNS)
            writer.writeheader()
            for r in rows:
                writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v)
                                 for k, v in r.items()})
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="results/benchmarks/speed.csv")
    parser.add_argument("--database", help="database .npz (vertices, faces) benchmarked beside the icosphere")
    parser.add_argument("--quick", action="store_true", help="smaller icosphere, no database rows")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    if args.repeats < 5:
        parser.error("--repeats must be at least 5")
    rows = run(args.out, quick=args.quick, repeats=args.repeats, database=args.database)
    width = max(len(r["step"]) for r in rows)
    for r in rows:
        print(f"{r['step']:<{width}}  {r['mesh']:<22} n={r['vertices']:>6}  ours {r['ours_s']:.4f}s"
              f"  {r['peer']} {r['peer_s']:.4f}s  ratio {r['ratio']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Scaling of the offline stage and of one morph query to databases of 10^5 models (issue 13).

    python workflow/benchmarks/scale.py --sizes 100,1000,10000,100000 \
        --data /tmp/morphlib_scale --out results/benchmarks/scale.csv --plot results/benchmarks/scale.png

Test data: the procedural database (``morphlib.procedural``, about 3.5k vertices) generated in
chunks straight into a float32 memory map under ``--data`` (data creation, timed apart in
``generate.csv``). Every size then runs in its own subprocess, stage by stage, through
:func:`morphlib.offline.scalable.prepare_scalable`; peak RSS is the process's VmHWM after each stage, so it
is cumulative (the peak of that stage and every stage before it in the same process). The
morph query (stage ``query``) is path + placement + interpolation of ``--frames`` frames, warm
(the second of two calls). Stage ``cluster`` is sparse Affinity Propagation on the kNN graph
(``--ap-damping``, ``--ap-max-iter``; its detail says whether it converged or took the majority
fallback of :func:`morphlib.offline.shape_space.sparse_affinity_propagation`). ``--threads`` sets the
BLAS threads and the threads measuring the candidates' distances. ``--quality DATASETS`` runs
the dense-vs-scalable plausibility comparison instead (:func:`quality`).
"""

import argparse
import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

STAGES = ("align", "reduce", "knn", "distances", "cluster", "query")


def peak_rss_gb():
    """VmHWM of this process (peak resident set since it started), GiB."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 2**20
    return float("nan")


def generate_memmap(n_models, folder, chunk=1000, seed=0):
    """The procedural database of ``n_models`` posed in chunks into ``folder/vertices.npy``.

    Writes ``vertices.npy`` ((N, n, 3) float32, a .npy memory map), ``faces.npy`` ((m, 3) int64) and
    ``meta.json`` (``n_models``, ``n_vertices``, ``seconds``). Returns the meta dict.
    """
    import numpy as np

    from morphlib.procedural.character import generate_character
    from morphlib.procedural.generate import database_poses

    folder = Path(folder)
    meta_path = folder / "meta.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if meta.get("n_models") == n_models:
            return meta
    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    char = generate_character("default")
    angles = database_poses(seed, n_models)[0]
    n = len(char.vertices)
    out = np.lib.format.open_memmap(folder / "vertices.npy", mode="w+", dtype=np.float32,
                                    shape=(n_models, n, 3))
    for lo in range(0, n_models, chunk):
        out[lo:lo + chunk] = char.pose(angles[lo:lo + chunk])
        if lo // chunk % 10 == 0:
            print(f"generate {n_models}: {lo + len(out[lo:lo + chunk])}/{n_models}", file=sys.stderr, flush=True)
    out.flush()
    del out
    np.save(folder / "faces.npy", np.asarray(char.faces, dtype=np.int64))
    meta = {"n_models": n_models, "n_vertices": n, "seconds": time.perf_counter() - start,
            "peak_rss_gb": peak_rss_gb()}
    meta_path.write_text(json.dumps(meta))
    return meta


def procedural_labels(n_models):
    """``(action (N,) str, frame (N,) int64)`` of the procedural database, in its model order."""
    import numpy as np

    from morphlib.procedural.generate import MIN_FRAMES, split_counts

    counts = split_counts(n_models, minimum=MIN_FRAMES)
    action = np.repeat(list(counts), list(counts.values()))
    frame = np.concatenate([np.arange(c) for c in counts.values()]).astype(np.int64)
    return action, frame


def run_one(n_models, folder, args):
    """Every stage on one size (run in its own process): list of CSV rows."""
    import numpy as np

    from morphlib.errors import MorphlibError
    from morphlib.offline.prepare import ShapeSpaceDatabase
    from morphlib.offline.scalable import knn_recall, prepare_scalable, sampled_median_sq_distance
    from morphlib.offline.shape_space import sparse_affinity_propagation
    from morphlib.offline.upsample import original_provenance
    from morphlib.online.morph import interpolate
    from morphlib.online.path import SparseReferencePathFinder
    from morphlib.online.plan import find_path, variant_references
    from morphlib.online.variants import variant_options
    from morphlib.procedural.generate import default_experiments

    folder = Path(folder)
    vertices = np.load(folder / "vertices.npy", mmap_mode="r")
    F = np.load(folder / "faces.npy")
    rows = []

    def on_stage(name, seconds):
        rows.append({"n_models": n_models, "stage": name, "seconds": seconds, "peak_rss_gb": peak_rss_gb(),
                     "detail": ""})
        print(f"N={n_models} {name}: {seconds:.2f} s, peak RSS {rows[-1]['peak_rss_gb']:.2f} GiB",
              file=sys.stderr, flush=True)

    prep = prepare_scalable(vertices, k=args.k, n_candidates=args.candidates, n_components=args.components,
                            cluster=False, on_stage=on_stage, search_dims=args.search_dims, threads=args.threads)
    N = n_models
    X = prep.aligned.reshape(N, -1)
    start = time.perf_counter()
    try:  # as prepare_scalable(cluster=True); the majority fallback is recorded, a failure is not fatal
        preference = -sampled_median_sq_distance(X, X.shape[1] // 3)
        info = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            spaces = sparse_affinity_propagation(prep.graph, preference=preference, damping=args.ap_damping,
                                                 max_iter=args.ap_max_iter, fallback=True, info=info)
        state = ("converged" if info["converged"] else
                 f"not converged, {info['unstable']} of {N} decisions still changing: majority fallback")
        detail = (f"{spaces.n_clusters} clusters, {spaces.n_iter} iterations ({state}), damping {args.ap_damping}, "
                  f"preference {preference:.3g}")
    except MorphlibError as exc:
        detail = f"failed: {exc}"
    on_stage("cluster", time.perf_counter() - start)
    rows[-1]["detail"] = detail
    degree = np.diff(prep.graph.indptr)
    next(r for r in rows if r["stage"] == "distances")["detail"] = (
        f"k={args.k} of {args.candidates} candidates (k-d tree on {args.search_dims} of {args.components} "
        f"components); "
        f"graph {prep.graph.nnz} entries, degree {degree.min()}..{degree.max()}")
    space_db = ShapeSpaceDatabase(prep.aligned, original_provenance(N), np.arange(N), np.arange(N),
                                  graph=prep.graph)
    space_db._finder = SparseReferencePathFinder(prep.aligned, prep.graph, reduction=prep.reduction, k=args.k,
                                                 n_candidates=args.candidates)
    action, frame = procedural_labels(N)
    experiment = next(e for e in default_experiments(action, frame) if e["name"] == args.experiment)
    S = np.asarray(prep.aligned[experiment["source"]], dtype=np.float64)
    T = np.asarray(prep.aligned[experiment["target"]], dtype=np.float64)
    options, interp = variant_options("chain", {"max_references": args.max_references})
    for attempt in ("cold", "warm"):
        start = time.perf_counter()
        path = find_path(space_db, S, T, **options)
        path_s = time.perf_counter() - start
        refs = variant_references(path, space_db, F, "chain")
        place_s = time.perf_counter() - start - path_s
        interpolate(refs, F, args.frames, interp, path=path)
        total = time.perf_counter() - start
        print(f"N={N} query ({attempt}): {total:.2f} s (path {path_s:.3f}, place {place_s:.2f}, "
              f"interpolate {total - path_s - place_s:.2f}), {path.n_references} references",
              file=sys.stderr, flush=True)
    rows.append({"n_models": N, "stage": "query", "seconds": total, "peak_rss_gb": peak_rss_gb(),
                 "detail": (f"{args.experiment}, {args.frames} frames, {path.n_references} references "
                            f"(max {args.max_references}); path {path_s:.3f} s, place {place_s:.2f} s, "
                            f"interpolate {total - path_s - place_s:.2f} s (warm; first call not shown)")})
    # recall of the graph's k neighbours against exact Eq. 1 kNN on a sample (after the stages)
    rng = np.random.default_rng(1)
    sample = np.sort(rng.choice(N, min(args.recall_sample, N), replace=False))
    exact = exact_knn(prep.aligned.reshape(N, -1), sample, args.k)
    recall = knn_recall(prep.neighbours[sample], exact)
    next(r for r in rows if r["stage"] == "knn")["detail"] = f"recall@{args.k} {recall:.4f} on {len(sample)} models"
    print(f"N={N} kNN recall@{args.k}: {recall:.4f}", file=sys.stderr, flush=True)
    return rows


def exact_knn(X, sample, k, chunk=2048):
    """Exact Eq. 1 k nearest neighbours of the models ``sample`` among all rows of ``X (N, D)``.

    Inner products of the centred rows in float64 (one pass over ``X``) give 4k candidates per
    model; their distances are then measured from coordinate differences. Returns (q, k) int64.
    """
    import numpy as np

    from morphlib.offline.scalable import exact_sq_distances

    N = len(X)
    mean = np.asarray(X[:chunk], dtype=np.float64).mean(axis=0)
    Q = np.asarray(X[sample], dtype=np.float64) - mean
    d2 = np.empty((len(sample), N))
    for lo in range(0, N, chunk):
        B = np.asarray(X[lo:lo + chunk], dtype=np.float64) - mean
        d2[:, lo:lo + len(B)] = (B * B).sum(axis=1)[None, :] - 2.0 * Q @ B.T
    d2[np.arange(len(sample)), sample] = np.inf
    c = min(4 * k, N - 1)
    cand = np.argpartition(d2, c - 1, axis=1)[:, :c]
    d = exact_sq_distances(X, sample, cand, X.shape[1] // 3)
    return np.take_along_axis(cand, np.argsort(d, axis=1, kind="stable")[:, :k], axis=1)


def plot(table, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(11, 4.2))
    for stage in STAGES:
        sub = table[table["stage"] == stage].sort_values("n_models")
        if len(sub):
            ax_t.plot(sub["n_models"], sub["seconds"], "o-", label=stage)
            ax_m.plot(sub["n_models"], sub["peak_rss_gb"], "o-", label=f"after {stage}")
    for ax, label in ((ax_t, "seconds"), (ax_m, "peak RSS (GiB, cumulative)")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("models in the database")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    ax_t.set_title("scalable preparation and one morph query")
    ax_m.set_title("memory")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def quality(args):
    """The visible plausibility protocol (:mod:`morphlib.evaluation.realism`) with dense and scalable spaces.

    ``chain``: dense Dijkstra over all originals vs :func:`morphlib.offline.prepare.scalable_spaces` (kNN
    graph). ``paper``: the same upsampled database, clustered by dense Affinity Propagation vs
    sparse Affinity Propagation on its kNN graph (paths through the local spaces by the dense
    finder in both). Writes the per-pair table and the medians per dataset and method.
    """
    import numpy as np
    import pandas as pd
    import yaml
    from sklearn.metrics import adjusted_rand_score

    from morphlib.evaluation import realism
    from morphlib.geometry.align import align_database
    from morphlib.io import results
    from morphlib.io.database import load_database
    from morphlib.offline.distance import distance_matrix
    from morphlib.offline.prepare import ShapeSpaceDatabase, scalable_spaces, variant_spaces
    from morphlib.offline.scalable import prepare_scalable
    from morphlib.progress import say

    root = Path(__file__).resolve().parents[2]
    config = yaml.safe_load((root / "config" / "config.yaml").read_text())
    dataset_root = (root / config["dataset_root"]).resolve()
    tables, clusters = [], []
    for name in [d for d in args.quality.split(",") if d]:
        entry = config["catalogue"][name]
        database = load_database(dataset_root / entry["path"])
        aligned = align_database(database.vertices)[0]
        F = database.faces
        setup = realism.protocol(database, entry, distance_matrix(aligned), args.per_class)
        heldout = aligned[setup["heldout"]]
        keep = np.setdiff1d(np.arange(database.n_models), setup["exclude"])
        db = aligned[keep]
        k = min(args.k, len(db) - 1)
        components = min(args.components, len(db) - 1)
        start = time.perf_counter()
        dense = {"chain": variant_spaces(db, F, "chain"),
                 "paper": variant_spaces(db, F, "paper", show_progress=False)}
        say(f"{name}: dense spaces {time.perf_counter() - start:.1f} s")
        up = dense["paper"]
        ku = min(args.k, up.n_models - 1)
        prep = prepare_scalable(up.vertices, k=ku, n_candidates=min(args.candidates, up.n_models - 1),
                                n_components=min(args.components, up.n_models - 1), cluster=True, align=False)
        scalable = {
            "chain": scalable_spaces(db, "chain", k=k, n_candidates=min(args.candidates, len(db) - 1),
                                     n_components=components),
            "paper": ShapeSpaceDatabase(up.vertices, up.provenance, prep.spaces.labels,
                                        prep.spaces.exemplars, graph=prep.graph),
        }
        clusters.append({"dataset": name, "models": int(len(db)), "upsampled": int(up.n_models),
                         "k": int(k), "graph_edges_chain": int(scalable["chain"].graph.nnz // 2),
                         "dense_clusters": int(len(up.exemplars)), "sparse_clusters": int(prep.spaces.n_clusters),
                         "adjusted_rand": float(adjusted_rand_score(up.labels, prep.spaces.labels))})
        say(f"{name}: {clusters[-1]}")
        methods = realism.protocol_methods(aligned, F, dense, ["chain", "paper"], args.baselines.split(","),
                                           args.protocol_frames)
        extra = realism.protocol_methods(aligned, F, scalable, ["chain", "paper"], (), args.protocol_frames)
        methods.update({f"{key}_scalable": m for key, m in extra.items()})
        table = realism.run_pairs(aligned, F, [tuple(p) for p in setup["pairs"]], heldout, methods,
                                  n_frames=args.protocol_frames, say=say)
        table.insert(0, "dataset", name)
        tables.append(table)
    table = pd.concat(tables, ignore_index=True)
    out = Path(args.quality_out)
    results.save_table(out, table, sep=",")
    summary = realism.summarise(table)
    summary.to_csv(out.with_name(out.stem + "_summary.csv"), index=False)
    pd.DataFrame(clusters).to_csv(out.with_name(out.stem + "_clusters.csv"), index=False)
    print(summary.to_string(index=False))
    print(pd.DataFrame(clusters).to_string(index=False))


def main(argv=None):
    from morphlib.offline.scalable import SCALABLE_AP_DAMPING, SCALABLE_AP_MAX_ITER

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100,1000,10000,100000")
    parser.add_argument("--data", default="/tmp/morphlib_scale", help="folder of the generated memory maps")
    parser.add_argument("--out", default="results/benchmarks/scale.csv")
    parser.add_argument("--plot", default="results/benchmarks/scale.png")
    parser.add_argument("--k", type=int, default=10)
    parser.add_argument("--candidates", type=int, default=20)
    parser.add_argument("--search-dims", type=int, default=16, help="k-d tree on this many principal coordinates")
    parser.add_argument("--components", type=int, default=48)
    parser.add_argument("--experiment", default="arms_down_to_overhead")
    parser.add_argument("--frames", type=int, default=22)
    parser.add_argument("--max-references", type=int, default=20)
    parser.add_argument("--recall-sample", type=int, default=100)
    parser.add_argument("--quality", default="", help="datasets of the dense-vs-scalable plausibility comparison "
                        "(e.g. sumner_horse_gallop,vlasic_samba); runs it instead of the scaling")
    parser.add_argument("--quality-out", default="results/benchmarks/scale_quality.csv")
    parser.add_argument("--per-class", type=int, default=3)
    parser.add_argument("--protocol-frames", type=int, default=9)
    parser.add_argument("--baselines", default="linear,poisson,arap")
    parser.add_argument("--threads", type=int, default=1,
                        help="BLAS threads of each size's process, and threads measuring the kNN distances")
    parser.add_argument("--ap-damping", type=float, default=SCALABLE_AP_DAMPING)
    parser.add_argument("--ap-max-iter", type=int, default=SCALABLE_AP_MAX_ITER)
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--rows", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.quality:
        quality(args)
        return
    if args.one is not None:
        rows = run_one(args.one, Path(args.data) / f"n{args.one}", args)
        Path(args.rows).write_text(json.dumps(rows))
        return
    import pandas as pd

    sizes = [int(s) for s in args.sizes.split(",") if s]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    table = pd.read_csv(out) if out.exists() else pd.DataFrame()
    generated = []
    for N in sizes:
        meta = generate_memmap(N, Path(args.data) / f"n{N}")
        generated.append({"n_models": N, "n_vertices": meta["n_vertices"], "seconds": meta["seconds"]})
        rows_path = Path(args.data) / f"{out.stem}_rows{N}.json"
        cmd = [sys.executable, __file__, "--one", str(N), "--rows", str(rows_path)] + [
            a for a in (argv if argv is not None else sys.argv[1:])]
        env = {**os.environ, "OPENBLAS_NUM_THREADS": str(args.threads), "OMP_NUM_THREADS": str(args.threads)}
        subprocess.run(cmd, check=True, env=env)
        rows = pd.DataFrame(json.loads(rows_path.read_text()))
        if len(table):
            table = table[table["n_models"] != N]
        table = pd.concat([table, rows], ignore_index=True).sort_values(["n_models"], kind="stable")
        table.to_csv(out, index=False)
        plot(table, args.plot)
    gen_path = out.with_name(out.stem + "_generate.csv")
    old = pd.read_csv(gen_path) if gen_path.exists() else pd.DataFrame(columns=["n_models"])
    gen = pd.concat([old[~old["n_models"].isin(sizes)], pd.DataFrame(generated)], ignore_index=True)
    gen.sort_values("n_models").to_csv(gen_path, index=False)
    print(table.to_string(index=False))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--generate-only"]:
        print(generate_memmap(int(sys.argv[2]), sys.argv[3]))
    else:
        main()

"""Inputs outside the database: time and fit of the foreign morph, stage by stage (issue 27).

Three cases:

* ``lion_cat``: the Sumner lion (reference pose and pose 5, 5,000 vertices) morphed with the cat
  poses as the database (7,207 vertices, another connectivity), landmarks
  ``config/landmarks/lion_to_cat.json``. Needs ``../shared/datasets``; skipped without it.
* ``cat_lion``: the same pair of datasets the other way round, set up after the method was tuned on
  ``lion_cat``: cat reference pose and pose 5 (7,207 vertices) morphed with the lion poses as the
  database, the landmark file's columns swapped.
* ``procedural30k``: a model of the procedural default database (3,524 vertices), subdivided
  (midpoint), remeshed isotropically to about 30,000 vertices, its skinning weights carried by
  barycentric interpolation, and posed by dual-quaternion skinning in two held-out poses (poses
  the database does not hold), with two holes (the eyes) and its own scale and placement (x 243,
  turned, moved). Landmarks: the skeleton landmarks of the database template and the nearest
  input vertex to each. No third-party data.

Each case runs ``--repeats`` times as ``morphlib morph`` in a subprocess (start-up included); the
table has, per run, the seconds of every remeshing stage of both inputs, the total, and per input
the fit: Hausdorff distance and the fraction of the input's area farther than
0.002 diagonals from the remeshed mesh (both in bounding-box diagonals), flipped faces,
self-intersections of the input and of the remeshed mesh. ``--peer DIR`` runs the same cases
with the morphlib of another checkout (e.g. an older commit), alternating with this tree's runs,
and adds its rows: the before/after ratio of one run (the fit of both is measured by this tree).
``--perturb K`` adds K runs of this tree per case with every input vertex moved by about 1e-6
bounding-box diagonals (normal per axis, seeds 1..K): the precision of a mesh file written with six
digits, and the grid :func:`morphlib.foreign.inputs.snap_to_grid` rounds inputs to (a smaller move
would mostly be rounded away). It shows how far the fit figures depend on such differences (the
non-rigid registration recomputes its correspondences after every solve).

    python workflow/benchmarks/foreign.py --repeats 3 --out results/benchmarks/foreign.csv
    python workflow/benchmarks/foreign.py --peer /tmp/morphlib-before --out results/benchmarks/foreign.csv
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DATASETS = ROOT.parent / "shared" / "datasets"
CASES = ("lion_cat", "cat_lion", "procedural30k")


def procedural_input(n_vertices=30000):
    """The ``procedural30k`` case: ``(database, (V_s, V_t, F_in), landmarks (L, 2))``."""
    import numpy as np

    from morphlib.foreign.correspondence import barycentric
    from morphlib.geometry.closest import closest_points
    from morphlib.geometry.meshing import isotropic_remesh
    from morphlib.io.database import load_database
    from morphlib.procedural import generate_character, generate_database, skeleton_landmarks
    from morphlib.procedural.character import ground
    from morphlib.procedural.skinning import dual_quaternion_skinning

    database = load_database("procedural:default")
    char = generate_character("default")
    V, F = np.asarray(char.vertices), np.asarray(char.faces)
    # midpoint subdivision, then isotropic remeshing to about n_vertices
    edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    mid = len(V) + inverse.reshape(3, -1).T  # (m, 3): midpoints of edges 01, 12, 20
    V1 = np.concatenate([V, 0.5 * (V[unique[:, 0]] + V[unique[:, 1]])])
    F1 = np.concatenate([np.c_[F[:, 0], mid[:, 0], mid[:, 2]], np.c_[F[:, 1], mid[:, 1], mid[:, 0]],
                         np.c_[F[:, 2], mid[:, 2], mid[:, 1]], mid])
    length = np.linalg.norm(V1[F1[:, 0]] - V1[F1[:, 1]], axis=1).mean()
    V2, F2 = isotropic_remesh(V1, F1, length * np.sqrt(len(V1) / n_vertices), iterations=6)
    # skinning weights at the closest rest-surface point (barycentric)
    _, face, C = closest_points(V2, V, F)
    tri = F[face]
    bary = barycentric(C, V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]])
    W = np.einsum("pk,pkj->pj", bary, char.weights[tri])
    W /= W.sum(axis=1, keepdims=True)
    data = generate_database()
    angles = data["heldout_joint_angles"][[0, 7]]
    R, t = char.skeleton.bone_transforms(angles)
    posed = ground(dual_quaternion_skinning(V2, W, R, t))
    pairs = np.array([[i, int(np.argmin(((V2 - V[i]) ** 2).sum(1)))] for i in skeleton_landmarks("default").values()])
    # two holes (the eyes: the faces within 1.2 cm of two points of the face), and the input's own
    # scale and placement (x 243, turned 30 degrees about y, moved), as a scanned mesh would have
    head = V2[:, 1].max()
    eyes = np.array([[0.032, head - 0.09, 0.0], [-0.032, head - 0.09, 0.0]])
    eyes[:, 2] = V2[np.abs(V2[:, 1] - eyes[0, 1]) < 0.02, 2].max()
    hole = np.zeros(len(F2), dtype=bool)
    for eye in eyes:
        eye = V2[np.argmin(((V2 - eye) ** 2).sum(1))]  # on the surface
        hole |= (np.linalg.norm(V2[F2].mean(1) - eye, axis=1) < 0.012)
    F3 = F2[~hole]
    used = np.unique(F3)
    remap = -np.ones(len(V2), dtype=np.int64)
    remap[used] = np.arange(len(used))
    F3, posed = remap[F3], posed[:, used]
    pairs = pairs[np.isin(pairs[:, 1], used)]
    pairs[:, 1] = remap[pairs[:, 1]]
    c, s_ = np.cos(np.radians(30.0)), np.sin(np.radians(30.0))
    R = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
    posed = 243.0 * posed @ R.T + np.array([120.0, -40.0, 310.0])
    return database, (posed[0], posed[1], F3), pairs


def lion_cat_input(reverse=False):
    """The ``lion_cat`` case (``reverse``: ``cat_lion``): ``(database, (V_s, V_t, F_in), landmarks
    (L, 2))`` or None."""
    import numpy as np

    from morphlib.foreign.landmarks import read_landmarks
    from morphlib.io.database import load_database

    cat = DATASETS / "sumner_cat_poses" / "sumner_cat_poses.npz"
    lion = DATASETS / "sumner_lion_poses" / "sumner_lion_poses.npz"
    if not (cat.is_file() and lion.is_file()):
        return None
    database = load_database(cat, validate=False)
    inputs = load_database(lion, validate=False)
    pairs = read_landmarks(ROOT / "config" / "landmarks" / "lion_to_cat.json", database.n_vertices, inputs.n_vertices)
    if reverse:
        database, inputs, pairs = inputs, database, pairs[:, ::-1].copy()
    V = np.asarray(inputs.vertices, dtype=np.float64)
    return database, (V[0], V[5], np.asarray(inputs.faces)), pairs


def write_case(name, folder, jitter=0.0, seed=0):
    """Write case ``name``'s inputs into ``folder``: ``(database spec, source, target, landmarks)``
    paths (meshes as OBJ, landmarks as JSON), or None when its data is absent. ``jitter``: every
    input vertex moved by a normal random offset of this many bounding-box diagonals (per axis;
    ``seed``; :data:`PERTURBATION`: the precision of a mesh file written with six digits)."""
    import numpy as np

    from morphlib.geometry.mesh import bounding_box_diagonal
    from morphlib.io.meshfiles import write_mesh

    made = {"lion_cat": lion_cat_input, "cat_lion": lambda: lion_cat_input(reverse=True),
            "procedural30k": procedural_input}[name]()
    if made is None:
        return None
    database, (V_s, V_t, F_in), pairs = made
    if jitter:
        rng = np.random.default_rng(seed)
        V_s = V_s + jitter * bounding_box_diagonal(V_s) * rng.standard_normal(V_s.shape)
        V_t = V_t + jitter * bounding_box_diagonal(V_t) * rng.standard_normal(V_t.shape)
    folder.mkdir(parents=True, exist_ok=True)
    write_mesh(folder / "source.obj", V_s, F_in)
    write_mesh(folder / "target.obj", V_t, F_in)
    (folder / "landmarks.json").write_text(json.dumps({f"pair_{k}": [int(i), int(j)] for k, (i, j) in enumerate(pairs)}))
    spec = "procedural:default" if name == "procedural30k" else str(database.path)
    return spec, folder / "source.obj", folder / "target.obj", folder / "landmarks.json"


def run_case(name, paths, tree, frames, out):
    """``morphlib morph`` of one case with the morphlib of ``tree``, in a subprocess (the whole
    command: start-up, reading, remeshing, morph, writing). Returns a row per input."""
    from morphlib.foreign.remesh import uncovered_area
    from morphlib.io.meshfiles import read_mesh

    spec, source, target, landmarks = paths
    env = {**os.environ, "PYTHONPATH": str(tree)}
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "morphlib", "morph", "--database", spec, "--source", str(source),
                    "--target", str(target), "--landmarks", str(landmarks), "--frames", str(frames),
                    "--out", str(out), "--quiet"], env=env, check=True, cwd=tree)
    total = time.perf_counter() - start
    summary = json.loads((out / "summary.json").read_text())
    frame_files = sorted(out.glob("frame_*.obj"))
    rows = []
    for role, quality, mesh, placed in zip(("source", "target"), summary["remeshing"], (source, target),
                                           (frame_files[0], frame_files[-1])):
        V_in, F_in = read_mesh(mesh)
        V_out, F_out = read_mesh(placed)
        rows.append({"case": name, "input": role, "input_vertices": len(V_in), "mode": quality["mode"],
                     "seconds": quality["seconds"],
                     **quality.get("timings", {}),
                     "hausdorff": quality["hausdorff"], "uncovered_area": uncovered_area(V_in, F_in, V_out, F_out),
                     "flipped_faces": quality["flipped_faces"],
                     "registration_attempts": "/".join(map(str, quality.get("registration_attempts", []))),
                     "self_intersections_input": quality["self_intersections_input"],
                     "self_intersections_remeshed": quality["self_intersections_remeshed"],
                     "unprojected_vertices": quality["unprojected_vertices"], "total_s": total})
    return rows


#: the --perturb runs' displacement of every input vertex (standard deviation per axis), in
#: bounding-box diagonals: about the input grid of :func:`morphlib.foreign.inputs.snap_to_grid`
PERTURBATION = 1e-6


def _described(found):
    """One line of a run's rows: the total, and per input its mode, seconds and fit."""
    return f"{found[0]['total_s']:.1f} s; " + "; ".join(
        f"{r['input']} {r['mode']} {r['seconds']:.1f} s, hausdorff {r['hausdorff']:.4f}, "
        f"uncovered {100 * r['uncovered_area']:.2f} %, {r['flipped_faces']} flipped" for r in found)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--peer", help="another checkout whose morphlib runs the same cases (before/after)")
    parser.add_argument("--label", default="this", help="the label of this tree's rows")
    parser.add_argument("--perturb", type=int, default=0,
                        help="runs more per case (this tree), the inputs moved by 1e-6 diagonals (seeds 1..K)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)

    import tempfile

    import pandas as pd

    from morphlib.progress import say

    trees = [(args.label, ROOT)] + ([("peer", Path(args.peer).resolve())] if args.peer else [])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for case in [c for c in args.cases.split(",") if c]:
            paths = write_case(case, tmp / case)
            if paths is None:
                say(f"{case}: skipped (no data in {DATASETS})")
                continue
            for repeat in range(args.repeats):
                for label, tree in trees:  # alternated, so that both see the same machine
                    found = run_case(case, paths, tree, args.frames, tmp / f"{case}-{label}-{repeat}")
                    rows += [{**r, "label": label, "repeat": repeat, "perturbation": 0} for r in found]
                    say(f"{case} ({label}, run {repeat + 1}): " + _described(found))
            for seed in range(1, args.perturb + 1):
                moved = write_case(case, tmp / f"{case}-perturbed-{seed}", jitter=PERTURBATION, seed=seed)
                found = run_case(case, moved, ROOT, args.frames, tmp / f"{case}-{args.label}-perturbed-{seed}")
                rows += [{**r, "label": args.label, "repeat": -1, "perturbation": seed} for r in found]
                say(f"{case} ({args.label}, inputs moved by {PERTURBATION:g} diagonals, seed {seed}): "
                    + _described(found))
    table = pd.DataFrame(rows)
    if table.empty:
        say("no case was run")
        return 0
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out, index=False)
    if args.perturb:
        spread = table[table["label"] == args.label].groupby(["case", "input"])[["flipped_faces", "hausdorff"]]
        say("as given and perturbed, this tree (min / median / max):\n" +
            spread.agg(["min", "median", "max"]).to_string())
        table = table[table["perturbation"] == 0]
    medians = table.groupby(["case", "label", "input"]).median(numeric_only=True)
    say(medians[["seconds", "total_s", "hausdorff", "uncovered_area", "flipped_faces"]].to_string())
    if args.peer:
        total = table.groupby(["case", "label"])["total_s"].median().unstack()
        say("median total seconds, this / peer:\n" + (total[args.label] / total["peer"]).to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())

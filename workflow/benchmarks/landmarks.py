"""Suggested landmark pairs (``morphlib landmarks --suggest``) against known ones, per input of the
foreign benchmark's cases (:mod:`foreign`): lion -> cat against the hand-checked
``config/landmarks/lion_to_cat.json`` (both lion poses), and the procedural 30k input against the
landmarks it was made with (both poses).

    python workflow/benchmarks/landmarks.py --out results/benchmarks/landmarks.csv

Rows: per input, the seconds of the suggestion, the fitted database pose, the fit's two-way mean
distance, and the distance of each suggested input vertex to the known one (in the input's
bounding-box diagonals): median, largest, and the share within 0.02 and 0.05.
"""

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import foreign  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default=",".join(foreign.CASES))
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)

    import numpy as np
    import pandas as pd

    from morphlib.foreign.suggest import suggest_landmarks
    from morphlib.geometry.mesh import bounding_box_diagonal
    from morphlib.progress import say

    made = {"lion_cat": foreign.lion_cat_input, "procedural30k": foreign.procedural_input}
    rows = []
    for case in [c for c in args.cases.split(",") if c]:
        found = made[case]()
        if found is None:
            say(f"{case}: skipped (no data in {foreign.DATASETS})")
            continue
        database, (V_s, V_t, F_in), known = found
        for role, V in (("source", V_s), ("target", V_t)):
            start = time.perf_counter()
            pairs, _, fit = suggest_landmarks(database.vertices, database.faces, V, F_in, known[:, 0])
            seconds = time.perf_counter() - start
            error = np.linalg.norm(V[pairs[:, 1]] - V[known[:, 1]], axis=1) / bounding_box_diagonal(V)
            rows.append({"case": case, "input": role, "pairs": len(pairs), "seconds": seconds,
                         "pose": str(database.names[fit.pose]), "fit_distance": fit.distance,
                         "median_error": float(np.median(error)), "max_error": float(error.max()),
                         "within_0.02": float((error <= 0.02).mean()), "within_0.05": float((error <= 0.05).mean())})
            say(f"{case} {role}: {len(pairs)} pairs in {seconds:.1f} s from {rows[-1]['pose']}; error median "
                f"{rows[-1]['median_error']:.3f}, largest {rows[-1]['max_error']:.3f} diagonals")
    table = pd.DataFrame(rows)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out, index=False)
    say(table.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())

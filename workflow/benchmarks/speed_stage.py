"""The speed benchmark stage (rule ``benchmark_speed``): ``speed.py`` plus path optimisation
against cvxpy (``path_solvers.py``), on the benchmark dataset chosen by the config's ``benchmark``
entry (see ``workflow/rules/common.smk``)."""

import json

import numpy as np
import pandas as pd

from morphlib.io.meshfiles import atomic_output
from morphlib.stages.common import log


def benchmark_speed(output, path_checks, database, upsampled, spaces, experiments_json, dataset, quick=False,
                    pairs=2, selection=None):
    """Write ``speed.csv`` (``step, mesh, vertices, ours_s, peer, peer_s, ratio``, ratio = ours / peer,
    medians of >= 5 side-by-side runs) and the path checks (same path, length agreement).

    ``database`` (5 of its models: ARAP rows), ``upsampled``, ``spaces`` and ``experiments_json``
    (path rows) belong to the benchmark dataset ``dataset``; ``selection`` is the line saying how
    it was chosen (which configured dataset was missing, what is used instead), logged first.
    """
    from path_solvers import benchmark_path
    from speed import make_row, run

    log(selection or f"benchmark dataset: {dataset}")
    if quick:
        log("quick mode: smaller icosphere, no rows on the dataset's mesh, one cvxpy run per path")

    with np.load(upsampled) as data:
        vertices, kept = data["vertices"], data["kept"]
    with np.load(spaces) as data:
        labels = data["labels"]
    with open(experiments_json) as handle:
        experiments = [e for e in json.load(handle)["experiments"].values() if e["protocol"] == "showcase"]
    # experiment indices refer to the full database; the variant keeps models `kept` (all, for "full")
    position = {int(k): i for i, k in enumerate(kept)}
    chosen = [(position[e["source"]], position[e["target"]]) for e in experiments[:pairs]]
    checks = []

    def path_rows(rows, quick):
        found = benchmark_path(vertices, labels, chosen, repeats=5, peer_repeats=1 if quick else 3,
                               mesh=f"{dataset} (upsampled, {len(vertices)} models)")
        for row in found:
            rows.append(make_row("path optimisation", row["mesh"], row["vertices"], row["ours_s"], "cvxpy",
                                 row["peer_s"]))
            checks.append(row)

    def cli_rows(rows, quick):
        # prepare once, morph many times: the workflow's shape-space file is prepared spaces
        if quick or not experiments:
            return
        from prepared import cli_rows as rows_of

        with np.load(database) as data:
            n = data["vertices"].shape[1]
        for variant in ("paper", "chain"):
            rows += rows_of(spaces, database, experiments[0]["source"], experiments[0]["target"], variant, dataset, n)

    with atomic_output(output) as tmp:
        rows = run(str(tmp), quick=quick, hooks=[path_rows, cli_rows], database=database, mesh=dataset)
    with atomic_output(path_checks) as tmp:
        pd.DataFrame(checks).to_csv(tmp, index=False, float_format="%.6g")
    for row in rows:
        log(f"{row['step']:<28} {row['mesh']:<40} n={row['vertices']:>6} ours {row['ours_s']:.4f} s  "
            f"{row['peer']} {row['peer_s']:.4f} s  ratio {row['ratio']:.3f}")

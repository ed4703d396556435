"""Ratios to the best geometric method, medians and targets of every realism protocol, and their report page."""

import numpy as np

from morphlib.evaluation.protocols import MOTION_PROTOCOLS, PROTOCOLS
from morphlib.evaluation.realism import GEOMETRIC


#: the measures of each protocol that are divided by the best geometric method's
PROTOCOL_MEASURES = {"dense": ("mean", "worst"), "sparse": ("mean", "worst"), "gap": ("set", "timed"),
                     "cross": ("set", "timed")}


def add_protocol_ratios(table):
    """``<measure>_ratio`` of every protocol measure (:data:`PROTOCOL_MEASURES`): each row over the
    best geometric method of its pair and protocol; ``rough_ratio``: roughness over the captured
    motion's at the same times (motion protocols)."""
    import pandas as pd

    parts = []
    for kind, part in table.groupby("protocol", sort=False):
        part = part.copy()
        measures = PROTOCOL_MEASURES[kind]
        geometric = part[part["method"].isin(GEOMETRIC)]
        keys = [k for k in ("dataset", "source", "target") if k in part]
        best = geometric.groupby(keys)[list(measures)].min().add_suffix("_best").reset_index()
        keyed = part.merge(best, on=keys, how="left")
        for measure in measures:
            part[f"{measure}_ratio"] = (keyed[measure] / keyed[f"{measure}_best"]).to_numpy()
        if "captured_roughness" in part:
            part["rough_ratio"] = part["roughness"] / part["captured_roughness"]
        parts.append(part)
    return pd.concat(parts, ignore_index=True)


def summarise_protocols(table):
    """Per dataset, protocol and method: medians of the ratios, the worst pair, the reversals."""
    table = table if any(c.endswith("_ratio") for c in table) else add_protocol_ratios(table)
    rows = []
    for (dataset, kind, method), part in table.groupby(["dataset", "protocol", "method"], sort=False):
        a, b = PROTOCOL_MEASURES[kind]
        row = {"dataset": dataset, "protocol": kind, "method": method, "pairs": len(part),
               f"median_{a}": part[f"{a}_ratio"].median(), f"median_{b}": part[f"{b}_ratio"].median(),
               f"max_{a}": part[f"{a}_ratio"].max(), "reversed": int(part["reversed"].sum()),
               "refs": part["n_references"].median()}
        if "rough_ratio" in part and part["rough_ratio"].notna().any():
            row["rough"] = part["rough_ratio"].median()
        rows.append(row)
    import pandas as pd

    return pd.DataFrame(rows)


#: targets of the default path variant on each protocol: (measure, median at most, worst pair at
#: most) of the ratios to the best geometric method
PROTOCOL_TARGETS = {"dense": (("mean", 0.45, None), ("worst", 0.60, None)),
                    "sparse": (("mean", 0.65, None), ("worst", 0.75, None)),
                    "gap": (("set", 1.0, 1.25),), "cross": (("set", 1.0, 1.15),)}

#: roughness of the default variant at most this many times the captured motion's (motion protocols)
ROUGHNESS_TARGET = 1.2


def protocols_markdown(summary, default_variant):
    """The report page of :func:`summarise_protocols`'s table: one grid of every method x every
    protocol per dataset, then the default variant's targets."""
    import pandas as pd

    from morphlib.output.markdown import to_markdown

    def cell(row):
        a, b = PROTOCOL_MEASURES[row["protocol"]]
        text = f"{row[f'median_{a}']:.3f} / {row[f'median_{b}']:.3f} (max {row[f'max_{a}']:.2f})"
        return text + (f", {int(row['reversed'])} reversed" if row.get("reversed", 0) else "")

    cells = summary.assign(cell=[cell(r) for _, r in summary.iterrows()])
    lines = ["# Realism: every path variant on every protocol", "",
             "Median over pairs of the ratio to the best geometric method of the pair "
             f"({', '.join(GEOMETRIC)}); below 1 is better. `dense`, `sparse`: distance of the in-between "
             "frames to the nearest held-out real pose, mean frame / worst frame. `gap`, `cross`: the "
             "symmetric pose-set distance to the real frames between the ends / the time-matched distance "
             "to the captured motion. `max`: the worst pair's ratio (first measure). `reversed`: pairs whose "
             "references run backwards along the sequence.", ""]
    for dataset, part in cells.groupby("dataset", sort=False):
        grid = part.pivot(index="method", columns="protocol", values="cell")
        grid = grid.reindex(index=list(dict.fromkeys(part["method"])),
                            columns=[p for p in PROTOCOLS if p in set(part["protocol"])]).reset_index()
        lines += [f"## {dataset}", "", to_markdown(grid)]
    checks = []
    for _, row in summary[summary["method"] == default_variant].iterrows():
        for measure, median, worst in PROTOCOL_TARGETS[row["protocol"]]:
            value = row.get(f"median_{measure}")
            checks.append({"dataset": row["dataset"], "protocol": row["protocol"], "measure": f"median {measure}",
                           "target": f"<= {median}", "measured": value,
                           "verdict": "met" if value <= median else "**missed**"})
            if worst is not None:
                value = row.get(f"max_{measure}")
                checks.append({"dataset": row["dataset"], "protocol": row["protocol"], "measure": f"max {measure}",
                               "target": f"<= {worst}", "measured": value,
                               "verdict": "met" if value <= worst else "**missed**"})
        if row["protocol"] in MOTION_PROTOCOLS and np.isfinite(row.get("rough", np.nan)):
            checks.append({"dataset": row["dataset"], "protocol": row["protocol"], "measure": "roughness / captured",
                           "target": f"<= {ROUGHNESS_TARGET}", "measured": row["rough"],
                           "verdict": "met" if row["rough"] <= ROUGHNESS_TARGET else "**missed**"})
        if row["protocol"] in MOTION_PROTOCOLS:
            checks.append({"dataset": row["dataset"], "protocol": row["protocol"], "measure": "reversed pairs",
                           "target": "0", "measured": row["reversed"],
                           "verdict": "met" if row["reversed"] == 0 else "**missed**"})
    if checks:
        lines += [f"## Targets of the default variant (`{default_variant}`)", "", to_markdown(pd.DataFrame(checks))]
    return "\n".join(lines) + "\n"

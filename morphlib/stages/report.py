"""The comparative report: Table 1, the metric tables and an index that says who wins where."""

import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from morphlib.io import results
from morphlib.io.results import load_json as read_json, save_text
from morphlib.output.markdown import to_markdown
from morphlib.stages.common import log

_PAPER_COLUMNS = ("paper_dataset", "paper_vertices", "paper_models", "paper_models_after_interp",
                  "paper_finding_path_s", "paper_cholesky_s", "paper_iteration_s")

#: Table 1 of the paper (Intel Core2Quad 2.4 GHz), keyed by our dataset names.
PAPER_TABLE1 = {name: dict(zip(_PAPER_COLUMNS, row)) for name, row in {
    "scape_convmesh_2161": ("SCAPE", 12500, 71, 225, 32.22, 1.27, 1.13),
    "vlasic_samba": ("Dancer", 9971, 149, 485, 89.28, 4.13, 0.86),
    "sumner_horse_gallop": ("Horse", 8431, 49, 173, 45.50, 1.41, 0.76),
    "sumner_cat_poses": ("Cat", 7207, 57, 162, 21.18, 1.38, 0.71),
}.items()}

#: Metrics the index discusses, whether lower is better, and what they mean.
HEADLINE_METRICS = [
    ("heldout_distance_interior_mean", "mean distance of the in-between frames to the nearest held-out real pose"),
    ("fidelity_distance", "distance to the real in-between frames"),
    ("db_distance_mean", "mean distance of the frames to the nearest database model"),
    ("self_intersections_excess_max", "self-intersecting face pairs beyond those of the end shapes (worst frame)"),
    ("arap_energy_excess_max", "ARAP rigidity energy against the source, beyond that of the end shapes (worst frame)"),
    ("edge_distortion_excess_max", "edge-length distortion beyond that of the end shapes (worst frame)"),
    ("volume_change_excess_max_abs", "volume change beyond that of the end shapes (worst frame)"),
    ("roughness", "acceleration per path length after removing each frame's rigid motion (scale-free; 0 for constant velocity)"),
    ("volume_change_sym_excess_max", "symmetric volume change V/V0 + V0/V - 2 beyond that of the end shapes (worst frame)"),
    ("conformal_distortion_excess_max", "area-weighted angle distortion s1/s2 + s2/s1 - 2 beyond that of the end shapes (worst frame)"),
]


def table1(datasets, upsampled, paths, morphs):
    """Rows of the Table 1 reproduction, one per dataset (in the order of ``datasets``).

    Parameters
    ----------
    datasets : list of str
    upsampled : list of str
        ``results/upsampled/{dataset}/full.json`` summaries.
    paths, morphs : list of str
        Path and data-driven morph summaries of the showcase experiments; each names its dataset.
    """
    ups = {s["dataset"]: s for s in map(read_json, upsampled)}
    path_summaries = [read_json(p) for p in paths]
    morph_summaries = [read_json(m) for m in morphs]
    rows = []
    for name in datasets:
        up = ups[name]
        finding = [p["finding_path_s"] for p in path_summaries if p["dataset"] == name]
        mine = [m for m in morph_summaries if m["dataset"] == name]
        cholesky = [m["cholesky_s"] for m in mine]
        iteration = [m["iteration_s"] for m in mine]
        row = {"dataset": name, "vertices": up["vertices"], "models": up["models"],
               "models_after_interp": up["models_after_interp"],
               "finding_path_s": float(np.mean(finding)) if finding else np.nan,
               "cholesky_s": float(np.mean(cholesky)) if cholesky else np.nan,
               "iteration_s": float(np.mean(iteration)) if iteration else np.nan,
               "experiments": len(mine)}
        paper = PAPER_TABLE1.get(name)
        if paper:
            row.update(paper)
            # Sec. 3.2 step 1: N + sum_k s_k (s_k - 1) / 2 models, set by the clustering (issue 29)
            row["ratio_models_after_interp"] = row["models_after_interp"] / paper["paper_models_after_interp"]
            for key in ("finding_path_s", "cholesky_s", "iteration_s"):
                row[f"speedup_{key}"] = paper[f"paper_{key}"] / row[key] if row[key] > 0 else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def metrics_table(metric_files):
    """One row per experiment and method with every metric (each file names its dataset)."""
    frame = pd.DataFrame([read_json(path) for path in metric_files])
    first = ["dataset", "experiment", "protocol", "method", "source", "target", "variant", "n_references"]
    return frame[first + [c for c in frame.columns if c not in first]]


def verdicts(metrics):
    """Plain-words comparison of the data-driven method with every baseline, from the numbers.

    For every dataset, protocol and headline metric: the mean over experiments per method and in
    how many experiments the data-driven morph is strictly better (lower) than each baseline.
    """
    lines = []
    if "datadriven" not in set(metrics["method"]):
        return ["The data-driven method was not run, so there is nothing to compare."]
    for (dataset, protocol), group in metrics.groupby(["dataset", "protocol"], sort=False):
        lines.append(f"\n### {dataset} — {protocol} ({group['experiment'].nunique()} experiments)\n")
        for metric, meaning in HEADLINE_METRICS:
            if metric not in group or group[metric].isna().all():
                continue
            pivot = group.pivot_table(index="experiment", columns="method", values=metric)
            if "datadriven" not in pivot:
                continue
            ours = pivot["datadriven"]
            parts, wins_all, losses_all = [], [], []
            for method in [m for m in pivot.columns if m != "datadriven"]:
                wins = int((ours < pivot[method] - 1e-12).sum())
                losses = int((ours > pivot[method] + 1e-12).sum())
                parts.append(f"{method} {pivot[method].mean():.4g} (data-driven lower in {wins}/{len(pivot)})")
                (wins_all if wins > losses else losses_all if losses > wins else []).append(method)
            summary = (f"- **{meaning}** (`{metric}`, lower is better): data-driven {ours.mean():.4g}; "
                       + "; ".join(parts) + ". ")
            if losses_all and not wins_all:
                summary += "The data-driven method does **not** win here: every baseline is better more often."
            elif losses_all:
                summary += (f"It beats {', '.join(wins_all) or 'no baseline'} more often than not, but "
                            f"**loses to {', '.join(losses_all)}**.")
            elif wins_all:
                summary += f"It is better more often than not against {', '.join(wins_all)}."
            else:
                summary += "No clear winner."
            lines.append(summary)
    return lines


#: targets of the default configuration on the visible plausibility protocol
REALISM_TARGETS = {"mean_ratio": 0.6, "worst_ratio": 0.65, "roughness_ratio": 1.2, "volume_ratio": 1.5}


def realism_tables(tables, default_variant):
    """The realism section: markdown of the variants x datasets table, the targets of the default
    variant per dataset, and the plain-words lines for the index.

    Parameters
    ----------
    tables : list of str
        ``results/realism/{dataset}.csv`` files (:func:`morphlib.evaluation.realism.run_pairs` rows).
    default_variant : str
        The configured path variant, judged against the targets.
    """
    from morphlib.evaluation.realism import CAPTURED, GEOMETRIC, read_tables

    table = read_tables(tables)
    pair = ["dataset", "source", "target"]
    geometric = table[table["method"].isin(GEOMETRIC)]
    best_rough = geometric.groupby(pair)["roughness"].min().rename("best_roughness").reset_index()
    rotation_aware = geometric[geometric["method"] != "linear"]
    best_rot = rotation_aware.groupby(pair)["roughness"].min().rename("best_rotation_aware").reset_index()
    table = table.merge(best_rough, on=pair, how="left").merge(best_rot, on=pair, how="left")
    table["roughness_ratio"] = table["roughness"] / table["best_roughness"]
    table["roughness_ratio_rot"] = table["roughness"] / table["best_rotation_aware"]
    medians = table.groupby(["dataset", "method"], sort=False)[
        ["mean_ratio", "worst_ratio", "roughness_ratio", "roughness_ratio_rot", "roughness", "volume_change",
         "conformal", "n_references"]].median().reset_index()
    cells = medians.assign(cell=[f"{m:.3f} / {w:.3f}" for m, w in zip(medians["mean_ratio"], medians["worst_ratio"])])
    grid = cells.pivot(index="method", columns="dataset", values="cell").reindex(
        list(dict.fromkeys(table["method"])))
    grid = grid.reset_index()

    def volume_ratio(row, poisson):
        # volume change beyond the ends against Poisson's (0 / 0 counts as equal)
        p_volume = poisson.iloc[0]["volume_change"] if not poisson.empty else np.nan
        return (1.0 if row["volume_change"] <= 1e-12 and p_volume <= 1e-12 else
                row["volume_change"] / p_volume if p_volume > 0 else np.inf)

    def measures(row, poisson):
        return {"mean_ratio": row["mean_ratio"], "worst_ratio": row["worst_ratio"],
                "roughness_ratio": row["roughness_ratio"], "roughness_ratio_rot": row["roughness_ratio_rot"],
                "volume_ratio": volume_ratio(row, poisson)}

    lines, checks = [], []
    for dataset, part in medians.groupby("dataset", sort=False):
        row = part[part["method"] == default_variant]
        poisson = part[part["method"] == "poisson"]
        if row.empty:
            continue
        measured = measures(row.iloc[0], poisson)
        captured = part[part["method"] == CAPTURED]
        motion = measures(captured.iloc[0], poisson) if not captured.empty else {}
        for key, target in REALISM_TARGETS.items():
            value = measured[key]
            verdict = "n/a" if not np.isfinite(value) else ("met" if value <= target else "**missed**")
            checks.append({"dataset": dataset, "measure": key, "target": f"<= {target}", "measured": value,
                           "verdict": verdict, CAPTURED: motion.get(key, np.nan)})
        if motion:
            checks.append({"dataset": dataset, "measure": "roughness_ratio_rot", "target": "", "measured":
                           measured["roughness_ratio_rot"], "verdict": "", CAPTURED: motion["roughness_ratio_rot"]})
        missed = [c["measure"] for c in checks if c["dataset"] == dataset and c["verdict"] == "**missed**"]
        lines.append(f"- `{dataset}`: the default path variant (`{default_variant}`) is at a median "
                     f"{row.iloc[0]['mean_ratio']:.3f} (mean frame) and {row.iloc[0]['worst_ratio']:.3f} (worst "
                     "frame) of the best geometric method's distance to held-out real poses; "
                     + (f"targets missed: {', '.join(missed)}." if missed else "every target met.")
                     + (f" The captured motion itself has {motion['roughness_ratio_rot']:.3g}x the roughness of "
                        f"the smoothest rotation-aware method (`{default_variant}`: "
                        f"{measured['roughness_ratio_rot']:.3g}x)." if motion else ""))
    md = ("# Realism: the visible plausibility protocol\n\nEven frames of each sequence form the database, odd "
          "frames are held out (the procedural database keeps its own held-out set). Per pair, the distance of the "
          "in-between frames to the nearest held-out real pose is divided by that of the best geometric method "
          f"({', '.join(GEOMETRIC)}) of the pair. Cells: median over pairs of that ratio for the mean frame / "
          "the worst frame (below 1: closer to real poses than every geometric method).\n\n"
          + to_markdown(grid) + "\n## Medians per method\n\n`roughness_ratio`: normalised roughness over the "
          "smoothest geometric method's of the pair. That is nearly always linear interpolation, whose frames move "
          "at constant velocity along a straight line and so have a roughness near 0 by construction; "
          "`roughness_ratio_rot` compares with the smoothest rotation-aware method (Poisson, ARAP, space-time) "
          "instead. `volume_change`, `conformal`: worst excess beyond the end shapes. `captured` (sequence "
          "datasets) is the recorded motion between the ends of each pair, at the same times as the morphs' frames "
          "(a C¹ cubic through the captured frames, held-out ones included): not a method but the yardstick of "
          "how rough real motion is at this frame spacing and how much its volume varies. Its distance ratios "
          "are low because its frames at odd times are held-out poses.\n\n" + to_markdown(medians)
          + f"\n## Targets of the default variant (`{default_variant}`)\n\n`captured`: the same measure "
          "for the captured motion (`roughness_ratio_rot`: against the smoothest rotation-aware method; no "
          "target).\n\n"
          + to_markdown(pd.DataFrame(checks)) + "\n![](figures/realism.png)\n")
    return md, lines


def viewer_link(path, outdir):
    """Relative link from the report folder to a file under ``results/`` (posix)."""
    import os

    return Path(os.path.relpath(Path(path).resolve(), Path(outdir).resolve())).as_posix()


def make_report(outdir, datasets, upsampled, paths, morphs, metric_files, figures, figure_root="results/figures",
                transfer=(), transfer_metrics=(), realism=(), default_variant=None, viewers=(), glbs=(),
                protocols=None):
    """Write ``table1.csv/md``, ``metrics.csv/md``, ``transfer.md``, ``index.md`` and copies of the
    figures.

    ``transfer`` is a flat list of the remeshing, fit and reference summaries of the transfer
    experiments (each names its experiment); ``transfer_metrics`` their morph summaries.
    ``viewers`` (the viewer pages, ``results/viewer/{dataset}/{experiment}.html``) and ``glbs``
    (animated glTF exports) are linked from the index where they lie, never copied.
    """
    outdir = Path(outdir)
    t1 = table1(datasets, upsampled, paths, morphs)
    metrics = metrics_table(metric_files)
    results.save_table(outdir / "table1.csv", t1, sep=",")
    results.save_table(outdir / "metrics.csv", metrics, sep=",")

    t1_cols = ["dataset", "vertices", "models", "models_after_interp", "finding_path_s", "cholesky_s", "iteration_s"]
    paper_cols = [c for c in ("paper_dataset", "paper_vertices", "paper_models", "paper_models_after_interp",
                              "ratio_models_after_interp", "paper_finding_path_s", "paper_cholesky_s",
                              "paper_iteration_s", "speedup_finding_path_s", "speedup_cholesky_s",
                              "speedup_iteration_s") if c in t1]
    sizes_cols = [c for c in ("dataset", "models", "paper_models", "models_after_interp", "paper_models_after_interp",
                              "ratio_models_after_interp") if c in t1]
    table1_md = ("# Table 1 reproduction\n\n## Database sizes\n\n`models_after_interp`: the database after "
                 "upsampling (Sec. 3.2 step 1: one ARAP model between every pair of an Affinity Propagation "
                 "cluster, N + sum s(s-1)/2 for cluster sizes s; config `upsample`), beside the paper's; "
                 "`ratio_models_after_interp` = ours / paper's. Our samba has 175 frames, the paper's Dancer "
                 "149 (docs/PERFORMANCE.md gives both counts).\n\n" + to_markdown(t1[sizes_cols])
                 + "\n## Timings and sizes\n\nOurs: this machine, mean over the showcase experiments of each "
                 "dataset (`finding_path_s`: path optimisation, `cholesky_s`: factorisation of the interpolation "
                 "matrix, `iteration_s`: one local/global iteration of one frame). Paper: Intel Core2Quad "
                 "2.4 GHz. `speedup_*` = paper seconds / our seconds (different machines and, for SCAPE, a "
                 "5.8x smaller mesh: read them as orders of magnitude).\n\n" + to_markdown(t1[t1_cols + paper_cols]))
    save_text(outdir / "table1.md", table1_md)

    summary_cols = [m for m, _ in HEADLINE_METRICS if m in metrics]
    summary = metrics.groupby(["dataset", "protocol", "method"], sort=False)[summary_cols].mean().reset_index()
    save_text(outdir / "metrics.md", "# Metrics\n\nDistances are in units of the source's bounding-box diagonal. "
                                     "Means over the experiments of each dataset and protocol:\n\n"
              + to_markdown(summary) + "\n## Every morph\n\n" + to_markdown(metrics))

    transfer_md = None
    if transfer:
        from morphlib.stages.transfer import guidance_sentences, transfer_table

        transfer_rows = transfer_table(transfer)
        quality = pd.DataFrame(transfer_rows)
        rows = []
        for path in transfer_metrics:
            data = read_json(path)
            rows.append({"experiment": data["experiment"], "method": data["method"],
                         **{k: data[k] for k in ("self_intersections_excess_max", "frames_with_self_intersections",
                                                 "arap_energy_excess_max", "edge_distortion_excess_max", "volume_change_excess_max_abs",
                                                 "roughness") if k in data}})
        transfer_md = ("# Inputs outside the database (Sec. 3.5)\n\nRemeshing distances are in units of the input's "
                       "bounding-box diagonal. `n_references`: references the path found in the guiding database "
                       "(0 means the direct path was shortest: the database gave no guidance, and the morph is "
                       "then the plain ARAP interpolation between the remeshed inputs).\n\n"
                       + "\n".join(guidance_sentences(transfer_rows)) + "\n\n" + to_markdown(quality)
                       + "\n## Metrics of the transferred morphs\n\n" + to_markdown(pd.DataFrame(rows)))
        from morphlib.stages.transfer import REMESH_TARGETS, remeshing_quality_table

        remesh_rows = remeshing_quality_table(transfer)
        if remesh_rows:
            transfer_md += ("\n## Remeshing quality\n\nPer remeshed input: self-intersecting face pairs of the "
                            "input, of the template (the database model) and of the remeshed input; "
                            "`si_excess_ratio` = (remeshed - template) / input; faces flipped against the input's "
                            "surface; two-way Hausdorff distance to the input in its bounding-box diagonals; "
                            "`mode`: registered, or carried from the source's registration (one connectivity). "
                            f"Targets: {', '.join(f'{k} <= {v}' for k, v in REMESH_TARGETS.items())}.\n\n"
                            + to_markdown(pd.DataFrame(remesh_rows)))
        save_text(outdir / "transfer.md", transfer_md)

    copied = []
    root = Path(figure_root)
    for figure in figures:
        figure = Path(figure)
        relative = figure.relative_to(root) if figure.is_relative_to(root) else Path(figure.name)
        target = outdir / "figures" / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(figure, target)
        copied.append(target.relative_to(outdir))

    realism_md = None
    if realism:
        realism_md, realism_lines = realism_tables(realism, default_variant)
        save_text(outdir / "realism.md", realism_md)

    lines = ["# morphlib report", "",
             "Data-driven shape morphing (Gao et al. 2013) against geometric interpolation "
             "(linear, Poisson [XZWB06], ARAP with source and target only).", "",
             "- [Table 1: database sizes and timings](table1.md) ([csv](table1.csv))",
             "- [Metrics per experiment and method](metrics.md) ([csv](metrics.csv))"]
    if realism_md:
        lines.append("- [Realism: in-between frames against held-out real poses, every path variant](realism.md)")
    if protocols:  # written by rule summarise_protocols into this folder
        lines.append("- [Realism of the motion: every path variant on the dense, sparse, gap and cross "
                     f"protocols]({Path(protocols).name})")
    if transfer_md:
        lines.append("- [Inputs outside the database: remeshing and deformation transfer](transfer.md)")
    lines += ["",
             "## Where the data-driven method wins, and where it does not",
             "Counted per experiment; a baseline that is better on a metric is named as such."]
    lines += verdicts(metrics)
    if transfer_md:
        lines += ["", "## Inputs outside the database", ""] + guidance_sentences(transfer_rows)
    if realism_md:
        lines += ["", "## Realism (visible plausibility protocol)", ""] + realism_lines
    if viewers or glbs:
        lines += ["", "## Interactive viewer and glTF exports", "",
                  "One self-contained page per experiment (every method in sync, shared orbit camera, the path's "
                  "references, a toggle for self-intersecting faces); the `.glb` files hold the data-driven morph "
                  "as one mesh with a morph target per frame and an animation (Blender, three.js).", ""]
        lines += [f"- {Path(p).parent.name} / {Path(p).stem}: [viewer]({viewer_link(p, outdir)})" for p in viewers]
        lines += [f"- {Path(p).parent.parent.name} / {Path(p).parent.name}: [{Path(p).name}]({viewer_link(p, outdir)})"
                  for p in glbs]
        shot = outdir / "figures" / "viewer.png"
        if shot.is_file():
            lines += ["", "Screenshot of a viewer page in headless Chromium (`make test-browser`):", "",
                      "![](figures/viewer.png)"]
    lines += ["", "## Figures", ""]
    for path in copied:
        suffix = "![](" if path.suffix == ".png" else "["
        label = str(path.with_suffix("")).replace("figures/", "")
        lines.append(f"- {label}: {suffix}{path.as_posix()})" if suffix == "![](" else
                     f"- {label}: [animation]({path.as_posix()})")
    save_text(outdir / "index.md", "\n".join(lines) + "\n")
    log(to_markdown(t1[t1_cols]))
    log("\n".join(verdicts(metrics)))

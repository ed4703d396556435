# Dataset resolution and the list of final outputs.
import sys
from pathlib import Path


def _resolve_datasets():
    """Requested datasets that can run here; the others are reported once and skipped."""
    available = []
    for name in config["datasets"]:
        entry = config["catalogue"].get(name)
        if entry is None:
            raise ValueError(
                f"config: dataset {name!r} is not in the catalogue "
                f"(known: {', '.join(sorted(config['catalogue']))})"
            )
        if "path" in entry and not (Path(config["dataset_root"]) / entry["path"]).is_file():
            print(
                f"morphlib: dataset {name!r} unavailable: "
                f"{Path(config['dataset_root']) / entry['path']} not found; skipped",
                file=sys.stderr,
            )
            continue
        available.append(name)
    if not available:
        raise ValueError("config: none of the requested datasets is available: "
                         + ", ".join(config["datasets"]))
    return available


DATASETS = _resolve_datasets()
PROCEDURAL = sorted({e["procedural"] for e in config["catalogue"].values() if "procedural" in e})


wildcard_constraints:
    dataset="|".join(sorted(config["catalogue"])),
    character="|".join(PROCEDURAL) if PROCEDURAL else "none",


def dataset_source(wildcards):
    """Input of build_database: the generated npz, or the real dataset's file."""
    entry = config["catalogue"][wildcards.dataset]
    if "procedural" in entry:
        return f"results/generated/{entry['procedural']}.npz"
    return str(Path(config["dataset_root"]) / entry["path"])


def all_outputs():
    outputs = ["results/figures/rank_fit.png", "results/figures/rank_fit.tsv"]
    outputs += expand("results/distances/{dataset}.npz", dataset=DATASETS)
    return outputs

# Dataset resolution and the list of final outputs.
import sys
from pathlib import Path

from morphlib.evaluation.experiments import experiment_names, variant_names
from morphlib.online.result import METHODS
from morphlib.evaluation.realism import CAPTURED, GEOMETRIC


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
PROCEDURAL = sorted(
    {e["procedural"] for e in config["catalogue"].values() if "procedural" in e}
    | {e["input"].split(":", 1)[1] for e in config["transfer"]["experiments"].values()
       if e["input"].startswith("procedural:")}
)
PROCEDURAL_USED = sorted({spec["procedural"] for d, spec in config["catalogue"].items()
                          if d in DATASETS and "procedural" in spec})


def _optional_methods():
    """Peer-library methods of the config's optional lists, when their extra is installed (else
    reported once and skipped). The realism protocol's join its baselines; the evaluation's are
    compared on the showcase experiments (:func:`methods_of`), being slow (10-80 s a morph)."""
    from morphlib.evaluation.baselines.morphomatics import available

    enabled = {}
    for section, listed, optional in (("evaluation", "methods", "optional_methods"),
                                      ("realism", "baselines", "optional_baselines")):
        extra = [m for m in config[section].get(optional, []) if m not in config[section][listed]]
        if extra and not available():
            print(f"morphlib: {', '.join(extra)} skipped ({section}): pip install 'morphlib[peers]'",
                  file=sys.stderr)
            extra = []
        enabled[section] = extra
    config["realism"]["baselines"] = list(config["realism"]["baselines"]) + enabled["realism"]
    return enabled["evaluation"]


#: peer methods compared beside config evaluation.methods on the showcase experiments
PEER_METHODS = _optional_methods()
#: the methods compared on every experiment (rule evaluate_experiment measures them together)
EVALUATED_METHODS = list(config["evaluation"]["methods"])
#: every geometric or peer baseline a morph can be asked for
ALL_BASELINES = [m for m in METHODS if m != "datadriven"]
#: the baselines among them compared on every experiment (rule morph_baselines makes them together)
BASELINE_METHODS = [m for m in EVALUATED_METHODS if m in ALL_BASELINES]
#: the realism protocol's geometric baselines and the captured motion (rule
#: evaluate_realism_baselines runs them together)
REALISM_BASELINES = [m for m in config["realism"]["baselines"] if m in GEOMETRIC + (CAPTURED,)]


wildcard_constraints:
    dataset="|".join(sorted(config["catalogue"])),
    variant=r"full|plausibility|realism|fidelity-\d+",
    experiment=r"[A-Za-z0-9_.]+(-\d+)?",
    method="|".join(METHODS),
    realism_method="|".join(config["realism"]["variants"] + config["realism"]["baselines"]) or "none",
    character="|".join(PROCEDURAL) if PROCEDURAL else "none",


def dataset_source(wildcards):
    """Input of build_database: the generated npz, or the real dataset's file."""
    entry = config["catalogue"][wildcards.dataset]
    if "procedural" in entry:
        return f"results/generated/{entry['procedural']}.npz"
    return str(Path(config["dataset_root"]) / entry["path"])


def dataset_file(name):
    """The npz of a catalogue dataset or of procedural:CHARACTER (None if it is not available)."""
    if name.startswith("procedural:"):
        return f"results/generated/{name.split(':', 1)[1]}.npz"
    entry = config["catalogue"].get(name)
    if entry is None:
        raise ValueError(f"config: transfer input {name!r} is not in the catalogue")
    if "procedural" in entry:
        return f"results/generated/{entry['procedural']}.npz"
    path = Path(config["dataset_root"]) / entry["path"]
    return str(path) if path.is_file() else None


def _transfer_experiments():
    runnable = {}
    for name, entry in config["transfer"]["experiments"].items():
        if entry["database"] not in DATASETS:
            continue
        if dataset_file(entry["input"]) is None:
            print(f"morphlib: transfer experiment {name!r} skipped: input {entry['input']!r} unavailable",
                  file=sys.stderr)
            continue
        runnable[name] = entry
    return runnable


TRANSFER = _transfer_experiments()


def _benchmark_dataset():
    """The benchmark_speed dataset (the first available of config benchmark.datasets, else the first
    dataset of the run) and the line that starts that job's log (what was missing, what is used)."""
    missing = []
    for name in config["benchmark"]["datasets"]:
        entry = config["catalogue"].get(name)
        if entry is None:
            raise ValueError(
                f"config: benchmark dataset {name!r} is not in the catalogue "
                f"(known: {', '.join(sorted(config['catalogue']))})"
            )
        path = Path(config["dataset_root"]) / entry["path"] if "path" in entry else None
        if path is None or path.is_file():
            break
        missing.append(f"{name!r} ({path} not found)")
    else:
        name = DATASETS[0]
    if not missing:
        return name, f"benchmark dataset: {name!r} (config benchmark.datasets)"
    fallback = "next in benchmark.datasets" if name in config["benchmark"]["datasets"] else "first of datasets"
    return name, (f"benchmark dataset: configured {', '.join(missing)} unavailable; "
                  f"using {name!r} ({fallback}) instead")


BENCH_DATASET, BENCH_SELECTION = _benchmark_dataset()


wildcard_constraints:
    name="|".join(TRANSFER) if TRANSFER else "no-transfer-experiment",


def transfer_files(name):
    prefix = f"results/transfer/{name}"
    return [f"{prefix}/remeshed.json", f"{prefix}/fitted.json", f"{prefix}/references.json"]


def spec(dataset):
    return config["catalogue"][dataset]


def experiments_of(dataset):
    """Static experiment names of a dataset (indices are resolved at run time)."""
    return experiment_names(spec(dataset), config["evaluation"])


def variants_of(dataset):
    return variant_names(spec(dataset), config["evaluation"])


def runs_realism(dataset):
    return "realism" in spec(dataset).get("protocols", [])


def realism_variant(dataset):
    """Database variant of the realism protocol: the even frames of a sequence, or the full
    database when it has its own held-out poses (procedural)."""
    return "realism" if "procedural" not in spec(dataset) and runs_realism(dataset) else "full"


REALISM_DATASETS = [d for d in DATASETS if runs_realism(d)]


def cross_recording(dataset):
    """The file of the other recording of a dataset's character (its catalogue entry's
    realism.cross), or None."""
    other = (spec(dataset).get("realism") or {}).get("cross")
    return dataset_file(other) if other else None


def protocols_of(dataset):
    """The motion-aware protocols a realism dataset runs: sparse and gap always, cross on a
    database of actions (procedural) or with another recording available."""
    out = []
    for protocol in config["realism"].get("protocols", []):
        if protocol == "cross" and "procedural" not in spec(dataset) and cross_recording(dataset) is None:
            continue
        out.append(protocol)
    return out


PROTOCOL_TABLES = [f"results/realism/{d}/protocol_{p}.csv" for d in REALISM_DATASETS for p in protocols_of(d)]


def upsample_max_size(dataset, variant):
    """Upsampling (Sec. 3.2) of a database variant: always for the full database (Figures 2-3,
    the paper variant of the realism protocol) and the realism variant; for the protocol
    variants only when the configured path variant searches upsampled spaces."""
    from morphlib.online.variants import variant_spec

    needed = variant in ("full", realism_variant(dataset)) or variant_spec(config["path"]["variant"])["spaces"] == "upsampled"
    return config["upsample"]["max_size"] if needed else 0


def experiment_variant(wildcards):
    """Database variant guiding an experiment: its protocol's own, or the full database."""
    name = wildcards.experiment
    if name.startswith("fidelity-"):
        return name
    if name.startswith("plausibility-") and "plausibility" in variants_of(wildcards.dataset):
        return "plausibility"
    return "full"


def showcase_of(dataset):
    return [e["name"] for e in spec(dataset).get("experiments", [])]


def methods_of(dataset, experiment):
    """The methods compared on one experiment: config evaluation.methods, then the enabled peer
    methods on showcase experiments."""
    peers = PEER_METHODS if experiment in showcase_of(dataset) else []
    return list(config["evaluation"]["methods"]) + peers


def experiment_methods(wildcards):
    return methods_of(wildcards.dataset, wildcards.experiment)


def experiment_morphs(wildcards):
    return [f"results/morph/{wildcards.dataset}/{wildcards.experiment}/{m}.npz" for m in experiment_methods(wildcards)]


def experiment_frame_metrics(wildcards):
    return [f"results/metrics/{wildcards.dataset}/{wildcards.experiment}/{m}.frames.tsv"
            for m in experiment_methods(wildcards)]


def metric_files():
    return [
        f"results/metrics/{d}/{e}/{m}.json"
        for d in DATASETS
        for e in experiments_of(d)
        for m in methods_of(d, e)
    ]


def figure_files():
    figures = ["results/figures/rank_fit.png"]
    figures += ["results/figures/realism.png"] if REALISM_DATASETS else []
    figures += [f"results/figures/transfer/{name}/comparison.png" for name in TRANSFER]
    figures += [f"results/figures/{c}_database.png" for c in PROCEDURAL_USED]
    for d in DATASETS:
        figures.append(f"results/figures/{d}/cluster.png")
        for e in experiments_of(d):
            figures += [f"results/figures/{d}/{e}/comparison.png", f"results/figures/{d}/{e}/strip.png"]
            figures += [f"results/figures/{d}/{e}/{m}.gif" for m in config["evaluation"]["methods"]]
        if "datadriven" in config["evaluation"]["methods"]:
            for e in showcase_of(d):
                figures += [f"results/figures/{d}/{e}/references.png", f"results/figures/{d}/{e}/displacement.png"]
    return figures


def camera_params(wildcards):
    """Up axis and view angles of a dataset's figures."""
    return camera_of(wildcards.dataset)


def camera_of(dataset):
    entry = spec(dataset)
    view = entry.get("view", {})
    return {"up": entry.get("up", "y"), "azimuth": view.get("azimuth", 30.0), "elevation": view.get("elevation", 15.0)}


def interpolation_params():
    return {k: v for k, v in config["interpolation"].items() if k != "frames"}


def viewer_files():
    """The viewer page of every experiment (rule render_viewer)."""
    return [f"results/viewer/{d}/{e}.html" for d in DATASETS for e in experiments_of(d)]


def glb_files():
    """The animated glTF of every showcase experiment's data-driven morph (rule export_glb; any
    other morph on request: results/morph/{dataset}/{experiment}/{method}.glb)."""
    if "datadriven" not in config["evaluation"]["methods"]:
        return []
    return [f"results/morph/{d}/{e}/datadriven.glb" for d in DATASETS for e in showcase_of(d)]


def all_outputs():
    outputs = ["results/figures/rank_fit.png", "results/figures/rank_fit.tsv"]
    outputs += expand("results/distances/{dataset}.npz", dataset=DATASETS)
    outputs += ["results/report/index.md"]
    outputs += viewer_files() + glb_files()
    return outputs

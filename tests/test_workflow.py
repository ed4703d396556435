"""The Snakemake workflow: dry run of the default configuration and a small end-to-end run."""

import subprocess
import sys

import numpy as np
import pytest
import yaml

from tests.conftest import REPO

SNAKEMAKE = [sys.executable, "-m", "snakemake"]


def run_snakemake(*args, cwd=REPO, timeout=900):
    result = subprocess.run([*SNAKEMAKE, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def test_dry_run_of_default_workflow():
    result = run_snakemake("-n", "--cores", "2")
    assert "generate_database" in result.stdout + result.stderr


def test_lint_is_clean():
    result = subprocess.run([*SNAKEMAKE, "--lint"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Congratulations" in result.stdout + result.stderr


def test_unknown_dataset_is_a_clear_error():
    result = subprocess.run([*SNAKEMAKE, "-n", "--cores", "2", "--config", "datasets=[nonesuch]"],
                            cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode != 0
    assert "dataset 'nonesuch' is not in the catalogue" in result.stdout + result.stderr


def test_missing_real_dataset_is_reported_and_skipped(tmp_path):
    result = run_snakemake("-n", "--cores", "2", "--config", "datasets=[default,sumner_horse_gallop]",
                           f"dataset_root={tmp_path}")
    assert "dataset 'sumner_horse_gallop' unavailable" in result.stderr


def test_peer_methods_are_compared_on_the_showcase_experiments_only():
    from morphlib.evaluation.baselines.morphomatics import available

    result = run_snakemake("-n", "--cores", "2", "--config", "datasets=[default]",
                           "evaluation={optional_methods: [morphomatics-dcm]}")
    text = result.stdout + result.stderr
    if not available():
        assert "morphomatics-dcm skipped (evaluation)" in text
        return
    import re

    peer_jobs = set(re.findall(r"results/morph/default/([A-Za-z0-9_.-]+)/morphomatics-dcm\.npz", text))
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    showcase = {e["name"] for e in config["catalogue"]["default"]["experiments"]}
    assert peer_jobs == showcase


def tiny_workflow(tmp_path, n_models=8):
    """A working directory with a bent-cylinder sequence dataset and a small config that runs it."""
    from morphlib.synthetic import bent_cylinder_database

    vertices, faces = bent_cylinder_database(angles=np.linspace(0, 1.3, n_models))
    np.savez(tmp_path / "tiny.npz", vertices=vertices, faces=faces,
             names=np.array([f"bend{i}" for i in range(len(vertices))]))
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    config["datasets"] = ["tiny"]
    config["dataset_root"] = str(tmp_path)
    config["interpolation"]["frames"] = 5
    config["evaluation"]["plausibility"]["pairs"] = 1
    config["evaluation"]["fidelity"] = {"pairs": 1, "gap": 3}
    config["catalogue"]["tiny"] = {"path": "tiny.npz", "up": "y", "sequence": [0, n_models - 1],
                                   "experiments": [{"name": "bend", "source": 1, "target": n_models - 1}],
                                   "protocols": ["plausibility", "fidelity", "realism"]}
    config["realism"]["pairs_per_class"] = 1
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(config))
    return ["-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "--configfile", str(tmp_path / "config.yaml")]


def config_methods(tmp_path):
    config = yaml.safe_load((tmp_path / "config.yaml").read_text())
    return config["realism"]["variants"] + config["realism"]["baselines"]


@pytest.mark.slow
def test_whole_workflow_end_to_end_on_a_tiny_database(tmp_path):
    args = tiny_workflow(tmp_path)
    run_snakemake(*args, "--cores", "2")
    results = tmp_path / "results"
    with np.load(results / "distances" / "tiny.npz") as data:
        dbar = data["dbar"]
    assert dbar.shape == (8, 8) and np.allclose(dbar, dbar.T) and np.all(np.diag(dbar) == 0)
    assert "tiny" in (results / "figures" / "rank_fit.tsv").read_text()
    with np.load(results / "morph" / "tiny" / "bend" / "datadriven.npz") as data:
        frames = data["frames"]
    with np.load(results / "aligned" / "tiny.npz") as data:
        aligned = data["vertices"]
    assert frames.shape == (5,) + aligned.shape[1:]
    np.testing.assert_allclose(frames[0], aligned[1], atol=1e-8)
    np.testing.assert_allclose(frames[-1], aligned[-1], atol=1e-8)
    # The CLI runs the same orchestration: its frames are the workflow's (aligned frame) placed by
    # the same function, the motion from the source's alignment undone to the target's
    # (keyframes, the default), or all moved by the inverse of the source's alignment (source).
    from morphlib.cli import main
    from morphlib.geometry.align import inverse_rigid
    from morphlib.online.placement import place_keyframes

    cli_frames = {}
    for placement in ("keyframes", "source"):
        out = tmp_path / f"cli-{placement}"
        assert main(["morph", "--database", str(tmp_path / "tiny.npz"), "--source", "1", "--target", "7",
                     "--frames", "5", "--out", str(out), "--placement", placement, "--quiet"]) == 0
        with np.load(out / "frames.npz") as data:
            cli_frames[placement] = data["vertices"]
    with np.load(results / "aligned" / "tiny.npz") as data:
        R, t = data["align_rotations"], data["align_translations"]
    with np.load(results / "morph" / "tiny" / "bend" / "datadriven.npz") as data:
        times = data["times"]
    assert not np.allclose(R[1], np.eye(3))
    np.testing.assert_allclose(cli_frames["source"] @ R[1].T + t[1], frames, rtol=0, atol=1e-12)
    placed, _ = place_keyframes(frames, times, inverse_rigid(R[1], t[1]), inverse_rigid(R[7], t[7]))
    np.testing.assert_allclose(cli_frames["keyframes"], placed, rtol=0, atol=1e-12)
    report = results / "report"
    for name in ("index.md", "table1.csv", "table1.md", "metrics.csv", "metrics.md"):
        assert (report / name).stat().st_size > 0
    import pandas as pd

    metrics = pd.read_csv(report / "metrics.csv")
    assert set(metrics["protocol"]) == {"showcase", "plausibility", "fidelity"}
    assert set(metrics["method"]) == {"datadriven", "arap", "poisson", "linear"}
    assert len(metrics) == 3 * 4
    table1 = pd.read_csv(report / "table1.csv")
    assert table1.loc[0, "models"] == 8 and table1.loc[0, "models_after_interp"] >= 8
    assert (report / "figures" / "tiny" / "bend" / "comparison.png").stat().st_size > 1000
    assert "Where the data-driven method wins" in (report / "index.md").read_text()
    realism = pd.read_csv(results / "realism" / "tiny.csv")
    assert set(realism["method"]) == set(config_methods(tmp_path))
    assert len(realism) == 3 * len(set(realism["method"]))
    assert "Targets of the default variant" in (report / "realism.md").read_text()
    assert (results / "figures" / "realism.png").stat().st_size > 1000
    for stage in ("build_database", "align_database", "distance_matrix"):
        assert (tmp_path / "logs" / stage / "tiny.log").is_file()
        assert (tmp_path / "benchmarks" / stage / "tiny.tsv").is_file()
    # a second run has nothing to do
    again = run_snakemake(*args, "--cores", "2", "-n")
    assert "Nothing to be done" in again.stdout + again.stderr


def test_nested_config_values_given_as_text_are_numbers():
    run_snakemake("-n", "--cores", "2", "--config", 'interpolation={"eps": 2}')
    from morphlib.config import coerce_numbers

    config = coerce_numbers({"seed": "3", "interpolation": {"eps": "2", "gamma": "1e-3", "frames": "22"},
                             "catalogue": {"x": {"up": "y", "sequence": ["1", "24"]}}})
    assert config["seed"] == "3"  # top level: Snakemake's own
    assert config["interpolation"] == {"eps": 2, "gamma": 1e-3, "frames": 22}
    assert config["catalogue"]["x"] == {"up": "y", "sequence": [1, 24]}


def test_a_misspelt_top_level_key_is_refused():
    result = subprocess.run([*SNAKEMAKE, "-n", "--cores", "2", "--config", "interpolaton=3"], cwd=REPO,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode != 0
    assert "'interpolaton' was unexpected" in result.stdout + result.stderr


def test_alignment_reference_beyond_the_database_is_a_clear_error(tiny_database, tmp_path):
    from morphlib.errors import MorphlibError
    from morphlib.stages.database import align_database

    with pytest.raises(MorphlibError, match=r"align.reference is 500, but the database has 7 models"):
        align_database(tiny_database, tmp_path / "aligned.npz", reference=500)
    assert not (tmp_path / "aligned.npz").exists()


def test_a_workflow_script_error_is_one_line_and_status_2(tmp_path, capfd):
    from types import SimpleNamespace

    from morphlib.errors import MorphlibError
    from morphlib.stages.common import logged

    log = tmp_path / "logs" / "job.log"
    with pytest.raises(SystemExit) as exit_info:
        with logged(SimpleNamespace(log=[str(log)])):
            raise MorphlibError("data.npz: something is wrong")
    assert exit_info.value.code == 2
    assert capfd.readouterr().err.splitlines() == ["morphlib: error: data.npz: something is wrong"]
    assert log.read_text().endswith("morphlib: error: data.npz: something is wrong\n")


def test_schema_accepts_the_affinity_propagation_settings():
    from snakemake.exceptions import WorkflowError
    from snakemake.utils import validate

    schema = str(REPO / "workflow" / "schemas" / "config.schema.yaml")
    base = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    paper = yaml.safe_load((REPO / "config" / "paper.yaml").read_text())
    assert paper["upsample"] == {"similarity": "distance", "preference": "median", "damping": 0.9}
    for upsample in ({"similarity": "squared", "preference": "minimum", "damping": 0.5},
                     {"similarity": "distance", "preference": -0.01}, {"preference": None}):
        config = {**base, "upsample": {"max_size": 200, **upsample}}
        validate(config, schema)
        assert config["upsample"]["similarity"] in ("distance", "squared") and config["upsample"]["damping"] >= 0.5
    for bad in ({"similarity": "cosine"}, {"preference": "mean"}, {"damping": 1.0}, {"damping": 0.3}):
        with pytest.raises(WorkflowError):
            validate({**base, "upsample": {"max_size": 200, **bad}}, schema)


def test_table1_gives_the_papers_upsampled_size_beside_ours(tmp_path):
    import json

    from morphlib.stages.report import table1

    up = tmp_path / "up.json"
    up.write_text(json.dumps({"dataset": "sumner_horse_gallop", "vertices": 8431, "models": 49,
                              "models_after_interp": 189}))
    path = tmp_path / "path.json"
    path.write_text(json.dumps({"dataset": "sumner_horse_gallop", "finding_path_s": 0.5}))
    morph = tmp_path / "morph.json"
    morph.write_text(json.dumps({"dataset": "sumner_horse_gallop", "cholesky_s": 0.1, "iteration_s": 0.2}))
    row = table1(["sumner_horse_gallop"], [up], [path], [morph]).iloc[0]
    assert row["models_after_interp"] == 189 and row["paper_models_after_interp"] == 173
    assert row["ratio_models_after_interp"] == pytest.approx(189 / 173)

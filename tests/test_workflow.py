"""The Snakemake workflow: dry run of the default configuration and a small end-to-end run."""

import subprocess
import sys
from pathlib import Path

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


def tiny_workflow(tmp_path):
    """A working directory with a seven-model bent-cylinder dataset and a config that runs it."""
    from morphlib.synthetic import bent_cylinder_database

    vertices, faces = bent_cylinder_database()
    np.savez(tmp_path / "tiny.npz", vertices=vertices, faces=faces,
             names=np.array([f"bend{i}" for i in range(len(vertices))]))
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    config["datasets"] = ["tiny"]
    config["dataset_root"] = str(tmp_path)
    config["catalogue"]["tiny"] = {"path": "tiny.npz", "up": "y"}
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(config))
    return ["-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "--configfile", str(tmp_path / "config.yaml")]


@pytest.mark.slow
def test_database_stages_end_to_end(tmp_path):
    args = tiny_workflow(tmp_path)
    run_snakemake(*args, "--cores", "2", "results/distances/tiny.npz", "results/figures/rank_fit.tsv")
    with np.load(tmp_path / "results" / "distances" / "tiny.npz") as data:
        dbar = data["dbar"]
    assert dbar.shape == (7, 7) and np.allclose(dbar, dbar.T) and np.all(np.diag(dbar) == 0)
    assert (tmp_path / "results" / "figures" / "rank_fit.png").stat().st_size > 1000
    assert "tiny" in Path(tmp_path / "results" / "figures" / "rank_fit.tsv").read_text()
    for stage in ("build_database", "align_database", "distance_matrix"):
        assert (tmp_path / "logs" / stage / "tiny.log").is_file()
        assert (tmp_path / "benchmarks" / stage / "tiny.tsv").is_file()

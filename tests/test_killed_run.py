"""A workflow run survives being killed (issue 28): SIGKILL to Snakemake at a random job, and
separately to one job; ``make run`` then finishes on its own (stale lock removed, incomplete jobs
redone: Makefile and ``profiles/default``) and ``metrics.csv`` equals an uninterrupted run's byte
for byte. Several minutes: ``make test-slow`` (``MORPHLIB_SLOW=1``)."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.conftest import REPO
from tests.test_workflow import tiny_workflow

pytestmark = pytest.mark.skipif(os.environ.get("MORPHLIB_SLOW") != "1",
                                reason="slow: run `make test-slow` (MORPHLIB_SLOW=1)")


def make_run(workdir):
    start = time.monotonic()
    result = subprocess.run(["make", "-C", str(REPO), "run", f"VENV={sys.prefix}", f"WORKDIR={workdir}",
                             f"SNAKEMAKE_ARGS=-s {REPO / 'Snakefile'} --configfile {workdir / 'config.yaml'}"],
                            capture_output=True, text=True, timeout=1200)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return time.monotonic() - start


def jobs_started(workdir):
    logs = workdir / "logs"
    return sum(1 for p in logs.rglob("*") if p.is_file()) if logs.exists() else 0


def descendants(pid):
    out = subprocess.run(["ps", "-e", "-o", "pid=,ppid="], capture_output=True, text=True).stdout.split()
    pairs = list(zip(map(int, out[::2]), map(int, out[1::2])))
    found, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        kids = [p for p, q in pairs if q == parent]
        found += kids
        frontier += kids
    return found


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("uninterrupted")
    tiny_workflow(workdir)
    seconds = make_run(workdir)
    print(f"uninterrupted run: {seconds:.1f} s")
    return (workdir / "results" / "report" / "metrics.csv").read_bytes()


@pytest.mark.parametrize("victim", ["snakemake", "job"])
def test_killed_run_finishes_on_rerun_with_identical_metrics(victim, reference, tmp_path):
    tiny_workflow(tmp_path)
    rng = np.random.default_rng(int(time.time()))
    at = int(rng.integers(3, 40))
    proc = subprocess.Popen([sys.executable, "-m", "snakemake", "-s", str(REPO / "Snakefile"), "-d", str(tmp_path),
                             "--configfile", str(tmp_path / "config.yaml"), "--cores", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    while jobs_started(tmp_path) < at and proc.poll() is None:
        time.sleep(0.1)
    assert proc.poll() is None, "the run ended before the chosen job"
    if victim == "snakemake":
        os.kill(proc.pid, signal.SIGKILL)
    else:
        jobs = [p for p in descendants(proc.pid)]
        assert jobs, "no job running"
        os.kill(jobs[-1], signal.SIGKILL)
    proc.wait(timeout=600)
    assert (tmp_path / ".snakemake" / "locks").exists() or victim == "job"
    seconds = make_run(tmp_path)
    print(f"killed {victim} after {at} jobs; rerun {seconds:.1f} s")
    assert (tmp_path / "results" / "report" / "metrics.csv").read_bytes() == reference

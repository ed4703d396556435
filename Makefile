# Two-command quick start:  make run  (set up + default workflow),  make test  (set up + tests).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.morphlib-installed
CORES  ?= 2

.PHONY: run test setup dry-run lint bench slurm-check clean test-browser test-slow

# After a killed run Snakemake leaves a lock: it is removed (snakemake --unlock) only while this
# `make run` holds .snakemake/make-run.lock (flock: the kernel releases it whatever killed a run),
# so a second `make run` in the same folder is refused instead of unlocking a live one.
# WORKDIR and SNAKEMAKE_ARGS (e.g. --configfile) select another run (tests/test_killed_run.py).
WORKDIR ?= .
run: $(STAMP)
	@mkdir -p $(WORKDIR)/.snakemake
	flock --nonblock --conflict-exit-code 75 $(WORKDIR)/.snakemake/make-run.lock sh -c \
	  '$(BIN)/snakemake -d $(WORKDIR) $(SNAKEMAKE_ARGS) --unlock --cores 1 >/dev/null 2>&1; \
	   exec $(BIN)/snakemake -d $(WORKDIR) $(SNAKEMAKE_ARGS) --cores $(CORES)' \
	  || { s=$$?; [ $$s -eq 75 ] && echo "make run: another make run is using this folder"; exit $$s; }

# The slow fault tests: the workflow killed at a random job (SIGKILL to Snakemake, then to one job)
# and rerun, its metrics.csv compared byte for byte with an uninterrupted run's (several minutes).
test-slow: $(STAMP)
	MORPHLIB_SLOW=1 $(BIN)/python -m pytest tests/test_killed_run.py -v -rs

test: $(STAMP)
	$(BIN)/python -m pytest

# The viewer page in headless Chromium (Debian: apt-get install chromium); skips where it is absent.
test-browser: $(STAMP)
	MORPHLIB_BROWSER=1 $(BIN)/python -m pytest tests/browser -v -rs

setup: $(STAMP)

dry-run: $(STAMP)
	$(BIN)/snakemake -n --cores $(CORES)

lint: $(STAMP)
	$(BIN)/snakemake --lint

bench: $(STAMP)
	$(BIN)/snakemake --cores $(CORES) results/benchmarks/speed.csv

# Default workflow on a one-node SLURM (installs slurm-wlm, munge, mariadb; needs root and minutes),
# compared with a local run; LOCAL_METRICS=path/to/metrics.csv skips the local run.
slurm-check: $(STAMP)
	VENV=$(abspath $(VENV)) CORES=$(CORES) bash workflow/cluster/slurm_check.sh $(LOCAL_METRICS)

$(BIN)/python:
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "morphlib needs Python >= 3.11, found " + sys.version.split()[0])'
	@$(PYTHON) -m venv $(VENV) || { echo "make: '$(PYTHON) -m venv' failed; on Debian/Ubuntu install it with: apt-get install python3-venv"; rm -rf $(VENV); exit 1; }

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

clean:
	rm -rf results logs benchmarks .snakemake

# Conda environment for `snakemake --use-conda`; the default set-up (make run) uses .venv instead.
channels:
  - conda-forge
dependencies:
  - python>=3.11
  - pip
  - pip:
      - -e ../..

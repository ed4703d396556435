# Speed benchmark (not part of the default target): `snakemake --cores 2 results/benchmarks/speed.csv`.
# The code is in workflow/benchmarks/ (outside the morphlib package); the dataset is chosen by the
# config's `benchmark` entry (common.smk: BENCH_DATASET, BENCH_SELECTION).


rule benchmark_speed:
    input:
        database=f"results/database/{BENCH_DATASET}.npz",
        upsampled=f"results/upsampled/{BENCH_DATASET}/full.npz",
        spaces=f"results/shape_spaces/{BENCH_DATASET}/full.npz",
        experiments=f"results/experiments/{BENCH_DATASET}.json",
    output:
        speed=report("results/benchmarks/speed.csv", caption="../report/speed.rst", category="Benchmarks"),
        path_checks="results/benchmarks/path_checks.csv",
    params:
        dataset=BENCH_DATASET,
        selection=BENCH_SELECTION,
        quick=config["benchmark"]["quick"],
    log:
        "logs/benchmark_speed/all.log",
    benchmark:
        "benchmarks/benchmark_speed/all.tsv"
    threads: 2
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/benchmark_speed.py"

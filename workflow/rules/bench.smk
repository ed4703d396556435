# Speed benchmark (not part of the default target): `snakemake --cores 2 results/benchmarks/speed.csv`.


rule benchmark_speed:
    input:
        upsampled=f"results/upsampled/{BENCH_DATASET}/full.npz",
        spaces=f"results/shape_spaces/{BENCH_DATASET}/full.npz",
        experiments=f"results/experiments/{BENCH_DATASET}.json",
    output:
        speed=report("results/benchmarks/speed.csv", category="Benchmarks"),
        path_checks="results/benchmarks/path_checks.csv",
    params:
        dataset=BENCH_DATASET,
    log:
        "logs/benchmark_speed/all.log",
    benchmark:
        "benchmarks/benchmark_speed/all.tsv"
    threads: 2
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/benchmark_speed.py"

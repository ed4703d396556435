# Online stage, part 2 (Sec. 3.4): reference-guided ARAP interpolation, and the geometric baselines.


rule interpolate_morph:
    input:
        path="results/path/{dataset}/{experiment}.npz",
        aligned="results/aligned/{dataset}.npz",
    output:
        morph="results/morph/{dataset}/{experiment}/datadriven.npz",
        summary="results/morph/{dataset}/{experiment}/datadriven.json",
    params:
        frames=config["interpolation"]["frames"],
        interpolation=interpolation_params(),
        variant=config["path"]["variant"],
    log:
        "logs/interpolate_morph/{dataset}/{experiment}.log",
    benchmark:
        "benchmarks/interpolate_morph/{dataset}/{experiment}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/interpolate_morph.py"


# the baselines compared on every experiment, one job per experiment
rule morph_baselines:
    input:
        aligned="results/aligned/{dataset}.npz",
        experiments="results/experiments/{dataset}.json",
    output:
        morphs=expand("results/morph/{{dataset}}/{{experiment}}/{method}.npz", method=BASELINE_METHODS),
        summaries=expand("results/morph/{{dataset}}/{{experiment}}/{method}.json", method=BASELINE_METHODS),
    params:
        frames=config["interpolation"]["frames"],
        methods=BASELINE_METHODS,
    log:
        "logs/morph_baselines/{dataset}/{experiment}.log",
    benchmark:
        "benchmarks/morph_baselines/{dataset}/{experiment}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/morph_baselines.py"


# any other baseline (space-time, the peer libraries), one morph per job
rule morph_baseline:
    input:
        aligned="results/aligned/{dataset}.npz",
        experiments="results/experiments/{dataset}.json",
    output:
        morph="results/morph/{dataset}/{experiment}/{method}.npz",
        summary="results/morph/{dataset}/{experiment}/{method}.json",
    wildcard_constraints:
        method="|".join(m for m in ALL_BASELINES if m not in BASELINE_METHODS),
    params:
        frames=config["interpolation"]["frames"],
    log:
        "logs/morph_baseline/{dataset}/{experiment}/{method}.log",
    benchmark:
        "benchmarks/morph_baseline/{dataset}/{experiment}/{method}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/morph_baseline.py"

# Offline stage (Sec. 3.2): experiments, upsampling of small databases, local shape spaces.


rule resolve_experiments:
    input:
        aligned="results/aligned/{dataset}.npz",
        distances="results/distances/{dataset}.npz",
    output:
        "results/experiments/{dataset}.json",
    params:
        spec=lambda wildcards: spec(wildcards.dataset),
        evaluation=config["evaluation"],
        realism=config["realism"],
    log:
        "logs/resolve_experiments/{dataset}.log",
    benchmark:
        "benchmarks/resolve_experiments/{dataset}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/resolve_experiments.py"


# a fidelity variant (the full database less a few frames) copies the pair models of the clusters
# it shares with the full database's upsampling instead of interpolating them again
rule upsample_database:
    input:
        aligned="results/aligned/{dataset}.npz",
        experiments="results/experiments/{dataset}.json",
        prior=lambda wildcards: (f"results/upsampled/{wildcards.dataset}/full.npz"
                                 if wildcards.variant.startswith("fidelity-") else []),
    output:
        database="results/upsampled/{dataset}/{variant}.npz",
        summary="results/upsampled/{dataset}/{variant}.json",
    threads: config["upsample"]["threads"]
    params:
        max_size=lambda wildcards: upsample_max_size(wildcards.dataset, wildcards.variant),
        preference=config["upsample"].get("preference"),
        similarity=config["upsample"]["similarity"],
        damping=config["upsample"]["damping"],
        seed=config["seed"],
        interpolation=interpolation_params(),
    log:
        "logs/upsample_database/{dataset}/{variant}.log",
    benchmark:
        "benchmarks/upsample_database/{dataset}/{variant}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/upsample_database.py"


rule build_shape_spaces:
    input:
        database="results/database/{dataset}.npz",
        aligned="results/aligned/{dataset}.npz",
        upsampled="results/upsampled/{dataset}/{variant}.npz",
    output:
        spaces="results/shape_spaces/{dataset}/{variant}.npz",
        summary="results/shape_spaces/{dataset}/{variant}.json",
    params:
        preference=config["upsample"].get("preference"),
        similarity=config["upsample"]["similarity"],
        damping=config["upsample"]["damping"],
        seed=config["seed"],
        max_size=lambda wildcards: upsample_max_size(wildcards.dataset, wildcards.variant),
        interpolation=interpolation_params(),
        reference=config["align"]["reference"],
    log:
        "logs/build_shape_spaces/{dataset}/{variant}.log",
    benchmark:
        "benchmarks/build_shape_spaces/{dataset}/{variant}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/build_shape_spaces.py"

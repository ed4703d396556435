# Database stages: generation, reading and validation, rigid alignment, distances (Sec. 3.1).


rule generate_database:
    output:
        "results/generated/{character}.npz",
    params:
        seed=config["seed"],
        n_models=config["procedural"]["n_models"],
        n_heldout=config["procedural"]["n_heldout"],
    log:
        "logs/generate_database/{character}.log",
    benchmark:
        "benchmarks/generate_database/{character}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/generate_database.py"


rule build_database:
    input:
        dataset_source,
    output:
        "results/database/{dataset}.npz",
    log:
        "logs/build_database/{dataset}.log",
    benchmark:
        "benchmarks/build_database/{dataset}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/build_database.py"


rule align_database:
    input:
        "results/database/{dataset}.npz",
    output:
        "results/aligned/{dataset}.npz",
    params:
        reference=config["align"]["reference"],
    log:
        "logs/align_database/{dataset}.log",
    benchmark:
        "benchmarks/align_database/{dataset}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/align_database.py"


rule distance_matrix:
    input:
        "results/aligned/{dataset}.npz",
    output:
        "results/distances/{dataset}.npz",
    log:
        "logs/distance_matrix/{dataset}.log",
    benchmark:
        "benchmarks/distance_matrix/{dataset}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/distance_matrix.py"


rule plot_rank_fit:
    input:
        expand("results/distances/{dataset}.npz", dataset=DATASETS),
    output:
        figure=report(
            "results/figures/rank_fit.png",
            caption="../report/rank_fit.rst",
            category="Figure 1: distance rank fit",
        ),
        table="results/figures/rank_fit.tsv",
    params:
        datasets=DATASETS,
        fit_fraction=config["rank_fit"]["fit_fraction"],
    log:
        "logs/plot_rank_fit/all.log",
    benchmark:
        "benchmarks/plot_rank_fit/all.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/plot_rank_fit.py"


rule plot_database:
    input:
        "results/generated/{character}.npz",
    output:
        report(
            "results/figures/{character}_database.png",
            caption="../report/database_grid.rst",
            category="Database",
            labels={"figure": "database poses", "character": "{character}"},
        ),
    log:
        "logs/plot_database/{character}.log",
    benchmark:
        "benchmarks/plot_database/{character}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/plot_database.py"

# The visible plausibility protocol: in-between frames against held-out real poses, every path
# variant and geometric baseline, many pairs per dataset (morphlib.realism).


rule evaluate_realism:
    input:
        aligned="results/aligned/{dataset}.npz",
        experiments="results/experiments/{dataset}.json",
        spaces=lambda wildcards: f"results/shape_spaces/{wildcards.dataset}/{realism_variant(wildcards.dataset)}.npz",
    output:
        "results/realism/{dataset}/{realism_method}.csv",
    # the longest jobs of a run (minutes each on the real sequences): started as soon as their
    # inputs exist, so that they do not set the end of the run
    priority: 10
    params:
        frames=config["realism"]["frames"],
        interpolation=interpolation_params(),
        path_options=config["path"],
    log:
        "logs/evaluate_realism/{dataset}/{realism_method}.log",
    benchmark:
        "benchmarks/evaluate_realism/{dataset}/{realism_method}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/evaluate_realism.py"


rule summarise_realism:
    input:
        expand(
            "results/realism/{{dataset}}/{realism_method}.csv",
            realism_method=config["realism"]["variants"] + config["realism"]["baselines"],
        ),
    output:
        table=report("results/realism/{dataset}.csv", caption="../report/realism_table.rst", category="Realism"),
        summary="results/realism/{dataset}.json",
    log:
        "logs/summarise_realism/{dataset}.log",
    benchmark:
        "benchmarks/summarise_realism/{dataset}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/summarise_realism.py"


rule plot_realism:
    input:
        expand("results/realism/{dataset}.csv", dataset=REALISM_DATASETS),
    output:
        report("results/figures/realism.png", caption="../report/realism.rst", category="Realism"),
    log:
        "logs/plot_realism/all.log",
    benchmark:
        "benchmarks/plot_realism/all.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/plot_realism.py"

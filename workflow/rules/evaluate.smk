# Evaluation: metrics of every morph, comparison figures (Figures 4, 6-9), animations, Figures 2, 3, 5.


# one job per experiment for the methods compared on every experiment: the source, the pools and
# the end shapes' self-intersections are prepared once for all of its morphs
rule evaluate_experiment:
    input:
        morphs=expand("results/morph/{{dataset}}/{{experiment}}/{method}.npz", method=EVALUATED_METHODS),
        aligned="results/aligned/{dataset}.npz",
        upsampled=lambda wildcards: f"results/upsampled/{wildcards.dataset}/{experiment_variant(wildcards)}.npz",
        experiments="results/experiments/{dataset}.json",
    output:
        metrics=expand("results/metrics/{{dataset}}/{{experiment}}/{method}.json", method=EVALUATED_METHODS),
        frames=expand("results/metrics/{{dataset}}/{{experiment}}/{method}.frames.tsv", method=EVALUATED_METHODS),
    params:
        methods=EVALUATED_METHODS,
    log:
        "logs/evaluate_experiment/{dataset}/{experiment}.log",
    benchmark:
        "benchmarks/evaluate_experiment/{dataset}/{experiment}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/evaluate_experiment.py"


# any other method (the peer methods of the showcase experiments, or one asked for by its
# file), one morph per job
rule evaluate_morph:
    input:
        morph="results/morph/{dataset}/{experiment}/{method}.npz",
        aligned="results/aligned/{dataset}.npz",
        upsampled=lambda wildcards: f"results/upsampled/{wildcards.dataset}/{experiment_variant(wildcards)}.npz",
        experiments="results/experiments/{dataset}.json",
    output:
        metrics="results/metrics/{dataset}/{experiment}/{method}.json",
        frames="results/metrics/{dataset}/{experiment}/{method}.frames.tsv",
    wildcard_constraints:
        method="|".join(m for m in METHODS if m not in EVALUATED_METHODS),
    log:
        "logs/evaluate_morph/{dataset}/{experiment}/{method}.log",
    benchmark:
        "benchmarks/evaluate_morph/{dataset}/{experiment}/{method}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/evaluate_morph.py"


rule plot_comparison:
    input:
        morphs=experiment_morphs,
        frames=experiment_frame_metrics,
        experiments="results/experiments/{dataset}.json",
    output:
        figure=report(
            "results/figures/{dataset}/{experiment}/comparison.png",
            caption="../report/comparison.rst",
            category="Morph comparisons",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "experiment": "{experiment}", "figure": "methods"},
        ),
        gifs=report(
            expand(
                "results/figures/{{dataset}}/{{experiment}}/{method}.gif",
                method=config["evaluation"]["methods"],
            ),
            caption="../report/animations.rst",
            category="Morph animations",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "experiment": "{experiment}", "figure": "animations"},
        ),
        strip=report(
            "results/figures/{dataset}/{experiment}/strip.png",
            caption="../report/strip.rst",
            category="Morph strips",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "experiment": "{experiment}", "figure": "strip"},
        ),
    params:
        methods=experiment_methods,
        camera=camera_params,
    log:
        "logs/plot_comparison/{dataset}/{experiment}.log",
    benchmark:
        "benchmarks/plot_comparison/{dataset}/{experiment}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/plot_comparison.py"


rule plot_cluster:
    input:
        "results/upsampled/{dataset}/full.npz",
    output:
        report(
            "results/figures/{dataset}/cluster.png",
            caption="../report/cluster.rst",
            category="Figure 2: upsampling cluster",
            labels={"dataset": "{dataset}", "figure": "cluster"},
        ),
    params:
        camera=camera_params,
    log:
        "logs/plot_cluster/{dataset}.log",
    benchmark:
        "benchmarks/plot_cluster/{dataset}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/plot_cluster.py"


rule plot_path:
    input:
        path="results/path/{dataset}/{experiment}.npz",
        morph="results/morph/{dataset}/{experiment}/datadriven.json",
        aligned="results/aligned/{dataset}.npz",
    output:
        references=report(
            "results/figures/{dataset}/{experiment}/references.png",
            caption="../report/references.rst",
            category="Figure 3: reference models",
            labels={"dataset": "{dataset}", "experiment": "{experiment}", "figure": "references"},
        ),
        displacement=report(
            "results/figures/{dataset}/{experiment}/displacement.png",
            caption="../report/displacement.rst",
            category="Figure 5: convergence",
            labels={"dataset": "{dataset}", "experiment": "{experiment}", "figure": "displacement"},
        ),
    params:
        camera=camera_params,
    log:
        "logs/plot_path/{dataset}/{experiment}.log",
    benchmark:
        "benchmarks/plot_path/{dataset}/{experiment}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/plot_path.py"

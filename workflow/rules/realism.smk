# The visible plausibility protocol: in-between frames against held-out real poses, every path
# variant and geometric baseline, many pairs per dataset (morphlib.evaluation.realism).


# one job per dataset for the geometric baselines: each pair's Poisson frames are solved once,
# for Poisson and as the start of ARAP and space-time
if REALISM_BASELINES:

    rule evaluate_realism_baselines:
        input:
            aligned="results/aligned/{dataset}.npz",
            experiments="results/experiments/{dataset}.json",
        output:
            expand("results/realism/{{dataset}}/{method}.csv", method=REALISM_BASELINES),
        priority: 10
        params:
            methods=REALISM_BASELINES,
            frames=config["realism"]["frames"],
        log:
            "logs/evaluate_realism_baselines/{dataset}.log",
        benchmark:
            "benchmarks/evaluate_realism_baselines/{dataset}.tsv"
        conda:
            "../envs/morphlib.yaml"
        script:
            "../scripts/evaluate_realism_baselines.py"


# every path variant (and any peer baseline), one job each
rule evaluate_realism:
    input:
        aligned="results/aligned/{dataset}.npz",
        experiments="results/experiments/{dataset}.json",
        spaces=lambda wildcards: f"results/shape_spaces/{wildcards.dataset}/{realism_variant(wildcards.dataset)}.npz",
    output:
        "results/realism/{dataset}/{realism_method}.csv",
    wildcard_constraints:
        realism_method="|".join(m for m in config["realism"]["variants"] + config["realism"]["baselines"]
                                if m not in REALISM_BASELINES) or "none",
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


# ----------------------------------------------------------------- the protocols that see motion
wildcard_constraints:
    protocol="sparse|gap|cross",


rule evaluate_protocol:
    input:
        aligned="results/aligned/{dataset}.npz",
        other=lambda wildcards: [cross_recording(wildcards.dataset)]
        if wildcards.protocol == "cross" and cross_recording(wildcards.dataset)
        else [],
    output:
        "results/realism/{dataset}/protocol_{protocol}.csv",
    priority: 10
    params:
        spec=lambda wildcards: spec(wildcards.dataset),
        variants=config["realism"].get("protocol_variants", []),
        baselines=config["realism"]["baselines"],
        frames=config["realism"]["frames"],
        pairs=config["realism"].get("protocol_pairs", 21),
        per_class=config["realism"].get("protocol_per_class", 7),
        interpolation=interpolation_params(),
        path_options=config["path"],
    log:
        "logs/evaluate_protocol/{dataset}/{protocol}.log",
    benchmark:
        "benchmarks/evaluate_protocol/{dataset}/{protocol}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/evaluate_protocol.py"


rule summarise_protocols:
    input:
        dense=expand("results/realism/{dataset}.csv", dataset=REALISM_DATASETS),
        protocols=PROTOCOL_TABLES,
    output:
        table=report("results/realism/protocols.csv", caption="../report/protocols.rst", category="Realism"),
        markdown="results/report/protocols.md",
    params:
        default_variant=config["path"]["variant"],
    log:
        "logs/summarise_protocols/all.log",
    benchmark:
        "benchmarks/summarise_protocols/all.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/summarise_protocols.py"

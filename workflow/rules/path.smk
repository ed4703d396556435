# Online stage, part 1 (Sec. 3.3): shortest path of reference models through local shape spaces.


rule find_path:
    input:
        aligned="results/aligned/{dataset}.npz",
        spaces=lambda wildcards: f"results/shape_spaces/{wildcards.dataset}/{experiment_variant(wildcards)}.npz",
        experiments="results/experiments/{dataset}.json",
    output:
        path="results/path/{dataset}/{experiment}.npz",
        summary="results/path/{dataset}/{experiment}.json",
    params:
        path_options=config["path"],
        frames=config["interpolation"]["frames"],
    log:
        "logs/find_path/{dataset}/{experiment}.log",
    benchmark:
        "benchmarks/find_path/{dataset}/{experiment}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/find_path.py"

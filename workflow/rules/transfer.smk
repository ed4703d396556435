# Inputs outside the database (Sec. 3.5): remeshing, Eq. 8 fit, deformation transfer, morph.


rule remesh_to_template:
    input:
        aligned=lambda wildcards: f"results/aligned/{TRANSFER[wildcards.name]['database']}.npz",
        poses=lambda wildcards: dataset_file(TRANSFER[wildcards.name]["input"]),
    output:
        remeshed="results/transfer/{name}/remeshed.npz",
        summary="results/transfer/{name}/remeshed.json",
    params:
        spec=lambda wildcards: TRANSFER[wildcards.name],
    log:
        "logs/remesh_to_template/{name}.log",
    benchmark:
        "benchmarks/remesh_to_template/{name}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/remesh_to_template.py"


rule fit_closest_model:
    input:
        aligned=lambda wildcards: f"results/aligned/{TRANSFER[wildcards.name]['database']}.npz",
        remeshed="results/transfer/{name}/remeshed.npz",
    output:
        fitted="results/transfer/{name}/fitted.npz",
        summary="results/transfer/{name}/fitted.json",
    params:
        lam=config["transfer"]["lambda"],
    log:
        "logs/fit_closest_model/{name}.log",
    benchmark:
        "benchmarks/fit_closest_model/{name}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/fit_closest_model.py"


rule transfer_references:
    input:
        spaces=lambda wildcards: f"results/shape_spaces/{TRANSFER[wildcards.name]['database']}/full.npz",
        remeshed="results/transfer/{name}/remeshed.npz",
        fitted="results/transfer/{name}/fitted.npz",
    output:
        references="results/transfer/{name}/references.npz",
        summary="results/transfer/{name}/references.json",
    params:
        path_options=config["path"],
    log:
        "logs/transfer_references/{name}.log",
    benchmark:
        "benchmarks/transfer_references/{name}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/transfer_references.py"


rule morph_foreign:
    input:
        references="results/transfer/{name}/references.npz",
    output:
        morph="results/transfer/{name}/{method}.npz",
        summary="results/transfer/{name}/{method}.json",
    params:
        frames=config["interpolation"]["frames"],
        interpolation=interpolation_params(),
        variant=config["path"]["variant"],
    log:
        "logs/morph_foreign/{name}/{method}.log",
    benchmark:
        "benchmarks/morph_foreign/{name}/{method}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/morph_foreign.py"


rule plot_transfer:
    input:
        references="results/transfer/{name}/references.npz",
        morphs=expand("results/transfer/{{name}}/{method}.npz", method=config["transfer"]["methods"]),
    output:
        figure=report(
            "results/figures/transfer/{name}/comparison.png",
            caption="../report/transfer.rst",
            category="Figures 9-10: inputs outside the database",
            labels={"experiment": "{name}", "figure": "transfer"},
        ),
        gifs=report(
            expand("results/figures/transfer/{{name}}/{method}.gif", method=config["transfer"]["methods"]),
            caption="../report/transfer_animations.rst",
            category="Figures 9-10: inputs outside the database",
            labels={"experiment": "{name}", "figure": "animations"},
        ),
    params:
        methods=config["transfer"]["methods"],
        title=lambda wildcards: f"{wildcards.name}: references in the {TRANSFER[wildcards.name]['database']} "
        "database (first row), transferred morph and baselines",
        camera=lambda wildcards: camera_of(TRANSFER[wildcards.name]["database"]),
    log:
        "logs/plot_transfer/{name}.log",
    benchmark:
        "benchmarks/plot_transfer/{name}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/plot_transfer.py"

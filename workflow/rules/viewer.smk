# Interactive viewer pages (one self-contained HTML page per experiment) and animated glTF exports.


rule render_viewer:
    input:
        morphs=experiment_morphs,
        frames=experiment_frame_metrics,
        experiments="results/experiments/{dataset}.json",
    output:
        page=report(
            "results/viewer/{dataset}/{experiment}.html",
            caption="../report/viewer.rst",
            category="Interactive viewer",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "experiment": "{experiment}", "figure": "viewer"},
        ),
    params:
        methods=experiment_methods,
        camera=camera_params,
    log:
        "logs/render_viewer/{dataset}/{experiment}.log",
    benchmark:
        "benchmarks/render_viewer/{dataset}/{experiment}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/render_viewer.py"


rule export_glb:
    input:
        morph="results/morph/{dataset}/{experiment}/{method}.npz",
    output:
        glb="results/morph/{dataset}/{experiment}/{method}.glb",
    log:
        "logs/export_glb/{dataset}/{experiment}/{method}.log",
    benchmark:
        "benchmarks/export_glb/{dataset}/{experiment}/{method}.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/export_glb.py"

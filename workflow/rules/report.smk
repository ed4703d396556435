# The comparative report: Table 1, metric tables, figures and a plain-words index.


rule make_report:
    input:
        upsampled=expand("results/upsampled/{dataset}/full.json", dataset=DATASETS),
        paths=[f"results/path/{d}/{e}.json" for d in DATASETS for e in showcase_of(d)],
        morphs=[f"results/morph/{d}/{e}/datadriven.json" for d in DATASETS for e in showcase_of(d)]
        if "datadriven" in config["evaluation"]["methods"]
        else [],
        metrics=metric_files(),
        figures=figure_files(),
        viewers=viewer_files(),
        glbs=glb_files(),
        transfer=[f for name in TRANSFER for f in transfer_files(name)],
        realism=expand("results/realism/{dataset}.csv", dataset=REALISM_DATASETS),
        protocols=["results/report/protocols.md"] if PROTOCOL_TABLES else [],
        transfer_metrics=[
            f"results/transfer/{name}/{method}.json" for name in TRANSFER for method in config["transfer"]["methods"]
        ],
    output:
        index=report("results/report/index.md", caption="../report/report_index.rst", category="Report"),
        table1=report("results/report/table1.csv", caption="../report/table1.rst", category="Report"),
        table1_md="results/report/table1.md",
        metrics=report("results/report/metrics.csv", caption="../report/metrics.rst", category="Report"),
        metrics_md="results/report/metrics.md",
    params:
        datasets=DATASETS,
        default_variant=config["path"]["variant"],
    log:
        "logs/make_report/all.log",
    benchmark:
        "benchmarks/make_report/all.tsv"
    conda:
        "../envs/morphlib.yaml"
    script:
        "../scripts/make_report.py"

from pathlib import Path

from morphlib.stages.common import logged
from morphlib.stages.report import make_report

with logged(snakemake):
    make_report(Path(snakemake.output.index).parent, snakemake.params.datasets, snakemake.input.databases,
                snakemake.input.upsampled, snakemake.params.paths, snakemake.params.morphs,
                snakemake.input.metrics, snakemake.params.metric_datasets, snakemake.input.figures,
                transfer=snakemake.params.transfer, transfer_metrics=snakemake.input.transfer_metrics)

from pathlib import Path

from morphlib.stages.common import logged
from morphlib.stages.report import make_report

with logged(snakemake):
    make_report(Path(snakemake.output.index).parent, snakemake.params.datasets, snakemake.input.upsampled,
                snakemake.input.paths, snakemake.input.morphs, snakemake.input.metrics, snakemake.input.figures,
                transfer=snakemake.input.transfer, transfer_metrics=snakemake.input.transfer_metrics,
                realism=snakemake.input.realism, default_variant=snakemake.params.default_variant,
                viewers=snakemake.input.viewers, glbs=snakemake.input.glbs,
                protocols=snakemake.input.protocols[0] if snakemake.input.protocols else None)

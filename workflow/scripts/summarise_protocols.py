from morphlib.stages.common import logged
from morphlib.stages.realism import summarise_protocols

with logged(snakemake):
    summarise_protocols(snakemake.input.dense, snakemake.input.protocols, snakemake.output.table,
                        snakemake.output.markdown, snakemake.params.default_variant)

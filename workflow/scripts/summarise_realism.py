from morphlib.stages.common import logged
from morphlib.stages.realism import summarise_realism

with logged(snakemake):
    summarise_realism(snakemake.input, snakemake.wildcards.dataset, snakemake.output.table, snakemake.output.summary)

from morphlib.stages.common import logged
from morphlib.stages.morph import upsample_database

with logged(snakemake):
    upsample_database(snakemake.input.aligned, snakemake.input.experiments, snakemake.wildcards.dataset,
                      snakemake.wildcards.variant, snakemake.output.database, snakemake.output.summary,
                      workers=snakemake.threads, prior=snakemake.input.prior or None, **snakemake.params)

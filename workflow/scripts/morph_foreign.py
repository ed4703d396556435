from morphlib.stages.common import logged
from morphlib.stages.transfer import morph_foreign

with logged(snakemake):
    morph_foreign(snakemake.input.references, snakemake.wildcards.name, snakemake.wildcards.method,
                  snakemake.output.morph, snakemake.output.summary, n_frames=snakemake.params.frames,
                  interpolation=snakemake.params.interpolation, variant=snakemake.params.variant)

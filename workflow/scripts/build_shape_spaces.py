from morphlib.stages.common import logged
from morphlib.stages.morph import build_shape_spaces

with logged(snakemake):
    build_shape_spaces(snakemake.input.database, snakemake.input.aligned, snakemake.input.upsampled,
                       snakemake.wildcards.dataset, snakemake.wildcards.variant, snakemake.output.spaces,
                       snakemake.output.summary, **snakemake.params)

from morphlib.stages.common import logged
from morphlib.stages.morph import build_shape_spaces

with logged(snakemake):
    build_shape_spaces(snakemake.input[0], snakemake.output.spaces, snakemake.output.summary, **snakemake.params)

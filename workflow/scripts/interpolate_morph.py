from morphlib.stages.common import logged
from morphlib.stages.morph import interpolate_morph

with logged(snakemake):
    interpolate_morph(snakemake.input.path, snakemake.input.aligned, snakemake.wildcards.dataset,
                      snakemake.wildcards.experiment, snakemake.output.morph, snakemake.output.summary,
                      n_frames=snakemake.params.frames, interpolation=snakemake.params.interpolation,
                      variant=snakemake.params.variant)

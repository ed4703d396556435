from morphlib.stages.common import logged
from morphlib.stages.morph import find_path

with logged(snakemake):
    find_path(snakemake.input.aligned, snakemake.input.spaces,
              snakemake.input.experiments, snakemake.wildcards.dataset, snakemake.wildcards.experiment,
              snakemake.output.path, snakemake.output.summary, path_options=snakemake.params.path_options,
              n_frames=snakemake.params.frames)

from morphlib.stages.common import logged
from morphlib.stages.realism import evaluate_realism

with logged(snakemake):
    evaluate_realism(snakemake.input.aligned, snakemake.input.experiments, snakemake.input.spaces, snakemake.wildcards.dataset, snakemake.wildcards.realism_method,
                     snakemake.output[0], n_frames=snakemake.params.frames,
                     interpolation=snakemake.params.interpolation, path_options=snakemake.params.path_options)

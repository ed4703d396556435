from morphlib.stages.common import logged
from morphlib.stages.realism import evaluate_realism_methods

with logged(snakemake):
    evaluate_realism_methods(snakemake.input.aligned, snakemake.input.experiments, None, snakemake.wildcards.dataset,
                             snakemake.params.methods, snakemake.output, n_frames=snakemake.params.frames)

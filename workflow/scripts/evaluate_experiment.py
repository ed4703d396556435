from morphlib.stages.common import logged
from morphlib.stages.evaluate import evaluate_morphs

with logged(snakemake):
    evaluate_morphs(snakemake.input.morphs, snakemake.params.methods, snakemake.input.aligned,
                    snakemake.input.upsampled, snakemake.input.experiments, snakemake.wildcards.dataset,
                    snakemake.wildcards.experiment, snakemake.output.metrics, snakemake.output.frames)

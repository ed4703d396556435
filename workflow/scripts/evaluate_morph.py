from morphlib.stages.common import logged
from morphlib.stages.evaluate import evaluate_morph

with logged(snakemake):
    evaluate_morph(snakemake.input.morph, snakemake.input.aligned, snakemake.input.upsampled,
                   snakemake.input.experiments, snakemake.wildcards.dataset, snakemake.wildcards.experiment,
                   snakemake.wildcards.method,
                   snakemake.output.metrics, snakemake.output.frames)

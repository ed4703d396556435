from morphlib.stages.common import logged
from morphlib.stages.morph import morph_baseline

with logged(snakemake):
    morph_baseline(snakemake.input.aligned, snakemake.input.experiments, snakemake.wildcards.dataset,
                   snakemake.wildcards.experiment, snakemake.wildcards.method, snakemake.output.morph,
                   snakemake.output.summary, n_frames=snakemake.params.frames)

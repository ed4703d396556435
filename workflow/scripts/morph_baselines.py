from morphlib.stages.common import logged
from morphlib.stages.morph import morph_baselines

with logged(snakemake):
    morph_baselines(snakemake.input.aligned, snakemake.input.experiments, snakemake.wildcards.dataset,
                    snakemake.wildcards.experiment, snakemake.params.methods, snakemake.output.morphs,
                    snakemake.output.summaries, n_frames=snakemake.params.frames)

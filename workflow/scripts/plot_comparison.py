from morphlib.stages.common import logged
from morphlib.stages.evaluate import plot_experiment

with logged(snakemake):
    plot_experiment(snakemake.input.morphs, snakemake.params.methods, snakemake.input.experiments,
                    snakemake.wildcards.experiment, snakemake.output.figure, snakemake.output.gifs,
                    snakemake.output.strip, frame_tables=snakemake.input.frames, **snakemake.params.camera)

from morphlib.stages.common import logged
from morphlib.stages.transfer import plot_transfer

with logged(snakemake):
    plot_transfer(snakemake.input.references, snakemake.input.morphs, snakemake.params.methods,
                  snakemake.output.figure, snakemake.output.gifs, snakemake.params.title, **snakemake.params.camera)

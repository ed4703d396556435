from morphlib.stages.common import logged
from morphlib.stages.realism import plot_realism

with logged(snakemake):
    plot_realism(snakemake.input, snakemake.output[0])

from morphlib.stages.common import logged
from morphlib.stages.evaluate import plot_upsampling_cluster

with logged(snakemake):
    plot_upsampling_cluster(snakemake.input[0], snakemake.output[0], **snakemake.params.camera)

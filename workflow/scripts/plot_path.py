from morphlib.stages.common import logged
from morphlib.stages.evaluate import plot_path_figures

with logged(snakemake):
    plot_path_figures(snakemake.input.path, snakemake.input.morph, snakemake.input.aligned,
                      snakemake.wildcards.experiment, snakemake.output.references, snakemake.output.displacement,
                      **snakemake.params.camera)

from morphlib.stages.common import logged
from morphlib.stages.viewer import render_viewer

with logged(snakemake):
    render_viewer(snakemake.input.morphs, snakemake.params.methods, snakemake.input.frames,
                  snakemake.input.experiments, snakemake.wildcards.dataset, snakemake.wildcards.experiment,
                  snakemake.output.page, **snakemake.params.camera)

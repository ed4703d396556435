from morphlib.stages.common import logged
from morphlib.stages.transfer import remesh_inputs

with logged(snakemake):
    remesh_inputs(snakemake.input.aligned, snakemake.input.poses, snakemake.wildcards.name, snakemake.params.spec,
                  snakemake.output.remeshed, snakemake.output.summary)

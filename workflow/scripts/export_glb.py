from morphlib.stages.common import logged
from morphlib.stages.viewer import export_glb

with logged(snakemake):
    export_glb(snakemake.input.morph, snakemake.output.glb)

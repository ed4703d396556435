from morphlib.stages.common import logged
from morphlib.stages.morph import resolve_experiments

with logged(snakemake):
    resolve_experiments(snakemake.input.aligned, snakemake.input.distances, snakemake.output[0],
                        snakemake.params.spec, snakemake.params.evaluation, realism=snakemake.params.realism)

from morphlib.stages.common import logged
from morphlib.stages.transfer import fit_closest_models

with logged(snakemake):
    fit_closest_models(snakemake.input.aligned, snakemake.input.remeshed, snakemake.wildcards.name,
                       snakemake.output.fitted, snakemake.output.summary, lam=snakemake.params.lam)

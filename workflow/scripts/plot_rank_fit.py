from morphlib.stages.common import logged
from morphlib.stages.database import plot_rank_fit

with logged(snakemake):
    plot_rank_fit(snakemake.input, snakemake.params.datasets, snakemake.output.figure,
                  snakemake.output.table, fit_fraction=snakemake.params.fit_fraction)

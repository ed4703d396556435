from morphlib.stages.common import logged
from morphlib.stages.database import plot_database

with logged(snakemake):
    plot_database(snakemake.input[0], snakemake.output[0])

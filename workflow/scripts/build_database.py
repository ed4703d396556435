from morphlib.stages.common import logged
from morphlib.stages.database import build_database

with logged(snakemake):
    build_database(snakemake.input[0], snakemake.output[0])

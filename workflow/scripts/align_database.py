from morphlib.stages.common import logged
from morphlib.stages.database import align_database

with logged(snakemake):
    align_database(snakemake.input[0], snakemake.output[0], reference=snakemake.params.reference)

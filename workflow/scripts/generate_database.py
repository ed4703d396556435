from morphlib.stages.common import logged
from morphlib.stages.database import generate_database

with logged(snakemake):
    generate_database(snakemake.output[0], character=snakemake.wildcards.character, **snakemake.params)

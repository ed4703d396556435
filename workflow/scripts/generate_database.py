from morphlib.pipeline import generate_database, logged

with logged(snakemake):
    generate_database(snakemake.output[0], character=snakemake.wildcards.character, **snakemake.params)

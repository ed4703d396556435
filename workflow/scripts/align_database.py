from morphlib.pipeline import align_database, logged

with logged(snakemake):
    align_database(snakemake.input[0], snakemake.output[0], reference=snakemake.params.reference)

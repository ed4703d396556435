from morphlib.pipeline import build_database, logged

with logged(snakemake):
    build_database(snakemake.input[0], snakemake.output[0])

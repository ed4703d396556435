from morphlib.pipeline import distance_matrix, logged

with logged(snakemake):
    distance_matrix(snakemake.input[0], snakemake.output[0])

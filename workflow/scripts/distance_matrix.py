from morphlib.stages.common import logged
from morphlib.stages.database import distance_matrix

with logged(snakemake):
    distance_matrix(snakemake.input[0], snakemake.output[0])

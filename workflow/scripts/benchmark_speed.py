from morphlib.stages.bench import benchmark_speed
from morphlib.stages.common import logged

with logged(snakemake):
    benchmark_speed(snakemake.output.speed, snakemake.output.path_checks, snakemake.input.upsampled,
                    snakemake.input.spaces, snakemake.input.experiments, snakemake.params.dataset)

import sys
from pathlib import Path

# the benchmark code lives outside the morphlib package, in workflow/benchmarks/
sys.path.insert(0, str(Path(snakemake.scriptdir).parent / "benchmarks"))

from morphlib.stages.common import logged  # noqa: E402
from speed_stage import benchmark_speed  # noqa: E402

with logged(snakemake):
    benchmark_speed(snakemake.output.speed, snakemake.output.path_checks, snakemake.input.database,
                    snakemake.input.upsampled, snakemake.input.spaces, snakemake.input.experiments,
                    snakemake.params.dataset, quick=snakemake.params.quick,
                    selection=snakemake.params.selection)

# morphlib experiment suite: data-driven shape morphing (Gao, Lai, Huang, Hu, Eurographics 2013).
#
#   snakemake --cores 2                                   default run (procedural database)
#   snakemake --cores 2 --configfile config/paper.yaml    paper reproduction on ../shared/datasets
#   snakemake -n                                          dry run
from snakemake.utils import min_version, validate

min_version("8.0")


configfile: "config/config.yaml"


from morphlib.config import coerce_numbers

coerce_numbers(config)  # nested --config values arrive as text
validate(config, "workflow/schemas/config.schema.yaml")


include: "workflow/rules/common.smk"
include: "workflow/rules/database.smk"
include: "workflow/rules/shape_space.smk"
include: "workflow/rules/path.smk"
include: "workflow/rules/interpolate.smk"
include: "workflow/rules/evaluate.smk"
include: "workflow/rules/realism.smk"
include: "workflow/rules/transfer.smk"
include: "workflow/rules/report.smk"
include: "workflow/rules/viewer.smk"
include: "workflow/rules/bench.smk"


rule all:
    input:
        all_outputs(),
    default_target: True

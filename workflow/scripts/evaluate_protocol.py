from morphlib.stages.common import logged
from morphlib.stages.realism import evaluate_protocol

with logged(snakemake):
    evaluate_protocol(snakemake.input.aligned, snakemake.wildcards.dataset, snakemake.params.spec,
                      snakemake.wildcards.protocol, snakemake.output[0], snakemake.params.variants,
                      snakemake.params.baselines, other=snakemake.input.other[0] if snakemake.input.other else None,
                      n_frames=snakemake.params.frames, count=snakemake.params.pairs,
                      per_class=snakemake.params.per_class, interpolation=snakemake.params.interpolation,
                      path_options=snakemake.params.path_options)

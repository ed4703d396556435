from morphlib.stages.common import logged
from morphlib.stages.transfer import transfer_references

with logged(snakemake):
    transfer_references(snakemake.input.spaces, snakemake.input.remeshed,
                        snakemake.input.fitted, snakemake.wildcards.name, snakemake.output.references,
                        snakemake.output.summary, path_options=snakemake.params.path_options)

# Quick speed benchmark (a few minutes on 2 cores; benchmark entry of config/config.yaml):
#   snakemake --cores 2 results/benchmarks/speed.csv --configfile config/bench_quick.yaml
# Only the keys below differ from config/config.yaml (Snakemake merges the two).
benchmark:
  datasets: [default]
  quick: true

# Default command-line options of every run of this workflow (Snakemake loads this workflow profile
# by itself). With hundreds of small jobs on a few cores, the ILP job selector costs the main process
# a fifth of a core; the greedy selector decides in microseconds and is as good on a few cores.
scheduler: greedy
# A killed run leaves jobs that started and did not finish; redo them instead of stopping on them
# (Snakemake's --rerun-incomplete). `make run` also removes the stale lock (--unlock) when no other
# `make run` holds this folder.
rerun-incomplete: true

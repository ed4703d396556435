# Paper reproduction: the real datasets of ../shared/datasets beside the default database.
#   snakemake --cores 2 --configfile config/paper.yaml
# Only the keys below differ from config/config.yaml (Snakemake merges the two). Datasets that are
# missing are reported and skipped.
datasets:
  - default
  - sumner_horse_gallop
  - vlasic_samba
  - scape_convmesh_2161
  - sumner_cat_poses
  - cragl_pjump

# Sec. 3.2-3.4 as published for every morph, Table 1 and the figures; the realism protocol still
# shows every variant side by side.
path:
  variant: paper
  solver: fast
  max_iterations: 50
  tol: 1.0e-9

# Peer library (morphomatics 4.x geodesics in differential and fundamental coordinates), compared
# beside the others on the showcase experiments when the extra is installed (pip install
# 'morphlib[peers]'); skipped otherwise. In the realism protocol it is opt-in, being ~170 more
# morphs at 10-80 s each:
#   --config 'realism={optional_baselines: [morphomatics-dcm, morphomatics-fcm]}'
evaluation:
  optional_methods: [morphomatics-dcm, morphomatics-fcm]

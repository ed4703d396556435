# Paper reproduction: the real datasets of ../shared/datasets beside the default database.
#   snakemake --cores 2 --configfile config/paper.yaml
# The keys below differ from config/config.yaml or are stated for Table 1 (Snakemake merges the two). Datasets that are
# missing are reported and skipped.
datasets:
  - default
  - sumner_horse_gallop
  - vlasic_samba
  - scape_convmesh_2161
  - sumner_cat_poses
  - cragl_pjump

# Affinity Propagation of Sec. 3.2 ("default parameter settings"): the settings whose upsampled
# databases come closest to Table 1 (horse 49 -> 189 models, paper 173; SCAPE 71 -> 272, paper 225;
# docs/PERFORMANCE.md). The same as config/config.yaml's, stated here because Table 1 depends on them.
upsample:
  similarity: distance
  preference: median
  damping: 0.9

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

# The motion-aware realism protocols with 21 pairs each and the variants without upsampling (the
# paper variant's upsampling would run once per pair of the gap and cross protocols).
realism:
  protocol_pairs: 21
  protocol_per_class: 7
  protocol_variants: [follow, chain, discrete, neighbourhood]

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

# morphlib workflow configuration. Validated against workflow/schemas/config.schema.yaml.

# Datasets to run. "default" is the embedded procedural database (generated, works anywhere).
# Real datasets are read at run time from `dataset_root` (never copied into the repository);
# those that are missing are reported and skipped. Example:
#   snakemake --cores 2 --config 'datasets=[default,sumner_horse_gallop]'
datasets: [default]

# Folder holding the third-party datasets (<name>/<name>.npz), relative to the repository root.
dataset_root: ../shared/datasets

# Seed for every random choice (procedural generation, clustering).
seed: 0

# Size of the embedded procedural database.
procedural:
  n_models: 80      # posed models in the database
  n_heldout: 200    # other plausible poses kept out of the database (ground truth for evaluation)

# Rigid alignment of every model to one reference model (Sec. 3.1).
align:
  reference: 0

# Figure 1: quadratic fit a·d̄² of the rank function on the lower `fit_fraction` of ranks.
rank_fit:
  fit_fraction: 0.5

# Catalogue of known datasets. `path` is relative to dataset_root; `procedural` names a character
# of the embedded generator instead. `up` is the up axis for figures.
catalogue:
  default:
    procedural: default
    up: "y"
  sumner_horse_gallop:
    path: sumner_horse_gallop/sumner_horse_gallop.npz
    up: "y"
  sumner_horse_poses:
    path: sumner_horse_poses/sumner_horse_poses.npz
    up: "y"
  vlasic_samba:
    path: vlasic_samba/vlasic_samba.npz
    up: "y"
  scape_convmesh_2161:
    path: scape_convmesh_2161/scape_convmesh_2161.npz
    up: "y"
  sumner_cat_poses:
    path: sumner_cat_poses/sumner_cat_poses.npz
    up: "y"
  sumner_lion_poses:
    path: sumner_lion_poses/sumner_lion_poses.npz
    up: "y"

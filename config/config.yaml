# morphlib workflow configuration. Validated against workflow/schemas/config.schema.yaml.
# The values of the method below equal the library's defaults, defined once in
# morphlib/defaults.py (the CLI and the Python API use those): change them here for a run.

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
  reference: 0            # defaults.ALIGN_REFERENCE

# Figure 1: quadratic fit a·d̄² of the rank function on the lower `fit_fraction` of ranks.
rank_fit:
  fit_fraction: 0.5

# Upsampling (Sec. 3.2 step 1): databases with fewer than `max_size` models are clustered with
# Affinity Propagation and one model is ARAP-interpolated half-way between every pair inside each
# cluster; the local shape spaces (step 2) cluster the upsampled database with the same settings.
# Only the `paper` path variant uses them. Similarity of two models: -d̄ (distance) or -d̄²
# (squared) of Eq. 1; preference: median or minimum of the similarities, or a number. -d̄ with the
# median comes closest to Table 1's upsampled sizes (docs/PERFORMANCE.md).
upsample:
  max_size: 200           # defaults.UPSAMPLE_MAX_SIZE
  similarity: distance    # defaults.AP_SIMILARITY
  preference: median      # defaults.AP_PREFERENCE
  damping: 0.9            # defaults.AP_DAMPING
  # processes of one upsampling job (the same result for any number). With 1, the upsampling of
  # the database variants runs beside the other jobs: the paper run took 16.6 min, against 18.9 min
  # with every core in each job, on 2 cores. Raise it for a run of one database on many cores.
  threads: 1

# Path optimisation (Sec. 3.3). solver: "fast" (exact active-set QP on Gram matrices) or "cvxpy"
# (the paper's CVX formulation, slow, kept as the reference).
path:
  # paper: Sec. 3.2-3.4 as published (upsampled database, Affinity Propagation spaces, Gaussian
  # weights, uniform t_k); discrete: the original models only; neighbourhood: small spaces of
  # mutually near originals, blends made rigid; chain: the original models with edges costing d̄⁴,
  # so the path walks through near real poses; follow (the default): chain's route where the
  # database covers the motion (data at both ends and along the geometric morph), else the
  # geometric ARAP morph pulled to the real poses right next to it (morphlib.online.follow,
  # docs/REALISM.md). The last four use C² B-spline weights, iterated to a tolerance. See
  # morphlib.pipeline.PATH_VARIANTS and the README.
  variant: follow         # defaults.PATH_VARIANT
  solver: fast            # defaults.PATH_SOLVER
  max_iterations: 50      # defaults.PATH_MAX_ITERATIONS
  tol: 1.0e-9             # defaults.PATH_TOL

# Reference-guided interpolation (Sec. 3.4).
interpolation:
  frames: 22              # frames in all, source and target included (20 in-between); defaults.N_FRAMES
  eps: 6.0                # Gaussian weight width, omega_k(t) ~ exp(-eps |t - t_k|^2); defaults.EPS
  gamma: 0.001            # per-vertex closeness to the references (Eq. 5); defaults.GAMMA
  # The path variant sets the rest (pipeline.PATH_VARIANTS): weights (gaussian, the paper's, or
  # bspline, C²), time_spacing (uniform t_k, the paper's, or by distance), start (linear, blend,
  # previous), iterations and tol (with relative_tol: in bounding-box diagonals). Give any of
  # them here to override, e.g.  iterations: 3

# The visible plausibility protocol (rule evaluate_realism, report realism.md) on every dataset whose
# `protocols` list realism: even sequence frames form the database, odd ones are held out
# (procedural: its own held-out set); `pairs_per_class` pairs at each of short, medium and long
# distance; every path variant beside the geometric baselines and, on sequences, the captured
# motion itself (`captured`: how rough and how volume-true real motion is at the same frame times).
realism:
  pairs_per_class: 7
  frames: 9
  variants: [paper, discrete, neighbourhood, chain, follow]
  baselines: [linear, poisson, arap, spacetime, captured]
  # the protocols that see motion (rule evaluate_protocol, report protocols.md): sparse (every 4th
  # frame in the database), gap (the real motion between the ends and 2 frames around it removed:
  # the morph against the real frames and their timing), cross (the database is another recording
  # of the character: the catalogue entry's realism.cross; the procedural database: the pair's whole
  # action held out). The paper run (config/paper.yaml) takes 21 pairs and every variant.
  protocols: [sparse, gap, cross]
  protocol_pairs: 8
  protocol_per_class: 3
  protocol_variants: [follow, chain]

# Evaluation: methods compared on every experiment, and the two protocols on sequence data.
evaluation:
  methods: [datadriven, arap, poisson, linear]
  plausibility:
    pairs: 5              # far-apart source/target pairs per dataset
    keep_every: 2         # sequences: keep every 2nd frame in the database, hold out the others
  fidelity:
    pairs: 3              # (a, a + gap) pairs per dataset, frames between them removed
    gap: 6

# Inputs outside the database (Sec. 3.5): a source and a target pose of another character (own
# connectivity) are remeshed to the guiding database's connectivity (landmark-guided non-rigid
# registration), fitted by Eq. 8 (closeness weight `lambda`, paper: 0.2-1, measured relative to the
# mesh's edge length and size so that the fit keeps the database model's proportions) and morphed with the
# database's references transferred onto them. An experiment runs when its `database` is among
# `datasets` and its `input` (a catalogue dataset or procedural:CHARACTER) is available. Poses are
# an index, a name, or EXPERIMENT:source|target of the experiments stored with the input.
transfer:
  lambda: 0.5             # defaults.FIT_LAMBDA
  methods: [datadriven, arap, poisson, linear]
  experiments:
    stocky_arms_overhead:
      database: default
      input: procedural:stocky
      source: "arms_down_to_overhead:source"
      target: "arms_down_to_overhead:target"
      landmarks: procedural
    lion_to_cat:
      database: sumner_cat_poses
      input: sumner_lion_poses
      source: 0
      target: 5
      landmarks: config/landmarks/lion_to_cat.json

# Speed benchmark (`make bench`, rule benchmark_speed; not part of the default target; code in
# workflow/benchmarks/). It runs on one dataset: the first of `datasets` below that is available
# (catalogue entry, file under dataset_root); when none is, the first dataset of the run (top-level
# `datasets`). Its log starts with the dataset used and, when a named one is missing, says so.
# ARAP rows (vs scipy and libigl): a twisted icosphere and 5 models of that dataset's database;
# path rows (vs cvxpy): its upsampled database and first two showcase experiments.
# `quick`: smaller icosphere, no rows on the dataset's mesh, one cvxpy run per path; for a quick
# run on the procedural database: --configfile config/bench_quick.yaml
benchmark:
  datasets: [sumner_horse_gallop]
  quick: false

# Catalogue of known datasets. `path` is relative to dataset_root; `procedural` names a character
# of the embedded generator instead. `up` and `view` (degrees) set the camera of the figures. `experiments` are showcase
# morphs (model index or name; for the procedural database the pairs stored with it, by name).
# `sequence: [first, last]` marks models first..last as one ordered motion. `protocols` lists the
# evaluation protocols to run on the dataset.
catalogue:
  default:
    procedural: default
    up: "y"
    view: {azimuth: 30, elevation: 15}
    experiments:
      - {name: arms_down_to_overhead}
      - {name: arms_down_to_sideways_overhead}
      - {name: stride_to_mirror}
      - {name: twist_past_90}
      - {name: stand_to_squat}
    protocols: [plausibility, fidelity, realism]
  sumner_horse_gallop:
    path: sumner_horse_gallop/sumner_horse_gallop.npz
    up: "y"
    view: {azimuth: 60, elevation: 15}
    sequence: [1, 48]     # two gallop cycles: frames 25-48 repeat frames 1-24 exactly
    experiments:
      - {name: gallop_06_12, source: 6, target: 12}
      - {name: gallop_15_23, source: 15, target: 23}
    protocols: [plausibility, fidelity, realism]
    # one gallop cycle (24 frames: a reference's phase is counted forward from the source's); the
    # cross protocol's database: another recording of the horse
    realism: {sequence: [1, 24], cycle: 24, cross: sumner_horse_poses}
  vlasic_samba:
    path: vlasic_samba/vlasic_samba.npz
    up: "y"
    view: {azimuth: 60, elevation: 10}
    sequence: [0, 174]
    experiments:
      - {name: samba_092_112, source: 92, target: 112}
      - {name: samba_071_092, source: 71, target: 92}
    protocols: [plausibility, fidelity, realism]
  cragl_pjump:
    path: cragl_pjump/cragl_pjump.npz
    up: "y"
    view: {azimuth: 30, elevation: 10}
    sequence: [0, 221]
    protocols: [realism]
  scape_convmesh_2161:
    path: scape_convmesh_2161/scape_convmesh_2161.npz
    up: "x"
    view: {azimuth: 240, elevation: 10}
    experiments:
      - {name: scape_33_70, source: 33, target: 70}
      - {name: scape_14_33, source: 14, target: 33}
      - {name: scape_18_55, source: 18, target: 55}
  sumner_horse_poses:
    path: sumner_horse_poses/sumner_horse_poses.npz
    up: "y"
    view: {azimuth: 60, elevation: 15}
  sumner_cat_poses:
    path: sumner_cat_poses/sumner_cat_poses.npz
    up: "y"
    experiments:
      - {name: cat_5_7, source: 5, target: 7}
    view: {azimuth: 60, elevation: 15}
  sumner_lion_poses:
    path: sumner_lion_poses/sumner_lion_poses.npz
    up: "y"
    view: {azimuth: 60, elevation: 15}

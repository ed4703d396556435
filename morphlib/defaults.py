"""The defaults of the method, defined once. The CLI, the Python API and ``config/config.yaml``
(whose comments point here) all take their values from this module."""

#: frames in a morph, source and target included (20 in-between, as in the paper's figures)
N_FRAMES = 22

#: databases with fewer models than this are upsampled (Sec. 3.2: "e.g. under 200")
UPSAMPLE_MAX_SIZE = 200

#: Eq. 8 closeness weight, relative to the mesh (paper: lambda in [0.2, 1])
FIT_LAMBDA = 0.5

#: Eq. 8 fit iterations
FIT_ITERATIONS = 10

#: Gaussian width of the reference weights omega_k(t) ~ exp(-eps |t - t_k|^2) (Eq. 6; paper: 6)
EPS = 6.0

#: per-vertex closeness to the references (Eq. 5; paper: 0.001)
GAMMA = 1e-3

#: local/global iterations per frame (Sec. 4: "three iterations are sufficient")
ITERATIONS = 3

#: reference times: "uniform" (paper, t_k = (k-1)/(N_R-1)) or "distance" (cumulative Eq. 1)
TIME_SPACING = "uniform"

#: Affinity Propagation [FD07], both clusterings of Sec. 3.2 (upsampling, local shape spaces), on the
#: paper's d = d̄² (Eq. 1). Similarity of two models: "distance" (s = -d̄ = -sqrt(d)) or "squared"
#: (s = -d̄² = -d). With "distance" and the median preference the upsampled databases come closest to
#: Table 1 (horse 49 -> 189 models, paper 173; SCAPE 71 -> 272, paper 225; "squared": 329 and 377;
#: docs/PERFORMANCE.md, issue 29)
AP_SIMILARITY = "distance"

#: preference (every model's self-similarity): "median" (Frey & Dueck's default) or "minimum" of the
#: off-diagonal similarities, or a number (a similarity)
AP_PREFERENCE = "median"

#: damping, at most this many iterations, stop after this many with unchanged exemplars: the
#: defaults of Frey & Dueck's reference implementation apcluster.m (lam 0.9, maxits 1000, convits
#: 100; their Science paper's experiments used lam 0.5: the same counts within 2 %, PERFORMANCE.md).
#: scikit-learn's defaults (0.5, 200, 15) fail to converge on upsampled databases of a few hundred
#: models.
AP_DAMPING = 0.9
AP_MAX_ITER = 1000
AP_CONVERGENCE_ITER = 100

#: path variant (see morphlib.online.variants.PATH_VARIANTS): "paper", "discrete", "neighbourhood", "chain" or
#: "follow"; "follow" (chain's route where the data covers the motion, else the geometric morph's)
#: measured best over the four realism protocols at once (docs/REALISM.md)
PATH_VARIANT = "follow"

#: path solver: "fast" (active-set QP on Gram matrices) or "cvxpy" (the paper's CVX formulation)
PATH_SOLVER = "fast"

#: alternation of Sec. 3.3: at most this many iterations, stop when the length changes less than tol
PATH_MAX_ITERATIONS = 50
PATH_TOL = 1e-9

#: how the deformation of a reference is fused onto an input outside the database (Sec. 3.5)
TRANSFER_METHOD = "poisson"

#: model every other model is rigidly aligned to (Sec. 3.1)
ALIGN_REFERENCE = 0

#: seed of every random choice
SEED = 0

"""The one orchestration of the method: every step on its own, and the two compositions.

The command line, the Python API and the workflow stages all call these functions::

    database -> align_database -> build_shape_spaces (upsample, cluster)      offline, Sec. 3.1-3.2
                                  or variant_spaces (the path variant's)
             -> find_path -> variant_references                               online,  Sec. 3.3
             -> [remesh_inputs -> fit_inputs -> transfer_references]          inputs outside, Sec. 3.5
             -> interpolate (or baseline)                                     Sec. 3.4
             -> place_keyframes (or place_in_source_frame)

Placement convention. Every step works in the *aligned database frame*: each model rigidly
aligned onto model ``reference`` (Sec. 3.1); an input outside the database is remeshed and rigidly
aligned onto that template, and the target end (input and Eq. 8 fit alike) is rigidly aligned onto
the source end. The workflow stores frames in that frame, so that every method of an experiment
shares one set of coordinates. :func:`morph` and :func:`morph_foreign` (CLI and API) then place
the frames (``placement=``, :data:`PLACEMENTS`):

* ``"keyframes"`` (default): the first frame is the source as given and the last the target as
  given. Each end has its own motion out of the aligned frame (a database model: the inverse of
  its alignment; a mesh file: the inverse of the similarity of its landmarks that brought it to
  the database, ``to_input`` of :func:`remesh_inputs`), and the frame of time ``t`` is moved by
  their interpolation at ``t`` about the ends' centroid (:func:`place_keyframes`,
  :func:`morphlib.align.interpolate_similarity`).
* ``"source"``: every frame moved by the source's motion (the target's own motion removed).
"""

import time
from dataclasses import dataclass, field

import numpy as np

from morphlib import defaults
from morphlib.follow import FOLLOW_DEFAULTS
from morphlib.errors import MorphlibError

#: where :func:`morph` and :func:`morph_foreign` put the frames (module docstring)
PLACEMENTS = ("keyframes", "source")
METHODS = ("datadriven", "arap", "poisson", "linear", "spacetime", "morphomatics-dcm", "morphomatics-fcm")
#: peer-library methods of METHODS, available with the optional extra ``[peers]``
PEER_METHODS = ("morphomatics-dcm", "morphomatics-fcm")


# ---------------------------------------------------------------------------------------- results
@dataclass
class ShapeSpaceDatabase:
    """The offline stage: upsampled database and its local shape spaces.

    Attributes
    ----------
    vertices : (M, n, 3) float64
        Original models first, then the interpolated ones.
    provenance : (M, 2) int64
        ``(i, -1)`` for original model ``i`` of the (variant) database, ``(i, j)`` for a model
        interpolated half-way between originals ``i`` and ``j``.
    labels : (M,) int64
        Local shape space of every model.
    exemplars : (m,) int64
        Affinity Propagation exemplar of each local space.
    upsample_labels : (N,) int64 or None
        Clusters used for upsampling (None when the database was large enough).
    upsample_s, cluster_s : float
        Wall-clock seconds of the two offline steps.
    graph : (M, M) scipy.sparse CSR float64 or None
        Eq. 1 distances d̄ between near models (:func:`scalable_spaces`); when set, paths are
        searched on it (:class:`~morphlib.path.SparseReferencePathFinder`).
    """

    vertices: np.ndarray = field(repr=False)
    provenance: np.ndarray = field(repr=False)
    labels: np.ndarray
    exemplars: np.ndarray
    upsample_labels: object = None
    upsample_s: float = 0.0
    cluster_s: float = 0.0
    graph: object = field(default=None, repr=False, compare=False)
    _finder: object = field(default=None, repr=False, compare=False)

    @property
    def n_original(self):
        return int(np.count_nonzero(self.provenance[:, 1] < 0))

    @property
    def n_models(self):
        return len(self.vertices)

    @property
    def spacing(self):
        """The database's resolution (:func:`morphlib.follow.database_spacing`) of the models."""
        if getattr(self, "_spacing", None) is None:
            from morphlib.follow import database_spacing

            K = self.finder.K
            d = np.diag(K)
            dbar = np.sqrt(np.maximum(d[:, None] + d[None, :] - 2.0 * K, 0.0) / self.finder.n)
            self._spacing = database_spacing(dbar)
        return self._spacing

    @property
    def pool(self):
        """The models prepared for nearest-shape queries (:class:`morphlib.metrics.ShapePool`)."""
        if getattr(self, "_pool", None) is None:
            from morphlib.metrics import ShapePool

            self._pool = ShapePool(np.asarray(self.vertices, dtype=np.float64))
        return self._pool

    @property
    def finder(self):
        """The :class:`~morphlib.path.ReferencePathFinder` of these spaces (Gram matrix computed once),
        or the :class:`~morphlib.path.SparseReferencePathFinder` on ``graph`` when it is set."""
        if self._finder is None:
            from morphlib.path import ReferencePathFinder, SparseReferencePathFinder

            if self.graph is not None:
                self._finder = SparseReferencePathFinder(self.vertices, self.graph, self.labels)
            else:
                self._finder = ReferencePathFinder(self.vertices, self.labels)
        return self._finder


@dataclass
class PreparedSpaces:
    """The offline stage of one database, prepared once for any number of morphs (Sec. 3.1-3.2).

    Written by ``morphlib prepare`` and the workflow's ``build_shape_spaces`` rule, read by
    ``morphlib morph --spaces`` (:func:`morphlib.results.save_spaces`, :func:`~morphlib.results.
    load_spaces`).

    Attributes
    ----------
    aligned : morphlib.database.MeshDatabase
        The whole database, every model rigidly aligned onto the reference model; extras
        ``align_rotations (N, 3, 3)`` and ``align_translations (N, 3)`` with
        ``aligned = V @ R.T + t``.
    kept : (K,) int64
        Models of ``aligned`` in the spaces (the rest were excluded).
    space_db : ShapeSpaceDatabase
        Its first ``K`` models are ``aligned.vertices[kept]``.
    meta : dict
        ``variant``, ``config`` (the options of the offline stage), ``content_hash`` of the input
        database (:func:`content_hash`), ``database`` (where it was read), ``timings``.
    path : str or None
        The file they were read from (for messages).
    """

    aligned: object = field(repr=False)
    kept: np.ndarray = field(repr=False)
    space_db: ShapeSpaceDatabase = field(repr=False)
    meta: dict = field(default_factory=dict)
    path: object = None

    @property
    def variant(self):
        return self.meta["variant"]

    def spaces_for(self, variant):
        """The ShapeSpaceDatabase ``variant`` searches: the stored spaces, or for a variant of the
        original models only those derived from stored ``paper`` spaces (:func:`variant_space_db`)."""
        if variant == self.variant:
            return self.space_db
        if variant_spec(variant)["spaces"] == variant_spec(self.variant)["spaces"] == "originals":
            return self.space_db  # chain, discrete and follow search the same spaces
        if self.variant == "paper" and variant_spec(variant)["spaces"] != "upsampled":
            return variant_space_db(self.space_db, variant)
        where = f"{self.path}: " if self.path else ""
        raise MorphlibError(f"{where}prepared for path variant {self.variant!r}, not {variant!r}: run morphlib "
                            f"prepare --path-variant {variant}, or leave out --path-variant")


def content_hash(database):
    """SHA-256 of a database's vertices (float64), faces (int64) and names: the identity of the
    input of :func:`prepare`. Returns a hex string."""
    import hashlib

    digest = hashlib.sha256()
    V = np.ascontiguousarray(database.vertices, dtype=np.float64)
    for chunk in range(0, len(V), 256):
        digest.update(V[chunk:chunk + 256].tobytes())
    digest.update(np.ascontiguousarray(database.faces, dtype=np.int64).tobytes())
    digest.update("\0".join(map(str, database.names)).encode())
    return digest.hexdigest()


@dataclass
class MorphResult:
    """Frames of a morph and what produced them.

    Attributes
    ----------
    frames : (K, n, 3) float64
        ``frames[0]`` is the source, ``frames[-1]`` the target.
    times : (K,) float64
    method : str
    references : (R, n, 3) float64 or None
        Reference models (source first, target last) of the data-driven method.
    reference_times : (R,) float64 or None
    path : morphlib.path.PathResult or None
    displacement : list of list of float
        Per frame, the average vertex displacement (Eq. 1 form) after each iteration (Figure 5).
    timings : dict
        ``path_s``, ``factor_s``, ``iteration_s`` (mean seconds per iteration), ``total_s``.
    iterations : list of int
        Local/global iterations used by each frame (data-driven method).
    placement : (K, 4, 4) float64 or None
        The similarity that moved each frame out of the aligned database frame
        (:func:`place_keyframes`); None for frames still in it.
    """

    frames: np.ndarray = field(repr=False)
    times: np.ndarray
    method: str
    references: object = field(default=None, repr=False)
    reference_times: object = None
    path: object = field(default=None, repr=False)
    displacement: list = field(default_factory=list, repr=False)
    timings: dict = field(default_factory=dict)
    iterations: list = field(default_factory=list, repr=False)
    placement: object = field(default=None, repr=False)

    def summary(self, space_db=None):
        """JSON-ready description: references chosen, path length per iteration, timings."""
        out = {"method": self.method, "frames": int(len(self.frames)), "n_references": 0, "timings": self.timings}
        if self.path is not None:
            refs = describe_references(self.path, space_db.provenance if space_db is not None else None)
            for k, entry in enumerate(refs):
                entry.update(index=k + 1, time=float(self.reference_times[k + 1]))
            out.update({
                "references": refs,
                "n_references": len(refs),
                "reference_times": [float(t) for t in self.reference_times],
                "path_length_per_iteration": [float(x) for x in self.path.lengths],
                "path_iterations": int(self.path.iterations),
                "path_solver": self.path.solver,
                "local_spaces": bool(self.path.local_spaces),
            })
        if self.iterations:
            out["iterations_per_frame"] = [int(i) for i in self.iterations]
        if self.displacement:
            # frames may stop at different iterations (tolerance): statistics over the frames
            # that ran each iteration
            steps = [[d[i] for d in self.displacement if len(d) > i]
                     for i in range(max(map(len, self.displacement)))]
            out["displacement_per_iteration"] = {"mean": [float(np.mean(v)) for v in steps],
                                                 "max": [float(np.max(v)) for v in steps]}
        return out


@dataclass
class FittedInputs:
    """Eq. 8 fits of the remeshed ends (Sec. 3.5).

    Attributes
    ----------
    closest : (2,) int64
        Indices (into the searched models) of the closest models S_S, S_T.
    fitted : (2, n, 3) float64
        Ŝ_S, Ŝ_T: the closest models deformed as rigidly as possible towards the inputs.
    """

    closest: np.ndarray
    fitted: np.ndarray = field(repr=False)


@dataclass
class TransferredReferences:
    """References of an input outside the database (Sec. 3.5).

    Attributes
    ----------
    path : morphlib.path.PathResult
        The path between Ŝ_S and Ŝ_T in the database.
    transferred : (R, n, 3) float64
        N̂_S, the references transferred onto the input, N̂_T (aligned onto N̂_S).
    transfer_from : list of str
        Per intermediate reference, "source" or "target": the end it was transferred from.
    times : (R,) float64 or None
        The references' times, when the path variant sets them (:class:`PlannedPath`).
    interpolation : dict
        Interpolation options of the plan (:class:`PlannedPath`).
    """

    path: object = field(repr=False)
    transferred: np.ndarray = field(repr=False)
    transfer_from: list = field(default_factory=list)
    times: object = None
    interpolation: dict = field(default_factory=dict)


def describe_references(path, provenance=None):
    """JSON-ready list of a path's intermediate references: cluster, members and weights (largest
    first, weights above 1e-9), and with ``provenance (M, 2)`` each member's provenance."""
    refs = []
    for cluster, members, weights in zip(path.clusters, path.members, path.weights):
        members, weights = np.asarray(members), np.asarray(weights)
        order = np.argsort(-weights)
        order = order[weights[order] > 1e-9]
        entry = {"cluster": int(cluster), "members": [int(m) for m in members[order]],
                 "weights": [float(w) for w in weights[order]]}
        if provenance is not None:
            entry["provenance"] = [provenance[m].tolist() for m in members[order]]
        refs.append(entry)
    return refs


# ---------------------------------------------------------------------------------- offline steps
def upsample(vertices, F, max_size=defaults.UPSAMPLE_MAX_SIZE, preference=None, seed=defaults.SEED,
             interpolation=None, show_progress=True, workers=1, prior=None, similarity=None, damping=None):
    """Sec. 3.2 step 1: :func:`morphlib.upsample.upsample_database` with ARAP pair interpolation.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        Rigidly aligned database.
    F : (m, 3) int64
    max_size : int
        Databases with fewer models are upsampled.
    preference : {"median", "minimum"} or float, optional
        Affinity Propagation preference (default :data:`morphlib.defaults.AP_PREFERENCE`).
    similarity : {"distance", "squared"}, optional
        Affinity Propagation similarities -d̄ or -d̄² (default :data:`morphlib.defaults.AP_SIMILARITY`).
    damping : float, optional
        Affinity Propagation damping (default :data:`morphlib.defaults.AP_DAMPING`).
    interpolation : dict, optional
        Options of the ARAP pair interpolation.
    workers : int
        Processes interpolating the pairs (one factorisation per cluster; the result does not
        depend on ``workers``).
    prior : morphlib.upsample.PriorUpsampling, optional
        An earlier upsampling with the same ``interpolation`` whose shared clusters are copied.

    Returns
    -------
    morphlib.upsample.UpsampleResult
    """
    from morphlib.upsample import upsample_database

    return upsample_database(vertices, F, max_size=max_size, preference=preference, random_state=seed,
                             show_progress=show_progress, workers=workers, prior=prior, similarity=similarity,
                             damping=damping, **pair_interpolation(interpolation))


def cluster(upsampled, preference=None, seed=defaults.SEED, upsample_s=0.0, similarity=None, damping=None):
    """Sec. 3.2 step 2: local shape spaces (Affinity Propagation) of an upsampled database.

    Parameters
    ----------
    upsampled : morphlib.upsample.UpsampleResult
        Or any object with ``vertices (M, n, 3)``, ``provenance (M, 2)`` and ``labels``.
    preference, similarity, damping
        Affinity Propagation settings, as in :func:`upsample`.

    Returns
    -------
    ShapeSpaceDatabase
    """
    from morphlib.shape_space import cluster_shapes

    start = time.perf_counter()
    spaces = cluster_shapes(upsampled.vertices, preference=preference, random_state=seed, similarity=similarity,
                            damping=damping)
    return ShapeSpaceDatabase(upsampled.vertices, upsampled.provenance, spaces.labels, spaces.exemplars,
                              upsampled.labels, upsample_s, time.perf_counter() - start)


def build_shape_spaces(vertices, F, max_size=defaults.UPSAMPLE_MAX_SIZE, preference=None, seed=defaults.SEED,
                       interpolation=None, show_progress=True, workers=1, similarity=None, damping=None):
    """The whole offline stage (Sec. 3.2): :func:`upsample`, then :func:`cluster` (both with the
    Affinity Propagation settings ``preference``, ``similarity``, ``damping``).

    Returns
    -------
    ShapeSpaceDatabase
    """
    start = time.perf_counter()
    upsampled = upsample(vertices, F, max_size, preference, seed, interpolation, show_progress, workers,
                         similarity=similarity, damping=damping)
    return cluster(upsampled, preference, seed, upsample_s=time.perf_counter() - start, similarity=similarity,
                   damping=damping)


#: interpolation of Sec. 3.4 as published (Gaussian weights, uniform t_k, three iterations)
PAPER_INTERPOLATION = {"weights": "gaussian", "time_spacing": "uniform", "start": "linear", "iterations": 3}

#: interpolation measured best on the visible plausibility protocol (C² B-spline weights, t_k by
#: distance along the path, start from the weighted blend, iterate to a tolerance)
REALISM_INTERPOLATION = {"weights": "bspline", "time_spacing": "distance", "start": "blend", "iterations": 30,
                         "tol": 1e-4, "relative_tol": True}

#: path variants: which offline spaces (Sec. 3.2), whether the path blends inside them (Sec. 3.3),
#: whether blended references are made rigid (:func:`rigid_references`) and placed with the least
#: rigid motion between neighbours (:func:`morphlib.align.place_chain`), and the interpolation
#: options they default to (the config's ``interpolation`` entries override them)
PATH_VARIANTS = {
    # Sec. 3.2-3.4 as published: upsampled database, Affinity Propagation spaces
    "paper": {"spaces": "upsampled", "local_spaces": True, "rigid": False, "place": False,
              "interpolation": PAPER_INTERPOLATION},
    # the original models only, one Dijkstra over them
    "discrete": {"spaces": "originals", "local_spaces": False, "rigid": False, "place": True,
                 "interpolation": REALISM_INTERPOLATION},
    # small spaces of mutually near originals (no upsampling): blends stay next to real poses
    "neighbourhood": {"spaces": "neighbourhoods", "local_spaces": True, "rigid": True, "place": True,
                      "interpolation": REALISM_INTERPOLATION},
    # the original models, edges costing d̄⁴ instead of d̄²: the path walks through chains of near
    # real poses instead of jumping across gaps that no real pose fills. The references, real poses,
    # get the paper's uniform t_k (Sec. 3.4, the knots of the Eq. 6 weights), not times by
    # distance: frames then linger where consecutive references lie close (the database is dense
    # in real poses there) and cross the long steps quickly (protocol medians of the mean ratio:
    # default 0.615 -> 0.566, samba 0.322 -> 0.218, pjump 0.291 -> 0.204, horse 0.646 unchanged)
    "chain": {"spaces": "originals", "local_spaces": False, "edge_power": 2.0, "rigid": False, "place": True,
              "interpolation": {**REALISM_INTERPOLATION, "time_spacing": "uniform"}},
    # chain's route where the database covers the motion (data at both ends and along the
    # geometric ARAP morph), else the geometric morph's route with its frames pulled to the real
    # poses right next to it, in its order and at its times (morphlib.follow): no detour through
    # unrelated poses, no cycle run backwards, the geometric morph where no pose lies near it
    "follow": {"spaces": "originals", "local_spaces": False, "follow": FOLLOW_DEFAULTS,
               "rigid": False, "place": False, "interpolation": {**REALISM_INTERPOLATION, "time_spacing": "uniform"}},
}


def variant_spaces(vertices, F, variant=defaults.PATH_VARIANT, max_size=defaults.UPSAMPLE_MAX_SIZE,
                   preference=None, seed=defaults.SEED, interpolation=None, show_progress=True, workers=1,
                   similarity=None, damping=None):
    """The offline stage of a :data:`PATH_VARIANTS` entry: a ShapeSpaceDatabase.

    ``paper`` runs :func:`build_shape_spaces` (Affinity Propagation settings ``preference``,
    ``similarity``, ``damping``); the other variants use the original models only,
    each its own space (``discrete``, ``chain``) or grouped by
    :func:`morphlib.shape_space.neighbourhood_shapes` (``neighbourhood``).
    """
    from morphlib.shape_space import neighbourhood_shapes
    from morphlib.upsample import original_provenance

    spec = variant_spec(variant)
    if spec["spaces"] == "upsampled":
        return build_shape_spaces(vertices, F, max_size, preference, seed, interpolation, show_progress, workers,
                                  similarity=similarity, damping=damping)
    vertices = np.asarray(vertices, dtype=np.float64)
    N = len(vertices)
    provenance = original_provenance(N)
    start = time.perf_counter()
    if spec["spaces"] == "originals":
        labels, exemplars = np.arange(N, dtype=np.int64), np.arange(N, dtype=np.int64)
    else:
        spaces = neighbourhood_shapes(vertices)
        labels, exemplars = spaces.labels, spaces.exemplars
    return ShapeSpaceDatabase(vertices, provenance, labels, exemplars, None, 0.0, time.perf_counter() - start)


def scalable_spaces(vertices, variant=defaults.PATH_VARIANT, k=10, n_candidates=30, n_components=48,
                    preference=None, seed=defaults.SEED, aligned=True, out=None, on_stage=None, F=None,
                    max_size=defaults.UPSAMPLE_MAX_SIZE, interpolation=None, workers=1, show_progress=True,
                    complete_max=None):
    """The offline stage of a :data:`PATH_VARIANTS` entry for large databases (10^5 models).

    :func:`morphlib.scalable.prepare_scalable`: randomized PCA, kNN candidates in the principal
    coordinates, Eq. 1 re-measured on them, a sparse d̄ graph; for ``neighbourhood``/``paper``
    spaces, Affinity Propagation on that graph
    (:func:`morphlib.shape_space.sparse_affinity_propagation`). For ``paper`` a database of fewer
    than ``max_size`` models is first upsampled as by the dense stage (:func:`upsample`: the same
    models and provenance), and the graph and clusters are those of the upsampled models. A stack
    to cluster of at most ``complete_max`` models gets the complete graph (the dense Eq. 1 matrix;
    :func:`~morphlib.scalable.prepare_scalable`) and the dense Affinity Propagation settings: the
    clusters of the dense stage. Paths are searched on the graph
    (:class:`~morphlib.path.SparseReferencePathFinder`) for the variants without local spaces
    (``discrete``, ``chain``); paths through local spaces use the dense finder, up to
    :data:`morphlib.path.DENSE_LIMIT` models.

    Parameters
    ----------
    vertices : (N, n, 3) float32 or float64 (may be a memory map)
        Aligned models (``aligned=True``), else aligned here onto model 0 (float32 storage).
    k, n_candidates, n_components
        Graph neighbours, candidates per model, principal coordinates.
    out : (N, n, 3) float32 array, optional
        Storage of the aligned models when ``aligned=False``.
    F : (m, 3) int64, optional
        Faces; needed to upsample (``paper`` below ``max_size`` models).
    max_size, interpolation, workers, show_progress
        Upsampling (:func:`upsample`), as in :func:`variant_spaces`.
    complete_max : int, optional
        Largest stack clustered on the complete graph (default
        :data:`morphlib.scalable.COMPLETE_GRAPH_MAX`; 0: always the kNN graph). The variants
        without clusters (``discrete``, ``chain``) keep the kNN graph.

    Returns
    -------
    ShapeSpaceDatabase
        ``vertices`` (M, n, 3): the models (float32 when aligned here), or, upsampled, the
        originals then the interpolated models (float64); ``provenance`` (M, 2) and
        ``upsample_labels`` as :func:`upsample` gives them; ``graph`` (M, M) set, its finder holding
        the reduction (none on a complete graph).
    """
    from morphlib.path import SparseReferencePathFinder
    from morphlib.scalable import COMPLETE_GRAPH_MAX, align_chunked, prepare_scalable
    from morphlib.upsample import original_provenance

    spec = variant_spec(variant)
    start = time.perf_counter()
    N = len(vertices)
    provenance, upsample_labels, upsample_s = original_provenance(N), None, 0.0
    if spec["spaces"] == "upsampled" and N < max_size:
        if F is None:
            raise MorphlibError(f"path variant {variant!r} upsamples databases of fewer than {max_size} models "
                                f"(this one has {N}): the faces are needed")
        if not aligned:
            vertices, aligned = align_chunked(vertices, reference=0, out=out)[0], True
        upsampled = upsample(np.asarray(vertices, dtype=np.float64), F, max_size, preference, seed, interpolation,
                             show_progress, workers)
        vertices, provenance, upsample_labels = upsampled.vertices, upsampled.provenance, upsampled.labels
        upsample_s = time.perf_counter() - start
    start = time.perf_counter()
    cluster = spec["spaces"] != "originals"
    limit = (COMPLETE_GRAPH_MAX if complete_max is None else int(complete_max)) if cluster else 0
    prep = prepare_scalable(vertices, k=k, n_candidates=n_candidates, n_components=n_components,
                            cluster=cluster, preference=preference, seed=seed,
                            out=out, align=not aligned, on_stage=on_stage, complete_max=limit)
    M = len(prep.aligned)
    if prep.complete:  # outside shapes join every model too (as in the dense finder), no reduction
        k = n_candidates = M - 1
    if prep.spaces is None:
        labels, exemplars = np.arange(M, dtype=np.int64), np.arange(M, dtype=np.int64)
    else:
        labels, exemplars = prep.spaces.labels, prep.spaces.exemplars
    space_db = ShapeSpaceDatabase(prep.aligned, provenance, labels, exemplars, upsample_labels, upsample_s,
                                  time.perf_counter() - start, graph=prep.graph)
    space_db._finder = SparseReferencePathFinder(prep.aligned, prep.graph, labels, prep.reduction, k=k,
                                                 n_candidates=n_candidates)
    return space_db


def pair_interpolation(interpolation):
    """The options of the ARAP pair interpolation of upsampling (Sec. 3.2): ``eps``, ``gamma``,
    ``iterations`` of ``interpolation`` (two references: weights and times do not matter)."""
    return {k: v for k, v in (interpolation or {}).items() if k in ("eps", "gamma", "iterations")}


def variant_spec(variant):
    if variant not in PATH_VARIANTS:
        raise MorphlibError(f"unknown path variant {variant!r} (expected one of {', '.join(PATH_VARIANTS)})")
    return PATH_VARIANTS[variant]


def variant_references(path, space_db, F, variant=defaults.PATH_VARIANT):
    """The references of ``path`` as the variant uses them (made rigid and placed, when it says
    so): (R, n, 3) float64, source first and target last, both unchanged."""
    from morphlib.align import place_chain

    spec = variant_spec(variant)
    refs = rigid_references(path, space_db, F) if spec["rigid"] else np.asarray(path.references)
    if spec["place"]:
        refs = place_chain(refs)[0]
    return refs


def variant_options(variant, path_options=None, interpolation=None):
    """``(path_options, interpolation)`` of a variant: its ``local_spaces`` (and ``edge_power``)
    and interpolation defaults, overridden by the explicit options."""
    spec = variant_spec(variant)
    own = {k: spec[k] for k in ("local_spaces", "edge_power") if k in spec}
    path_options = {**own, **(path_options or {})}
    interpolation = {**spec["interpolation"], **(interpolation or {})}
    return path_options, interpolation


def split_path_config(path_config):
    """``(variant, path_options)`` of the config's ``path`` entry."""
    options = dict(path_config or {})
    return options.pop("variant", defaults.PATH_VARIANT), options


def variant_space_db(space_db, variant):
    """The spaces ``variant`` searches, derived from the paper's offline stage ``space_db`` (its
    original models are the database): ``space_db`` itself for ``paper``."""
    if variant_spec(variant)["spaces"] == "upsampled":
        return space_db
    return variant_spaces(space_db.vertices[space_db.provenance[:, 1] < 0], None, variant)


#: path options of morphs on scalable spaces: intermediate models kept along a path through
#: thousands of near-identical models (:meth:`~morphlib.path.SparseReferencePathFinder.find`)
SCALABLE_PATH_OPTIONS = {"max_references": 20}


def prepare(database, variant=defaults.PATH_VARIANT, max_size=defaults.UPSAMPLE_MAX_SIZE, preference=None,
            seed=defaults.SEED, interpolation=None, exclude=None, reference=defaults.ALIGN_REFERENCE, workers=1,
            show_progress=True, scalable=None, similarity=None, damping=None):
    """The whole offline stage of ``database`` for path ``variant``: alignment (Sec. 3.1) and the
    variant's spaces (:func:`variant_spaces`: upsampling and clustering for ``paper``).

    Parameters
    ----------
    database : MeshDatabase
    exclude : sequence of int or str, optional
        Models left out of the spaces (they stay in the aligned database).
    preference, similarity, damping
        Affinity Propagation settings of the dense ``paper`` stage (:func:`upsample`).
    workers : int
        Processes for the upsampling.
    scalable : bool, optional
        Prepare for large databases instead (:func:`scalable_spaces`: float32 models, a sparse
        kNN graph of Eq. 1 distances, sparse Affinity Propagation; ``paper`` upsamples databases
        of fewer than ``max_size`` models as the dense stage does, and clusters at most
        :data:`morphlib.scalable.COMPLETE_GRAPH_MAX` models on the complete graph). Default: when
        the database has more than :data:`morphlib.path.DENSE_LIMIT` models.

    Returns
    -------
    PreparedSpaces
    """
    from morphlib.align import align_database
    from morphlib.database import MeshDatabase
    from morphlib.path import DENSE_LIMIT

    start = time.perf_counter()
    keep = kept_models(database, exclude)
    scalable = bool(database.n_models > DENSE_LIMIT if scalable is None else scalable)
    if scalable:
        from morphlib.scalable import align_chunked

        aligned, rotations, translations = align_chunked(database.vertices, reference=reference)
    else:
        aligned, rotations, translations = align_database(database.vertices, reference=reference)
    align_s = time.perf_counter() - start
    if scalable:
        space_db = scalable_spaces(aligned if keep.all() else aligned[keep], variant, preference=preference,
                                   seed=seed, F=database.faces, max_size=max_size, interpolation=interpolation,
                                   workers=workers, show_progress=show_progress)
    else:
        space_db = variant_spaces(aligned[keep], database.faces, variant, max_size=max_size, preference=preference,
                                  seed=seed, interpolation=interpolation, show_progress=show_progress,
                                  workers=workers, similarity=similarity, damping=damping)
    aligned_db = MeshDatabase(aligned, database.faces, database.names,
                              {"align_rotations": rotations, "align_translations": translations}, database.path)
    kept = np.flatnonzero(keep).astype(np.int64)
    config = {"max_size": max_size, **ap_settings(preference, similarity, damping), "seed": seed,
              "reference": reference, "interpolation": interpolation}
    if scalable:
        finder = space_db.finder
        config.update(scalable=True, k=int(finder.k), n_candidates=int(finder.n_candidates))
    timings = {"align_s": align_s, "upsample_s": space_db.upsample_s, "cluster_s": space_db.cluster_s,
               "total_s": time.perf_counter() - start}
    # the thinning of long discrete paths on the graph; paths through local spaces, and the spaces
    # of the other variants derived from these (spaces_for), are the dense finder's
    sparse_paths = scalable and not variant_spec(variant)["local_spaces"]
    meta = spaces_meta(database, variant, space_db, kept, config, timings,
                       path_options=dict(SCALABLE_PATH_OPTIONS) if sparse_paths else {})
    return PreparedSpaces(aligned_db, kept, space_db, meta)


def ap_settings(preference=None, similarity=None, damping=None):
    """The Affinity Propagation settings of the offline stage, JSON-ready, defaults filled in
    (:mod:`morphlib.defaults`): dict with ``preference`` ("median", "minimum" or a number),
    ``similarity`` and ``damping``."""
    return {"preference": defaults.AP_PREFERENCE if preference is None else preference,
            "similarity": defaults.AP_SIMILARITY if similarity is None else similarity,
            "damping": float(defaults.AP_DAMPING if damping is None else damping)}


def spaces_meta(database, variant, space_db, kept, config, timings, **extra):
    """The ``meta`` of :class:`PreparedSpaces` (JSON-ready): ``variant``, ``config`` (the offline
    options: ``max_size``, ``preference``, ``similarity``, ``damping`` (:func:`ap_settings`), ``seed``,
    ``reference``, ``interpolation`` as given,
    ``exclude`` derived from ``kept``), the input's :func:`content_hash`, sizes, ``timings`` and
    ``extra`` entries."""
    config = dict(config, max_size=int(config["max_size"]), seed=int(config["seed"]),
                  reference=int(config["reference"]), interpolation=pair_interpolation(config["interpolation"]),
                  exclude=[int(i) for i in np.setdiff1d(np.arange(database.n_models), kept)])
    return {"variant": variant, "config": config, "content_hash": content_hash(database),
            "database": str(database.path) if database.path is not None else None,
            "models": int(database.n_models), "vertices": int(database.n_vertices),
            "models_after_interp": int(space_db.n_models), "local_spaces": int(len(space_db.exemplars)),
            "timings": timings, **extra}


# ----------------------------------------------------------------------------------- online steps
def find_path(space_db, source, target, **path_options):
    """Sec. 3.3: the shortest path of references from ``source`` to ``target``.

    Parameters
    ----------
    space_db : ShapeSpaceDatabase
    source, target : (n, 3) float64
        In the aligned database frame.
    **path_options
        ``solver``, ``local_spaces``, ``max_iterations``, ``tol`` of
        :meth:`morphlib.path.ReferencePathFinder.find`.

    Returns
    -------
    morphlib.path.PathResult
    """
    options = {"solver": defaults.PATH_SOLVER, "max_iterations": defaults.PATH_MAX_ITERATIONS,
               "tol": defaults.PATH_TOL, **path_options}
    return space_db.finder.find(source, target, **options)


def rigid_references(path, space_db, F, lam=defaults.FIT_LAMBDA):
    """References of ``path`` that blend several models, projected by ARAP (Eq. 8) onto their main
    member: the blend's pose with the member's edge lengths (a convex blend of vertex positions
    shrinks every part that turns between members). Returns (R, n, 3); the ends are unchanged."""
    from morphlib.fit import arap_fit

    refs = np.array(path.references, dtype=np.float64)
    for k, (members, weights) in enumerate(zip(path.members, path.weights)):
        weights = np.asarray(weights)
        if np.count_nonzero(weights > 1e-9) > 1:
            main = space_db.vertices[int(np.asarray(members)[np.argmax(weights)])]
            refs[k + 1] = arap_fit(main, F, refs[k + 1], lam=lam, V_init=refs[k + 1])
    return refs


def interpolate(references, F, n_frames=defaults.N_FRAMES, interpolation=None, path=None, show_progress=False,
                times=None):
    """Sec. 3.4: frames guided by ``references (R, n, 3)`` (source first, target last).

    ``times (R,)``: the references' times (default: the interpolation's ``time_spacing``). With
    ``interpolation["start"] == "geometric"`` every frame starts from the geometric ARAP morph
    between the ends (:class:`morphlib.baselines.arap.ARAPInterpolator`) at its time; with no
    intermediate reference the frames are that morph's.

    Returns
    -------
    MorphResult
        With ``timings`` ``factor_s``, ``iteration_s``, ``interpolation_s`` (and ``path_s`` when
        ``path`` is given).
    """
    from morphlib.interpolate import ReferenceGuidedInterpolator
    from morphlib.progress import progress

    check_frames(n_frames)
    start = time.perf_counter()
    options = dict(interpolation or {})
    geometric = None
    if options.get("start") == "geometric":
        from morphlib.baselines.arap import ARAPInterpolator

        del options["start"]
        geometric = ARAPInterpolator(references[0], references[-1], F, align=False)
    frame_times = np.linspace(0.0, 1.0, int(n_frames))
    steps = progress(frame_times, desc="interpolating frames") if show_progress else frame_times
    interpolator = None
    if geometric is not None and len(references) == 2:
        frames = geometric.frames(frame_times)
        reference_times = np.array([0.0, 1.0])
    else:
        if times is not None:
            options["times"] = np.asarray(times, dtype=np.float64)
        interpolator = ReferenceGuidedInterpolator(references, F, **options)
        frames = np.stack([interpolator.frame(t, start=None if geometric is None else geometric.frame(t))
                           for t in steps])
        reference_times = np.asarray(interpolator.times, dtype=np.float64)
    if geometric is not None:  # the ends exactly as given
        frames[0], frames[-1] = references[0], references[-1]
    timings = {"factor_s": float(interpolator.factor_s) if interpolator else 0.0,
               "iteration_s": interpolator.mean_iteration_s if interpolator else 0.0,
               "interpolation_s": time.perf_counter() - start}
    if path is not None:
        timings = {"path_s": float(path.time_s), **timings}
    return MorphResult(frames=frames, times=frame_times, method="datadriven", references=np.asarray(references),
                       reference_times=reference_times, path=path,
                       displacement=[list(r.displacement) for r in interpolator.history] if interpolator else [],
                       timings=timings, iterations=interpolator.iterations_used if interpolator else [])


def baseline(method, source, target, F, n_frames=defaults.N_FRAMES):
    """A geometric baseline ("arap", "poisson", "linear", "spacetime") or a peer library's
    ("morphomatics-dcm", "morphomatics-fcm": needs the ``[peers]`` extra) between two shapes
    already in one frame.

    Returns
    -------
    MorphResult
    """
    return baselines([method], source, target, F, n_frames)[method]


def baselines(methods, source, target, F, n_frames=defaults.N_FRAMES):
    """:func:`baseline` of several methods between one pair. ``poisson``, ``arap`` and
    ``spacetime`` share one set of Poisson frames (the start frames of the other two), so each
    is solved once; the ``timings`` of ARAP and space-time still include the Poisson setup and
    frames they start from, as when each runs alone.

    Returns
    -------
    dict of str -> MorphResult, in the order of ``methods``
    """
    from morphlib.baselines import make_interpolator
    from morphlib.baselines._common import MemoizedFrames

    check_frames(n_frames)
    times = np.linspace(0.0, 1.0, int(n_frames))
    poisson, poisson_setup_s = None, 0.0
    if len({"poisson", "arap", "spacetime"} & set(methods)) > 1:
        start = time.perf_counter()
        poisson = MemoizedFrames(make_interpolator("poisson", source, target, F, align=False))
        poisson_setup_s = time.perf_counter() - start
    shared = ("poisson", "arap", "spacetime") if poisson is not None else ()
    out = {}
    for method in methods:
        start = time.perf_counter()
        before = poisson.seconds if poisson is not None else 0.0
        if method in PEER_METHODS:
            from morphlib.baselines.morphomatics import MorphomaticsInterpolator

            interpolator = MorphomaticsInterpolator(source, target, F, method=method, align=False)
        elif method == "poisson" and shared:
            interpolator = poisson
        elif method in shared:
            interpolator = make_interpolator(method, source, target, F, align=False, start=poisson)
        else:
            interpolator = make_interpolator(method, source, target, F, align=False)
        setup_s = time.perf_counter() - start
        frames = interpolator.frames(times)
        total_s = time.perf_counter() - start
        if method in shared:  # the method's own time, without the Poisson frames computed meanwhile
            total_s -= poisson.seconds - before
        out[method] = MorphResult(frames=frames, times=times, method=method,
                                  timings={"setup_s": setup_s, "total_s": total_s})
    if shared:  # every shared method is charged the whole Poisson setup and frames it used
        poisson_s = poisson_setup_s + poisson.seconds
        for method in set(shared) & set(methods):
            out[method].timings["setup_s"] += poisson_setup_s
            out[method].timings["total_s"] += poisson_s
    return out


@dataclass
class PlannedPath:
    """The references of a path variant between two shapes (:func:`plan_path`).

    Attributes
    ----------
    path : morphlib.path.PathResult
    references : (R, n, 3) float64
        Source first and target last.
    times : (R,) float64 or None
        Their times, when the variant sets them (None: the interpolation's ``time_spacing``).
    interpolation : dict
        Interpolation options the plan sets over the variant's (``start="geometric"``: every frame
        starts from the geometric ARAP morph between the ends).
    followed : bool
        The references follow the geometric morph (``follow`` variant, route not covered by data).
    """

    path: object
    references: np.ndarray
    times: object = None
    interpolation: dict = field(default_factory=dict)
    followed: bool = False


def plan_path(space_db, source, target, F, variant=defaults.PATH_VARIANT, path_options=None,
              n_frames=defaults.N_FRAMES):
    """Sec. 3.3 as the path variant does it: :func:`find_path` and :func:`variant_references`, or,
    for ``follow`` (:mod:`morphlib.follow`), the ``chain`` path where the data covers the route
    (:func:`morphlib.follow.data_covers_route`), else the references along the geometric morph
    (:func:`morphlib.follow.follow_references`) with frames started from it.

    Returns
    -------
    PlannedPath
    """
    spec = variant_spec(variant)
    options, _ = variant_options(variant, path_options)
    if "follow" in spec and space_db.graph is not None:
        # scalable spaces (10^5 models): the data covers the route by construction of the kNN
        # graph's use, and a nearest-shape pool of every model would not fit: the chain path
        variant, spec = "chain", variant_spec("chain")
        options, _ = variant_options("chain", {k: v for k, v in (path_options or {}).items() if k != "follow"})
    if "follow" not in spec:
        path = find_path(space_db, source, target, **options)
        return PlannedPath(path, variant_references(path, space_db, F, variant))
    from morphlib.follow import data_covers_route, follow_references, geometric_route
    from morphlib.path import PathResult

    follow = {**spec["follow"], **options.pop("follow", {})}
    options.pop("local_spaces", None)
    chain_options, _ = variant_options("chain", options)
    path = find_path(space_db, source, target, **chain_options)
    start = time.perf_counter()
    steps = np.sqrt(((path.references[1:] - path.references[:-1]) ** 2).sum(-1).mean(-1))
    spacing = space_db.spacing
    route = geometric_route(space_db.pool, source, target, F, follow["samples"])
    if data_covers_route(steps, route, spacing, follow["trust"], follow["coverage"], follow["relative"]):
        path.time_s += time.perf_counter() - start  # the route's test is part of the search
        return PlannedPath(path, variant_references(path, space_db, F, "chain"))
    followed = follow_references(route, space_db.pool, spacing, source, target, follow["radius"], follow["relative"])
    members = followed.members
    path = PathResult(references=followed.references, clusters=np.asarray(space_db.labels)[members],
                      members=[np.array([m]) for m in members], weights=[np.ones(1) for _ in members],
                      lengths=np.zeros(1), paths=[tuple(members.tolist())], iterations=0, converged=True,
                      time_s=path.time_s + time.perf_counter() - start, solver="follow", local_spaces=False)
    return PlannedPath(path, followed.references, followed.times, {"start": "geometric"}, followed=True)


def guided_morph(space_db, source, target, F, n_frames=defaults.N_FRAMES, variant=defaults.PATH_VARIANT,
                 path_options=None, interpolation=None, show_progress=False):
    """The data-driven morph of a path variant: :func:`plan_path` in the variant's spaces, then
    :func:`interpolate`. ``space_db`` holds the variant's spaces (:func:`variant_spaces` or
    :func:`variant_space_db`). Returns a MorphResult."""
    plan = plan_path(space_db, source, target, F, variant, path_options, n_frames)
    interp = {**variant_options(variant, None, interpolation)[1], **plan.interpolation}
    return interpolate(plan.references, F, n_frames, interp, path=plan.path, show_progress=show_progress,
                       times=plan.times)


def morph_pair(method, space_db, source, target, F, n_frames=defaults.N_FRAMES, path_options=None,
               interpolation=None, show_progress=False, variant=defaults.PATH_VARIANT):
    """``method`` between two shapes of the aligned frame: the path variant's guided morph
    (``"datadriven"``) or a baseline. Returns a MorphResult."""
    check_method(method)
    if method != "datadriven":
        return baseline(method, source, target, F, n_frames)
    start = time.perf_counter()
    result = guided_morph(space_db, source, target, F, n_frames, variant, path_options, interpolation,
                          show_progress)
    result.timings["total_s"] = time.perf_counter() - start
    return result


# ------------------------------------------------------------------------- inputs outside (3.5)
def closest_pose_by_landmarks(models, V, pairs):
    """Index of the model whose landmarks best match the input's after a similarity alignment.

    Parameters
    ----------
    models : (N, n, 3) float64
        Candidate templates (database models, one connectivity).
    V : (p, 3) float64
        The input mesh's vertices.
    pairs : (L, 2) int64
        Landmark pairs (template vertex, input vertex).

    Returns
    -------
    index : int
    rms : (N,) float64
        Landmark RMS residual of each model after the best similarity transform, in units of the
        input's landmark spread.
    """
    from morphlib.align import similarity_transform

    Q = np.asarray(V, dtype=np.float64)[pairs[:, 1]]
    spread = np.sqrt(((Q - Q.mean(0)) ** 2).sum(1).mean())
    rms = np.empty(len(models))
    for i, model in enumerate(models):
        P = model[pairs[:, 0]]
        M = similarity_transform(P, Q, scale=True)
        rms[i] = np.sqrt((((P @ M[:3, :3].T + M[:3, 3]) - Q) ** 2).sum(1).mean()) / max(spread, 1e-300)
    return int(np.argmin(rms)), rms


#: grid of :func:`snap_to_grid`: 2**-SNAP_BITS of the template's bounding-box diagonal
SNAP_BITS = 20


def snap_to_grid(V, template):
    """``V (p, 3)`` rounded to a grid of the database frame, ``2**-SNAP_BITS`` (about 1e-6) of the
    template's bounding-box diagonal, rounded down to a power of two (so the rounding is exact).

    Registration is a discontinuous function of its input (closest-point and inlier decisions):
    the rounding differences (1e-16) of the similarity transforms of two copies of an input at
    different scales could move its result by 1e-3. On the grid both copies are the same numbers
    (unless a coordinate straddles a grid boundary, chance about 1e-9 per coordinate), so the
    whole morph is the same in the database frame; the geometry moves by at most 1e-6 diagonals.
    """
    from morphlib.geometry import bounding_box_diagonal

    q = 2.0 ** (np.floor(np.log2(bounding_box_diagonal(template))) - SNAP_BITS)
    return np.round(np.asarray(V, dtype=np.float64) / q) * q


def remesh_inputs(templates, F, inputs, landmarks, template=0, say=print, names=None, **remesh_options):
    """Remesh each input mesh to the database connectivity in the database's frame.

    Each input is first brought to the database by the similarity transform (scale, rotation,
    translation; Umeyama) that takes its landmarks onto those of the database model closest to it
    in pose (:func:`closest_pose_by_landmarks`); every input after the first gets the first's
    scale (one morph, one size). Then:

    * the first input is registered from that closest model (:class:`~morphlib.remesh.
      CorrespondenceRemesher`);
    * a later input with the first's connectivity is not registered again: the first's
      barycentric correspondence is carried to it (:meth:`~morphlib.remesh.
      CorrespondenceRemesher.carry`);
    * a later input of another connectivity is registered starting from the first's remeshing,
      carried into its pose by deformation transfer of the pose change between the two closest
      database models.

    Finally each remeshed input is moved rigidly onto ``templates[template]``.

    Parameters
    ----------
    templates : (N, n, 3) float64
        Aligned database models (connectivity ``F``).
    F : (m, 3) int64
    inputs : list of (V (p, 3), F_in (q, 3))
    landmarks : list of (L, 2) int64
        Per input, pairs (template vertex, input vertex).
    template : int
        The model the remeshed inputs are aligned onto (the database's alignment reference).
    names : list of str, optional
        Per input, its role and file for messages (``"source mesh lion0.obj"``).

    Returns
    -------
    remeshed : (len(inputs), n, 3) float64
        In the aligned database frame.
    quality : list of dict
        Per input: registration distances, the figures of :func:`morphlib.remesh.
        remeshing_quality` (self-intersections of input, template and remeshed input, flipped
        faces, Hausdorff distance in bbox diagonals), degenerate faces, unprojected vertices,
        landmark error, ``scale`` (of the similarity), seconds, ``template`` (the model
        registered from, or -1 when carried), ``mode`` (``"registered"``, ``"carried"``, ``"registered_from_source"``)
        and ``to_input`` (4, 4): the similarity taking the remeshed input back onto the input's
        own scale and placement, ``[V_input, 1]^T ≈ to_input @ [remeshed, 1]^T``.
    """
    from morphlib.align import procrustes, similarity_transform
    from morphlib.remesh import CorrespondenceRemesher, remeshing_quality
    from morphlib.transfer import DeformationTransfer

    names = names or [f"input mesh {k + 1}" for k in range(len(inputs))]
    remeshers = {}
    out, quality = [], []
    first, first_choice = None, None  # (remesher, result, (V, F_in), to_db) of the first input, its model
    scale = None
    for k, ((V, F_in), pairs) in enumerate(zip(inputs, landmarks)):
        start = time.perf_counter()
        V, F_in = np.asarray(V, dtype=np.float64), np.asarray(F_in, dtype=np.int64)
        choice = closest_pose_by_landmarks(templates, V, pairs)[0]
        P, Q = V[pairs[:, 1]], templates[choice][pairs[:, 0]]
        if scale is None:
            to_db = similarity_transform(P, Q)
            scale = float(np.cbrt(np.linalg.det(to_db[:3, :3])))
        else:
            to_db = similarity_transform(scale * P, Q, scale=False) @ np.diag([scale, scale, scale, 1.0])
        V_db = snap_to_grid(V @ to_db[:3, :3].T + to_db[:3, 3], templates[choice])
        same = first is not None and len(V) == len(first[2][0]) and np.array_equal(F_in, first[2][1])
        if same:
            mode = "carried"
            result = first[0].carry(first[1], V_db, F_in, pairs, name=names[k])
            choice = -1
        elif first is not None:
            # start from the source's remeshing, carried into this input's pose: the deformation
            # from the source's closest database pose to this input's, transferred onto it [SP04]
            mode = "registered_from_source"
            start_shape = DeformationTransfer(templates[first_choice], first[1].V, F).transfer(templates[choice])
            result = CorrespondenceRemesher(start_shape, F, **remesh_options).remesh(V_db, F_in, pairs, name=names[k])
        else:
            mode = "registered"
            if choice not in remeshers:
                remeshers[choice] = CorrespondenceRemesher(templates[choice], F, **remesh_options)
            result = remeshers[choice].remesh(V_db, F_in, pairs, name=names[k])
        if first is None:
            first, first_choice = (remeshers[choice], result, (V, F_in), to_db), choice
        R, t = procrustes(result.V, templates[template])
        placed = result.V @ R.T + t
        rigid = np.eye(4)
        rigid[:3, :3], rigid[:3, 3] = R, t
        out.append(placed)
        to_input = np.linalg.inv(rigid @ to_db)
        figures = remeshing_quality(V, F_in, placed @ to_input[:3, :3].T + to_input[:3, 3], F,
                                    templates[first_choice if choice < 0 else choice])
        quality.append({
            "template": int(choice),
            "mode": mode,
            **{key: figures[key] for key in ("self_intersections_input", "self_intersections_template",
                                             "self_intersections_remeshed", "self_intersection_excess")},
            "mean_distance": float(result.mean_template_to_target),
            "max_distance": float(result.max_template_to_target),
            "mean_distance_back": float(result.mean_target_to_template),
            "max_distance_back": float(result.max_target_to_template),
            "hausdorff": figures["hausdorff"],
            "flipped_faces": figures["flipped_faces"],
            "degenerate_faces": int(result.n_degenerate),
            "unprojected_vertices": int(result.n_unprojected),
            "landmark_error": float(result.landmark_error),
            "scale": scale,
            "to_input": to_input.tolist(),
            "seconds": time.perf_counter() - start,
        })
        say(f"remeshed {names[k]} ({mode}): {result.summary()}")
    return np.stack(out), quality


def fit_inputs(remeshed, database_vertices, F, lam=defaults.FIT_LAMBDA):
    """Closest database models of the remeshed ends, deformed towards them by Eq. 8.

    Parameters
    ----------
    remeshed : (2, n, 3) float64
        N̂_S, N̂_T.
    database_vertices : (N, n, 3) float64
        The aligned models searched.

    Returns
    -------
    FittedInputs
    """
    from morphlib.transfer import fit_closest_model

    fits = [fit_closest_model(V, database_vertices, F, lam=lam) for V in remeshed]
    return FittedInputs(np.array([int(i) for i, _ in fits]), np.stack([f for _, f in fits]))


def transfer_references(space_db, remeshed, fitted, F, path_options=None, transfer_method=defaults.TRANSFER_METHOD,
                        variant=defaults.PATH_VARIANT, n_frames=defaults.N_FRAMES):
    """The path between the Eq. 8 fits Ŝ_S, Ŝ_T (Sec. 3.3), each reference transferred [SP04] from
    the closer end onto the input.

    Parameters
    ----------
    space_db : ShapeSpaceDatabase
    remeshed, fitted : (2, n, 3) float64
        N̂_S, N̂_T and Ŝ_S, Ŝ_T; the target ends are aligned onto the source ends here.

    Returns
    -------
    TransferredReferences
    """
    from morphlib.align import rigid_align
    from morphlib.distance import pairwise_sq_distance
    from morphlib.transfer import DeformationTransfer

    N_s, N_t = remeshed
    S_s, S_t = fitted
    S_t, N_t = rigid_align(S_t, S_s), rigid_align(N_t, N_s)
    plan = plan_path(space_db, S_s, S_t, F, variant, path_options, n_frames)
    path, inner = plan.path, plan.references[1:-1]
    sides, transferred = [], [N_s]
    if len(inner):
        closer = pairwise_sq_distance(inner, np.stack([S_s, S_t]))
        transfer = {"source": DeformationTransfer(S_s, N_s, F, method=transfer_method),
                    "target": DeformationTransfer(S_t, N_t, F, method=transfer_method)}
        for ref, (ds, dt) in zip(inner, closer):
            side = "source" if ds <= dt else "target"
            sides.append(side)
            transferred.append(transfer[side].transfer(ref))
    transferred.append(N_t)
    return TransferredReferences(path, np.stack(transferred), sides, plan.times, plan.interpolation)


def morph_transferred(method, references, F, n_frames=defaults.N_FRAMES, interpolation=None, path=None,
                      show_progress=False, variant=defaults.PATH_VARIANT, times=None, plan_interpolation=None):
    """Frames of an input outside the database: guided by its transferred ``references (R, n, 3)``
    (at ``times``, with the plan's options ``plan_interpolation`` over the variant's
    interpolation: :class:`TransferredReferences`), or a baseline between its ends. Returns a
    MorphResult."""
    check_method(method)
    if method == "datadriven":
        interp = {**variant_options(variant, interpolation=interpolation)[1], **(plan_interpolation or {})}
        return interpolate(references, F, n_frames, interp, path=path, show_progress=show_progress, times=times)
    return baseline(method, references[0], references[-1], F, n_frames)


# ------------------------------------------------------------------------------- compositions
def check_method(method):
    if method not in METHODS:
        raise MorphlibError(f"unknown method {method!r} (expected one of {', '.join(METHODS)})")


def check_frames(n_frames):
    if int(n_frames) < 2:
        raise MorphlibError(f"need at least 2 frames, got {n_frames}")


def check_placement(placement):
    if placement not in PLACEMENTS:
        raise MorphlibError(f"unknown placement {placement!r} (expected one of {', '.join(PLACEMENTS)})")


def place_in_source_frame(frames, rotation, translation):
    """Undo a rigid alignment ``aligned = V @ rotation.T + translation``: (K, n, 3) float64."""
    return (np.asarray(frames, dtype=np.float64) - translation) @ rotation


def place_keyframes(frames, times, start, end, centre=None):
    """Frames of the aligned database frame moved so that the first is the source as given and the
    last the target as given, the motion between them interpolated along the morph.

    The frame of time ``t`` is moved by :func:`morphlib.align.interpolate_similarity` of ``start``
    and ``end`` at ``t``: log-linear scale, geodesic rotation, and the centre moving on a straight
    line, the rotation turning about ``centre``. In the aligned frame both ends have one centroid
    (Procrustes moves centroids onto each other), so by default the motion turns about the shape's
    own centroid and no frame swings about a far origin.

    Parameters
    ----------
    frames : (K, n, 3) float64
        In the aligned frame; ``frames[0]`` the source end, ``frames[-1]`` the target end.
    times : (K,) float64
        Their times in [0, 1] (:attr:`MorphResult.times`).
    start, end : (4, 4) float64
        Similarities taking the source end (time 0) and the target end (time 1) from the aligned
        frame onto the source and the target as given.
    centre : (3,) float64, optional
        Default: the midpoint of the centroids of ``frames[0]`` and ``frames[-1]``.

    Returns
    -------
    placed : (K, n, 3) float64
    placement : (K, 4, 4) float64
        ``placed[k] = frames[k] @ placement[k, :3, :3].T + placement[k, :3, 3]``.
    """
    from morphlib.align import interpolate_similarity, transform_points

    frames = np.asarray(frames, dtype=np.float64)
    if centre is None:
        centre = 0.5 * (frames[0].mean(axis=0) + frames[-1].mean(axis=0))
    placement = interpolate_similarity(start, end, times, centre)
    return transform_points(frames, placement), placement


def place_result(result, start, end, placement="keyframes", source=None):
    """Move a MorphResult out of the aligned frame, in place: frames at ``result.times`` and
    references at ``result.reference_times`` (:func:`place_keyframes`, about the frames' centre),
    or, for ``placement="source"``, everything by the source's motion ``start`` (``source``: a
    function doing exactly that to a (K, n, 3) stack, default :func:`~morphlib.align.
    transform_points` by ``start``). Sets ``result.placement``; returns ``result``.
    """
    from morphlib.align import transform_points

    check_placement(placement)
    K = len(result.frames)
    if placement == "source":
        move = source or (lambda X: transform_points(X, start))
        result.frames = move(result.frames)
        if result.references is not None:
            result.references = move(result.references)
        result.placement = np.tile(np.asarray(start, dtype=np.float64), (K, 1, 1))
        return result
    centre = 0.5 * (result.frames[0].mean(axis=0) + result.frames[-1].mean(axis=0))
    result.frames, result.placement = place_keyframes(result.frames, result.times, start, end, centre)
    if result.references is not None:
        result.references = place_keyframes(result.references, result.reference_times, start, end, centre)[0]
    return result


def kept_models(database, exclude, protected=()):
    """(N,) bool mask of the models kept after removing ``exclude`` (indices or names)."""
    keep = np.ones(database.n_models, dtype=bool)
    if exclude is not None and len(exclude):
        removed = np.asarray([database.index(e) for e in exclude], dtype=np.int64)
        if np.isin(protected, removed).any():
            raise MorphlibError("--exclude removes the source or the target from the database")
        keep[removed] = False
    return keep


def morph(database, source, target, n_frames=defaults.N_FRAMES, method="datadriven", exclude=None,
          max_size=defaults.UPSAMPLE_MAX_SIZE, preference=None, seed=defaults.SEED, path_options=None,
          interpolation=None, reference=defaults.ALIGN_REFERENCE, show_progress=True,
          variant=defaults.PATH_VARIANT, prepared=None, placement="keyframes"):
    """One call: morph model ``source`` of ``database`` into model ``target``.

    Parameters
    ----------
    database : MeshDatabase
    source, target : int or str
        Model indices or names.
    n_frames : int
        Frames in all; the first equals the source, the last the target.
    method : {"datadriven", "arap", "poisson", "linear"}
    exclude : sequence of int, optional
        Models removed from the database before the offline stage (never the source or target).
    max_size, preference, seed, path_options, interpolation
        See :func:`build_shape_spaces`, :func:`find_path` and :func:`interpolate`.
    reference : int
        Model the database is rigidly aligned to.
    variant : str
        Path variant (:data:`PATH_VARIANTS`).
    prepared : PreparedSpaces, optional
        The offline stage of ``database``, done before (:func:`prepare`); ``exclude``,
        ``max_size``, ``preference``, ``seed`` and ``reference`` are then those it was prepared with.
    placement : {"keyframes", "source"}
        ``"keyframes"``: the first frame is the source and the last the target, each where the
        database has it, the rigid motion between them interpolated along the morph
        (:func:`place_keyframes`); ``"source"``: every frame (and reference) in the source's
        position and orientation.

    Returns
    -------
    result : MorphResult
        Frames and references placed; ``result.placement`` holds each frame's rigid motion out of
        the aligned frame.
    space_db : ShapeSpaceDatabase or None
    """
    from morphlib.align import align_database, inverse_rigid

    check_method(method)
    check_frames(n_frames)
    check_placement(placement)
    i, j = database.index(source), database.index(target)
    space_db = None
    if prepared is not None:
        aligned = prepared.aligned.vertices
        rotations = prepared.aligned.extras["align_rotations"]
        translations = prepared.aligned.extras["align_translations"]
        if method == "datadriven":
            space_db = prepared.spaces_for(variant)
            path_options = {**prepared.meta.get("path_options", {}), **(path_options or {})}
    else:
        aligned, rotations, translations = align_database(database.vertices, reference=reference)
    if method == "datadriven" and space_db is None:
        keep = kept_models(database, exclude, protected=(i, j))
        space_db = variant_spaces(aligned[keep], database.faces, variant, max_size=max_size, preference=preference,
                                  seed=seed, interpolation=interpolation, show_progress=show_progress)
    result = morph_pair(method, space_db, aligned[i], aligned[j], database.faces, n_frames, path_options,
                        interpolation, show_progress=show_progress, variant=variant)
    # the morph ends at aligned[j] itself (no alignment onto the source): its own alignment, undone
    place_result(result, inverse_rigid(rotations[i], translations[i]), inverse_rigid(rotations[j], translations[j]),
                 placement, source=lambda X: place_in_source_frame(X, rotations[i], translations[i]))
    return result, space_db


def morph_foreign(database, source, target, landmarks=None, target_landmarks=None, n_frames=defaults.N_FRAMES,
                  method="datadriven", exclude=None, max_size=defaults.UPSAMPLE_MAX_SIZE, preference=None,
                  seed=defaults.SEED, path_options=None, interpolation=None, lam=defaults.FIT_LAMBDA,
                  reference=defaults.ALIGN_REFERENCE, transfer_method=defaults.TRANSFER_METHOD, say=print,
                  show_progress=True, variant=defaults.PATH_VARIANT, prepared=None, placement="keyframes"):
    """Morph mesh files ``source`` and ``target`` (or database models) guided by ``database``
    (with ``prepared`` spaces, as :func:`morph`).

    Mesh files may be open (holes, borders) and of any scale and placement: each is brought to the
    database by the similarity transform of its landmarks (:func:`remesh_inputs`) and every step
    runs in the database's frame. With ``placement="keyframes"`` (default) the first frame is the
    remeshed source in the source's own scale and placement and the last the remeshed target in
    the target's (each moved by its own ``to_input``), the similarity between them interpolated
    along the morph (:func:`place_keyframes`); with ``"source"`` every frame comes back in the
    source's scale and placement. Either way a similarity transform of both inputs moves the frames
    by just that transform. Frames have the database connectivity.

    Returns
    -------
    result : MorphResult
    summary : dict
        JSON-ready description (closest models, remeshing quality, transfer sides) and ``faces``.
    """
    from morphlib.align import align_database, inverse_rigid, procrustes, rigid_align
    from morphlib.errors import LandmarkError
    from morphlib.io import MESH_SUFFIXES, read_mesh
    from morphlib.landmarks import read_landmarks

    check_method(method)
    check_frames(n_frames)
    check_placement(placement)
    if prepared is not None:
        aligned = prepared.aligned.vertices
        rotations = prepared.aligned.extras["align_rotations"]
        translations = prepared.aligned.extras["align_translations"]
        reference = prepared.meta["config"]["reference"]
    else:
        aligned, rotations, translations = align_database(database.vertices, reference=reference)
    F = database.faces
    ends, files, inputs, pairs, names = {}, {}, [], [], []
    for role, item, lm in (("source", source, landmarks), ("target", target, target_landmarks or landmarks)):
        if str(item).lower().endswith(MESH_SUFFIXES):
            V, F_in = read_mesh(item)
            if lm is None:
                raise MorphlibError(f"{item}: the {role} mesh is outside the database and needs --landmarks "
                                    "(pairs of database template vertex and input vertex)")
            files[role] = (V, F_in)
            inputs.append((V, F_in))
            names.append(f"{role} mesh {item}")
            try:
                pairs.append(read_landmarks(lm, aligned.shape[1], len(V)))
            except LandmarkError as error:
                raise LandmarkError(f"{error} (landmarks of the {role} mesh {item}: columns database template "
                                    "vertex, input vertex; give --target-landmarks when the target mesh's "
                                    "connectivity differs from the source's)") from None
        else:
            ends[role] = aligned[database.index(item)]
    if inputs:
        remeshed, quality = remesh_inputs(aligned, F, inputs, pairs, template=reference, say=say, names=names)
    else:
        remeshed, quality = np.zeros((0,)), []
    for k, role in enumerate(role for role in ("source", "target") if role in files):
        ends[role] = remeshed[k]
    summary = {"source": str(source), "target": str(target), "remeshing": quality, "faces": F}
    if method == "datadriven":
        if prepared is not None:
            keep = np.zeros(len(aligned), dtype=bool)
            keep[prepared.kept] = True
            space_db = prepared.spaces_for(variant)
        else:
            keep = kept_models(database, exclude)
            space_db = variant_spaces(aligned[keep], F, variant, max_size=max_size, preference=preference,
                                      seed=seed, interpolation=interpolation, show_progress=show_progress)
        ends_V = np.stack([ends["source"], ends["target"]])
        fits = fit_inputs(ends_V, aligned[keep], F, lam=lam)
        refs = transfer_references(space_db, ends_V, fits.fitted, F, path_options, transfer_method, variant, n_frames)
        result = morph_transferred(method, refs.transferred, F, n_frames, interpolation, path=refs.path,
                                   times=refs.times, plan_interpolation=refs.interpolation,
                                   show_progress=show_progress, variant=variant)
        kept = np.flatnonzero(keep)
        summary.update(closest_models=[database.names[kept[i]].item() for i in fits.closest],
                       transfer_from=refs.transfer_from, models=database.n_models,
                       models_after_interp=space_db.n_models)
    else:
        ends_V = np.stack([ends["source"], rigid_align(ends["target"], ends["source"])])
        result = morph_transferred(method, ends_V, F, n_frames)
    # every step ran in the database's frame: each end's motion out of it, the similarity that
    # brought a mesh file there inverted, or a database model's alignment undone
    out_of_aligned = {}
    for role, item in (("source", source), ("target", target)):
        if role in files:
            out_of_aligned[role] = np.asarray(quality[list(files).index(role)]["to_input"], dtype=np.float64)
        else:
            i = database.index(item)
            out_of_aligned[role] = inverse_rigid(rotations[i], translations[i])
    # the morph ends at the target end rigidly aligned onto the source end: that motion, undone
    R, t = procrustes(ends["target"], ends["source"])
    end = out_of_aligned["target"] @ inverse_rigid(R, t)
    source_motion = None  # placement="source", mesh file: its to_input (transform_points)
    if "source" not in files:
        i = database.index(source)
        source_motion = lambda X: place_in_source_frame(X, rotations[i], translations[i])
    place_result(result, out_of_aligned["source"], end, placement, source=source_motion)
    return result, summary

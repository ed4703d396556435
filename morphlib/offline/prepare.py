"""The offline stage of one database, prepared once for any number of morphs (Sec. 3.1-3.2).

Alignment, then the path variant's spaces (:data:`morphlib.online.variants.PATH_VARIANTS`):
upsampling and Affinity Propagation for ``paper`` (:func:`build_shape_spaces`), the original models
for the others (:func:`variant_spaces`), or the sparse kNN graph of large databases
(:func:`scalable_spaces`). :func:`prepare` composes them into :class:`PreparedSpaces`.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from morphlib import defaults
from morphlib.errors import MorphlibError
from morphlib.online.variants import SCALABLE_PATH_OPTIONS, pair_interpolation, variant_spec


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
        searched on it (:class:`~morphlib.online.path.SparseReferencePathFinder`).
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
        """The database's resolution (:func:`morphlib.online.follow.database_spacing`) of the models."""
        if getattr(self, "_spacing", None) is None:
            from morphlib.online.follow import database_spacing

            K = self.finder.K
            d = np.diag(K)
            dbar = np.sqrt(np.maximum(d[:, None] + d[None, :] - 2.0 * K, 0.0) / self.finder.n)
            self._spacing = database_spacing(dbar)
        return self._spacing

    @property
    def pool(self):
        """The models prepared for nearest-shape queries (:class:`morphlib.evaluation.plausibility.ShapePool`)."""
        if getattr(self, "_pool", None) is None:
            from morphlib.evaluation.plausibility import ShapePool

            self._pool = ShapePool(np.asarray(self.vertices, dtype=np.float64))
        return self._pool

    @property
    def finder(self):
        """The :class:`~morphlib.online.path.ReferencePathFinder` of these spaces (Gram matrix computed once),
        or the :class:`~morphlib.online.path.SparseReferencePathFinder` on ``graph`` when it is set."""
        if self._finder is None:
            from morphlib.online.path import ReferencePathFinder, SparseReferencePathFinder

            if self.graph is not None:
                self._finder = SparseReferencePathFinder(self.vertices, self.graph, self.labels)
            else:
                self._finder = ReferencePathFinder(self.vertices, self.labels)
        return self._finder


@dataclass
class PreparedSpaces:
    """The offline stage of one database, prepared once for any number of morphs (Sec. 3.1-3.2).

    Written by ``morphlib prepare`` and the workflow's ``build_shape_spaces`` rule, read by
    ``morphlib morph --spaces`` (:func:`morphlib.io.results.save_spaces`, :func:`~morphlib.io.results.
    load_spaces`).

    Attributes
    ----------
    aligned : morphlib.io.database.MeshDatabase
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


def upsample(vertices, F, max_size=defaults.UPSAMPLE_MAX_SIZE, preference=None, seed=defaults.SEED,
             interpolation=None, show_progress=True, workers=1, prior=None, similarity=None, damping=None):
    """Sec. 3.2 step 1: :func:`morphlib.offline.upsample.upsample_database` with ARAP pair interpolation.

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
    prior : morphlib.offline.upsample.PriorUpsampling, optional
        An earlier upsampling with the same ``interpolation`` whose shared clusters are copied.

    Returns
    -------
    morphlib.offline.upsample.UpsampleResult
    """
    from morphlib.offline.upsample import upsample_database

    return upsample_database(vertices, F, max_size=max_size, preference=preference, random_state=seed,
                             show_progress=show_progress, workers=workers, prior=prior, similarity=similarity,
                             damping=damping, **pair_interpolation(interpolation))


def cluster(upsampled, preference=None, seed=defaults.SEED, upsample_s=0.0, similarity=None, damping=None):
    """Sec. 3.2 step 2: local shape spaces (Affinity Propagation) of an upsampled database.

    Parameters
    ----------
    upsampled : morphlib.offline.upsample.UpsampleResult
        Or any object with ``vertices (M, n, 3)``, ``provenance (M, 2)`` and ``labels``.
    preference, similarity, damping
        Affinity Propagation settings, as in :func:`upsample`.

    Returns
    -------
    ShapeSpaceDatabase
    """
    from morphlib.offline.shape_space import cluster_shapes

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


def variant_spaces(vertices, F, variant=defaults.PATH_VARIANT, max_size=defaults.UPSAMPLE_MAX_SIZE,
                   preference=None, seed=defaults.SEED, interpolation=None, show_progress=True, workers=1,
                   similarity=None, damping=None):
    """The offline stage of a :data:`~morphlib.online.variants.PATH_VARIANTS` entry: a ShapeSpaceDatabase.

    ``paper`` runs :func:`build_shape_spaces` (Affinity Propagation settings ``preference``,
    ``similarity``, ``damping``); the other variants use the original models only,
    each its own space (``discrete``, ``chain``) or grouped by
    :func:`morphlib.offline.shape_space.neighbourhood_shapes` (``neighbourhood``).
    """
    from morphlib.offline.shape_space import neighbourhood_shapes
    from morphlib.offline.upsample import original_provenance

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
    """The offline stage of a :data:`~morphlib.online.variants.PATH_VARIANTS` entry for large databases (10^5 models).

    :func:`morphlib.offline.scalable.prepare_scalable`: randomized PCA, kNN candidates in the principal
    coordinates, Eq. 1 re-measured on them, a sparse d̄ graph; for ``neighbourhood``/``paper``
    spaces, Affinity Propagation on that graph
    (:func:`morphlib.offline.shape_space.sparse_affinity_propagation`). For ``paper`` a database of fewer
    than ``max_size`` models is first upsampled as by the dense stage (:func:`upsample`: the same
    models and provenance), and the graph and clusters are those of the upsampled models. A stack
    to cluster of at most ``complete_max`` models gets the complete graph (the dense Eq. 1 matrix;
    :func:`~morphlib.offline.scalable.prepare_scalable`) and the dense Affinity Propagation settings: the
    clusters of the dense stage. Paths are searched on the graph
    (:class:`~morphlib.online.path.SparseReferencePathFinder`) for the variants without local spaces
    (``discrete``, ``chain``); paths through local spaces use the dense finder, up to
    :data:`morphlib.online.path.DENSE_LIMIT` models.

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
        :data:`morphlib.offline.scalable.COMPLETE_GRAPH_MAX`; 0: always the kNN graph). The variants
        without clusters (``discrete``, ``chain``) keep the kNN graph.

    Returns
    -------
    ShapeSpaceDatabase
        ``vertices`` (M, n, 3): the models (float32 when aligned here), or, upsampled, the
        originals then the interpolated models (float64); ``provenance`` (M, 2) and
        ``upsample_labels`` as :func:`upsample` gives them; ``graph`` (M, M) set, its finder holding
        the reduction (none on a complete graph).
    """
    from morphlib.offline.scalable import COMPLETE_GRAPH_MAX, align_chunked, prepare_scalable
    from morphlib.offline.upsample import original_provenance
    from morphlib.online.path import SparseReferencePathFinder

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


def variant_space_db(space_db, variant):
    """The spaces ``variant`` searches, derived from the paper's offline stage ``space_db`` (its
    original models are the database): ``space_db`` itself for ``paper``."""
    if variant_spec(variant)["spaces"] == "upsampled":
        return space_db
    return variant_spaces(space_db.vertices[space_db.provenance[:, 1] < 0], None, variant)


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
        :data:`morphlib.offline.scalable.COMPLETE_GRAPH_MAX` models on the complete graph). Default: when
        the database has more than :data:`morphlib.online.path.DENSE_LIMIT` models.

    Returns
    -------
    PreparedSpaces
    """
    from morphlib.geometry.align import align_database
    from morphlib.io.database import MeshDatabase
    from morphlib.online.path import DENSE_LIMIT

    start = time.perf_counter()
    keep = kept_models(database, exclude)
    scalable = bool(database.n_models > DENSE_LIMIT if scalable is None else scalable)
    if scalable:
        from morphlib.offline.scalable import align_chunked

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


def kept_models(database, exclude, protected=()):
    """(N,) bool mask of the models kept after removing ``exclude`` (indices or names)."""
    keep = np.ones(database.n_models, dtype=bool)
    if exclude is not None and len(exclude):
        removed = np.asarray([database.index(e) for e in exclude], dtype=np.int64)
        if np.isin(protected, removed).any():
            raise MorphlibError("--exclude removes the source or the target from the database")
        keep[removed] = False
    return keep

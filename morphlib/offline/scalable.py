"""The offline stage for large databases (issue 13: 10^5 models of about 3.5k vertices).

The dense stage keeps (N, N) matrices (Eq. 1 distances, the Gram matrix of Sec. 3.3, Affinity
Propagation messages). Here every step is O(N·k) in memory:

1. :func:`align_chunked`: Sec. 3.1 rigid alignment in chunks (one float64 matrix product per
   chunk for the centroids and cross-covariances), stored as float32;
2. :func:`randomized_pca`: a randomized range finder [HMT11] on the implicitly centred
   (N, 3n) matrix, ``n_components`` principal coordinates per model;
3. :func:`reduced_candidates`: nearest neighbours in the leading principal coordinates (a k-d
   tree, or chunked brute force), ``n_candidates`` per model;
4. :func:`rerank`: Eq. 1 re-measured in the full space on the candidates only (differences of
   the float32 coordinates, squared and summed pairwise; each mutual pair once), the ``k``
   nearest kept;
5. :func:`knn_graph`: the symmetric sparse graph of d̄ on those edges, made connected
   (:func:`connect_components`).

Clusters (the local spaces of Sec. 3.2) come from
:func:`morphlib.offline.shape_space.sparse_affinity_propagation` on that graph (damping
:data:`SCALABLE_AP_DAMPING`; where a few decisions keep oscillating, the majority fallback); paths from
:class:`morphlib.online.path.SparseReferencePathFinder` (Dijkstra on it). A stack of at most
``complete_max`` models (:data:`COMPLETE_GRAPH_MAX` from :func:`morphlib.offline.prepare.scalable_spaces`)
gets the complete graph instead, from the dense Eq. 1 matrix, and the dense Affinity Propagation
settings: its clusters are those of the dense stage.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.geometry.align import kabsch_rotations


def _as_rows(vertices):
    """(N, 3n) view of a (N, n, 3) stack (memory maps stay memory maps)."""
    if vertices.ndim != 3 or vertices.shape[2] != 3 or len(vertices) == 0:
        raise MorphlibError(f"vertices must be a non-empty (N, n, 3) stack, got {vertices.shape}")
    return vertices.reshape(len(vertices), -1)


# ------------------------------------------------------------------------------------- align
def _release(array, lo, hi):
    """Drop the pages of rows ``lo:hi`` of a read-only memory map from this process (they stay in
    the page cache): a pass over a large memory map then does not count it all as resident."""
    mm = getattr(array, "_mmap", None)
    if mm is None or getattr(array, "mode", None) != "r" or not array.flags.c_contiguous:
        return
    try:
        import mmap

        row = array.strides[0]
        begin = array.ctypes.data - np.frombuffer(mm, dtype=np.uint8).ctypes.data  # rows' place in the map
        start = begin + lo * row
        start -= start % mmap.PAGESIZE
        length = begin + hi * row - start
        if length > 0 and hasattr(mm, "madvise"):
            mm.madvise(mmap.MADV_DONTNEED, start, min(length, len(mm) - start))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - advice only
        pass


def align_chunked(vertices, reference=0, out=None, chunk=1024, dtype=np.float32):
    """Every model rigidly aligned onto model ``reference`` (Sec. 3.1), chunk by chunk.

    The centroids and cross-covariances of a whole chunk come from one float64 matrix product
    (the flattened models times a (3n, 12) matrix built from the centred reference); the rotations
    are then applied in the precision of ``out`` (float32 by default: float32 round-off, as the
    storage).

    Parameters
    ----------
    vertices : (N, n, 3) array-like (float32 or float64, may be a memory map)
    reference : int
    out : (N, n, 3) array, optional
        Where to write (e.g. a float32 memory map); allocated with ``dtype`` when omitted.
    chunk : int
        Models aligned at once.

    Returns
    -------
    aligned : (N, n, 3) ``dtype``
    rotations : (N, 3, 3) float64
    translations : (N, 3) float64
        ``aligned[k] = vertices[k] @ rotations[k].T + translations[k]``.
    """
    N = len(vertices)
    if N == 0 or vertices.ndim != 3 or vertices.shape[2] != 3:
        raise MorphlibError(f"vertices must be a non-empty (N, n, 3) stack, got {vertices.shape}")
    if not 0 <= reference < N:
        raise MorphlibError(f"alignment reference {reference} is not a model index (0..{N - 1})")
    if out is None:
        out = np.empty(vertices.shape, dtype=dtype)
    target = np.array(vertices[reference], dtype=np.float64)
    n = len(target)
    cy = target.mean(axis=0)
    # flattened model (3n,) @ M (3n, 12) = (H_k row-major (9,), centroid (3,))
    M = np.zeros((3 * n, 12))
    for a in range(3):
        M[a::3, 3 * a:3 * a + 3] = target - cy
        M[a::3, 9 + a] = 1.0 / n
    R = np.empty((N, 3, 3))
    t = np.empty((N, 3))
    for lo in range(0, N, chunk):
        X = np.asarray(vertices[lo:lo + chunk])
        hi = lo + len(X)
        P = X.reshape(len(X), -1).astype(np.float64, copy=False) @ M
        R[lo:hi] = kabsch_rotations(P[:, :9].reshape(-1, 3, 3))
        t[lo:hi] = cy - np.einsum("kj,kij->ki", P[:, 9:], R[lo:hi])
        if lo <= reference < hi:
            R[reference], t[reference] = np.eye(3), 0.0
        Rt = np.ascontiguousarray(R[lo:hi].transpose(0, 2, 1), dtype=out.dtype)
        np.add(np.matmul(X.astype(out.dtype, copy=False), Rt), t[lo:hi, None, :].astype(out.dtype),
               out=out[lo:hi])
        _release(vertices, lo, hi)
    return out, R, t


# ------------------------------------------------------------------------------------ reduce
@dataclass
class Reduction:
    """Principal coordinates of a database.

    Attributes
    ----------
    mean : (D,) float64
        Mean flattened model (D = 3n).
    components : (d, D) float32
        Orthonormal principal directions.
    coords : (N, d) float32
        ``(X - mean) @ components.T``.
    singular_values : (d,) float64
    """

    mean: np.ndarray = field(repr=False)
    components: np.ndarray = field(repr=False)
    coords: np.ndarray = field(repr=False)
    singular_values: np.ndarray

    def project(self, Q):
        """Principal coordinates of flattened shapes ``Q (q, D)``: (q, d) float32."""
        Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
        return (Q - self.mean).astype(np.float32) @ self.components.T


def _times(X, B, mean, chunk):
    """``(X - mean) @ B`` for ``X (N, D)`` read in row chunks: (N, l) float64."""
    B32 = B.astype(np.float32)
    shift = mean @ B
    out = np.empty((len(X), B.shape[1]))
    for lo in range(0, len(X), chunk):
        out[lo:lo + chunk] = np.asarray(X[lo:lo + chunk], dtype=np.float32) @ B32 - shift
    return out


def _times_transpose(X, Q, mean, chunk):
    """``(X - mean).T @ Q`` for ``X (N, D)`` read in row chunks: (D, l) float64."""
    out = np.zeros((X.shape[1], Q.shape[1]))
    for lo in range(0, len(X), chunk):
        out += (np.asarray(X[lo:lo + chunk], dtype=np.float32).T @ Q[lo:lo + chunk].astype(np.float32))
    return out - np.outer(mean, Q.sum(axis=0))


def randomized_pca(X, n_components=48, n_oversamples=16, n_iter=4, chunk=4096, seed=0):
    """Randomized PCA of the rows of ``X`` without forming the centred matrix.

    Halko, Martinsson and Tropp's range finder with ``n_iter`` power iterations (re-orthonormalised
    each half-step), on ``X - mean`` applied implicitly: every pass reads ``X`` once in chunks.

    Parameters
    ----------
    X : (N, D) float32 or float64 (may be a memory map)
    n_components : int
    n_oversamples, n_iter : int
    chunk : int
        Rows per chunk.
    seed : int

    Returns
    -------
    Reduction
    """
    N, D = X.shape
    d = int(min(n_components, N, D))
    if d < 1:
        raise MorphlibError(f"randomized PCA needs n_components >= 1, got {n_components}")
    l = min(d + int(n_oversamples), N, D)
    mean = np.zeros(D)
    for lo in range(0, N, chunk):
        mean += np.asarray(X[lo:lo + chunk]).sum(axis=0, dtype=np.float64)  # no float64 copy
    mean /= N
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(_times(X, rng.standard_normal((D, l)), mean, chunk))[0]
    for _ in range(int(n_iter)):
        Z = np.linalg.qr(_times_transpose(X, Q, mean, chunk))[0]
        Q = np.linalg.qr(_times(X, Z, mean, chunk))[0]
    Bt = _times_transpose(X, Q, mean, chunk)  # (D, l) = ((X - mean).T Q)
    # (X - mean) ≈ Q Bᵀ... B = Qᵀ(X - mean) = Btᵀ; SVD B = U_b S Vᵀ
    U_b, s, Vt = np.linalg.svd(Bt.T, full_matrices=False)
    coords = (Q @ (U_b[:, :d] * s[:d])).astype(np.float32)
    return Reduction(mean, Vt[:d].astype(np.float32), coords, s[:d])


# --------------------------------------------------------------------------------------- knn
def reduced_candidates(coords, n_candidates, chunk=1024, queries=None, method="brute"):
    """Nearest neighbours in principal coordinates.

    Parameters
    ----------
    coords : (N, d) float32
    n_candidates : int
        Neighbours per model (itself excluded).
    queries : (q, d) float32, optional
        Other points to query (nothing excluded); default: every model of ``coords``.
    method : {"brute", "tree"}
        Chunked brute force (O(N²d)), or a k-d tree (:class:`scipy.spatial.cKDTree`, exact too,
        fast in the few leading coordinates of a database of low intrinsic dimension).

    Returns
    -------
    (N or q, c) int64
        Candidate indices, nearest first, ``c = min(n_candidates, N - 1)`` (``N`` for queries).
    """
    coords = np.asarray(coords, dtype=np.float32)
    N = len(coords)
    own = queries is None
    Q = coords if own else np.atleast_2d(np.asarray(queries, dtype=np.float32))
    c = int(min(n_candidates, N - 1 if own else N))
    if c < 1:
        raise MorphlibError(f"need at least one neighbour candidate, got {c} (N={N})")
    if method == "tree":
        from scipy.spatial import cKDTree

        tree = cKDTree(coords)
        _, idx = tree.query(Q, k=c + 1 if own else c)
        idx = np.asarray(idx, dtype=np.int64).reshape(len(Q), -1)
        if not own:
            return idx
        # drop each model itself (or, among duplicates, the last of its ties)
        mine = idx == np.arange(len(Q))[:, None]
        mine[~mine.any(axis=1), -1] = True
        return idx[~mine].reshape(len(Q), c)
    if method != "brute":
        raise MorphlibError(f"unknown neighbour search {method!r} (use 'brute' or 'tree')")
    sq = np.einsum("ij,ij->i", coords, coords)
    out = np.empty((len(Q), c), dtype=np.int64)
    for lo in range(0, len(Q), chunk):
        q = Q[lo:lo + chunk]
        d2 = sq[None, :] - 2.0 * (q @ coords.T)  # + |q|², constant per row
        if own:
            d2[np.arange(len(q)), np.arange(lo, lo + len(q))] = np.inf
        part = np.argpartition(d2, c - 1, axis=1)[:, :c] if c < N else np.tile(np.arange(N), (len(q), 1))
        order = np.argsort(np.take_along_axis(d2, part, axis=1), axis=1, kind="stable")
        out[lo:lo + len(q)] = np.take_along_axis(part, order, axis=1)
    return out


def exact_sq_distances(X, rows, candidates, n_vertices, chunk=32, queries=None):
    """Eq. 1 (d = d̄²) between models (or query shapes) and their candidates, in full space.

    Differences of the stored coordinates are squared and summed (pairwise summation), so close
    shapes suffer no cancellation of the inner-product form; relative error about 1e-7 for float32
    storage.

    Parameters
    ----------
    X : (N, D) float32 or float64
        Flattened models (D = 3 n_vertices).
    rows : (q,) int64
        Models whose candidates are measured (ignored when ``queries`` is given).
    candidates : (q, c) int64
    n_vertices : int
    queries : (q, D) float64, optional
        Shapes outside the stack in place of ``X[rows]``.
    chunk : int
        Candidate rows gathered at once (whole models; small blocks stay in cache).

    Returns
    -------
    (q, c) float64
    """
    candidates = np.asarray(candidates, dtype=np.int64)
    out = np.empty(candidates.shape)
    step = max(1, int(chunk // max(candidates.shape[1], 1)))
    for lo in range(0, len(candidates), step):
        cand = candidates[lo:lo + step]
        if queries is None:
            A = np.asarray(X[np.asarray(rows[lo:lo + step])])
        else:
            A = np.asarray(queries[lo:lo + step], dtype=X.dtype)
        B = np.asarray(X[cand.ravel()]).reshape(cand.shape + (X.shape[1],))
        diff = B - A[:, None, :]
        # pairwise summation along the contiguous axis: relative error ~1e-7 in float32
        out[lo:lo + step] = np.square(diff, out=diff).sum(axis=-1) / n_vertices
    return np.maximum(out, 0.0)


def _sq_distances_once(X, candidates, n_vertices, threads=1):
    """``exact_sq_distances(X, arange(N), candidates)`` with every unordered pair measured once.

    Candidate lists are largely mutual (two thirds of the pairs are distinct on the procedural
    database); each distinct pair ``(a, b), a < b`` is measured as in :func:`exact_sq_distances`
    (``X[b] - X[a]`` squared and summed along the row, pairwise), the pairs of one model ``a`` at
    once, the models split into ``threads`` contiguous ranges run in threads (numpy releases the
    GIL in the gathers and arithmetic). The values are those of :func:`exact_sq_distances`, bit for
    bit.
    """
    N, c = candidates.shape
    a = np.repeat(np.arange(N, dtype=np.int64), c)
    b = candidates.ravel()
    key = np.minimum(a, b) * N + np.maximum(a, b)
    pairs, back = np.unique(key, return_inverse=True)
    first, second = np.divmod(pairs, N)
    bounds = np.searchsorted(first, np.arange(N + 1))
    d = np.empty(len(pairs))

    def work(r0, r1):
        for i in range(r0, r1):
            lo, hi = bounds[i], bounds[i + 1]
            if hi > lo:
                B = X[second[lo:hi]]
                np.subtract(B, X[i], out=B)
                d[lo:hi] = np.square(B, out=B).sum(axis=-1) / n_vertices

    threads = max(1, int(threads or 1))
    if threads == 1:
        work(0, N)
    else:
        from concurrent.futures import ThreadPoolExecutor

        cuts = np.searchsorted(bounds, np.linspace(0, len(pairs), threads + 1)[1:-1])
        edges = np.r_[0, cuts, N]
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(lambda r: work(*r), zip(edges[:-1], edges[1:])))
    return d[back.ravel()].reshape(N, c)


def rerank(X, candidates, k, n_vertices, chunk=32, threads=1):
    """The ``k`` nearest of each model's candidates by exact Eq. 1 distance.

    ``threads``: threads measuring the distances (of the models ``X`` has, one row of
    ``candidates`` each).

    Returns
    -------
    idx : (N, k) int64
    d : (N, k) float64
        d = d̄², nearest first.
    """
    candidates = np.asarray(candidates, dtype=np.int64)
    k = int(min(k, candidates.shape[1]))
    if len(candidates) == len(X) and candidates.size:
        d = _sq_distances_once(X, candidates, n_vertices, threads)
    else:
        d = exact_sq_distances(X, np.arange(len(candidates)), candidates, n_vertices, chunk)
    order = np.argsort(d, axis=1, kind="stable")[:, :k]
    return np.take_along_axis(candidates, order, axis=1), np.take_along_axis(d, order, axis=1)


def connect_components(graph, X, n_vertices, coords=None):
    """Join the connected components of a d̄ graph by their nearest pair (Eq. 1, full space).

    For every component but the largest, the pair (member, non-member) nearest in ``coords``
    (principal coordinates, searched with a k-d tree; the full space, by blocks of brute force, when
    omitted) is measured exactly and added, until the graph is connected.

    Parameters
    ----------
    graph : (N, N) scipy.sparse CSR float64
        Symmetric, d̄ on edges.
    X : (N, D) flattened models
    coords : (N, d) float32, optional

    Returns
    -------
    (N, N) CSR float64, connected
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    space = coords if coords is not None else X
    while True:
        count, comp = connected_components(graph, directed=False)
        if count <= 1:
            return graph
        sizes = np.bincount(comp)
        main = int(np.argmax(sizes))
        rows, cols, vals = [], [], []
        for c in range(count):
            if c == main:
                continue
            inside = np.flatnonzero(comp == c)
            outside = np.flatnonzero(comp != c)
            best = (np.inf, -1, -1)
            if space.shape[1] <= 64:  # few coordinates: a k-d tree on the larger side (exact)
                from scipy.spatial import cKDTree

                small, big = (inside, outside) if len(inside) <= len(outside) else (outside, inside)
                dist, near = cKDTree(np.asarray(space[big], dtype=np.float64)).query(
                    np.asarray(space[small], dtype=np.float64), k=1)
                a = int(np.argmin(dist))
                best = (dist[a], small[a], big[near[a]])
            for la in range(0, len(inside) if best[1] < 0 else 0, 4096):  # blocks of 4096 x 4096
                A = np.asarray(space[inside[la:la + 4096]], dtype=np.float64)
                for lo in range(0, len(outside), 4096):
                    B = np.asarray(space[outside[lo:lo + 4096]], dtype=np.float64)
                    d2 = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * A @ B.T
                    a, b = np.unravel_index(np.argmin(d2), d2.shape)
                    if d2[a, b] < best[0]:
                        best = (d2[a, b], inside[la + a], outside[lo + b])
            i, j = best[1], best[2]
            dij = exact_sq_distances(X, np.array([i]), np.array([[j]]), n_vertices)[0, 0]
            rows += [i, j]
            cols += [j, i]
            vals += [np.sqrt(dij)] * 2
        extra = sp.csr_matrix((vals, (rows, cols)), shape=graph.shape)
        graph = graph.maximum(extra).tocsr()


def knn_graph(idx, d, n_models):
    """Symmetric sparse graph of Eq. 1 distances d̄ on kNN edges (the union of both directions).

    Parameters
    ----------
    idx : (N, k) int64
    d : (N, k) float64
        d = d̄² of each edge.

    Returns
    -------
    (N, N) scipy.sparse CSR float64
        ``G[i, j] = d̄(S_i, S_j)`` on edges (duplicate models: the smallest positive float), no
        diagonal.
    """
    import scipy.sparse as sp

    rows = np.repeat(np.arange(n_models), idx.shape[1])
    # duplicates (d̄ = 0) keep their edge as the smallest positive float: CSR drops no entry
    dbar = np.maximum(np.sqrt(np.maximum(d.ravel(), 0.0)), np.finfo(np.float64).tiny)
    keep = rows != idx.ravel()
    G = sp.csr_matrix((dbar[keep], (rows[keep], idx.ravel()[keep])), shape=(n_models, n_models))
    # both directions of an edge carry the same value ((a-b)² == (b-a)²): the maximum is the union
    G = G.maximum(G.T).tocsr()
    G.sort_indices()
    return G


# ----------------------------------------------------------------------------------- prepare
#: Sparse Affinity Propagation on kNN graphs: the dense settings (0.9, 1000 iterations) oscillate
#: on the procedural database of 10^3 models, where damping 0.97 converges in 1172 iterations (as
#: scikit-learn's dense form restricted to the graph). From 10^4 models on, a few tens of decisions
#: keep changing at any damping (0.99 and 8000 iterations included): the majority fallback.
SCALABLE_AP_DAMPING, SCALABLE_AP_MAX_ITER = 0.97, 2000

#: similarity on kNN graphs (:func:`morphlib.offline.shape_space.similarities`): -d̄², with which the
#: settings above were measured; a complete graph takes the dense stage's
#: :data:`morphlib.defaults.AP_SIMILARITY`
SCALABLE_AP_SIMILARITY = "squared"

#: Stacks of at most this many models to cluster get the complete graph of Eq. 1 distances
#: (:func:`morphlib.offline.prepare.scalable_spaces`): the upsampled small databases of Sec. 3.2 (the
#: samba's 175 models give 2,375). The dense (N, N) matrix costs 8 N² bytes (72 MB here), the
#: graph and the messages on its edges a few times that; sparse Affinity Propagation on it gives
#: the dense stage's clusters (upsampled samba: the same 21 in 27 s, scikit-learn's in 16 s).
COMPLETE_GRAPH_MAX = 3000


@dataclass
class ScalablePreparation:
    """Everything :func:`prepare_scalable` measured.

    Attributes
    ----------
    aligned : (N, n, 3) float32
    rotations : (N, 3, 3) float64
    translations : (N, 3) float64
    reduction : Reduction or None
        None on a complete graph (no neighbour search needs it).
    neighbours : (N, k) int64
    graph : (N, N) scipy.sparse CSR float64
        Eq. 1 d̄ on the (symmetrised, connected) kNN edges.
    spaces : morphlib.offline.shape_space.ShapeSpaces or None
        Sparse Affinity Propagation clusters (``cluster=True``).
    seconds : dict
        Seconds per stage: ``align``, ``reduce``, ``knn``, ``distances``, ``cluster``.
    cluster_info : dict
        Affinity Propagation diagnostics (``converged``, ``n_iter``, ``unstable``, ``damping``; see
        :func:`morphlib.offline.shape_space.sparse_affinity_propagation`), empty without ``cluster``.
    complete : bool
        The graph joins every pair (``complete_max``); ``neighbours`` are then (N, N - 1).
    """

    aligned: np.ndarray = field(repr=False)
    rotations: np.ndarray = field(repr=False)
    translations: np.ndarray = field(repr=False)
    reduction: Reduction = field(repr=False)
    neighbours: np.ndarray = field(repr=False)
    graph: object = field(repr=False)
    spaces: object = None
    seconds: dict = field(default_factory=dict)
    cluster_info: dict = field(default_factory=dict)
    complete: bool = False


def prepare_scalable(vertices, k=10, n_candidates=30, n_components=48, reference=0, cluster=False,
                     preference=None, out=None, seed=0, align=True, on_stage=None, search_dims=16,
                     n_iter=2, damping=None, max_iter=None, fallback=True, threads=1, complete_max=0,
                     similarity=None):
    """The scalable offline stage: align, reduce, kNN, exact distances, (clusters).

    Parameters
    ----------
    vertices : (N, n, 3) float32 or float64 (may be a memory map)
    k : int
        Neighbours per model in the graph (before symmetrisation).
    n_candidates : int
        Candidates per model from the principal coordinates, re-measured exactly.
    n_components : int
        Principal coordinates.
    reference : int
        Alignment reference model.
    cluster : bool
        Also compute sparse Affinity Propagation clusters (the local spaces of ``paper``).
    preference : float, optional
        Affinity Propagation preference (default: median similarity of random pairs; on a complete
        graph, of all pairs, as the dense stage).
    out : (N, n, 3) float32 array, optional
        Storage of the aligned models (e.g. a memory map).
    align : bool
        False: ``vertices`` are aligned already (kept as they are, identity motions).
    search_dims : int or None
        Candidates come from a k-d tree on this many leading principal coordinates (None: brute
        force on all of them).
    n_iter : int
        Power iterations of the randomized PCA.
    damping, max_iter, similarity : float, int, str, optional
        Affinity Propagation settings (default: :data:`SCALABLE_AP_DAMPING`,
        :data:`SCALABLE_AP_MAX_ITER`, :data:`SCALABLE_AP_SIMILARITY` on a kNN graph; the dense
        stage's :data:`morphlib.defaults.AP_DAMPING`, :data:`~morphlib.defaults.AP_MAX_ITER`,
        :data:`~morphlib.defaults.AP_SIMILARITY` on a complete graph).
    fallback : bool
        When the messages do not converge in ``max_iter`` iterations, take the majority exemplar
        decisions of the last window (True, with a warning; ``cluster_info`` records it) or raise.
    threads : int
        Threads measuring the Eq. 1 distances of the candidates (:func:`rerank`).
    complete_max : int
        Up to this many models (and at least two) the graph is complete instead: d̄ of every pair
        from the dense (N, N) Eq. 1 matrix (:func:`morphlib.offline.distance.distance_matrix`, the dense
        stage's), no principal coordinates nor candidate search, ``k = n_candidates = N - 1``.
        0: never.
    on_stage : callable, optional
        ``on_stage(name, seconds)`` after every stage (benchmarks measure memory there).

    Returns
    -------
    ScalablePreparation
    """
    from morphlib.offline.shape_space import sparse_affinity_propagation

    seconds = {}

    def done(name, start):
        seconds[name] = time.perf_counter() - start
        if on_stage is not None:
            on_stage(name, seconds[name])

    start = time.perf_counter()
    if align:
        aligned, R, t = align_chunked(vertices, reference=reference, out=out)
    else:
        aligned, R, t = vertices, np.tile(np.eye(3), (len(vertices), 1, 1)), np.zeros((len(vertices), 3))
    X = _as_rows(aligned)
    n = aligned.shape[1]
    done("align", start)
    N = len(X)
    complete = 1 < N <= int(complete_max or 0)
    start = time.perf_counter()
    reduction = None if complete else randomized_pca(X, n_components=n_components, n_iter=n_iter, seed=seed)
    done("reduce", start)
    start = time.perf_counter()
    if complete:  # every pair is an edge: no candidates to search
        cand = None
    elif search_dims:
        cand = reduced_candidates(reduction.coords[:, :search_dims], max(n_candidates, k), method="tree")
    else:
        cand = reduced_candidates(reduction.coords, max(n_candidates, k))
    done("knn", start)
    start = time.perf_counter()
    if complete:
        from morphlib.offline.distance import distance_matrix

        d = distance_matrix(np.asarray(aligned, dtype=np.float64), squared=True)  # as the dense stage
        np.fill_diagonal(d, np.inf)
        idx = np.argsort(d, axis=1, kind="stable")[:, :N - 1].astype(np.int64)
        d = np.take_along_axis(d, idx, axis=1)
        graph = knn_graph(idx, d, N)
    else:
        idx, d = rerank(X, cand, k, n, threads=threads)
        graph = connect_components(knn_graph(idx, d, N), X, n, reduction.coords)
    done("distances", start)
    spaces = None
    if cluster:
        from morphlib import defaults
        from morphlib.offline.shape_space import similarities

        start = time.perf_counter()
        if damping is None:
            damping = defaults.AP_DAMPING if complete else SCALABLE_AP_DAMPING
        if max_iter is None:
            max_iter = defaults.AP_MAX_ITER if complete else SCALABLE_AP_MAX_ITER
        if similarity is None:
            similarity = defaults.AP_SIMILARITY if complete else SCALABLE_AP_SIMILARITY
        if preference in (None, "median") and not complete:  # complete: the median edge similarity, of all pairs
            preference = float(similarities(sampled_median_sq_distance(X, n, seed=seed), similarity))
        cluster_info = {}
        spaces = sparse_affinity_propagation(graph, preference=preference, damping=damping, max_iter=max_iter,
                                             fallback=fallback, info=cluster_info, similarity=similarity)
        done("cluster", start)
    return ScalablePreparation(aligned, R, t, reduction, idx, graph, spaces, seconds,
                               cluster_info if cluster else {}, complete)


def sampled_median_sq_distance(X, n_vertices, n_pairs=4000, seed=0):
    """Median d = d̄² over random pairs of distinct models (the dense AP default preference is
    minus the median over all pairs)."""
    N = len(X)
    if N < 2:
        return 0.0
    rng = np.random.default_rng([seed, 13])
    i = rng.integers(0, N, n_pairs)
    j = (i + rng.integers(1, N, n_pairs)) % N
    order = np.argsort(i, kind="stable")
    d = exact_sq_distances(X, i[order], j[order, None], n_vertices)[:, 0]
    return float(np.median(d))


def knn_recall(found, exact):
    """Fraction of the exact k nearest neighbours (rows of ``exact (N, k)``) present in ``found``."""
    hits = sum(len(np.intersect1d(a, b)) for a, b in zip(found, exact))
    return hits / exact.size

"""Path optimisation through local shape spaces (Sec. 3.3, Eqs. 2-4).

Source and target are singleton clusters. Two steps alternate (the paper's EM-like scheme):

(a) representatives fixed: shortest path (Dijkstra) over the complete cluster graph with edge
    weights ``f_ij = d̄(cs_i, cs_j)²`` (Eq. 4);
(b) path fixed: new convex weights of every cluster on the path. This module does one
    block-coordinate (Gauss-Seidel) sweep along the path per iteration: cluster ``k`` at path
    position ``p`` gets the exact minimiser of
    ``(||sum_t w_t S_{k,t} - a||² + ||sum_t w_t S_{k,t} - b||²) / n`` over the simplex, where ``a``
    and ``b`` are the *current* representatives of the previous and next node (already updated for
    the previous one). Each block update is exact, and Dijkstra never returns a longer path than
    the current one, so the total length is non-increasing.

Two solvers for (b):

* ``solver="fast"`` (default): everything from Gram matrices. The database Gram matrix is
  computed once; a representative is a weight vector over database models, so
  ``<S_{k,t}, a>`` is a product of a Gram block with the neighbour's weights. Each block is a
  simplex-constrained QP solved exactly by :func:`morphlib.solvers.qp.simplex_qp` (Wolfe's active-set
  method).
* ``solver="cvxpy"``: the paper's reference (CVX [CR12]), written on the 3n-dimensional vertex
  arrays; representatives are explicit vertex arrays and ``f`` is computed from them. It lives
  in :mod:`morphlib.solvers.path_cvxpy`, imported on demand; cvxpy is optional
  (``pip install 'morphlib[reference]'``).

Step (a) is :func:`morphlib.solvers.graph.dijkstra_dense`. Models are ``(n, 3)`` float64 vertex arrays
with the database's connectivity F (m, 3) int64; the database is a stack ``(N, n, 3)``.

``local_spaces=False`` treats every database model as a discrete node (plain Dijkstra over all
models; the paper's Figure 3, top row).
"""

import time
from dataclasses import dataclass, field

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.solvers.graph import dijkstra_dense
from morphlib.solvers.qp import simplex_qp


@dataclass
class PathResult:
    """Result of :func:`find_reference_path`.

    Attributes
    ----------
    references : (K, n, 3) float64
        Reference models, source first and target last.
    clusters : (K-2,) int64
        Cluster label of each intermediate reference.
    members : list of (N_k,) int64
        Database indices of the models combined into each intermediate reference.
    weights : list of (N_k,) float64
        Their convex weights (one-hot without local spaces).
    lengths : (I+1,) float64
        Total path length ``sum d̄(S_p, S_{p+1})²`` after the initial Dijkstra (equal weights) and
        after every iteration; non-increasing.
    paths : list of tuple
        Cluster labels of the intermediate nodes after the initial step and every iteration.
    iterations : int
    converged : bool
    time_s : float
        Wall-clock time of the search (precomputation of the Gram matrix excluded when a
        :class:`ReferencePathFinder` is reused).
    solver : str
    local_spaces : bool
    """

    references: np.ndarray = field(repr=False)
    clusters: np.ndarray
    members: list = field(repr=False)
    weights: list = field(repr=False)
    lengths: np.ndarray
    paths: list = field(repr=False)
    iterations: int
    converged: bool
    time_s: float
    solver: str
    local_spaces: bool

    @property
    def length(self):
        """Final total path length."""
        return float(self.lengths[-1])

    @property
    def n_references(self):
        """Number of intermediate references (N_R without source and target)."""
        return len(self.clusters)


def flat_shape(V, n, name):
    """``V (n, 3)`` checked (shape, finite coordinates) and flattened to (3 n,) float64."""
    V = np.asarray(V, dtype=np.float64)
    if V.shape != (n, 3):
        raise MorphlibError(f"{name} must have shape ({n}, 3), got {V.shape}")
    if not np.all(np.isfinite(V)):
        raise MorphlibError(f"{name} has non-finite coordinates")
    return V.reshape(-1)


class ReferencePathFinder:
    """Precomputed database (Gram matrix, cluster blocks) for repeated path searches.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        The (upsampled) database, rigidly aligned.
    labels : (N,) int
        Cluster of every model (local shape spaces, :func:`morphlib.offline.shape_space.cluster_shapes`).
    gram : (N, N) float64, optional
        ``X Xᵀ`` of the flattened models (e.g. :func:`morphlib.offline.distance.gram_matrix`), or of the
        models less ``centre``. When omitted it is computed from mean-centred models (better
        conditioned distances).
    centre : (3 n,) float64, optional
        The vector subtracted from every flattened model before ``gram`` was computed (default
        zero); see :attr:`centre`.
    symmetric : bool
        ``gram`` is exactly symmetric already (a stored :attr:`K`): used as given, not averaged
        with its transpose (which would return the same bits).
    """

    def __init__(self, vertices, labels, gram=None, centre=None, symmetric=False):
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.ndim != 3 or vertices.shape[2] != 3 or len(vertices) == 0:
            raise MorphlibError(f"vertices must be a non-empty (N, n, 3) stack, got {vertices.shape}")
        labels = np.asarray(labels)
        if labels.shape != (len(vertices),):
            raise MorphlibError(f"labels must have shape ({len(vertices)},), got {labels.shape}")
        self.N, self.n = vertices.shape[:2]
        self.vertices = vertices
        self.X = vertices.reshape(self.N, -1)
        if gram is None:
            self.centre = self.X.mean(axis=0)
            self._K = None
        else:
            K = np.asarray(gram, dtype=np.float64)
            if K.shape != (self.N, self.N):
                raise MorphlibError(f"gram must be ({self.N}, {self.N}), got {K.shape}")
            self.centre = np.zeros(self.X.shape[1]) if centre is None else np.asarray(centre, dtype=np.float64)
            self._K = K if symmetric else 0.5 * (K + K.T)
        self.cluster_labels, inverse = np.unique(labels, return_inverse=True)
        self.labels = inverse.astype(np.int64)
        self.members = [np.flatnonzero(self.labels == k) for k in range(len(self.cluster_labels))]
        self._blocks = None
        self._cvx = {}  # cluster -> cached problem of the cvxpy reference (morphlib.solvers.path_cvxpy)

    @property
    def K(self):
        """(N, N) Gram matrix of the (centred) flattened database, computed on first use."""
        if self._K is None:
            Xc = self.X - self.centre
            K = Xc @ Xc.T
            self._K = 0.5 * (K + K.T)
        return self._K

    @property
    def blocks(self):
        """Gram block ``G_k = X_k X_kᵀ`` of every cluster."""
        if self._blocks is None:
            self._blocks = [self.K[np.ix_(m, m)] for m in self.members]
        return self._blocks

    @property
    def n_clusters(self):
        return len(self.members)

    # ---------------------------------------------------------------- helpers
    def _augmented_gram(self, S, T):
        """Gram matrix of [database; source; target] (N+2, N+2), centred like the database."""
        N = self.N
        K = np.empty((N + 2, N + 2))
        K[:N, :N] = self.K
        rows = []
        for shape in (S, T):
            # first-coordinate filter, then whole rows: one page per model of a memory-mapped X
            candidates = np.flatnonzero(self.X[:, 0] == shape[0])
            hit = [int(i) for i in candidates if np.array_equal(self.X[i], shape)]
            rows.append(hit[0] if hit else None)
        ext = np.stack([S, T]) - self.centre
        cross = None
        if rows[0] is None or rows[1] is None:
            cross = self.X @ ext.T - self.centre @ ext.T
        for a, (shape, row) in enumerate(zip(ext, rows)):
            # a database member reuses its own Gram row: bit-identical distances, no spurious
            # zero-length detours through its copy
            K[:N, N + a] = self.K[:, row] if row is not None else cross[:, a]
            K[N + a, :N] = K[:N, N + a]
        for a in range(2):
            for b in range(2):
                if rows[a] is not None and rows[b] is not None:
                    K[N + a, N + b] = self.K[rows[a], rows[b]]
                elif rows[a] is not None:
                    K[N + a, N + b] = K[rows[a], N + b]
                elif rows[b] is not None:
                    K[N + a, N + b] = K[N + a, rows[b]]
                else:
                    K[N + a, N + b] = ext[a] @ ext[b]
        K[N:, N:] = 0.5 * (K[N:, N:] + K[N:, N:].T)
        return K

    def _check_shape(self, V, name):
        return flat_shape(V, self.n, name)

    @staticmethod
    def _edge_weights(ip, n):
        d = np.diag(ip)
        f = np.maximum(d[:, None] + d[None, :] - 2.0 * ip, 0.0) / n
        np.fill_diagonal(f, np.inf)
        return f

    # ---------------------------------------------------------------- search
    def find(self, source, target, solver="fast", local_spaces=True, max_iterations=50,
             tol=1e-9, qp_tol=1e-13, edge_power=1.0):
        """Reference models from ``source`` to ``target`` (see :func:`find_reference_path`).

        ``edge_power`` (without local spaces only): edges cost ``d^edge_power`` with d = d̄² of
        Eq. 4, so a value above 1 makes long jumps dearer than chains of short steps through
        real models."""
        if solver not in ("fast", "cvxpy"):
            raise MorphlibError(f"unknown path solver {solver!r} (use 'fast' or 'cvxpy')")
        start = time.perf_counter()
        S = self._check_shape(source, "source")
        T = self._check_shape(target, "target")
        if not local_spaces:
            return self._discrete(S, T, solver, start, edge_power)
        if edge_power != 1.0:
            raise MorphlibError("edge_power applies to paths without local spaces only")
        if solver == "fast":
            return self._fast(S, T, max_iterations, tol, qp_tol, start)
        from morphlib.solvers.path_cvxpy import find_path_cvxpy  # optional: needs morphlib[reference]

        return find_path_cvxpy(self, S, T, max_iterations, tol, start)

    def _result(self, path_nodes, node_members, node_weights, refs, lengths, paths, iterations,
                converged, solver, local_spaces, start):
        inter = path_nodes[1:-1]
        return PathResult(
            references=np.stack(refs).reshape(len(refs), self.n, 3),
            clusters=np.array([self.cluster_labels[self.labels[node_members[p][0]]] for p in inter]
                              if inter else [], dtype=self.cluster_labels.dtype),
            members=[np.asarray(node_members[p], dtype=np.int64) for p in inter],
            weights=[np.asarray(node_weights[p], dtype=np.float64) for p in inter],
            lengths=np.asarray(lengths, dtype=np.float64),
            paths=paths, iterations=iterations, converged=converged,
            time_s=time.perf_counter() - start, solver=solver, local_spaces=local_spaces)

    def _discrete(self, S, T, solver, start, edge_power=1.0):
        """Every database model is a node; one Dijkstra (Figure 3, top)."""
        N = self.N
        K = self._augmented_gram(S, T)
        W = self._edge_weights(K, self.n)
        path, length = dijkstra_dense(W if edge_power == 1.0 else W ** edge_power, N, N + 1)
        members = {p: np.array([p]) for p in path[1:-1]}
        weights = {p: np.ones(1) for p in path[1:-1]}
        refs = [S] + [self.X[p] for p in path[1:-1]] + [T]
        labels = tuple(int(self.cluster_labels[self.labels[p]]) for p in path[1:-1])
        return self._result(path, members, weights, refs, [length], [labels], 0, True, solver,
                            False, start)

    def _fast(self, S, T, max_iterations, tol, qp_tol, start):
        import scipy.sparse as sp

        N, m, n = self.N, self.n_clusters, self.n
        K = self._augmented_gram(S, T)
        # node 0 = source, 1..m = clusters, m+1 = target; members index the augmented Gram
        node_idx = [np.array([N])] + self.members + [np.array([N + 1])]
        blocks = [K[np.ix_(node_idx[0], node_idx[0])]] + self.blocks + [
            K[np.ix_(node_idx[-1], node_idx[-1])]]
        weights = [np.full(len(ix), 1.0 / len(ix)) for ix in node_idx]
        rows = np.concatenate([np.full(len(ix), k) for k, ix in enumerate(node_idx)])
        cols = np.concatenate(node_idx)

        def edge_weights():
            R = sp.csr_matrix((np.concatenate(weights), (rows, cols)), shape=(m + 2, N + 2))
            RK = np.asarray(R @ K)
            ip = np.asarray(R @ RK.T).T
            return self._edge_weights(0.5 * (ip + ip.T), n)

        def cross(p, q):  # <member_t of p, rep of q> for all members t of node p
            return K[np.ix_(node_idx[p], node_idx[q])] @ weights[q]

        def path_length(path):
            total = 0.0
            for p, q in zip(path[:-1], path[1:]):
                wp, wq = weights[p], weights[q]
                total += (wp @ blocks[p] @ wp + wq @ blocks[q] @ wq - 2.0 * wp @ cross(p, q))
            return max(total, 0.0) / n

        def update_node(k, a, b):
            G = blocks[k]
            h = cross(k, a) + cross(k, b)
            # ||y-a||² + ||y-b||² = 2 wᵀGw - 2 wᵀh + const  (y = sum_t w_t S_{k,t})
            w_new, info = simplex_qp(2.0 * G, h, tol=qp_tol)
            if info["kkt"] > 1e-6:
                raise MorphlibError(f"path QP for cluster {k - 1} failed (KKT {info['kkt']:.2e})")
            w_old = weights[k]
            if w_new @ G @ w_new - w_new @ h <= w_old @ G @ w_old - w_old @ h:
                weights[k] = w_new

        path, lengths, paths, it, converged = self._alternate(edge_weights, path_length, update_node,
                                                              max_iterations, tol)
        refs = [self._node_shape(node_idx[p], weights[p], S, T) for p in path]
        return self._result(path, node_idx, weights, refs, lengths, paths, it, converged, "fast",
                            True, start)

    def _alternate(self, edge_weights, path_length, update_node, max_iterations, tol):
        """The alternation of Sec. 3.3, shared by both weight solvers.

        Step (a): Dijkstra on ``edge_weights()`` ((m+2, m+2), node 0 the source, the last the
        target). Step (b): ``update_node(k, a, b)`` for every interior node ``k`` of the path in
        turn, ``a``/``b`` its neighbours (one Gauss-Seidel sweep). Stops when the path is unchanged
        and the length ``path_length(path)`` no longer falls by more than ``tol`` relative.

        Returns
        -------
        path : list of int
        lengths : list of float
            Length before the first sweep and after every iteration (non-increasing).
        paths : list of tuple
            Cluster labels of the path after every step (a).
        iterations : int
        converged : bool
        """
        path, _ = dijkstra_dense(edge_weights(), 0, self.n_clusters + 1)
        lengths = [path_length(path)]
        paths = [self._labels_of(path)]
        converged = False
        it = 0
        for it in range(1, max_iterations + 1):
            for pos in range(1, len(path) - 1):
                update_node(path[pos], path[pos - 1], path[pos + 1])
            new_path, _ = dijkstra_dense(edge_weights(), 0, self.n_clusters + 1)
            length = path_length(new_path)
            if length > lengths[-1]:  # rounding: keep the old path when Dijkstra gains nothing
                keep = path_length(path)
                if keep <= length:
                    new_path, length = path, keep
            lengths.append(length)
            paths.append(self._labels_of(new_path))
            stalled = lengths[-2] - lengths[-1] <= tol * max(lengths[-2], 1e-300)
            converged = new_path == path and stalled
            path = new_path
            if converged:
                break
        return path, lengths, paths, it, converged

    def _node_shape(self, idx, w, S, T):
        """Explicit (3n,) representative of augmented member indices ``idx`` with weights ``w``."""
        if idx[0] == self.N:
            return S
        if idx[0] == self.N + 1:
            return T
        return w @ self.X[idx]

    def _labels_of(self, path):
        return tuple(int(self.cluster_labels[p - 1]) for p in path[1:-1])


def find_reference_path(source, target, vertices, labels, solver="fast", local_spaces=True,
                        max_iterations=50, tol=1e-9, gram=None):
    """Reference models of the shortest path through local shape spaces (Sec. 3.3).

    Parameters
    ----------
    source, target : (n, 3) float64
        Source and target (database members or external shapes with the same connectivity,
        rigidly aligned to the database). They become singleton clusters.
    vertices : (N, n, 3) float64
        The (upsampled) database.
    labels : (N,) int
        Local shape space (cluster) of every model.
    solver : {"fast", "cvxpy"}
        Weight step: exact Gram-matrix active-set QP, or the paper's CVX formulation.
    local_spaces : bool
        False: every model is a discrete node, one Dijkstra over all models (Figure 3, top).
    max_iterations : int
        Limit on (Dijkstra + weight sweep) iterations.
    tol : float
        Stop when the path is unchanged and the relative length decrease is at most ``tol``.
    gram : (N, N) float64, optional
        Precomputed ``X Xᵀ`` of the flattened database.

    Returns
    -------
    PathResult
    """
    finder = ReferencePathFinder(vertices, labels, gram=gram)
    return finder.find(source, target, solver=solver, local_spaces=local_spaces,
                       max_iterations=max_iterations, tol=tol)


#: largest database whose local-space paths the sparse finder hands to the dense one (Gram matrix)
DENSE_LIMIT = 5000


class SparseReferencePathFinder:
    """Paths over the original models on a sparse kNN graph (databases of 10^5 models).

    The discrete path of :meth:`ReferencePathFinder.find` with ``local_spaces=False`` (variants
    ``discrete`` and ``chain``) without the (N, N) Gram matrix: Dijkstra
    (:func:`morphlib.solvers.graph.dijkstra_sparse`) on the edges of ``graph``, each costing
    ``(d̄²)^edge_power`` (Eq. 4). A source or target that is a database model is that model's
    node; any other shape becomes a new node joined to its ``k`` nearest models (candidates from
    the principal coordinates when a reduction is given, else from inner products with every
    model; then exact Eq. 1 distances). Source and target are also joined directly, as in the
    complete graph. On a complete graph the path equals the dense finder's. Paths through local
    spaces (``local_spaces=True``) go to a dense :class:`ReferencePathFinder` of the same models
    (databases up to :data:`DENSE_LIMIT` models).

    Parameters
    ----------
    vertices : (N, n, 3) float32 or float64
        Aligned original models (a memory map is read, not copied).
    graph : (N, N) scipy.sparse matrix
        Symmetric Eq. 1 distances d̄ on the edges (:func:`morphlib.offline.scalable.knn_graph`).
    labels : (N,) int, optional
        Local space of every model (default: each model its own).
    reduction : morphlib.offline.scalable.Reduction, optional
        Principal coordinates of ``vertices``, to attach outside shapes quickly.
    k, n_candidates : int
        Edges of an outside shape; candidates re-measured exactly for them.
    """

    def __init__(self, vertices, graph, labels=None, reduction=None, k=10, n_candidates=30):
        import scipy.sparse as sp

        if vertices.ndim != 3 or vertices.shape[2] != 3 or len(vertices) == 0:
            raise MorphlibError(f"vertices must be a non-empty (N, n, 3) stack, got {vertices.shape}")
        self.N, self.n = vertices.shape[:2]
        G = sp.csr_matrix(graph, dtype=np.float64)
        if G.shape != (self.N, self.N):
            raise MorphlibError(f"graph must be ({self.N}, {self.N}), got {G.shape}")
        if G.nnz and (np.any(G.data < 0) or not np.all(np.isfinite(G.data))):
            raise MorphlibError("graph distances must be finite and non-negative")
        G.sort_indices()
        self.graph = G
        labels = np.arange(self.N) if labels is None else np.asarray(labels)
        if labels.shape != (self.N,):
            raise MorphlibError(f"labels must have shape ({self.N},), got {labels.shape}")
        self.labels = labels.astype(np.int64)
        self.vertices = vertices
        self.X = vertices.reshape(self.N, -1)
        self.reduction = reduction
        self.k, self.n_candidates = int(k), int(n_candidates)
        self._costs = {}
        self._sq_norms = None
        self._dense = None

    def _check_shape(self, V, name):
        return flat_shape(V, self.n, name)

    def costs(self, edge_power=1.0):
        """(N, N) CSR edge costs ``max((d̄²)^edge_power, tiny)`` (no edge cost is exactly zero)."""
        if edge_power not in self._costs:
            C = self.graph.copy()
            C.data = np.maximum((C.data ** 2) ** edge_power, np.finfo(np.float64).tiny)
            self._costs[edge_power] = C
        return self._costs[edge_power]

    def nearest(self, Q, k=None):
        """The ``k`` nearest models of shapes ``Q (q, 3n)`` by Eq. 1.

        Returns
        -------
        idx : (q, k) int64
        d : (q, k) float64
            d = d̄², nearest first.
        """
        from morphlib.offline.scalable import exact_sq_distances, reduced_candidates

        Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
        k = int(min(k or self.k, self.N))
        c = int(min(max(self.n_candidates, k), self.N))
        if self.reduction is not None:
            cand = reduced_candidates(self.reduction.coords, c, queries=self.reduction.project(Q))
        else:
            if self._sq_norms is None:
                self._sq_norms = np.concatenate([
                    np.einsum("ij,ij->i", x, x, dtype=np.float64)
                    for x in (np.asarray(self.X[lo:lo + 4096]) for lo in range(0, self.N, 4096))])
            q = Q.astype(self.X.dtype)
            ip = np.concatenate([np.asarray(self.X[lo:lo + 4096]) @ q.T for lo in range(0, self.N, 4096)])
            d2 = self._sq_norms[:, None] - 2.0 * ip
            cand = np.argsort(d2, axis=0, kind="stable")[:c].T
        d = exact_sq_distances(self.X, None, cand, self.n, queries=Q)
        order = np.argsort(d, axis=1, kind="stable")[:, :k]
        return np.take_along_axis(cand, order, axis=1), np.take_along_axis(d, order, axis=1)

    def find(self, source, target, solver="fast", local_spaces=False, max_iterations=None, tol=None,
             qp_tol=None, edge_power=1.0, max_references=None):
        """The discrete path from ``source`` to ``target`` (arguments as
        :meth:`ReferencePathFinder.find`; ``max_iterations``, ``tol``, ``qp_tol`` do not apply).

        ``max_references``: keep at most this many intermediate models of the path, the ones
        nearest to even steps of its arc length (cumulative d̄). On a dense database the chain
        path passes through thousands of near-identical models; the interpolation of a few tens
        of frames needs a few tens of references. ``lengths`` stays the full path's.

        Raises
        ------
        MorphlibError
            For ``local_spaces=True`` on more than :data:`DENSE_LIMIT` models.
        """
        import scipy.sparse as sp

        from morphlib.solvers.graph import dijkstra_sparse

        if local_spaces:
            if self.N > DENSE_LIMIT:
                raise MorphlibError(f"paths through local spaces need the dense finder, limited to {DENSE_LIMIT} "
                                    f"models (got {self.N}); use path variant 'chain' or 'discrete'")
            if self._dense is None:
                self._dense = ReferencePathFinder(np.asarray(self.vertices, dtype=np.float64), self.labels)
            return self._dense.find(source, target, solver=solver, local_spaces=True,
                                    **{k: v for k, v in (("max_iterations", max_iterations), ("tol", tol),
                                                         ("qp_tol", qp_tol)) if v is not None},
                                    edge_power=edge_power)
        if solver not in ("fast", "cvxpy"):
            raise MorphlibError(f"unknown path solver {solver!r} (use 'fast' or 'cvxpy')")
        start = time.perf_counter()
        ends = np.stack([self._check_shape(source, "source"), self._check_shape(target, "target")])
        idx, d = self.nearest(ends, self.k)
        nodes, rows, cols, vals = [], [], [], []
        tiny = np.finfo(np.float64).tiny
        for a, (end, near, dist) in enumerate(zip(ends, idx, d)):
            member = dist[0] == 0.0 and np.array_equal(np.asarray(self.X[near[0]], dtype=np.float64), end)
            if member:
                nodes.append(int(near[0]))
                continue
            node = self.N + a
            nodes.append(node)
            cost = np.maximum(dist ** edge_power, tiny)
            rows += [np.full(len(near), node), near]
            cols += [near, np.full(len(near), node)]
            vals += [cost, cost]
        s, t = nodes
        if s != t and not (s < self.N and t < self.N and self.graph[s, t] != 0):
            direct = max((float(np.sum((ends[0] - ends[1]) ** 2)) / self.n) ** edge_power, tiny)
            rows += [np.array([s, t])]
            cols += [np.array([t, s])]
            vals += [np.array([direct, direct])]
        C = self.costs(edge_power).copy()
        C.resize((self.N + 2, self.N + 2))
        if rows:
            C = (C + sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                   shape=C.shape)).tocsr()
        if s == t:
            path, length = [s, t], 0.0
        else:
            path, length = dijkstra_sparse(C, s, t)
        if max_references is not None and len(path) - 2 > int(max_references):
            step = np.asarray(C[path[:-1], path[1:]]).ravel() ** (0.5 / edge_power)  # d̄ per step
            arc = np.concatenate([[0.0], np.cumsum(step)])
            goals = np.linspace(0.0, arc[-1], int(max_references) + 2)[1:-1]
            keep = np.unique(np.clip(np.searchsorted(arc, goals), 1, len(path) - 2))
            path = [path[0]] + [path[p] for p in keep] + [path[-1]]
        inner = path[1:-1]
        refs = [ends[0]] + [np.asarray(self.X[p], dtype=np.float64) for p in inner] + [ends[1]]
        labels = tuple(int(self.labels[p]) for p in inner)
        return PathResult(
            references=np.stack(refs).reshape(len(refs), self.n, 3),
            clusters=np.array([self.labels[p] for p in inner], dtype=np.int64),
            members=[np.array([p], dtype=np.int64) for p in inner],
            weights=[np.ones(1) for _ in inner],
            lengths=np.array([length]), paths=[labels], iterations=0, converged=True,
            time_s=time.perf_counter() - start, solver=solver, local_spaces=False)

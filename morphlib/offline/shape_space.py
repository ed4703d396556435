"""Local shape spaces (Sec. 3.2, step 2): Affinity Propagation clustering of a database.

Each cluster ``C_k`` spans a local linear shape space of convex combinations
``cs_k = sum_t w_{k,t} S_{k,t}`` with ``w >= 0`` and ``sum_t w_{k,t} = 1``.
"""

import warnings
from dataclasses import dataclass, field

import numpy as np

from morphlib import defaults
from morphlib.errors import MorphlibError
from morphlib.solvers import kernels
from morphlib.solvers.kernels import clustering as clustering_kernels


@dataclass
class ShapeSpaces:
    """Result of :func:`cluster_shapes`.

    Attributes
    ----------
    labels : (N,) int64
        Cluster id ``0 .. m-1`` of every model.
    members : list of (N_k,) int64
        Sorted model indices of each cluster.
    exemplars : (m,) int64
        Index of the Affinity Propagation exemplar of each cluster.
    preference : float
        Preference (self-similarity) that was used.
    n_iter : int
        Affinity Propagation iterations.
    """

    labels: np.ndarray
    members: list = field(repr=False)
    exemplars: np.ndarray
    preference: float
    n_iter: int

    @property
    def n_clusters(self):
        return len(self.members)

    @property
    def sizes(self):
        """(m,) int64 number of models per cluster."""
        return np.array([len(m) for m in self.members], dtype=np.int64)


def squared_distances(vertices):
    """d = d̄² (Sec. 3.1) for all pairs: (N, N) float64 from (N, n, 3) via the Gram matrix."""
    try:
        from morphlib.offline.distance import distance_matrix
    except ImportError:  # pragma: no cover - distance.py is part of the package
        distance_matrix = None
    if distance_matrix is not None:
        return distance_matrix(vertices, squared=True)
    vertices = np.asarray(vertices, dtype=np.float64)
    X = vertices.reshape(len(vertices), -1)
    X = X - X.mean(axis=0)
    G = X @ X.T
    g = np.diag(G)
    d = np.maximum(g[:, None] + g[None, :] - 2.0 * G, 0.0) / vertices.shape[1]
    d = 0.5 * (d + d.T)
    np.fill_diagonal(d, 0.0)
    return d


#: Affinity Propagation settings (their one home is :mod:`morphlib.defaults`)
AP_DAMPING, AP_MAX_ITER, AP_CONVERGENCE_ITER = defaults.AP_DAMPING, defaults.AP_MAX_ITER, defaults.AP_CONVERGENCE_ITER

#: similarity choices of :func:`affinity_propagation`: s from the paper's d = d̄²
AP_SIMILARITIES = ("distance", "squared")

#: preference choices of :func:`affinity_propagation` besides a number
AP_PREFERENCES = ("median", "minimum")


def similarities(d, similarity=None):
    """Affinity Propagation similarities of dissimilarities ``d`` (the paper's d = d̄²).

    Parameters
    ----------
    d : (N, N) or (E,) float64
        Non-negative d = d̄² (a matrix, or the entries of a sparse graph).
    similarity : {"distance", "squared"}, optional
        ``s = -sqrt(d) = -d̄`` or ``s = -d = -d̄²`` (default :data:`morphlib.defaults.AP_SIMILARITY`).

    Returns
    -------
    ndarray, the shape of ``d``
    """
    similarity = defaults.AP_SIMILARITY if similarity is None else similarity
    if similarity == "distance":
        return -np.sqrt(np.maximum(d, 0.0))
    if similarity == "squared":
        return -np.asarray(d, dtype=np.float64)
    raise MorphlibError(f"affinity propagation: unknown similarity {similarity!r} "
                        f"(expected one of {', '.join(AP_SIMILARITIES)})")


def resolve_preference(off, preference=None):
    """The numeric preference of ``preference`` given the off-diagonal similarities ``off``.

    Parameters
    ----------
    off : (K,) float64
        Similarities between distinct models.
    preference : {"median", "minimum"} or float, optional
        Default :data:`morphlib.defaults.AP_PREFERENCE`; a number is returned as it is.

    Returns
    -------
    float
    """
    preference = defaults.AP_PREFERENCE if preference is None else preference
    if isinstance(preference, str):
        if preference not in AP_PREFERENCES:
            raise MorphlibError(f"affinity propagation: unknown preference {preference!r} "
                                f"(expected a number or one of {', '.join(AP_PREFERENCES)})")
        if off.size == 0:
            return 0.0
        return float(np.median(off) if preference == "median" else np.min(off))
    return float(preference)


#: stacks of at least this many models are clustered by the compiled message passing
#: (:func:`morphlib.solvers.kernels.clustering.affinity_propagation_messages`, the same decisions as
#: scikit-learn's)
AP_COMPILED_MIN = 500


def _all_equal(S):
    """scikit-learn's degenerate case (with the one scalar preference): every off-diagonal
    similarity the same."""
    off = S[~np.eye(len(S), dtype=bool)]
    return bool(np.all(off == off[0]))


def _compiled_affinity_propagation(S, preference, damping, max_iter, convergence_iter, random_state):
    """scikit-learn's ``AffinityPropagation(affinity="precomputed").fit(S)`` with the message
    passing compiled: the same noise, iterations and exemplar refinement, step by step.

    Returns
    -------
    centres : (K,) int64
    labels : (N,) int64
    converged : bool
    n_iter : int
    """
    N = len(S)
    S = np.array(S, dtype=np.float64)
    S.flat[:: N + 1] = preference
    if not isinstance(random_state, np.random.RandomState):  # sklearn.utils.check_random_state
        random_state = np.random.mtrand._rand if random_state is None else np.random.RandomState(random_state)
    noise = random_state.standard_normal(size=(N, N))
    S += (np.finfo(S.dtype).eps * S + np.finfo(S.dtype).tiny * 100) * noise
    E = np.zeros(N, dtype=bool)
    it, converged = clustering_kernels.affinity_propagation_messages(S, float(damping), int(max_iter),
                                                                     int(convergence_iter), E)
    I = np.flatnonzero(E)
    K = I.size
    if K == 0:
        return np.zeros(0, np.int64), np.full(N, -1, np.int64), False, it + 1
    c = np.argmax(S[:, I], axis=1)
    c[I] = np.arange(K)
    for k in range(K):  # refine each exemplar within its cluster
        ii = np.flatnonzero(c == k)
        I[k] = ii[np.argmax(np.sum(S[ii[:, None], ii], axis=0))]
    c = np.argmax(S[:, I], axis=1)
    c[I] = np.arange(K)
    labels = I[c]
    centres = np.unique(labels)
    return centres.astype(np.int64), np.searchsorted(centres, labels).astype(np.int64), bool(converged), it + 1


def affinity_propagation(d, preference=None, damping=None, max_iter=AP_MAX_ITER,
                         convergence_iter=AP_CONVERGENCE_ITER, random_state=0, similarity=None):
    """Affinity Propagation [FD07] on similarities ``-d̄`` or ``-d`` (:func:`similarities`).

    Parameters
    ----------
    d : (N, N) float64
        Symmetric dissimilarities (the paper's d = d̄²).
    preference : {"median", "minimum"} or float, optional
        Self-similarity: the median (Frey and Dueck's default, "default parameter settings" in
        Sec. 3.2) or minimum of the off-diagonal similarities, or a number (default
        :data:`morphlib.defaults.AP_PREFERENCE`).
    similarity : {"distance", "squared"}, optional
        Default :data:`morphlib.defaults.AP_SIMILARITY`.
    damping : float, optional
        Default :data:`morphlib.defaults.AP_DAMPING`.
    max_iter, convergence_iter, random_state
        As in :class:`sklearn.cluster.AffinityPropagation`, which clusters fewer than
        :data:`AP_COMPILED_MIN` models (and any without numba); larger stacks take the compiled
        message passing, step by step the same.

    Returns
    -------
    ShapeSpaces

    Raises
    ------
    MorphlibError
        When Affinity Propagation does not converge.
    """
    d = np.asarray(d, dtype=np.float64)
    N = len(d)
    if d.ndim != 2 or d.shape != (N, N) or N == 0:
        raise MorphlibError(f"affinity propagation needs a square non-empty matrix, got {d.shape}")
    if not np.all(np.isfinite(d)):
        raise MorphlibError("affinity propagation: distance matrix has non-finite values")
    damping = defaults.AP_DAMPING if damping is None else float(damping)
    S = similarities(d, similarity)
    preference = resolve_preference(S[~np.eye(N, dtype=bool)], preference)
    if N == 1:
        return ShapeSpaces(np.zeros(1, np.int64), [np.zeros(1, np.int64)], np.zeros(1, np.int64),
                           float(preference), 0)
    if N >= AP_COMPILED_MIN and kernels.AVAILABLE and not _all_equal(S):
        centres, raw, converged, n_iter = _compiled_affinity_propagation(S, preference, damping, max_iter,
                                                                         convergence_iter, random_state)
    else:
        from sklearn.cluster import AffinityPropagation
        from sklearn.exceptions import ConvergenceWarning

        ap = AffinityPropagation(affinity="precomputed", preference=preference, damping=damping,
                                 max_iter=max_iter, convergence_iter=convergence_iter,
                                 random_state=random_state)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            ap.fit(S)
        converged = not any(issubclass(w.category, ConvergenceWarning) for w in caught)
        raw = np.asarray(ap.labels_, dtype=np.int64)
        centres = np.asarray(ap.cluster_centers_indices_, dtype=np.int64)
        n_iter = int(ap.n_iter_)
    if not converged:
        raise MorphlibError(f"affinity propagation did not converge in {max_iter} iterations "
                            f"(N={N}, damping={damping}); raise max_iter or damping")
    if np.any(raw < 0) or len(centres) == 0:
        raise MorphlibError("affinity propagation found no clusters")
    # relabel clusters in order of their smallest member (deterministic, compact ids)
    order = np.unique(raw, return_index=True)
    first = {lab: idx for lab, idx in zip(*order)}
    ranked = sorted(first, key=lambda lab: first[lab])
    remap = {lab: k for k, lab in enumerate(ranked)}
    labels = np.array([remap[lab] for lab in raw], dtype=np.int64)
    exemplars = np.array([centres[lab] for lab in ranked], dtype=np.int64)
    members = [np.flatnonzero(labels == k).astype(np.int64) for k in range(len(ranked))]
    return ShapeSpaces(labels, members, exemplars, float(preference), int(n_iter))


def cluster_shapes(vertices, d=None, preference=None, random_state=0, **ap_kwargs):
    """Local shape spaces of a (possibly upsampled) database (Sec. 3.2, step 2).

    Parameters
    ----------
    vertices : (N, n, 3) float64
        Rigidly aligned models.
    d : (N, N) float64, optional
        Precomputed d = d̄²; computed from ``vertices`` when omitted.
    preference, random_state, **ap_kwargs
        See :func:`affinity_propagation` (``similarity``, ``damping``, ...).

    Returns
    -------
    ShapeSpaces
    """
    if d is None:
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.ndim != 3 or vertices.shape[2] != 3:
            raise MorphlibError(f"vertices must be (N, n, 3), got {vertices.shape}")
        d = squared_distances(vertices)
    return affinity_propagation(d, preference=preference, random_state=random_state, **ap_kwargs)


def neighbourhood_shapes(vertices, d=None, scale=2.0):
    """Small local shape spaces: groups of mutually near models (complete linkage).

    Every two models of a group are at most ``scale`` times the median nearest-neighbour distance
    (Eq. 1) apart, so a convex blend of a group stays close to each of its members: the local
    spaces keep the continuity of Sec. 3.2 without the long chords through far-apart members that
    large Affinity Propagation clusters allow.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        Rigidly aligned models.
    d : (N, N) float64, optional
        Precomputed d = d̄².
    scale : float
        Largest within-group distance, in median nearest-neighbour distances.

    Returns
    -------
    ShapeSpaces
        ``exemplars`` are the groups' medoids; ``preference`` holds the distance threshold.
    """
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    if d is None:
        d = squared_distances(np.asarray(vertices, dtype=np.float64))
    dbar = np.sqrt(np.maximum(d, 0.0))
    N = len(dbar)
    if N < 2:
        return ShapeSpaces(np.zeros(N, dtype=np.int64), [np.arange(N)], np.arange(N), 0.0, 0)
    off = dbar + np.diag(np.full(N, np.inf))
    threshold = float(scale * np.median(off.min(axis=1)))
    condensed = squareform(0.5 * (dbar + dbar.T), checks=False)
    labels = fcluster(linkage(condensed, method="complete"), t=threshold, criterion="distance") - 1
    # number the groups in order of their first member (deterministic, sequence order)
    _, first = np.unique(labels, return_index=True)
    order = np.argsort(first)
    relabel = np.empty_like(order)
    relabel[order] = np.arange(len(order))
    labels = relabel[labels].astype(np.int64)
    members = [np.flatnonzero(labels == k) for k in range(len(order))]
    exemplars = np.array([m[np.argmin(d[np.ix_(m, m)].sum(axis=1))] for m in members], dtype=np.int64)
    return ShapeSpaces(labels, members, exemplars, threshold, 0)


def _row_argmax(values, indptr):
    """First position of the maximum of every CSR row of ``values`` (every row non-empty).

    Returns
    -------
    top : (N,) float64
        Row maxima.
    pos : (N,) int64
        Index into ``values`` of each row's first maximum.
    """
    top = np.maximum.reduceat(values, indptr[:-1])
    rows = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    hit = np.flatnonzero(values == top[rows])
    first = np.r_[True, rows[hit][1:] != rows[hit][:-1]]
    return top, hit[first]


def _ap_messages(s, indptr, cols, diag, damping, max_iter, convergence_iter):
    """The message loop of :func:`sparse_affinity_propagation` on the CSR entries ``s``.

    ``s`` holds each model's similarities to its neighbours and itself (CSR order, sorted columns
    ``cols``, ``diag`` flags the self-similarities). The rows are regrouped by length, so that the
    row maxima are (rows, length) reductions of plain 2-D blocks; each entry's arithmetic, the
    tie-breaking (the first maximum of a row) and the order of the column sums are those of the
    CSR form, and of the dense form of scikit-learn. Work arrays are allocated once.

    Returns
    -------
    it : int
        Iterations run.
    converged : bool
    E : (N,) bool
        Exemplar decisions of the last iteration.
    held : (N,) int64
        Of the last ``min(it, convergence_iter)`` iterations, how many had each model an exemplar.
    evidence : (N,) float64
        ``a(k,k) + r(k,k)`` after the last iteration.
    """
    N = len(indptr) - 1
    degree = np.diff(indptr)
    order = np.argsort(degree, kind="stable")
    length = degree[order]
    begin = np.r_[0, np.cumsum(length)[:-1]]
    perm = np.repeat(indptr[order] - begin, length) + np.arange(len(s))  # grouped position -> CSR
    back = np.empty_like(perm)
    back[perm] = np.arange(len(perm))  # CSR position -> grouped
    s = s[perm]
    col = cols[perm]
    where_diag = back[np.flatnonzero(diag)]  # grouped position of each model's self-similarity
    blocks = []  # (first entry, last entry, rows, length) of every group of equal-length rows
    cuts = np.r_[0, np.flatnonzero(np.diff(length)) + 1, N]
    for r0, r1 in zip(cuts[:-1], cuts[1:]):
        if r1 > r0:
            blocks.append((int(begin[r0]), int(begin[r0] + (r1 - r0) * length[r0]), int(r1 - r0), int(length[r0])))
    rows = np.arange(N)
    R = np.zeros_like(s)
    A = np.zeros_like(s)
    AS = np.empty_like(s)
    new = np.empty_like(s)
    Rp = np.empty_like(s)
    window = np.zeros((convergence_iter, N), dtype=bool)
    keep, step = damping, 1.0 - damping
    converged, it, E = False, 0, np.zeros(N, dtype=bool)
    for it in range(1, max_iter + 1):
        # responsibilities: r(i,k) = s(i,k) - max_{k' != k} (a(i,k') + s(i,k'))
        np.add(A, s, out=AS)
        for e0, e1, m, w in blocks:
            block = AS[e0:e1].reshape(m, w)
            sb = s[e0:e1].reshape(m, w)
            nb = new[e0:e1].reshape(m, w)
            r = rows[:m]
            first = block.argmax(axis=1)
            top = block[r, first]
            block[r, first] = -np.inf
            second = block.max(axis=1)
            np.subtract(sb, top[:, None], out=nb)
            nb[r, first] = sb[r, first] - second
        R *= keep
        new *= step
        R += new
        # availabilities: a(i,k) = min(0, r(k,k) + sum_{i' not in {i,k}} max(0, r(i',k))),
        # a(k,k) = sum_{i' != k} max(0, r(i',k)); the column sums in CSR order
        np.maximum(R, 0.0, out=Rp)
        Rp[where_diag] = R[where_diag]
        total = np.bincount(cols, weights=Rp[back], minlength=N)
        np.subtract(total[col], Rp, out=new)
        self_a = new[where_diag]
        np.minimum(new, 0.0, out=new)
        new[where_diag] = self_a
        A *= keep
        new *= step
        A += new
        E = (A[where_diag] + R[where_diag]) > 0
        window[it % convergence_iter] = E
        if it >= convergence_iter:
            se = window.sum(axis=0)
            if np.all((se == convergence_iter) | (se == 0)) and E.any():
                converged = True
                break
    return it, converged, E, window.sum(axis=0).astype(np.int64), A[where_diag] + R[where_diag]


def sparse_affinity_propagation(graph, preference=None, damping=None, max_iter=AP_MAX_ITER,
                                convergence_iter=AP_CONVERGENCE_ITER, fallback=False, info=None, similarity=None):
    """Affinity Propagation [FD07] with messages on the edges of a sparse graph only.

    Similarities are ``s(i, k) = -d̄(i, k)`` or ``-d̄(i, k)²`` (:func:`similarities`) on the edges of ``graph`` and
    the preference on the diagonal; a pair without an edge has similarity -inf (it can never be a
    member and its exemplar). The updates, damping, convergence test (the exemplar decisions
    unchanged for ``convergence_iter`` iterations) and final exemplar refinement are those of
    :func:`affinity_propagation` (scikit-learn), restricted to the edges, so on a complete graph
    both give the same clusters (scikit-learn's 1e-16 noise aside). A model with no exemplar among
    its neighbours joins the exemplar nearest along the graph (Dijkstra on d̄²).

    On large kNN graphs the messages of a few models may keep oscillating at any damping (the
    procedural database of 10^4 models: about 30 of 10^4 decisions still change after 8000
    iterations at damping 0.99). With ``fallback=True`` the exemplars are then the models that were
    exemplars in at least half of the last ``convergence_iter`` iterations (Frey and Dueck's own
    ``apcluster`` returns the last iteration's decisions with a warning; the majority over the
    window is that, smoothed over an oscillation), and a :class:`RuntimeWarning` says so.

    Parameters
    ----------
    graph : (N, N) scipy.sparse matrix
        Symmetric Eq. 1 distances d̄ on edges (e.g. :func:`morphlib.offline.scalable.knn_graph`).
    preference : {"median", "minimum"} or float, optional
        Self-similarity: the median or minimum edge similarity, or a number (default
        :data:`morphlib.defaults.AP_PREFERENCE`).
    damping, max_iter, convergence_iter, similarity
        As in :func:`affinity_propagation`.
    fallback : bool
        Without convergence: False raises, True takes the majority decisions (above).
    info : dict, optional
        Filled with ``converged`` (bool), ``n_iter``, ``unstable`` (models whose decision changed
        within the last window), ``damping``.

    Returns a :class:`ShapeSpaces`; raises MorphlibError when the messages do not converge (and
    ``fallback`` is False).
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    G = sp.csr_matrix(graph, dtype=np.float64)
    N = G.shape[0]
    if G.shape != (N, N) or N == 0:
        raise MorphlibError(f"sparse affinity propagation needs a square non-empty graph, got {G.shape}")
    G.setdiag(0.0)
    G.eliminate_zeros()
    if not np.all(np.isfinite(G.data)):
        raise MorphlibError("sparse affinity propagation: graph has non-finite distances")
    damping = defaults.AP_DAMPING if damping is None else float(damping)
    preference = resolve_preference(similarities(G.data ** 2, similarity), preference)
    if N == 1:
        return ShapeSpaces(np.zeros(1, np.int64), [np.zeros(1, np.int64)], np.zeros(1, np.int64),
                           float(preference), 0)
    # the diagonal joins the pattern: CSR with sorted columns, diagonal entries flagged
    S = (G + sp.identity(N, format="csr")).tocsr()
    S.sort_indices()
    indptr, cols = S.indptr, S.indices.astype(np.int64)
    rows = np.repeat(np.arange(N), np.diff(indptr))
    diag = rows == cols
    s = similarities(S.data ** 2, similarity)
    s[diag] = preference
    it, converged, E, held, evidence = _ap_messages(s, indptr, cols, diag, damping, max_iter, convergence_iter)
    window = min(it, convergence_iter)
    unstable = int(np.count_nonzero((held > 0) & (held < window)))
    if info is not None:
        info.update(converged=bool(converged), n_iter=int(it), unstable=unstable, damping=float(damping))
    if not converged:
        message = (f"sparse affinity propagation did not converge in {max_iter} iterations "
                   f"(N={N}, damping={damping}, {unstable} decisions still changing)")
        if not fallback:
            raise MorphlibError(message + "; raise max_iter or damping")
        E = 2 * held >= window
        if not E.any():  # no exemplar yet: the one of most evidence a(k,k) + r(k,k)
            E = evidence == evidence.max()
        warnings.warn(message + "; exemplars: the majority decisions of the last "
                      f"{window} iterations", RuntimeWarning, stacklevel=2)
    exemplars = np.flatnonzero(E)

    def assign(ex):
        # each model to the exemplar of highest similarity among its edges; exemplars to themselves
        is_ex = np.zeros(N, dtype=bool)
        is_ex[ex] = True
        which = np.full(N, -1, dtype=np.int64)
        which[ex] = np.arange(len(ex))
        v = np.where(is_ex[cols] & ~diag, s, -np.inf)
        top, pos = _row_argmax(v, indptr)
        label = np.where(np.isfinite(top), which[cols[pos]], -1)
        label[ex] = np.arange(len(ex))
        lost = np.flatnonzero(label < 0)
        if len(lost):
            C = G.multiply(G).tocsr()
            _, _, source = dijkstra(C, directed=False, indices=ex, min_only=True, return_predecessors=True)
            if np.any(source[lost] < 0):
                raise MorphlibError("sparse affinity propagation: the graph is not connected")
            label[lost] = which[source[lost]]
        return label

    label = assign(exemplars)
    # refinement (as scikit-learn): each cluster's exemplar becomes the member with the largest
    # summed similarity to the cluster's members (preference on the diagonal)
    same = label[rows] == label[cols]
    score = np.bincount(cols[same], weights=s[same], minlength=N)
    # (the first member of each cluster by decreasing score, ties to the lowest index)
    ranked = np.lexsort((-score, label))
    refined = ranked[np.r_[0, np.flatnonzero(np.diff(label[ranked])) + 1]]
    label = assign(refined)
    # relabel in order of the smallest member (as affinity_propagation); no cluster is empty
    _, first = np.unique(label, return_index=True)
    order = np.argsort(first)
    relabel = np.empty(len(order), dtype=np.int64)
    relabel[order] = np.arange(len(order))
    labels = relabel[label]
    centres = refined[order]
    members = np.split(np.argsort(labels, kind="stable"), np.cumsum(np.bincount(labels))[:-1])
    return ShapeSpaces(labels, members, centres, float(preference), int(it))

"""Shortest paths: the Dijkstra step (a) of Sec. 3.3 (Eq. 4), on a dense complete graph or a
sparse one (:func:`dijkstra_sparse`, the kNN graphs of :mod:`morphlib.offline.scalable`).

The graph has ``V`` nodes (source, the local shape spaces, target) and a dense ``(V, V)`` float64
weight matrix ``W[i, j] = f_ij = d̄(cs_i, cs_j)²``; :func:`dijkstra_dense` returns the node
sequence of the shortest source-target path and its length.
"""

import numpy as np

from morphlib.errors import MorphlibError


def dijkstra_dense(W, source, target):
    """Shortest path on a dense graph with non-negative weights (O(V²), vectorised).

    Parameters
    ----------
    W : (V, V) float64
        ``W[i, j]`` weight of edge i→j, ``inf`` for no edge (the diagonal is ignored).
    source, target : int

    Returns
    -------
    path : list of int
        Node sequence from ``source`` to ``target``.
    length : float
        Sum of its edge weights.

    Ties are broken deterministically (lowest node index first, strict improvement only).
    """
    W = np.asarray(W, dtype=np.float64)
    V = len(W)
    _check_costs(W.shape, W, "weight")
    dist = np.full(V, np.inf)
    prev = np.full(V, -1, dtype=np.int64)
    done = np.zeros(V, dtype=bool)
    dist[source] = 0.0
    for _ in range(V):
        u = int(np.argmin(np.where(done, np.inf, dist)))
        if done[u] or not np.isfinite(dist[u]):
            break
        done[u] = True
        if u == target:
            break
        cand = dist[u] + W[u]
        better = (~done) & (cand < dist)
        dist[better] = cand[better]
        prev[better] = u
    return _path_back(prev, dist, source, target)


def dijkstra_sparse(C, source, target):
    """Shortest path on a sparse undirected graph with non-negative edge costs.

    Parameters
    ----------
    C : (V, V) scipy.sparse matrix
        ``C[i, j]`` cost of edge i–j; stored entries are edges (explicit zeros included), the
        pattern symmetric.
    source, target : int

    Returns
    -------
    path, length
        As :func:`dijkstra_dense` (``length``: the sum of the edge costs).
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    C = sp.csr_matrix(C)
    V = C.shape[0]
    _check_costs(C.shape, C.data, "cost")
    if not (0 <= source < V and 0 <= target < V):
        raise MorphlibError(f"dijkstra: source {source} or target {target} is not a node (0..{V - 1})")
    dist, prev = dijkstra(C, directed=True, indices=int(source), return_predecessors=True)
    return _path_back(prev, dist, source, target)


def _check_costs(shape, values, what):
    """A square matrix of non-negative edge costs, or MorphlibError."""
    if len(shape) != 2 or shape[0] != shape[1]:
        raise MorphlibError(f"dijkstra: {what} matrix must be square, got {shape}")
    if np.size(values) and np.any(np.asarray(values) < 0):
        raise MorphlibError("dijkstra: negative edge weight")


def _path_back(prev, dist, source, target):
    """The node sequence ``source`` ... ``target`` of a predecessor array ``prev (V,)`` and its
    length ``dist[target]``; MorphlibError when the target was not reached."""
    if not np.isfinite(dist[target]):
        raise MorphlibError("dijkstra: target not reachable")
    path = [int(target)]
    while path[-1] != source:
        path.append(int(prev[path[-1]]))
    return path[::-1], float(dist[target])

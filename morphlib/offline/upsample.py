"""Database upsampling (Sec. 3.2, step 1).

Small databases (fewer than ``max_size`` models, 200 in the paper) are clustered with Affinity
Propagation on d = d̄² (similarities -d̄ by default, :data:`morphlib.defaults.AP_SIMILARITY`), and
one model is interpolated (ARAP, [HAWG08]) half-way between every pair
of models of the same cluster.
"""

import os
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from morphlib import defaults
from morphlib.errors import MorphlibError
from morphlib.offline.shape_space import ShapeSpaces, cluster_shapes, squared_distances
from morphlib.progress import progress


@dataclass
class UpsampleResult:
    """Result of :func:`upsample_database`.

    Attributes
    ----------
    vertices : (M, n, 3) float64
        The ``N`` original models first (same order), then the interpolated ones;
        ``M = N + sum_k C(N_k, 2)`` (:func:`upsampled_count`).
    provenance : (M, 2) int64
        Row ``(i, -1)`` for original model ``i``; row ``(i, j)`` (``i < j``) for a model
        interpolated between originals ``i`` and ``j`` at time ``t``.
    labels : (N,) int64 or None
        Cluster of each original model (None when the database was not upsampled).
    clusters : ShapeSpaces or None
        The clustering itself.
    t : float
        Interpolation time of the new models.
    """

    vertices: np.ndarray
    provenance: np.ndarray
    labels: object
    clusters: object
    t: float

    @property
    def is_original(self):
        """(M,) bool: True for models of the input database."""
        return self.provenance[:, 1] < 0

    @property
    def upsampled(self):
        return self.clusters is not None


def upsampled_count(sizes):
    """Models after upsampling: the originals plus one per pair inside each cluster.

    Parameters
    ----------
    sizes : (k,) int
        Models per cluster (they sum to the database's N).

    Returns
    -------
    int
        ``sum_k s_k + sum_k s_k (s_k - 1) / 2``.
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    return int(sizes.sum() + (sizes * (sizes - 1) // 2).sum())


def original_provenance(N):
    """Provenance rows ``(i, -1)`` of ``N`` original models: (N, 2) int64."""
    return np.stack([np.arange(N), np.full(N, -1)], axis=1).astype(np.int64)


@dataclass
class PriorUpsampling:
    """An earlier upsampling of a database that holds this one's models (e.g. the full database of
    a variant that leaves a few models out), made with the same interpolation settings: the
    clusters it shares with this database are not interpolated again (:func:`upsample_database`).

    Attributes
    ----------
    vertices : (M, n, 3) float64
        Its models (originals first, as :class:`UpsampleResult`).
    provenance : (M, 2) int64
    labels : (N0,) int64
        Its upsampling cluster of each original model.
    exemplars : (k,) int64
        Each cluster's exemplar (an index of its originals).
    index : (N,) int64
        Where each model of this database is among its originals.
    """

    vertices: np.ndarray
    provenance: np.ndarray
    labels: np.ndarray
    exemplars: np.ndarray
    index: np.ndarray

    def shared_pairs(self, clusters):
        """The rows of ``vertices`` holding the pair models of every cluster of ``clusters`` (a
        :class:`ShapeSpaces` of this database) that it made too: same members, same exemplar (so
        the same interpolator and the same tiles). Returns dict cluster -> (P_c,) int64 rows, each
        cluster's pairs in :func:`itertools.combinations` order."""
        index = np.asarray(self.index, dtype=np.int64)
        prior_members = {}
        for k, exemplar in enumerate(np.asarray(self.exemplars, dtype=np.int64)):
            members = np.flatnonzero(self.labels == self.labels[exemplar])
            prior_members[tuple(members.tolist())] = int(exemplar)
        rows = {(int(i), int(j)): r for r, (i, j) in enumerate(np.asarray(self.provenance).tolist()) if j >= 0}
        shared = {}
        for c, members in enumerate(clusters.members):
            mapped = index[members]
            key = tuple(mapped.tolist())
            if (mapped < 0).any() or prior_members.get(key) != int(index[clusters.exemplars[c]]):
                continue
            pairs = [rows.get((int(a), int(b))) for a, b in combinations(key, 2)]
            if all(r is not None for r in pairs):
                shared[c] = np.array(pairs, dtype=np.int64)
        return shared


def upsample_database(vertices, F, max_size=defaults.UPSAMPLE_MAX_SIZE, interpolate=None, t=0.5, d=None,
                      preference=None, random_state=0, show_progress=True, workers=1, prior=None,
                      similarity=None, damping=None, **interp_kwargs):
    """Cluster a small database and add one interpolated model per intra-cluster pair.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        Rigidly aligned database.
    F : (m, 3) int64
        Shared faces.
    max_size : int
        Only databases with ``N < max_size`` are upsampled; larger ones are returned unchanged
        (``labels`` and ``clusters`` None).
    interpolate : callable, optional
        ``interpolate(V0, V1, F, t, **interp_kwargs) -> (n, 3)``, called once per pair. By
        default every cluster's pairs are interpolated by ARAP (Eq. 5-6, two references) with one
        factorisation per cluster (:func:`interpolate_cluster_pairs`).
    t : float
        Interpolation time of the new models (0.5 in the paper).
    d : (N, N) float64, optional
        Precomputed d = d̄²; computed when omitted.
    preference, random_state, similarity, damping
        Affinity Propagation settings (see :func:`morphlib.offline.shape_space.affinity_propagation`;
        defaults :data:`morphlib.defaults.AP_PREFERENCE`, ``AP_SIMILARITY``, ``AP_DAMPING``).
    show_progress : bool
        Print progress of the interpolation loop to stderr.
    workers : int
        Processes sharing the default interpolation (results do not depend on it).
    prior : PriorUpsampling, optional
        An earlier upsampling with the same ``t`` and interpolation options of a database holding
        these models: the pair models of the clusters it shares are copied from it, not
        interpolated again (the same numbers: a cluster's pairs depend only on its members and
        exemplar). Used with the default interpolation only.

    Returns
    -------
    UpsampleResult
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 3 or vertices.shape[2] != 3 or len(vertices) == 0:
        raise MorphlibError(f"vertices must be a non-empty (N, n, 3) stack, got {vertices.shape}")
    N = len(vertices)
    originals = original_provenance(N)
    if N >= max_size:
        return UpsampleResult(vertices.copy(), originals, None, None, float(t))
    if d is None:
        d = squared_distances(vertices)
    clusters = cluster_shapes(vertices, d=d, preference=preference, random_state=random_state,
                              similarity=similarity, damping=damping)
    pairs = [pair for members in clusters.members for pair in combinations(members.tolist(), 2)]
    if interpolate is None:
        reused = {}
        if prior is not None:
            for c, rows in prior.shared_pairs(clusters).items():
                reused[c] = np.asarray(prior.vertices[rows], dtype=np.float64)
        new = interpolate_cluster_pairs(vertices, F, clusters, t, workers=workers, show_progress=show_progress,
                                        reused=reused, **interp_kwargs)
    else:
        new = np.empty((len(pairs),) + vertices.shape[1:], dtype=np.float64)
        iterator = progress(pairs, desc="upsample: interpolating pairs") if show_progress else pairs
        for k, (i, j) in enumerate(iterator):
            V = np.asarray(interpolate(vertices[i], vertices[j], F, t, **interp_kwargs), np.float64)
            if V.shape != vertices.shape[1:]:
                raise MorphlibError(f"interpolator returned shape {V.shape} for pair ({i}, {j}), "
                                    f"expected {vertices.shape[1:]}")
            new[k] = V
    provenance = np.concatenate([originals, np.array(pairs, dtype=np.int64).reshape(-1, 2)])
    return UpsampleResult(np.concatenate([vertices, new]), provenance, clusters.labels.copy(),
                          clusters, float(t))


#: models per tile: a task interpolates the pairs between two groups of this many models of one
#: cluster, so that each model's rotations are warm-started across its pairs in the task; every
#: task starts from fresh rotations, so the result does not depend on how tasks are spread
PAIR_TILE = 8


def pair_tiles(size, tile=PAIR_TILE):
    """The pairs ``i < j`` of ``size`` models in tiles: list of ``(P_t, 2)`` int64 arrays, each
    holding the pairs between model groups ``a <= b`` of ``tile`` consecutive models; together
    they cover :func:`itertools.combinations` ``(range(size), 2)`` once."""
    groups = [np.arange(g, min(g + tile, size)) for g in range(0, size, tile)]
    tiles = []
    for a in range(len(groups)):
        for b in range(a, len(groups)):
            I, J = np.meshgrid(groups[a], groups[b], indexing="ij")
            keep = I < J
            if keep.any():
                tiles.append(np.stack([I[keep], J[keep]], 1).astype(np.int64))
    return tiles


def interpolate_cluster_pairs(vertices, F, clusters, t=0.5, workers=1, show_progress=True, reused=None,
                              **interp_kwargs):
    """One ARAP-interpolated model for every pair of models inside each cluster (Sec. 3.2).

    Each cluster gets one :class:`morphlib.online.interpolate.PairInterpolator` (one factorisation, with
    the cotangent weights of its exemplar); its pairs, cut into :func:`pair_tiles`, run on
    ``workers`` processes.

    Parameters
    ----------
    vertices : (N, n, 3) float64
    F : (m, 3) int64
    clusters : ShapeSpaces
    t : float
    workers : int
    reused : dict of int -> (C(N_k, 2), n, 3) float64, optional
        Pair models of some clusters, already made (:class:`PriorUpsampling`): copied, not
        interpolated.
    **interp_kwargs
        Options of the pair interpolation (``gamma``, ``iterations``, ...).

    Returns
    -------
    (P, n, 3) float64
        One model per pair, clusters in order and each cluster's pairs in
        :func:`itertools.combinations` order; P = sum_k C(N_k, 2).
    """
    reused = reused or {}
    tasks, offset, copies = [], 0, []
    for c, members in enumerate(clusters.members):
        size = len(members)
        if c in reused:
            copies.append((offset, reused[c]))
            offset += size * (size - 1) // 2
            continue
        for tile in pair_tiles(size):
            i, j = tile[:, 0], tile[:, 1]
            # position of pair (i, j) in combinations(range(size), 2)
            rank = i * size - i * (i + 1) // 2 + (j - i - 1)
            tasks.append((c, tile, offset + rank))
        offset += size * (size - 1) // 2
    n_pairs = offset
    out = np.empty((n_pairs,) + vertices.shape[1:], dtype=np.float64)
    for start, block in copies:
        if block.shape[1:] != vertices.shape[1:]:
            raise MorphlibError(f"reused pair models have shape {block.shape[1:]}, expected {vertices.shape[1:]}")
        out[start:start + len(block)] = block
    if not tasks:
        return out
    state = (vertices, F, clusters, float(t), interp_kwargs)
    workers = max(1, min(int(workers), len(tasks)))
    if workers == 1:
        _PAIR_STATE.update(state=state, cache={})
        results = map(_interpolate_block, tasks)
        pool = None
    else:
        import multiprocessing
        import sys
        from concurrent.futures import ProcessPoolExecutor

        # fork shares the models without copying them; a process running jax threads (the peer
        # baselines) must spawn instead. Unlike multiprocessing.Pool, whose imap waits forever
        # for the task of a worker that died, the executor reports the dead worker.
        fork = "fork" in multiprocessing.get_all_start_methods() and "jax" not in sys.modules
        context = multiprocessing.get_context("fork" if fork else "spawn")
        pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_pair_worker,
                                   initargs=(state, os.getpid()))
        results = pool.map(_interpolate_block, tasks)
    try:
        blocks = progress(results, desc="upsample: interpolating pairs", total=len(tasks)) if show_progress \
            else results
        for (_, _, positions), block in zip(tasks, blocks):
            out[positions] = block
    except BrokenProcessPool as error:
        raise MorphlibError(f"upsampling: a worker process died ({error}); out of memory? "
                            "try fewer workers (--cores)") from None
    finally:
        _PAIR_STATE.clear()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    return out


_PAIR_STATE = {}


def _init_pair_worker(state, parent_pid):
    from morphlib.io.faults import die_with_parent

    die_with_parent(parent_pid)  # a killed command leaves no worker behind
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _PAIR_STATE.update(state=state, cache={})


def _interpolate_block(task):
    from morphlib.online.interpolate import PairInterpolator

    vertices, F, clusters, t, interp_kwargs = _PAIR_STATE["state"]
    c, block, _ = task
    members = clusters.members[c]
    cache = _PAIR_STATE["cache"]
    if c not in cache:
        cache.clear()  # blocks arrive cluster by cluster: keep one cluster's system
        exemplar = int(np.flatnonzero(members == clusters.exemplars[c])[0]) \
            if np.any(members == clusters.exemplars[c]) else 0
        cache[c] = PairInterpolator(vertices[members], F, weights_from=exemplar, **interp_kwargs)
    interp = cache[c]
    interp.reset()
    return np.stack([interp.pair(i, j, t) for i, j in block])


__all__ = ["UpsampleResult", "PriorUpsampling", "upsample_database", "upsampled_count", "interpolate_cluster_pairs", "ShapeSpaces"]

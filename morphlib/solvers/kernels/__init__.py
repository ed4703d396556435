"""Compiled (numba) kernels, by concern: the ARAP local step (:mod:`~morphlib.solvers.kernels.local_step`),
space-time ARAP (:mod:`~morphlib.solvers.kernels.spacetime`), the self-intersection filter
(:mod:`~morphlib.solvers.kernels.intersections`) and Affinity Propagation
(:mod:`~morphlib.solvers.kernels.clustering`); here what they share: :data:`AVAILABLE`, the one-ring
layout and numba's decorators.

numba is optional: :data:`AVAILABLE` is False when it is not installed, and callers fall back
to the numpy path. numba is imported, and the kernels compiled (or loaded from the on-disk cache,
``cache=True``), on first use of a kernel; importing these modules does not import numba.

One-rings (``n`` vertices) are in CSR form ``indptr (n+1,)``, ``indices (nnz,)``
(:func:`one_ring_csr`), and

* ``wE (nnz, 3)``: ``w_ij (S[i] - S[j])`` for the directed edge ``p`` from ``i`` to
  ``j = indices[p]`` of one rest shape ``S`` (:func:`weighted_rest_edges`).
"""

import importlib.util

import numpy as np

#: True when the compiled kernels can be used
AVAILABLE = importlib.util.find_spec("numba") is not None


def one_ring_csr(E, w, n):
    """Directed one-ring structure of an undirected weighted edge list.

    Parameters
    ----------
    E : (e, 2) int
        Unique undirected edges.
    w : (e,) float
        Their weights.
    n : int
        Number of vertices.

    Returns
    -------
    indptr : (n + 1,) int64
    indices : (2 e,) int64
        Neighbour ``j`` of each directed edge, grouped by source vertex ``i``.
    weights : (2 e,) float64
        ``w_ij`` of each directed edge.
    """
    E = np.asarray(E, dtype=np.int64)
    src = np.concatenate([E[:, 0], E[:, 1]])
    dst = np.concatenate([E[:, 1], E[:, 0]])
    ww = np.concatenate([w, w]).astype(np.float64)
    order = np.lexsort((dst, src))
    src, dst, ww = src[order], dst[order], ww[order]
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=indptr[1:])
    return indptr, dst, ww


def weighted_rest_edges(indptr, indices, weights, S):
    """``wE (nnz, 3)`` of rest shape ``S (n, 3)``: ``w_ij (S[i] - S[j])`` per directed edge."""
    src = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    return np.ascontiguousarray(weights[:, None] * (S[src] - S[indices]))


def numba_decorators():
    """numba's decorators of the kernels, importing numba: ``(jit, inline)``, ``jit`` compiling with
    the on-disk cache, ``inline`` a helper inlined into the kernels that call it."""
    try:
        import numba
    except ImportError as error:  # pragma: no cover - a broken numba installation
        from morphlib.errors import MorphlibError

        raise MorphlibError(f"numba is installed but cannot be imported ({error}); "
                            "reinstall it or uninstall it to use the numpy path") from error

    return (numba.njit(cache=True, nogil=True, fastmath=False),
            numba.njit(inline="always", nogil=True, fastmath=False))


def compiled_on_first_use(module_globals, compiled, compile):
    """The ``__getattr__`` of a kernel module: a kernel named in ``compiled`` is built on first use
    by ``compile()``, which sets it among ``module_globals`` (numba is imported then, not before)."""

    def __getattr__(name):
        if name in compiled and AVAILABLE:
            compile()
            return module_globals[name]
        raise AttributeError(f"module {module_globals['__name__']!r} has no attribute {name!r}")

    return __getattr__

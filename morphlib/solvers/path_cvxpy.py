"""The paper's reference solver (CVX [CR12]) for the weight step (b) of Sec. 3.3 (Eqs. 2-4).

:meth:`morphlib.online.path.ReferencePathFinder.find` with ``solver="cvxpy"`` imports this module on
demand. Each block update is the simplex-constrained least-squares problem written, as CVX sees
it, on the explicit vertex arrays ``Y (3n, N_k)`` float64 of the cluster's members (models of
``n`` vertices with coordinates V (n, 3) float64 flattened), solved by Clarabel when installed.
It reaches the same optimum as the exact Gram-matrix solver (:func:`morphlib.solvers.qp.simplex_qp`),
far more slowly: the tests and the speed benchmark use it as the reference.

cvxpy is optional: ``pip install 'morphlib[reference]'``.
"""

import numpy as np

from morphlib.errors import MorphlibError

#: Clarabel settings of the cvxpy reference solve
CLARABEL_TOLERANCES = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "max_iter": 500}


def require_cvxpy():
    """The ``cvxpy`` module; :class:`MorphlibError` with the install hint when it is missing."""
    try:
        import cvxpy
    except ImportError:
        raise MorphlibError("path solver 'cvxpy' needs the optional package cvxpy: "
                            "pip install 'morphlib[reference]'") from None
    return cvxpy


def _installed_solvers():
    return require_cvxpy().installed_solvers()


def cvx_problem(finder, k):
    """Cached CVX problem of cluster k: min ||Y w - a||² + ||Y w - b||², w in the simplex.

    Written, as CVX sees it, on the explicit (3n, N_k) vertex arrays ``Y`` of the members.
    Two exact rewrites make it well conditioned without changing the minimiser:
    ``||Yw - a||² + ||Yw - b||² = 2 ||Yw - m||² + ½||a - b||²`` with ``m = (a + b) / 2``, and
    ``Yw - m = (Y - ȳ1ᵀ)w - (m - ȳ)`` on the simplex, divided by the RMS ``σ`` of ``Y - ȳ1ᵀ``.
    On one horse QP (N_k = 64, 3n = 25293) Clarabel ends 1.7e-13 above the exact optimum this
    way, and 6.6e-7 above it ("optimal_inaccurate") with the two-term objective.
    """
    cp = require_cvxpy()
    if k not in finder._cvx:
        Y = (finder.X[finder.members[k]] - finder.centre).T  # (3n, N_k) vertex arrays
        ybar = Y.mean(axis=1)
        Yc = Y - ybar[:, None]
        sigma = float(np.sqrt(np.mean(Yc ** 2)))
        sigma = sigma if sigma > 0.0 else 1.0
        w = cp.Variable(Y.shape[1], nonneg=True)
        m = cp.Parameter(Y.shape[0])  # ((a + b) / 2 - ȳ) / σ
        objective = cp.Minimize(cp.sum_squares((Yc / sigma) @ w - m))
        finder._cvx[k] = (cp.Problem(objective, [cp.sum(w) == 1]), w, m, ybar, sigma, Y)
    return finder._cvx[k]


def find_path_cvxpy(finder, S, T, max_iterations, tol, start):
    """Sec. 3.3 with the weight step solved by CVX (``ReferencePathFinder.find(solver="cvxpy")``).

    Representatives are explicit centred vertex arrays ``(3n,)`` and the edge weights ``f`` are
    computed from them; the alternation itself is the finder's (shared with the fast solver).

    Parameters
    ----------
    finder : morphlib.online.path.ReferencePathFinder
    S, T : (3n,) float64
        Flattened source and target.
    max_iterations : int
    tol : float
    start : float
        ``time.perf_counter()`` at the start of the search.

    Returns
    -------
    morphlib.online.path.PathResult
    """
    require_cvxpy()
    n = finder.n
    Sc, Tc = S - finder.centre, T - finder.centre
    weights = [np.ones(1)] + [np.full(len(ix), 1.0 / len(ix)) for ix in finder.members] + [
        np.ones(1)]
    Xc = finder.X - finder.centre
    reps = np.stack([Sc] + [w @ Xc[ix] for w, ix in zip(weights[1:-1], finder.members)] + [Tc])

    def edge_weights():
        return finder._edge_weights(reps @ reps.T, n)

    def path_length(path):
        return float(sum(np.sum((reps[p] - reps[q]) ** 2) for p, q in zip(path[:-1], path[1:]))
                     / n)

    def update_node(k, a, b):
        prob, w, mid_param, ybar, sigma, Y = cvx_problem(finder, k - 1)
        mid = 0.5 * (reps[a] + reps[b])
        mid_param.value = (mid - ybar) / sigma
        if "CLARABEL" in _installed_solvers():
            prob.solve(solver="CLARABEL", **CLARABEL_TOLERANCES)
        else:
            prob.solve()
        if w.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
            raise MorphlibError(f"cvxpy path QP for cluster {k - 1} failed: {prob.status}")
        w_new = np.maximum(np.asarray(w.value, dtype=np.float64), 0.0)
        w_new /= w_new.sum()
        y_new, y_old = Y @ w_new, reps[k]
        if np.sum((y_new - mid) ** 2) <= np.sum((y_old - mid) ** 2):
            weights[k], reps[k] = w_new, y_new

    path, lengths, paths, it, converged = finder._alternate(edge_weights, path_length,
                                                            update_node, max_iterations, tol)
    node_idx = [np.array([finder.N])] + finder.members + [np.array([finder.N + 1])]
    refs = [reps[p] + finder.centre for p in path]
    refs[0], refs[-1] = S, T
    return finder._result(path, node_idx, weights, refs, lengths, paths, it, converged, "cvxpy",
                          True, start)

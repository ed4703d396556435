"""Simplex-constrained convex QP: ``min ½ wᵀQw - cᵀw`` over ``w >= 0, sum w = 1``, solved exactly.

The weight step (b) of the path optimisation (Sec. 3.3, Eq. 3) is, for each cluster on the path,
such a QP in the ``k`` convex weights of its members: ``Q (k, k)`` float64 is (twice) the Gram
block of the members and ``c (k,)`` float64 their inner products with the neighbours'
representatives (:mod:`morphlib.online.path`). :func:`simplex_qp` is Wolfe's active-set method in Gram
form; :func:`kkt_residual` measures how far a weight vector ``w (k,)`` is from optimal.
"""

import numpy as np

from morphlib.errors import MorphlibError


def _affine_minimiser(Q, c, scale):
    """Minimiser of ``½ vᵀQv - cᵀv`` subject to ``sum v = 1`` (KKT system), or None."""
    k = len(c)
    if k == 1:
        return np.ones(1)
    A = np.zeros((k + 1, k + 1))
    A[:k, :k] = Q
    A[:k, k] = scale
    A[k, :k] = scale
    rhs = np.concatenate([c, [scale]])
    try:
        sol = np.linalg.solve(A, rhs)
    except np.linalg.LinAlgError:
        sol = np.linalg.lstsq(A, rhs, rcond=None)[0]
    if not np.all(np.isfinite(sol)):
        return None
    return sol[:k]


def simplex_qp(Q, c, tol=1e-13, max_iter=None):
    """Exact minimiser of ``½ wᵀQw - cᵀw`` over the simplex ``w >= 0, sum w = 1``.

    Wolfe's minimum-norm-point active-set method in Gram form: the support (a set of affinely
    independent points, the "corral") grows by the most violating coordinate; an affine
    minimiser with a negative weight triggers a step back to the simplex boundary and the
    removal of a coordinate. Finite for positive semi-definite ``Q``; stops on the KKT test
    ``wᵀg - min_j g_j <= tol * scale`` with ``g = Qw - c``.

    Parameters
    ----------
    Q : (k, k) float64
        Symmetric positive semi-definite.
    c : (k,) float64
    tol : float
        Relative KKT tolerance.
    max_iter : int, optional
        Limit on major + minor cycles (default ``50 * k + 50``).

    Returns
    -------
    w : (k,) float64
    info : dict
        ``iterations``, ``kkt`` (relative KKT residual, see :func:`kkt_residual`), ``support``.
    """
    Q = np.asarray(Q, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    k = len(c)
    if Q.shape != (k, k) or k == 0:
        raise MorphlibError(f"simplex_qp: Q must be (k, k) matching c (k,), got {Q.shape}, {c.shape}")
    Q = 0.5 * (Q + Q.T)
    scale = max(float(np.max(np.abs(np.diag(Q)))), float(np.max(np.abs(c))), 1e-300)
    gap_tol = tol * scale
    max_iter = 50 * k + 50 if max_iter is None else max_iter
    w = np.zeros(k)
    j = int(np.argmin(0.5 * np.diag(Q) - c))
    w[j] = 1.0
    support = [j]
    iterations = 0
    while iterations < max_iter:
        iterations += 1
        g = Q @ w - c
        j = int(np.argmin(g))
        if w @ g - g[j] <= gap_tol or j in support:
            break
        support.append(j)
        while iterations < max_iter:  # minor cycles
            iterations += 1
            idx = np.array(support)
            v = _affine_minimiser(Q[np.ix_(idx, idx)], c[idx], scale)
            if v is None:
                support.pop()
                break
            if np.all(v > 0.0):
                w[:] = 0.0
                w[idx] = v / v.sum()
                break
            lam = w[idx]
            neg = v <= 0.0
            ratios = lam[neg] / (lam[neg] - v[neg])
            theta = float(np.min(ratios))
            lam = lam + theta * (v - lam)
            drop = np.flatnonzero(neg)[int(np.argmin(ratios))]
            keep = lam > 0.0
            keep[drop] = False
            if not np.any(keep):  # cannot happen in exact arithmetic; keep the best vertex
                keep[int(np.argmax(lam))] = True
            w[:] = 0.0
            w[idx[keep]] = lam[keep] / lam[keep].sum()
            support = idx[keep].tolist()
    w = np.maximum(w, 0.0)
    w /= w.sum()
    return w, {"iterations": iterations, "kkt": kkt_residual(Q, c, w), "support": support}


def kkt_residual(Q, c, w):
    """Relative KKT residual of ``w`` for the simplex QP of :func:`simplex_qp`.

    With ``g = Qw - c`` and ``mu = wᵀg``: ``max(max_{w_i>0} |g_i - mu|, max(0, mu - min_i g_i))``
    divided by ``max(|diag Q|, |c|)``; 0 at the exact optimum. Negative weights or a sum other than
    one add their violation.
    """
    Q = np.asarray(Q, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    scale = max(float(np.max(np.abs(np.diag(Q)))), float(np.max(np.abs(c))), 1e-300)
    g = Q @ w - c
    mu = float(w @ g)
    pos = w > 1e-12 * max(1.0, float(np.max(w)))
    stat = float(np.max(np.abs(g[pos] - mu))) if np.any(pos) else 0.0
    dual = max(0.0, mu - float(np.min(g)))
    primal = max(0.0, -float(np.min(w))) * scale + abs(float(w.sum()) - 1.0) * scale
    return (max(stat, dual) + primal) / scale

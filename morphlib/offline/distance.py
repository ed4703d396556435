"""The distance measure of Sec. 3.1 (Eq. 1) and the rank fit of Figure 1."""

import numpy as np


def gram_matrix(vertices):
    """Inner products of flattened models: (N, N) float64 with ``G[i, j] = <S_i, S_j>``.

    Parameters
    ----------
    vertices : (N, n, 3) float64
    """
    X = np.asarray(vertices, dtype=np.float64).reshape(len(vertices), -1)
    return X @ X.T


def pairwise_sq_distance(A, B):
    """Mean squared vertex distance between every model of ``A`` and of ``B``: d = d̄² (Eq. 1).

    Parameters
    ----------
    A : (N, n, 3) float64
    B : (M, n, 3) float64

    Returns
    -------
    (N, M) float64
        ``sum_k ||A_i[k] - B_j[k]||² / n``, computed from inner products (memory O((N+M)·n + N·M)).
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    n = A.shape[1]
    a = A.reshape(len(A), -1)
    b = B.reshape(len(B), -1)
    sq = np.einsum("ij,ij->i", a, a)[:, None] + np.einsum("ij,ij->i", b, b)[None, :] - 2.0 * (a @ b.T)
    return np.maximum(sq, 0.0) / n


def distance_matrix(vertices, squared=False):
    """Eq. 1 for all pairs of a database, through its Gram matrix.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        Rigidly aligned models.
    squared : bool
        Return d = d̄² (the paper's distance measure, Sec. 3.1) instead of d̄.

    Returns
    -------
    (N, N) float64
        Symmetric, zero diagonal.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    G = gram_matrix(vertices)
    diag = np.diag(G)
    sq = np.maximum(diag[:, None] + diag[None, :] - 2.0 * G, 0.0) / vertices.shape[1]
    sq = 0.5 * (sq + sq.T)
    np.fill_diagonal(sq, 0.0)
    return sq if squared else np.sqrt(sq)


def rank_function(dbar):
    """The rank function F̄ of Figure 1 over all pairs i < j.

    Parameters
    ----------
    dbar : (N, N) float64

    Returns
    -------
    d : (P,) float64
        Sorted pairwise distances, P = N(N-1)/2.
    rank : (P,) float64
        Position in the sorted list, normalised to (0, 1].
    """
    iu = np.triu_indices(len(dbar), k=1)
    d = np.sort(np.asarray(dbar)[iu])
    return d, np.arange(1, len(d) + 1) / len(d)


def rank_fit(dbar, fit_fraction=0.5):
    """Least-squares fit F(d̄) = a·d̄² to the rank function on its lower ``fit_fraction`` of ranks.

    The paper fits "the range of relatively small d̄" with a zero constant term (F(0) = 0).

    Returns
    -------
    dict
        ``a`` (coefficient, rank per squared distance unit), ``rmse`` (root-mean-square error of the
        fit over the fitted range, in rank units), ``rmse_all`` (over all pairs), ``fit_max_d``
        (largest d̄ in the fitted range), ``pairs``.
    """
    d, rank = rank_function(dbar)
    m = max(2, int(np.ceil(fit_fraction * len(d))))
    x, y = d[:m] ** 2, rank[:m]
    a = float(x @ y / (x @ x)) if x @ x > 0 else 0.0
    return {
        "a": a,
        "rmse": float(np.sqrt(np.mean((a * x - y) ** 2))),
        "rmse_all": float(np.sqrt(np.mean((a * d**2 - rank) ** 2))),
        "fit_max_d": float(d[m - 1]),
        "pairs": int(len(d)),
    }

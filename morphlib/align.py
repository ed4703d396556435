"""Rigid and similarity alignment (Kabsch / Umeyama): rotation, translation and optionally one
uniform scale; never a reflection."""

import numpy as np


def _proper_rotation(A, B):
    """``R = A @ D @ B`` with ``D = diag(1, 1, ±1)`` chosen so that ``det R = +1``.

    Parameters
    ----------
    A, B : (3, 3) float64
        Orthogonal SVD factors whose product ``A @ B`` is the best orthogonal matrix.

    Returns
    -------
    R : (3, 3) float64
    D : (3, 3) float64
    """
    # Reflection fix: flip the singular vector of the smallest singular value.
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(A @ B)) or 1.0])
    return A @ D @ B, D


def procrustes(X, Y, weights=None):
    """Best rigid motion taking ``X`` onto ``Y`` in the least-squares sense.

    Parameters
    ----------
    X, Y : (n, 3) float64
        Corresponding points.
    weights : (n,) float64, optional
        Non-negative per-point weights.

    Returns
    -------
    R : (3, 3) float64
        Proper rotation (det R = +1).
    t : (3,) float64
        Translation, so that ``Y ≈ X @ R.T + t``.
    """
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    w = np.ones(len(X)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    cx, cy = w @ X, w @ Y
    H = (X - cx).T @ ((Y - cy) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    R, _ = _proper_rotation(Vt.T, U.T)
    return R, cy - cx @ R.T


def similarity_transform(P, Q, scale=True):
    """Least-squares similarity ``Q ≈ s · P @ R.T + t`` (Umeyama 1991), no reflection.

    Parameters
    ----------
    P, Q : (k, 3) float64
        Corresponding points.
    scale : bool
        Estimate ``s``; otherwise ``s = 1`` (a rigid motion).

    Returns
    -------
    M : (4, 4) float64
        Homogeneous matrix with ``[Q, 1]^T ≈ M @ [P, 1]^T``.
    """
    mp, mq = P.mean(0), Q.mean(0)
    X, Y = P - mp, Q - mq
    U, S, Wt = np.linalg.svd(Y.T @ X)
    R, D = _proper_rotation(U, Wt)
    s = np.trace(np.diag(S) @ D) / max(np.sum(X * X), 1e-300) if scale else 1.0
    M = np.eye(4)
    M[:3, :3] = s * R
    M[:3, 3] = mq - s * R @ mp
    return M


def rigid_align(X, Y, weights=None):
    """``X`` moved rigidly onto ``Y``: (n, 3) float64."""
    R, t = procrustes(X, Y, weights)
    return np.asarray(X, dtype=np.float64) @ R.T + t


def kabsch_rotations(H):
    """Best rotations ``(K, 3, 3)`` for cross-covariances ``H (K, 3, 3)``, ``H_k = X_kᵀ Y_k`` of
    centred point sets: ``R_k`` maximises ``tr(R H_kᵀ)``, never a reflection."""
    U, _, Vt = np.linalg.svd(H)
    V = Vt.transpose(0, 2, 1)
    # reflection fix: flip the singular vector of the smallest singular value when det < 0
    d = np.sign(np.linalg.det(np.matmul(V, U.transpose(0, 2, 1))))
    d[d == 0] = 1.0
    V[:, :, 2] *= d[:, None]
    return np.matmul(V, U.transpose(0, 2, 1))


def procrustes_batch(X, Y):
    """Best rigid motions taking each ``X[k]`` onto ``Y`` (or ``Y[k]``).

    Parameters
    ----------
    X : (K, n, 3) float64
    Y : (n, 3) or (K, n, 3) float64

    Returns
    -------
    R : (K, 3, 3) float64
    t : (K, 3) float64
        ``Y[k] ≈ X[k] @ R[k].T + t[k]``.
    """
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    cx, cy = X.mean(axis=1), Y.mean(axis=-2)
    # H_k = (X_k - cx_k)ᵀ (Y_k - cy_k) = X_kᵀ (Y_k - cy_k): the centred Y sums to zero
    R = kabsch_rotations(np.matmul(X.transpose(0, 2, 1), Y - cy[..., None, :]))
    return R, np.broadcast_to(cy, cx.shape) - np.einsum("kj,kij->ki", cx, R)


def align_to(vertices, target):
    """Each model of ``vertices (K, n, 3)`` moved rigidly onto ``target (n, 3)``: (K, n, 3) float64."""
    vertices = np.asarray(vertices, dtype=np.float64)
    R, t = procrustes_batch(vertices, target)
    return np.einsum("kni,kji->knj", vertices, R) + t[:, None, :]


def align_database(vertices, reference=0):
    """Align every model rigidly onto one reference model.

    Parameters
    ----------
    vertices : (N, n, 3) float64
    reference : int
        Index of the model the others are aligned to (it is left where it is).

    Returns
    -------
    aligned : (N, n, 3) float64
    rotations : (N, 3, 3) float64
    translations : (N, 3) float64
        ``aligned[k] = vertices[k] @ rotations[k].T + translations[k]``.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    R, t = procrustes_batch(vertices, vertices[reference])
    R[reference], t[reference] = np.eye(3), 0.0
    return np.einsum("kni,kji->knj", vertices, R) + t[:, None, :], R, t


def place_chain(shapes, sweeps=200, tol=1e-9):
    """Rigid placement of the inner shapes of a sequence with the least motion between neighbours.

    Minimises ``sum_k ||S_{k+1} - S_k||^2`` over one rigid motion per inner shape, the first and
    last shape fixed, by block coordinate descent: each inner shape is moved by Procrustes onto
    the midpoint of its two neighbours, which minimises its two terms exactly, so the sum never
    increases. The first pass moves the inner shapes one by one from the first to the last (which
    carries the first shape's placement along the chain); every later pass moves the odd inner
    shapes, then the even ones: shapes of one parity share no term, so moving them together (one
    batched 3×3 SVD) is the same as moving them one by one. Used to place reference models without
    whole-body jitter.

    A pass costs O(K) 3×3 operations: with centred shapes ``S̄_k``, rotations ``R_k`` and
    centroids ``p_k``, the covariance of shape ``k`` with its neighbours' midpoint is
    ``(C_{k-1}ᵀ R_{k-1}ᵀ + C_k R_{k+1}ᵀ) / 2`` for ``C_k = S̄_kᵀ S̄_{k+1}``, and the sum is
    ``sum_k |S̄_k|² + |S̄_{k+1}|² - 2 tr(R_k C_k R_{k+1}ᵀ) + n |p_{k+1} - p_k|²``.

    Parameters
    ----------
    shapes : (K, n, 3) float64
    sweeps : int
        At most this many passes over the inner shapes.
    tol : float
        Stop when a pass lowers the sum by less than ``tol`` times its value.

    Returns
    -------
    placed : (K, n, 3) float64
        The first and last shape unchanged.
    energies : list of float
        The sum before the first pass and after each pass.
    """
    S = np.array(shapes, dtype=np.float64)
    K, n = S.shape[:2]
    centres = S.mean(axis=1)
    centred = S - centres[:, None]
    norms = (centred ** 2).sum(axis=(1, 2))
    C = np.swapaxes(centred[:-1], 1, 2) @ centred[1:]  # (K-1, 3, 3): S̄_kᵀ S̄_{k+1}
    R = np.tile(np.eye(3), (K, 1, 1))
    p = centres.copy()

    def energy():
        cross = np.einsum("kij,kij->k", R[:-1] @ C, R[1:])
        return float(max((norms[:-1] + norms[1:] - 2.0 * cross).sum(), 0.0) + n * ((p[1:] - p[:-1]) ** 2).sum())

    energies = [energy()]
    parities = [k for k in (np.arange(1, K - 1, 2), np.arange(2, K - 1, 2)) if len(k)]
    for sweep in range(sweeps if K > 2 else 0):
        for k in ([np.array([j]) for j in range(1, K - 1)] if sweep == 0 else parities):
            # covariance of shape k with its neighbours' midpoint: (C_{k-1}ᵀ R_{k-1}ᵀ + C_k R_{k+1}ᵀ) / 2
            H = 0.5 * (np.swapaxes(R[k - 1] @ C[k - 1], 1, 2) + C[k] @ np.swapaxes(R[k + 1], 1, 2))
            R[k] = kabsch_rotations(H)
            p[k] = 0.5 * (p[k - 1] + p[k + 1])
        energies.append(energy())
        if energies[-2] - energies[-1] <= tol * max(energies[-2], 1e-300):
            break
    X = S.copy()
    X[1:-1] = centred[1:-1] @ np.swapaxes(R[1:-1], 1, 2) + p[1:-1, None, :]
    return X, energies

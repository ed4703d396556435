"""Rigid and similarity alignment (Kabsch / Umeyama): rotation, translation and optionally one
uniform scale; never a reflection. Homogeneous matrices of these motions, and their interpolation
(the keyframe placement of a morph)."""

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


def rigid_matrix(R, t):
    """The homogeneous matrix (4, 4) float64 of the motion ``x -> x @ R.T + t``: ``R (3, 3)``, ``t (3,)``."""
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    return M


def inverse_rigid(R, t):
    """The homogeneous matrix (4, 4) float64 undoing ``aligned = V @ R.T + t``: ``V = (aligned - t) @ R``."""
    R = np.asarray(R, dtype=np.float64)
    return rigid_matrix(R.T, -np.asarray(t, dtype=np.float64) @ R)


def transform_points(V, M):
    """Points moved by homogeneous matrices: ``V @ M[:3, :3].T + M[:3, 3]``.

    Parameters
    ----------
    V : (n, 3) or (K, n, 3) float64
    M : (4, 4) or (K, 4, 4) float64
        One matrix for all points, or one per stacked shape.

    Returns
    -------
    (n, 3) or (K, n, 3) float64
    """
    V, M = np.asarray(V, dtype=np.float64), np.asarray(M, dtype=np.float64)
    return V @ np.swapaxes(M[..., :3, :3], -1, -2) + M[..., None, :3, 3]


def split_similarity(M):
    """``(s, R, b)`` of a similarity ``M (4, 4)``: ``M x = s R x + b`` with ``s > 0``, ``R`` proper.

    Raises MorphlibError when ``M[:3, :3]`` is not a positive multiple of a rotation.
    """
    from morphlib.errors import MorphlibError

    M = np.asarray(M, dtype=np.float64)
    A = M[:3, :3]
    det = np.linalg.det(A)
    s = float(np.cbrt(det)) if det > 0 else 0.0
    if s <= 0 or not np.allclose(A.T @ A, s * s * np.eye(3), rtol=0, atol=1e-6 * s * s):
        raise MorphlibError("placement: the transform is not a similarity (scale, rotation, translation)")
    return s, A / s, M[:3, 3].copy()


def rotation_angle(R):
    """Angle in radians, in [0, π], of a rotation ``R (3, 3)`` (or ``(K, 3, 3)``: (K,))."""
    from scipy.spatial.transform import Rotation

    return np.linalg.norm(Rotation.from_matrix(R).as_rotvec(), axis=-1)


def interpolate_similarity(M0, M1, times, centre):
    """Similarities from ``M0`` (time 0) to ``M1`` (time 1) that move a shape about ``centre``
    without jumps or swing.

    With ``M_i x = s_i R_i x + b_i``: the scale is log-linear, ``s(t) = s_0^(1-t) s_1^t``; the
    rotation follows the geodesic of SO(3), ``R(t) = exp(t log(R_1 R_0ᵀ)) R_0``; and the image of
    ``centre`` moves on the straight line from ``M0 @ centre`` to ``M1 @ centre``:
    ``M(t) x = s(t) R(t) (x - c) + (1 - t) M_0 c + t M_1 c``. Rotating about a point of the shape
    (its centroid) rather than the origin keeps the shape from swinging along an arc when the
    origin lies far from it. Times 0 and 1 give ``M0`` and ``M1`` exactly.

    Parameters
    ----------
    M0, M1 : (4, 4) float64
        Similarities (:func:`split_similarity`).
    times : (K,) float64
        In [0, 1].
    centre : (3,) float64
        The point the motion turns about, in the coordinates ``M0`` and ``M1`` act on.

    Returns
    -------
    M : (K, 4, 4) float64
    """
    from scipy.spatial.transform import Rotation

    times = np.asarray(times, dtype=np.float64)
    c = np.asarray(centre, dtype=np.float64)
    (s0, R0, b0), (s1, R1, b1) = split_similarity(M0), split_similarity(M1)
    w = Rotation.from_matrix(R1 @ R0.T).as_rotvec()
    R = Rotation.from_rotvec(times[:, None] * w).as_matrix() @ R0
    s = s0 ** (1.0 - times) * s1 ** times
    p0, p1 = s0 * R0 @ c + b0, s1 * R1 @ c + b1
    M = np.tile(np.eye(4), (len(times), 1, 1))
    M[:, :3, :3] = s[:, None, None] * R
    M[:, :3, 3] = (1.0 - times)[:, None] * p0 + times[:, None] * p1 - np.einsum("kij,j->ki", M[:, :3, :3], c)
    M[times == 0.0], M[times == 1.0] = M0, M1
    return M

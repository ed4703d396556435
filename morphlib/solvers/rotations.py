"""Optimal rotations of the ARAP local step: batched SVD and warm-started Newton on SO(3).

For per-vertex covariances ``P[i] = sum_{j in N_i} w_ij e_ij d_ij^T`` (rest edges ``e``,
deformed edges ``d`` of a mesh V (n, 3) float64, F (m, 3) int64) the local step of Eq. 5 and
Eq. 8 needs ``R[i] = argmax_{R in SO(3)} tr(R P[i])`` (Sorkine & Alexa 2007).
:func:`best_rotations` computes it by a batched 3x3 SVD; :func:`refine_rotations` (and the
stacked-layout :func:`refine_rotations_stacked`) reach the same rotations from a nearby start
by a few Newton steps, several times cheaper. The Newton step's arithmetic
(:func:`morphlib.solvers.kernels.local_step.newton_system`,
:func:`morphlib.solvers.kernels.local_step.cayley_step`) is shared with the compiled kernel
:func:`morphlib.solvers.kernels.local_step.refine_rotations`.
"""

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.solvers.kernels.local_step import cayley_step, newton_system


def best_rotations(P, method="auto"):
    """Optimal rotations from covariance matrices (Sorkine & Alexa 2007), batched.

    For ``P = sum_j w_j e_j d_j^T`` (rest edges ``e``, deformed edges ``d``) the rotation
    maximising ``tr(R P)``, i.e. minimising ``sum_j w_j ||d_j - R e_j||^2``, is ``R = V U^T``
    with ``P = U S V^T``. A reflection (``det < 0``) is fixed by negating the singular vector of
    the smallest singular value.

    Parameters
    ----------
    P : (..., 3, 3) float
    method : {"auto", "igl", "svd"}
        ``"igl"``: libigl's compiled batched 3x3 SVD (``igl.fit_rotations`` in double
        precision); ``"svd"``: ``numpy.linalg.svd``. Both give the same rotations to ~1e-13;
        ``"auto"`` picks igl when it can be imported.

    Returns
    -------
    R : (..., 3, 3) float64
        Proper rotations, ``det R = +1``.
    """
    P = np.asarray(P, dtype=np.float64)
    if P.shape[-2:] != (3, 3):
        raise MorphlibError(f"covariances must have shape (..., 3, 3), got {P.shape}")
    shape = P.shape
    P = P.reshape(-1, 3, 3)
    if method in ("auto", "igl") and len(P):
        try:
            import igl
        except ImportError:
            if method == "igl":
                raise MorphlibError("best_rotations(method='igl') needs libigl (import igl)")
        else:
            # libigl wants the stack with row (a * count + r) holding row a of matrix r and
            # returns R as a 3 x (3 * count) block row of the transposed rotations
            S = np.ascontiguousarray(P.transpose(1, 0, 2).reshape(-1, 3))
            R = igl.fit_rotations(S, False)
            return R.reshape(3, -1, 3).transpose(1, 0, 2).reshape(shape)
    elif method not in ("auto", "igl", "svd"):
        raise MorphlibError(f"unknown rotation method {method!r}")
    U, _, Vt = np.linalg.svd(P)  # singular values descending: index 2 is the smallest
    R = np.matmul(np.swapaxes(Vt, -1, -2), np.swapaxes(U, -1, -2))
    flip = np.linalg.det(R) < 0
    if np.any(flip):
        U_f = U[flip].copy()
        U_f[..., :, 2] *= -1.0
        R[flip] = np.matmul(np.swapaxes(Vt[flip], -1, -2), np.swapaxes(U_f, -1, -2))
    return R.reshape(shape)


def best_rotations_stacked(S, method="auto"):
    """:func:`best_rotations` on the "stacked" layout ``S (3, M, 3)``, ``S[a, r, b] = P_r[a, b]``.

    This is libigl's native layout, so no copies are made on that path. Returns ``R (3, M, 3)``
    with ``R[a, r, b] = R_r[a, b]``.
    """
    S = np.asarray(S, dtype=np.float64)
    if S.ndim != 3 or S.shape[0] != 3 or S.shape[2] != 3:
        raise MorphlibError(f"stacked covariances must have shape (3, M, 3), got {S.shape}")
    M = S.shape[1]
    if method in ("auto", "igl") and M:
        try:
            import igl
        except ImportError:
            if method == "igl":
                raise MorphlibError("best_rotations(method='igl') needs libigl (import igl)")
        else:
            R = igl.fit_rotations(np.ascontiguousarray(S).reshape(3 * M, 3), False)
            return R.reshape(3, M, 3)
    return best_rotations(S.transpose(1, 0, 2), method="svd").transpose(1, 0, 2)


#: Newton steps (radians) at or below this count as converged in :func:`refine_rotations`
ROTATION_TOL = 1e-7

#: matrices per batch inside :func:`refine_rotations`: small enough that the ~60 temporaries of
#: one Newton step stay in a core's L2 cache, large enough to amortise numpy's per-call overhead
_ROTATION_CHUNK = 8192


def _matmul3(A, B):
    """Batched 3x3 products of C-contiguous component-major stacks ``(3, 3, m)``."""
    return np.einsum("abm,bcm->acm", A, B)  # order="C" would be several times slower


def _newton_chunk(P, R, tol, max_iter):
    """Newton iterations for ``max_R tr(R P)`` on one chunk, component-major ``(3, 3, m)`` views.

    ``P[a, b, r]`` and ``R[a, b, r]`` hold entry ``(a, b)`` of matrix ``r``. Writing the update
    as ``R <- exp([w]x) R``, ``A = R P`` and ``f(w) = tr(exp([w]x) A)``:

        f(w) = tr A + g . w - 1/2 w^T H w + O(|w|^3),
        g = (A_12 - A_21, A_20 - A_02, A_01 - A_10),   H = tr(A) I - sym(A),

    so a Newton step is ``w = H^{-1} g``. It is applied as the Cayley rotation of ``v = w / 2``,
    ``Q = I + 2 ([v]x + [v]x^2) / (1 + |v|^2)``, which agrees with ``exp([w]x)`` to second
    order (so convergence stays quadratic) and is exactly orthogonal. At a stationary point
    ``A = R P`` is symmetric; it is the global maximum (the SVD answer) iff ``H`` is positive
    definite, because H's eigenvalues are then the pairwise sums ``s_i + s_j`` of the signed
    singular values.

    Returns
    -------
    R : (3, 3, m) float64
    ok : (m,) bool
        Converged (last step <= ``tol``) to a point with positive-definite ``H``.
    """
    A = _matmul3(R, P)
    half_tol2 = (0.5 * tol) ** 2  # compared with |v|^2 = |w|^2 / 4
    straggle = P.shape[2] // 256
    for _ in range(max_iter):
        g, h00, c, det = newton_system(A.reshape(9, A.shape[2]))
        with np.errstate(divide="ignore", invalid="ignore"):
            q, n2 = cayley_step(g, c, det)
        Q = np.stack(q).reshape(A.shape)
        R = _matmul3(Q, R)
        # stop once all but a few have converged: stragglers (slow or NaN) go to the SVD
        if np.count_nonzero(n2 <= half_tol2) >= len(n2) - straggle:
            break
        A = _matmul3(Q, A)
    ok = (n2 <= half_tol2) & (h00 > 0) & (c[5] > 0) & (det > 0)  # Sylvester: H > 0 (c[5] = c22)
    return R, ok


def refine_rotations_stacked(P, T0, out=None, tol=ROTATION_TOL, max_iter=8):
    """Warm-started optimal rotations (same answer as :func:`best_rotations`), stacked layouts.

    Starting from rotations close to the optimum (those of the previous local/global
    iteration or frame), a few vectorised Newton steps on SO(3) (see :func:`_newton_chunk`)
    converge quadratically to the maximiser of ``tr(R P)``: 2-3 steps reach machine precision,
    several times cheaper than a batched 3x3 SVD. Matrices whose iteration does not converge
    to a maximum (a poor start, rank-deficient ``P``) are recomputed by :func:`best_rotations`.

    Parameters
    ----------
    P : (3, M, 3) float64
        Covariances, ``P[a, r, b] = P_r[a, b]`` (what
        :meth:`morphlib.geometry.operators.ReferenceOperators.covariance` returns).
    T0 : (3, M, 3) float64
        Starting rotations, transposed: ``T0[c, r, a] = R_r[a, c]`` (the layout that
        :meth:`morphlib.geometry.operators.ReferenceOperators.rotation_rhs_one` multiplies).
    out : (3, M, 3) float64, optional
        Where to write the result (may be ``T0`` itself).
    tol : float
        Convergence threshold on the Newton step (radians).
    max_iter : int

    Returns
    -------
    T : (3, M, 3) float64
        Optimal rotations in the layout of ``T0``; ``det = +1``.
    """
    M = P.shape[1]
    if out is None:
        out = np.empty_like(T0)
    bad = []
    n_chunks = max(1, -(-M // _ROTATION_CHUNK))
    bounds = np.linspace(0, M, n_chunks + 1).astype(int)
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        R, ok = _newton_chunk(np.ascontiguousarray(P[:, lo:hi].transpose(0, 2, 1)),
                              np.ascontiguousarray(T0[:, lo:hi].transpose(2, 0, 1)), tol, max_iter)
        out[:, lo:hi] = R.transpose(1, 2, 0)
        if not ok.all():
            bad.append(lo + np.nonzero(~ok)[0])
    if bad:
        bad = np.concatenate(bad)
        R = best_rotations_stacked(np.ascontiguousarray(P[:, bad]))  # R[a, r, b] = R_r[a, b]
        out[:, bad] = R.transpose(2, 1, 0)
    return out


def refine_rotations(P, R0, tol=ROTATION_TOL, max_iter=8):
    """:func:`best_rotations` warm-started from rotations ``R0`` near the answer.

    Parameters
    ----------
    P : (..., 3, 3) float
        Covariances.
    R0 : (..., 3, 3) float
        Proper rotations to start from (e.g. the previous iteration's).
    tol, max_iter : see :func:`refine_rotations_stacked`.

    Returns
    -------
    R : (..., 3, 3) float64
        Equal to ``best_rotations(P)`` to ~1e-12 wherever the optimum is unique; ``det R = +1``.
    """
    P = np.asarray(P, dtype=np.float64)
    R0 = np.asarray(R0, dtype=np.float64)
    if P.shape[-2:] != (3, 3) or R0.shape != P.shape:
        raise MorphlibError(f"covariances {P.shape} and start rotations {R0.shape} must both "
                            "have shape (..., 3, 3)")
    shape = P.shape
    P, R0 = P.reshape(-1, 3, 3), R0.reshape(-1, 3, 3)
    T = refine_rotations_stacked(np.ascontiguousarray(P.transpose(1, 0, 2)),
                                 np.ascontiguousarray(R0.transpose(2, 0, 1)), tol=tol,
                                 max_iter=max_iter)
    return T.transpose(1, 2, 0).reshape(shape)

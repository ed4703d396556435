"""As-rigid-as-possible machinery: optimal rotations, the sparse ARAP system, Eq. 8 fitting.

The ARAP energy of the paper (Eq. 5 and Eq. 8) for unknown positions ``X`` and rest shapes
``S_k`` is, with cotangent weights ``w_ij`` summed over every ordered pair ``(i, j in N_i)``,

    sum_i sum_{j in N_i} w_ij || (X_i - X_j) - R_k[i] (S_k[i] - S_k[j]) ||^2 + c sum_i ||X_i - A_i||^2

(``c = gamma`` with anchors ``A = S_k`` in Eq. 5, ``c = lambda`` with anchors ``A = N_S`` in Eq. 8).
Each undirected edge appears twice, once with the rotation of each endpoint. Setting the
gradient with respect to ``X_i`` to zero gives (dividing by 2)

    (2 L + c I) X = b(R) + c A,   b(R)_i = sum_{j in N_i} w_ij (R[i] + R[j]) (S[i] - S[j])

where ``L = diag(W 1) - W`` is the cotangent Laplacian. ``2 L + c I`` does not depend on the
rotations, so it is factorised once (:class:`SparseCholesky`) and reused for every iteration.
"""

import time

import numpy as np
import scipy.sparse as sp

from morphlib.errors import MorphlibError
from morphlib.geometry import edge_difference_operator, edge_weights

#: default lower bound on cotangent weights inside the ARAP system (see :class:`ARAPSystem`)
ARAP_WEIGHT_CLAMP = 1e-3


class SparseCholesky:
    """Factorise a sparse symmetric positive-definite matrix once, solve many right-hand sides.

    Backends, in order of preference for ``backend="auto"``: ``"cholespy"`` (supernodal
    Cholesky, CHOLMOD-derived, if the package is installed), ``"qdldl"`` (LDL^T with AMD
    ordering), ``"splu"`` (scipy's SuperLU).

    Parameters
    ----------
    A : (n, n) scipy.sparse matrix
        Symmetric positive definite.
    backend : {"auto", "cholespy", "qdldl", "splu"}

    Attributes
    ----------
    backend : str
        The backend actually used.
    factor_s : float
        Wall-clock seconds spent factorising.
    """

    def __init__(self, A, backend="auto"):
        A = sp.csr_matrix(A, dtype=np.float64)
        if A.shape[0] != A.shape[1]:
            raise MorphlibError(f"matrix to factorise must be square, got {A.shape}")
        self.n = A.shape[0]
        order = ["cholespy", "qdldl", "splu"] if backend == "auto" else [backend]
        start = time.perf_counter()
        for name in order:
            try:
                self._factor(name, A)
            except ImportError:
                if backend != "auto":
                    raise MorphlibError(f"factorisation backend {name!r} is not installed")
                continue
            self.backend = name
            break
        self.factor_s = time.perf_counter() - start

    def _factor(self, name, A):
        if name == "cholespy":
            import cholespy

            C = A.tocoo()
            self._solver = cholespy.CholeskySolverD(
                self.n, C.row.astype(np.int32), C.col.astype(np.int32),
                C.data.astype(np.float64), cholespy.MatrixType.COO)
        elif name == "qdldl":
            import qdldl

            self._solver = qdldl.Solver(sp.triu(A, format="csc"))
        elif name == "splu":
            import scipy.sparse.linalg as sla

            self._solver = sla.splu(A.tocsc())
        else:
            raise MorphlibError(f"unknown factorisation backend {name!r}")

    def solve(self, B):
        """Solve ``A X = B`` for ``B (n,)`` or ``(n, k)``; returns an array of B's shape."""
        B = np.ascontiguousarray(B, dtype=np.float64)
        if B.shape[0] != self.n:
            raise MorphlibError(f"right-hand side has {B.shape[0]} rows, matrix has {self.n}")
        if self.backend == "cholespy":
            X = np.zeros_like(B)
            self._solver.solve(B, X)
            return X
        if self.backend == "qdldl":
            if B.ndim == 1:
                return self._solver.solve(B)
            return np.stack([self._solver.solve(B[:, c].copy()) for c in range(B.shape[1])], 1)
        return self._solver.solve(B)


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
        g0, g1, g2 = A[1, 2] - A[2, 1], A[2, 0] - A[0, 2], A[0, 1] - A[1, 0]
        tr = A[0, 0] + A[1, 1] + A[2, 2]
        h00, h11, h22 = tr - A[0, 0], tr - A[1, 1], tr - A[2, 2]
        h01 = -0.5 * (A[0, 1] + A[1, 0])
        h02 = -0.5 * (A[0, 2] + A[2, 0])
        h12 = -0.5 * (A[1, 2] + A[2, 1])
        # v = H^{-1} g / 2 through the cofactors of the symmetric H
        c00, c01, c02 = h11 * h22 - h12 * h12, h02 * h12 - h01 * h22, h01 * h12 - h02 * h11
        c11, c12, c22 = h00 * h22 - h02 * h02, h01 * h02 - h00 * h12, h00 * h11 - h01 * h01
        det = h00 * c00 + h01 * c01 + h02 * c02
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 0.5 / det
            v0 = (c00 * g0 + c01 * g1 + c02 * g2) * inv
            v1 = (c01 * g0 + c11 * g1 + c12 * g2) * inv
            v2 = (c02 * g0 + c12 * g1 + c22 * g2) * inv
            n2 = v0 * v0 + v1 * v1 + v2 * v2
            s = 2.0 / (1.0 + n2)
            sv0, sv1, sv2 = s * v0, s * v1, s * v2
            Q = np.empty_like(A)
            np.subtract(1.0 - sv1 * v1, sv2 * v2, out=Q[0, 0])
            np.subtract(1.0 - sv0 * v0, sv2 * v2, out=Q[1, 1])
            np.subtract(1.0 - sv0 * v0, sv1 * v1, out=Q[2, 2])
            x = sv0 * v1
            np.subtract(x, sv2, out=Q[0, 1])
            np.add(x, sv2, out=Q[1, 0])
            x = sv0 * v2
            np.add(x, sv1, out=Q[0, 2])
            np.subtract(x, sv1, out=Q[2, 0])
            x = sv1 * v2
            np.subtract(x, sv0, out=Q[1, 2])
            np.add(x, sv0, out=Q[2, 1])
        R = _matmul3(Q, R)
        # stop once all but a few have converged: stragglers (slow or NaN) go to the SVD
        if np.count_nonzero(n2 <= half_tol2) >= len(n2) - straggle:
            break
        A = _matmul3(Q, A)
    ok = (n2 <= half_tol2) & (h00 > 0) & (c22 > 0) & (det > 0)  # Sylvester: H > 0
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
        Covariances, ``P[a, r, b] = P_r[a, b]`` (what :meth:`ReferenceOperators.covariance`
        returns).
    T0 : (3, M, 3) float64
        Starting rotations, transposed: ``T0[c, r, a] = R_r[a, c]`` (the layout that
        :meth:`ReferenceOperators.rotation_rhs_one` multiplies).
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


class ARAPSystem:
    """Edge structure, cotangent weights and the factorised matrix ``2 L + c I``.

    Parameters
    ----------
    V : (n, 3) float
        Mesh whose cotangent weights define ``L`` (the rest shape or, for interpolation, the
        first reference).
    F : (m, 3) int
    diag : float
        ``c > 0``: gamma of Eq. 5 or lambda of Eq. 8.
    clamp : float or None
        Cotangent weights below ``clamp`` are raised to it (default ``ARAP_WEIGHT_CLAMP =
        1e-3``). With positive weights every covariance of the rest shape against itself is
        positive semi-definite, so the optimal rotations of an undeformed mesh are exactly the
        identity; ``None`` keeps negative weights.
    backend : str
        :class:`SparseCholesky` backend.

    Attributes
    ----------
    E : (e, 2) int64, w : (e,) float64, D : (e, n) sparse edge-difference operator,
    L : (n, n) Laplacian, solver : SparseCholesky, factor_s : float
    """

    def __init__(self, V, F, diag, clamp=ARAP_WEIGHT_CLAMP, backend="auto"):
        V = np.asarray(V, dtype=np.float64)
        if not diag > 0:
            raise MorphlibError(f"ARAP diagonal weight must be positive, got {diag}")
        self.n = len(V)
        self.diag = float(diag)
        self.E, self.w = edge_weights(V, F, clamp=clamp)
        self.D = edge_difference_operator(self.E, self.n)
        self.DT = self.D.T.tocsr()
        self._scatter = abs(self.D).T.tocsr()  # (n, e): adds an edge quantity to both endpoints
        self.L = (self.DT @ sp.diags(self.w) @ self.D).tocsr()
        A = 2.0 * self.L + self.diag * sp.identity(self.n, format="csr")
        self.solver = SparseCholesky(A, backend=backend)
        self.factor_s = self.solver.factor_s

    def edge_vectors(self, X):
        """Edge vectors ``X[i] - X[j]`` for ``X (n, 3)`` -> ``(e, 3)`` or ``(K, n, 3)`` -> ``(K, e, 3)``."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 2:
            return self.D @ X
        K = X.shape[0]
        flat = np.ascontiguousarray(X.transpose(1, 0, 2)).reshape(self.n, 3 * K)
        return (self.D @ flat).reshape(-1, K, 3).transpose(1, 0, 2)

    def covariances(self, rest_edges, X):
        """Per-vertex covariances ``P_k[i] = sum_{j in N_i} w_ij e^k_ij d_ij^T``.

        Parameters
        ----------
        rest_edges : (K, e, 3)
            Edge vectors of the K rest shapes.
        X : (n, 3)
            Current positions.

        Returns
        -------
        P : (K, n, 3, 3)
        """
        K = rest_edges.shape[0]
        d = self.D @ X
        outer = (self.w[None, :, None, None] * rest_edges[..., :, None]) * d[None, :, None, :]
        flat = np.ascontiguousarray(outer.transpose(1, 0, 2, 3)).reshape(len(self.w), 9 * K)
        return (self._scatter @ flat).reshape(self.n, K, 3, 3).transpose(1, 0, 2, 3)

    def rotation_rhs(self, R, rest_edges, omega):
        """``sum_k omega_k b_k(R_k)`` with ``b(R)_i = sum_j w_ij (R[i] + R[j]) (S[i] - S[j])``.

        Parameters
        ----------
        R : (K, n, 3, 3)
        rest_edges : (K, e, 3)
        omega : (K,)

        Returns
        -------
        b : (n, 3)
        """
        i, j = self.E[:, 0], self.E[:, 1]
        scaled = rest_edges * (np.asarray(omega, float)[:, None] * self.w[None, :])[..., None]
        Rsum = R[:, i] + R[:, j]  # (K, e, 3, 3)
        f = np.einsum("keab,keb->ea", Rsum, scaled, optimize=True)
        return self.DT @ f

    def energy(self, X, R, rest_edges, anchors, omega, diag=None):
        """``sum_k omega_k E_k`` of Eq. 5/6 (or Eq. 8 with K = 1), for fixed rotations.

        Parameters
        ----------
        X : (n, 3)
        R : (K, n, 3, 3)
        rest_edges : (K, e, 3)
        anchors : (K, n, 3)
            Positions pulled towards by the ``diag`` term (``S_k`` in Eq. 5).
        omega : (K,)
        diag : float, optional
            Defaults to the system's ``c``.

        Returns
        -------
        float
        """
        c = self.diag if diag is None else diag
        i, j = self.E[:, 0], self.E[:, 1]
        d = self.D @ X
        total = 0.0
        for k, om in enumerate(np.asarray(omega, float)):
            ri = np.einsum("eab,eb->ea", R[k][i], rest_edges[k])
            rj = np.einsum("eab,eb->ea", R[k][j], rest_edges[k])
            Ek = np.dot(self.w, ((d - ri) ** 2).sum(1) + ((d - rj) ** 2).sum(1))
            Ek += c * ((X - anchors[k]) ** 2).sum()
            total += om * Ek
        return float(total)

    def solve(self, B):
        """Solve ``(2 L + c I) X = B`` for ``B (n, 3)``."""
        return self.solver.solve(B)


class ReferenceOperators:
    """Sparse local-step and right-hand-side operators of K rest shapes under one weighting.

    For rest shape ``S_k`` with edge vectors ``e_ij = S_k[i] - S_k[j]``:

    * ``cov[k]`` (3n, n): ``(cov[k] @ X).reshape(3, n, 3)[a, i, :] = P_k[i][a, :]`` with
      ``P_k[i] = sum_{j in N_i} w_ij e_ij (X_i - X_j)^T`` (the covariance of Sec. 3.4);
    * ``rhs[k]`` (n, 3n): ``rhs[k] @ Rmat = b_k(R)`` with ``b(R)_i = sum_j w_ij (R[i] + R[j]) e_ij``
      and ``Rmat[(c, j), a] = R[j][a, c]``.

    Both are assembled once, so each iteration is a few sparse products.

    Parameters
    ----------
    system : ARAPSystem
    S : (K, n, 3) or (n, 3) float
    """

    def __init__(self, system, S):
        S = np.asarray(S, dtype=np.float64)
        if S.ndim == 2:
            S = S[None]
        n = system.n
        if S.shape[1:] != (n, 3):
            raise MorphlibError(f"rest shapes must have shape (K, {n}, 3), got {S.shape}")
        self.n = n
        self.K = len(S)
        p, q = system.E[:, 0], system.E[:, 1]
        ar = np.arange(n)
        rest = system.edge_vectors(S)  # (K, e, 3)
        self.cov, self.rhs = [], []
        for k in range(self.K):
            we = system.w[:, None] * rest[k]  # (e, 3)
            diag = system.DT @ we  # (n, 3): sum_j w_ij e_ij
            rows_c, cols_c, vals_c = [], [], []
            rows_h, cols_h, vals_h = [], [], []
            for a in range(3):
                # N^a: diag, N[p, q] = -w e[a], N[q, p] = +w e[a]; stored at rows a*n + i
                rows_c += [a * n + ar, a * n + p, a * n + q]
                cols_c += [ar, q, p]
                vals_c += [diag[:, a], -we[:, a], we[:, a]]
                # M^a: diag, M[p, q] = +w e[a], M[q, p] = -w e[a]; stored at columns a*n + j
                rows_h += [ar, p, q]
                cols_h += [a * n + ar, a * n + q, a * n + p]
                vals_h += [diag[:, a], we[:, a], -we[:, a]]
            self.cov.append(sp.csr_matrix(
                (np.concatenate(vals_c), (np.concatenate(rows_c), np.concatenate(cols_c))),
                shape=(3 * n, n)))
            self.rhs.append(sp.csr_matrix(
                (np.concatenate(vals_h), (np.concatenate(rows_h), np.concatenate(cols_h))),
                shape=(n, 3 * n)))

    def covariance(self, X, k):
        """Covariances ``P_k[i]`` of ``X (n, 3)`` against rest shape ``k``, stacked layout.

        Returns ``(3, n, 3)`` with ``[a, i, b] = P_k[i][a, b]`` (one sparse product).
        """
        return (self.cov[k] @ X).reshape(3, self.n, 3)

    def rotation_rhs_one(self, T, k):
        """``b_k(R)`` for rotations ``T (3, n, 3)`` in transposed layout ``T[c, i, a] = R[i][a, c]``.

        This is the layout :func:`refine_rotations_stacked` returns, so no copy is made.
        Returns ``(n, 3)``.
        """
        return self.rhs[k] @ T.reshape(3 * self.n, 3)

    def covariance_stack(self, X, ks):
        """Covariances of ``X (n, 3)`` against the rest shapes ``ks`` in stacked layout.

        Returns ``(3, len(ks) * n, 3)``; matrix ``r = idx * n + i`` is ``P_{ks[idx]}[i]``.
        """
        X = np.asarray(X, dtype=np.float64)
        return np.stack([(self.cov[k] @ X).reshape(3, self.n, 3) for k in ks], axis=1).reshape(
            3, len(ks) * self.n, 3)

    def rotation_rhs(self, R, ks, omega):
        """``sum_idx omega[idx] b_{ks[idx]}(R_idx)`` for stacked rotations ``R (3, len(ks) n, 3)``."""
        R = R.reshape(3, len(ks), self.n, 3)
        b = np.zeros((self.n, 3))
        for idx, k in enumerate(ks):
            Rmat = R[:, idx].transpose(2, 1, 0).reshape(3 * self.n, 3)
            b += omega[idx] * (self.rhs[k] @ Rmat)
        return b


def rms_displacement(X, Y):
    """Eq. 1 form ``sqrt(mean_i ||X_i - Y_i||^2)`` for ``(n, 3)`` arrays."""
    return float(np.sqrt(((np.asarray(X) - np.asarray(Y)) ** 2).sum(-1).mean()))


class ARAPFit:
    """Eq. 8: deform a rest shape as-rigidly-as-possible towards target positions.

    Minimises ``sum_i sum_{j in N_i} w_ij ||(X_i - X_j) - R[i] (S[i] - S[j])||^2
    + c sum_i ||X_i - T_i||^2`` by local/global iterations, with the cotangent weights of the
    rest shape ``S`` and one factorisation of ``2 L + c I``.

    The closeness weight is relative to the mesh (``relative=True``, default): the two terms
    are compared as ``sum w ||strain||^2 / h^2`` against ``lam sum ||X - T||^2 / l^2`` with ``h``
    the mean edge length and ``l`` the bounding-box diagonal of the rest shape, i.e.
    ``c = lam (h / l)^2``. The paper's range ``lam in [0.2, 1]`` then means the same on every
    mesh: the fit follows the target's pose but keeps the rest shape's proportions. With the raw
    weight (``relative=False``, ``c = lam``) closeness dominates on fine meshes, because a
    change of proportions costs little strain per edge but moves vertices far: the fit copies
    the target's proportions (on the stocky character, 28% more volume than the database model
    at ``lam = 0.5``), and deformation transfer would then carry that change into every
    reference.

    Parameters
    ----------
    V_rest : (n, 3) float
    F : (m, 3) int
    lam : float
        Closeness weight lambda of Eq. 8; the paper picks it in [0.2, 1]; default 0.5.
    relative : bool
        Measure ``lam`` relative to the mesh as above (default) or use it as the raw weight.
    clamp, backend : see :class:`ARAPSystem`.

    Attributes
    ----------
    closeness : float
        The raw weight ``c`` used in the system.
    """

    def __init__(self, V_rest, F, lam=0.5, relative=True, clamp=ARAP_WEIGHT_CLAMP, backend="auto"):
        self.V_rest = np.asarray(V_rest, dtype=np.float64)
        self.lam = float(lam)
        self.closeness = self.lam * relative_closeness_scale(self.V_rest, F) if relative else self.lam
        self.system = ARAPSystem(self.V_rest, F, self.closeness, clamp=clamp, backend=backend)
        self.rest_edges = self.system.edge_vectors(self.V_rest)[None]
        self.operators = ReferenceOperators(self.system, self.V_rest)
        self.history = []

    def fit(self, V_target, iterations=10, tol=None, V_init=None):
        """Run the local/global iterations.

        Parameters
        ----------
        V_target : (n, 3)
        iterations : int
            Maximum number of local/global iterations.
        tol : float, optional
            Stop when the Eq. 1 displacement of an iteration falls below ``tol``.
        V_init : (n, 3), optional
            Starting positions for the first rotation estimate; default ``V_target``.

        Returns
        -------
        X : (n, 3) float64
            Also records the per-iteration displacements in ``self.history``.
        """
        T = np.asarray(V_target, dtype=np.float64)
        if T.shape != self.V_rest.shape:
            raise MorphlibError(f"target shape {T.shape} differs from rest shape {self.V_rest.shape}")
        X = T.copy() if V_init is None else np.asarray(V_init, dtype=np.float64).copy()
        self.history = []
        R = None  # transposed stacked rotations, warm start of the next local step
        for _ in range(int(iterations)):
            P = self.operators.covariance(X, 0)
            if R is None:
                R = np.ascontiguousarray(best_rotations_stacked(P).transpose(2, 1, 0))
            else:
                refine_rotations_stacked(P, R, out=R)
            b = self.operators.rotation_rhs_one(R, 0) + self.closeness * T
            X_new = self.system.solve(b)
            step = rms_displacement(X_new, X)
            X = X_new
            self.history.append(step)
            if tol is not None and step < tol:
                break
        return X


def relative_closeness_scale(V, F):
    """``(h / l)^2``: squared mean edge length over squared bounding-box diagonal of ``V (n, 3)``."""
    from morphlib.geometry import edges

    V = np.asarray(V, dtype=np.float64)
    E = edges(F)
    h = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean()
    diag = np.linalg.norm(V.max(0) - V.min(0))
    if not diag > 0:
        raise MorphlibError("ARAP fit: the rest shape has zero extent")
    return float((h / diag) ** 2)


def arap_fit(V_rest, F, V_target, lam=0.5, iterations=10, tol=None, V_init=None, relative=True):
    """One-call form of :class:`ARAPFit` (Eq. 8). Returns the deformed ``(n, 3)`` positions.

    ``lam`` is the closeness weight lambda of Eq. 8 (paper: [0.2, 1]; default 0.5), relative to
    the mesh unless ``relative=False`` (see :class:`ARAPFit`); large ``lam`` reproduces
    ``V_target``, ``V_target == V_rest`` returns ``V_rest``.
    """
    return ARAPFit(V_rest, F, lam=lam, relative=relative).fit(V_target, iterations=iterations, tol=tol,
                                                              V_init=V_init)

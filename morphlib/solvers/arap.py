"""The sparse ARAP system of Eq. 5 and Eq. 8: edges, cotangent weights, factorised ``2 L + c I``.

The ARAP energy of the paper (Eq. 5 and Eq. 8) for unknown positions ``X`` and rest shapes
``S_k`` is, with cotangent weights ``w_ij`` summed over every ordered pair ``(i, j in N_i)``,

    sum_i sum_{j in N_i} w_ij || (X_i - X_j) - R_k[i] (S_k[i] - S_k[j]) ||^2 + c sum_i ||X_i - A_i||^2

(``c = gamma`` with anchors ``A = S_k`` in Eq. 5, ``c = lambda`` with anchors ``A = N_S`` in Eq. 8).
Each undirected edge appears twice, once with the rotation of each endpoint. Setting the
gradient with respect to ``X_i`` to zero gives (dividing by 2)

    (2 L + c I) X = b(R) + c A,   b(R)_i = sum_{j in N_i} w_ij (R[i] + R[j]) (S[i] - S[j])

where ``L = diag(W 1) - W`` is the cotangent Laplacian. ``2 L + c I`` does not depend on the
rotations, so it is factorised once (:class:`morphlib.solvers.factorization.SparseCholesky`) and reused
for every iteration. Meshes are V (n, 3) float64 with faces F (m, 3) int64.

The rotations of the local step come from :mod:`morphlib.solvers.rotations`, the assembled per-reference
operators of the interpolation from :mod:`morphlib.geometry.operators`, the Eq. 8 fit from
:mod:`morphlib.solvers.fit`.
"""

import numpy as np
import scipy.sparse as sp

from morphlib.errors import MorphlibError
from morphlib.geometry.mesh import edge_difference_operator, edge_weights
from morphlib.solvers.factorization import SparseCholesky

#: default lower bound on cotangent weights inside the ARAP system (see :class:`ARAPSystem`)
ARAP_WEIGHT_CLAMP = 1e-3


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
        :class:`morphlib.solvers.factorization.SparseCholesky` backend.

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


def rms_displacement(X, Y):
    """Eq. 1 form ``sqrt(mean_i ||X_i - Y_i||^2)`` for ``(n, 3)`` arrays."""
    return float(np.sqrt(((np.asarray(X) - np.asarray(Y)) ** 2).sum(-1).mean()))

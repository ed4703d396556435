"""Assembled local-step operators of K rest shapes: covariances and rotation right-hand sides.

For a mesh with faces F (m, 3) int64 and rest shapes S (K, n, 3) float64 under one set of
cotangent weights (an :class:`morphlib.solvers.arap.ARAPSystem`), :class:`ReferenceOperators` builds, once,
the sparse matrices that turn positions X (n, 3) into the per-vertex covariances ``P_k[i]`` of
the local step (Sec. 3.4) and rotations into the right-hand side ``b_k(R)`` of Eq. 5-7. They are
the numpy path of the reference-guided interpolation (:mod:`morphlib.online.interpolate`) and of the
Eq. 8 fit (:mod:`morphlib.solvers.fit`); :mod:`morphlib.solvers.kernels.local_step` computes the same
quantities compiled.
"""

import numpy as np
import scipy.sparse as sp

from morphlib.errors import MorphlibError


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
    system : morphlib.solvers.arap.ARAPSystem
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

        This is the layout :func:`morphlib.solvers.rotations.refine_rotations_stacked` returns, so no copy
        is made.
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

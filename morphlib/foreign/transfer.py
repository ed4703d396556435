"""Deformation transfer and closest-model fitting for new input shapes (Sec. 3.5).

* :func:`closest_model` / :func:`fit_closest_model`: find the database model S_S closest to a
  remeshed input \\hat N_S (Eq. 1 after rigid alignment) and deform it as-rigidly-as-possible
  towards \\hat N_S (Eq. 8) to get \\hat S_S.
* :class:`DeformationTransfer` [Sumner & Popović 2004]: transfer the deformation
  \\hat S_S -> \\bar S_k of the database-side shape to the input side \\hat N_S, giving the
  reference models \\hat S_k for the actual inputs.

Per face f the source deformation is the unique affine map ``Q_f = Ṽ_f V_f^{-1}`` with
``V_f = [v2 - v1, v3 - v1, v4 - v1]`` and the auxiliary fourth vertex
``v4 = v1 + (v2 - v1) × (v3 - v1) / sqrt(|(v2 - v1) × (v3 - v1)|)`` [SP04]. The maps are fused
on the target by one of two least-squares problems (both factorised once):

``"poisson"`` (default, as the paper describes: maps applied per face, then "the Poisson equation
is used to fuse the triangles" [YZX*04]): vertex-only unknowns; minimise
``sum_f area_f || grad_f x - Q_f ||_F^2`` with the piecewise-linear gradient ``grad_f`` of the
target rest mesh, i.e. ``L x = G^T A q`` with the cotangent Laplacian ``L = G^T A G``.
(Only the in-plane part of ``Q_f`` is seen by ``grad_f``.)

``"sumner"``: Sumner & Popović's formulation with the target's fourth vertices as extra unknowns;
minimise ``sum_f || T_f(x) - Q_f ||_F^2`` with ``T_f = [x2-x1, x3-x1, x4-x1] W_f^{-1}``,
``W_f`` the target rest frame. (Degenerate or sliver target faces, height/edge < 1e-4, are left
out and their fourth vertex is tied weakly to their first so that the system stays definite.)

Both energies are invariant to translation. Convention: vertex 0 is pinned in the factorised
system, then the result is translated so that its centroid moves by the same offset as the
source centroid, ``mean(x) = mean(target_rest) + mean(deformed_source) - mean(source_rest)``.
"""

import numpy as np
import scipy.sparse as sp

from morphlib import defaults
from morphlib.errors import MorphlibError, TransferError
from morphlib.geometry.gradients import face_frames, gradient_operator
from morphlib.geometry.mesh import as_mesh_arrays, face_areas



def _as_mesh(V, what, n=None):
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise TransferError(f"{what} must be (n, 3), got shape {V.shape}")
    if n is not None and len(V) != n:
        raise TransferError(f"{what} has {len(V)} vertices, expected {n}")
    if not np.all(np.isfinite(V)):
        raise TransferError(f"{what} contains NaN or infinite values")
    return V


def _safe_inverse(M, return_mask=False):
    """Inverse of a stack of 3x3 matrices, pseudo-inverse where (nearly) singular.

    With ``return_mask`` also return the (m,) mask of the regular (truly inverted) matrices.
    """
    out = np.empty_like(M)
    scale = np.abs(M).max(axis=(-2, -1)) ** 3 + 1e-300
    ok = np.abs(np.linalg.det(M)) > 1e-6 * scale  # sliver faces (height/edge < 1e-4) too
    out[ok] = np.linalg.inv(M[ok])
    if np.any(~ok):
        out[~ok] = np.linalg.pinv(M[~ok])
    return (out, ok) if return_mask else out


def _gradient_operator(V, F):
    """Piecewise-linear gradient G (3m, n) and face areas (m,) of a triangle mesh.

    Degenerate faces (twice the area at most 1e-14 times the squared coordinate extent) get zero
    rows and zero area.
    """
    area = face_areas(V, F)
    ok = 2.0 * area > 1e-14 * max(np.abs(V).max(), 1e-300) ** 2
    return gradient_operator(V, F, degenerate=~ok), area * ok


def _graph_laplacian(F, n, only=None):
    """Uniform (combinatorial) Laplacian of the mesh edges, or of the edges touching the vertices
    flagged in ``only (n,) bool``: (n, n) sparse, PSD."""
    from morphlib.geometry.mesh import edges

    E = edges(F)
    if only is not None:
        E = E[only[E[:, 0]] | only[E[:, 1]]]
    W = sp.csr_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    W = W + W.T
    return sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W


class DeformationTransfer:
    """Transfer deformations of a source mesh onto a target mesh of the same connectivity.

    Parameters
    ----------
    source_rest : (n, 3)
        The database-side shape (\\hat S_S in Sec. 3.5).
    target_rest : (n, 3)
        The input-side shape with the same connectivity (\\hat N_S).
    F : (m, 3) int
    method : {"poisson", "sumner"}
        Vertex-only Poisson fuse [YZX*04] (default, the paper's description) or Sumner &
        Popović's system with the fourth vertices as unknowns. See the module docstring.
    backend : str
        Factorisation backend of :class:`morphlib.solvers.factorization.SparseCholesky`.

    Notes
    -----
    The normal matrix is factorised once in the constructor; :meth:`transfer` and
    :meth:`transfer_many` are back-substitutions.
    """

    def __init__(self, source_rest, target_rest, F, method="poisson", backend="auto"):
        from morphlib.solvers.factorization import SparseCholesky

        self.source_rest, self.F = as_mesh_arrays(_as_mesh(source_rest, "source rest shape"), F,
                                                  error=TransferError)
        n = len(self.source_rest)
        self.target_rest = _as_mesh(target_rest, "target rest shape", n)
        if method not in ("poisson", "sumner"):
            raise TransferError(f"unknown deformation transfer method {method!r} "
                                f"(use poisson or sumner)")
        self.method = method
        self.n, m = n, len(self.F)
        self._source_inv = _safe_inverse(face_frames(self.source_rest, self.F))

        if method == "poisson":
            G, area = _gradient_operator(self.target_rest, self.F)
            self._op_T = (G.T @ sp.diags(np.repeat(area, 3))).tocsr()  # G^T A
            A = (self._op_T @ G).tocsr()
            # Vertices whose faces are all degenerate (left out) would make A singular: tie
            # them to their neighbours with a uniform graph Laplacian on their edges only.
            scale = np.median(A.diagonal())
            weak = A.diagonal() < 1e-8 * scale
            if weak.any():
                A = (A + 1e-3 * scale * _graph_laplacian(self.F, n, only=weak)).tocsr()
            self._n_unknowns = n
        else:
            Winv, regular = _safe_inverse(face_frames(self.target_rest, self.F), True)
            Winv[~regular] = 0.0  # degenerate target faces are left out (as in "poisson")
            # T_f[c, d] = sum_k (x_{k+1} - x_1)[c] Winv[f, k, d], k = 0, 1 (v2, v3), 2 (v4)
            cols = np.concatenate([self.F, n + np.arange(m)[:, None]], axis=1)  # (m, 4)
            coef = np.concatenate([-Winv.sum(axis=1, keepdims=True), Winv], axis=1)  # (m,4,3)
            rows = np.broadcast_to(3 * np.arange(m)[:, None, None] + np.arange(3), (m, 4, 3))
            Op = sp.csr_matrix((coef.ravel(), (rows.ravel(),
                                               np.broadcast_to(cols[:, :, None],
                                                               (m, 4, 3)).ravel())),
                               shape=(3 * m, n + m))
            self._op_T = Op.T.tocsr()
            A = (self._op_T @ Op).tocsr()
            bad = np.nonzero(~regular)[0]
            if len(bad):
                # a degenerate target face leaves its fourth vertex free: tie it to v1
                w = 1.0 / max(np.abs(self.target_rest).max(), 1e-300) ** 2
                i, j = self.F[bad, 0], n + bad
                A = A + sp.csr_matrix((w * np.r_[np.ones(2 * len(bad)), -np.ones(2 * len(bad))],
                                       (np.r_[i, j, i, j], np.r_[i, j, j, i])), shape=A.shape)
            self._n_unknowns = n + m
        # translation is free: pin vertex 0 (removed from the system)
        self._free = np.arange(1, self._n_unknowns)
        self._op_T = self._op_T[self._free]
        A = A[self._free][:, self._free]
        try:
            self._solver = SparseCholesky(A, backend=backend)
        except (ValueError, RuntimeError, MorphlibError):
            # numerically singular (slivers of a remeshed input): a Tikhonov term 1e-9 times as
            # stiff as the median diagonal makes it definite and moves the result by ~1e-9.
            A = A + 1e-9 * np.median(A.diagonal()) * sp.eye(A.shape[0], format="csr")
            self._solver = SparseCholesky(A, backend=backend)
        self.factor_s = self._solver.factor_s

    def deformation_gradients(self, deformed_source):
        """Per-face affine maps ``Q_f = Ṽ_f V_f^{-1}`` of the source deformation.

        Parameters
        ----------
        deformed_source : (n, 3) or (K, n, 3)

        Returns
        -------
        (m, 3, 3) or (K, m, 3, 3)
        """
        return face_frames(deformed_source, self.F) @ self._source_inv

    def transfer_many(self, deformed_sources):
        """Transfer several deformations at once (one back-substitution for all).

        Parameters
        ----------
        deformed_sources : (K, n, 3)
            Deformed versions of ``source_rest`` (same connectivity).

        Returns
        -------
        (K, n, 3) float64
            The target rest shape deformed likewise.
        """
        D = np.asarray(deformed_sources, dtype=np.float64)
        if D.ndim != 3 or D.shape[1:] != (self.n, 3):
            raise TransferError(f"deformed sources must be (K, {self.n}, 3), got shape {D.shape}")
        if not np.all(np.isfinite(D)):
            raise TransferError("deformed sources contain NaN or infinite values")
        K, m = len(D), len(self.F)
        Q = self.deformation_gradients(D)  # (K, m, 3 coords, 3 dims)
        # right-hand side rows 3 f + d, columns (k, coordinate c): Q[k, f, c, d]
        q = Q.transpose(1, 3, 0, 2).reshape(3 * m, 3 * K)
        X = np.zeros((self._n_unknowns, 3 * K))
        X[self._free] = self._solver.solve(self._op_T @ q)
        X = X[: self.n].reshape(self.n, K, 3).transpose(1, 0, 2)
        shift = (self.target_rest.mean(0) + D.mean(axis=1) - self.source_rest.mean(0)
                 - X.mean(axis=1))
        return X + shift[:, None, :]

    def transfer(self, deformed_source):
        """Transfer one deformation: ``(n, 3)`` deformed source -> ``(n, 3)`` deformed target."""
        D = np.asarray(deformed_source, dtype=np.float64)
        if D.shape != (self.n, 3):
            raise TransferError(f"deformed source must be ({self.n}, 3), got shape {D.shape}")
        return self.transfer_many(D[None])[0]


def deformation_transfer(source_rest, target_rest, F, deformed_sources, method="poisson"):
    """One-call form of :class:`DeformationTransfer` for ``(n, 3)`` or ``(K, n, 3)`` input."""
    dt = DeformationTransfer(source_rest, target_rest, F, method=method)
    D = np.asarray(deformed_sources, dtype=np.float64)
    return dt.transfer(D) if D.ndim == 2 else dt.transfer_many(D)


def closest_model(shape, database, return_distances=False):
    """Index of the database model closest to ``shape`` (Eq. 1 after rigid alignment).

    Parameters
    ----------
    shape : (n, 3)
        E.g. a remeshed input \\hat N_S (database connectivity).
    database : (N, n, 3)
    return_distances : bool
        Also return the Eq. 1 distances ``dbar`` (N,) of every model.

    Returns
    -------
    index : int
    distances : (N,) float64, only with ``return_distances``
    """
    from morphlib.geometry.align import align_to

    shape = _as_mesh(shape, "shape")
    database = np.asarray(database, dtype=np.float64)
    if database.ndim != 3 or database.shape[1:] != shape.shape or len(database) == 0:
        raise TransferError(f"database must be (N, {len(shape)}, 3), got shape {database.shape}")
    aligned = align_to(database, shape)
    dbar = np.sqrt(((aligned - shape) ** 2).sum(-1).mean(-1))
    index = int(np.argmin(dbar))
    return (index, dbar) if return_distances else index


def fit_closest_model(remeshed, database, F, lam=defaults.FIT_LAMBDA, iterations=defaults.FIT_ITERATIONS):
    """Closest database model S_S, deformed by Eq. 8 towards the remeshed input: \\hat S_S.

    Parameters
    ----------
    remeshed : (n, 3)
        \\hat N_S: the input with the database connectivity (:func:`morphlib.foreign.remesh.
        remesh_to_template`).
    database : (N, n, 3)
    F : (m, 3) int
    lam : float
        Eq. 8 closeness weight lambda (paper: [0.2, 1]; default 0.5). Large values return the
        remeshed geometry, small values keep the database model's local shape.
    iterations : int
        ARAP local/global iterations.

    Returns
    -------
    index : int
        Index of S_S in ``database``.
    fitted : (n, 3) float64
        \\hat S_S, in the frame of ``remeshed`` (S_S is first moved rigidly onto it).
    """
    from morphlib.geometry.align import rigid_align
    from morphlib.solvers.fit import arap_fit

    index = closest_model(remeshed, database)
    remeshed = np.asarray(remeshed, dtype=np.float64)
    rest = rigid_align(np.asarray(database[index], dtype=np.float64), remeshed)
    return index, arap_fit(rest, F, remeshed, lam=lam, iterations=iterations)

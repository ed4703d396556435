"""Sparse factorisation: factorise a symmetric positive-definite matrix once, solve many times.

The ARAP systems of the paper (Eq. 5-7 and Eq. 8) all have the matrix ``2 L + c I`` (``L`` the
(n, n) cotangent Laplacian of a mesh with vertices V (n, 3) float64 and faces F (m, 3) int64),
which depends on neither the rotations nor the frame; :class:`SparseCholesky` factorises it
once with the fastest installed backend (cholespy, qdldl or scipy's SuperLU) and then solves
right-hand sides ``B (n,)`` or ``(n, k)`` float64. The closest-point surface fit of Sec. 3.5
(:mod:`morphlib.foreign.surface_fit`) solves a new matrix every iteration, always inside one
sparsity pattern: :class:`PatternLDL` orders and analyses that pattern once and refactorises
numerically.
"""

import time

import numpy as np
import scipy.sparse as sp

from morphlib.errors import MorphlibError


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


def _csc_keys(U):
    """Column-major linear index ``col * rows + row`` of every stored entry of a csc matrix with
    sorted indices: (nnz,) int64, increasing."""
    cols = np.repeat(np.arange(U.shape[1], dtype=np.int64), np.diff(U.indptr))
    return cols * U.shape[0] + U.indices


class PatternLDL:
    """LDL^T (qdldl, AMD ordering) of symmetric matrices that all lie in one sparsity pattern.

    The fill-reducing ordering and the symbolic factorisation are computed once, on the pattern;
    each matrix given to :meth:`solve` costs a numeric refactorisation only (``qdldl.Solver.update``).
    The result is the direct solve of that matrix: only the ordering differs from a factorisation
    of the matrix alone.

    Parameters
    ----------
    pattern : (k, k) scipy.sparse matrix
        Symmetric; its stored entries (values ignored) must include every nonzero of the matrices
        solved.

    Attributes
    ----------
    factorisations : int
        Matrices factorised so far.
    """

    def __init__(self, pattern):
        U = sp.triu(sp.csc_matrix(pattern, dtype=np.float64), format="csc")
        U.sum_duplicates()
        U.sort_indices()
        self.shape = U.shape
        self._indptr, self._indices = U.indptr, U.indices
        self._keys = _csc_keys(U)
        self._solver = None
        self.factorisations = 0

    def factorise(self, A):
        """Factorise ``A (k, k)`` (symmetric, its nonzeros in the pattern; only its upper triangle
        is read)."""
        U = sp.triu(sp.csc_matrix(A, dtype=np.float64), format="csc")
        U.sum_duplicates()
        U.eliminate_zeros()  # stored zeros are no nonzeros
        U.sort_indices()
        if U.shape != self.shape:
            raise MorphlibError(f"matrix is {U.shape}, the factorisation's pattern {self.shape}")
        keys = _csc_keys(U)
        pos = np.searchsorted(self._keys, keys)
        if len(keys) and (pos[-1] >= len(self._keys) or not np.array_equal(self._keys[pos], keys)):
            raise MorphlibError("matrix has nonzeros outside the factorisation's pattern")
        data = np.zeros(len(self._keys))
        data[pos] = U.data
        M = sp.csc_matrix((data, self._indices, self._indptr), shape=self.shape)
        if self._solver is None:
            import qdldl

            self._solver = qdldl.Solver(M)
        else:
            self._solver.update(M)
        self.factorisations += 1

    def solve(self, A, B):
        """Solution of ``A X = B``, ``B (k,)`` or ``(k, c)``: :meth:`factorise` ``A``, then solve."""
        self.factorise(A)
        B = np.ascontiguousarray(B, dtype=np.float64)
        if B.ndim == 1:
            return self._solver.solve(B)
        return np.stack([self._solver.solve(np.ascontiguousarray(B[:, c])) for c in range(B.shape[1])], axis=1)

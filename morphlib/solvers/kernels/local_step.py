"""Compiled kernels of the ARAP local step: one-ring covariances, warm-started rotations,
rotation right-hand sides, the rigidity residual.

These do exactly what :class:`morphlib.geometry.operators.ReferenceOperators` and
:func:`morphlib.solvers.rotations.refine_rotations_stacked` do with sparse products and vectorised numpy,
in one pass over the one-rings and without temporaries; they read and write the same stacked
layouts, so the two paths are interchangeable (the tests check they agree to round-off).

Layouts (``n`` vertices, one-rings and ``wE`` as in :mod:`morphlib.solvers.kernels`):

* covariances ``P (3, n, 3)``: ``P[a, i, b] = P[i][a, b]``,
  ``P[i] = sum_j w_ij (S[i] - S[j]) (X[i] - X[j])^T``;
* rotations ``T (3, n, 3)``: transposed, ``T[c, i, a] = R[i][a, c]``.

The arithmetic of one Newton step on SO(3) (:func:`newton_system`, :func:`cayley_step`) is plain
Python on nine-entry sequences, shared by the compiled :func:`refine_rotations` (on scalars) and
:func:`morphlib.solvers.rotations._newton_chunk` (on arrays), so both run the same floating-point
operations. It lives in this file because numba's on-disk cache of a kernel is invalidated only
by edits to the kernel's own source file.
"""

from morphlib.solvers.kernels import compiled_on_first_use, numba_decorators


def mul3(x, y):
    """Product ``X Y`` of two 3x3 matrices given as row-major nine-entry sequences."""
    return (x[0] * y[0] + x[1] * y[3] + x[2] * y[6],
            x[0] * y[1] + x[1] * y[4] + x[2] * y[7],
            x[0] * y[2] + x[1] * y[5] + x[2] * y[8],
            x[3] * y[0] + x[4] * y[3] + x[5] * y[6],
            x[3] * y[1] + x[4] * y[4] + x[5] * y[7],
            x[3] * y[2] + x[4] * y[5] + x[5] * y[8],
            x[6] * y[0] + x[7] * y[3] + x[8] * y[6],
            x[6] * y[1] + x[7] * y[4] + x[8] * y[7],
            x[6] * y[2] + x[7] * y[5] + x[8] * y[8])


def newton_system(a):
    """Gradient and Hessian of one Newton step for ``max_R tr(R P)`` on SO(3).

    With ``A = R P`` and ``f(w) = tr(exp([w]x) A) = tr A + g . w - 1/2 w^T H w + O(|w|^3)``:
    ``g = (A_12 - A_21, A_20 - A_02, A_01 - A_10)`` and ``H = tr(A) I - sym(A)``.

    Parameters
    ----------
    a : nine-entry sequence
        ``A`` row-major, ``a[3 r + c] = A[r, c]``: floats, or ``(9, m)`` float64 for ``m``
        matrices at once.

    Returns
    -------
    g : (g0, g1, g2)
    h00 : ``H[0, 0]``
    c : (c00, c01, c02, c11, c12, c22)
        Cofactors of the symmetric ``H``; ``c22 = H00 H11 - H01^2`` is its leading 2x2 minor.
    det : ``det H``
        ``H`` is positive definite iff ``h00 > 0``, ``c22 > 0`` and ``det > 0`` (Sylvester).
    """
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = a
    g0, g1, g2 = a12 - a21, a20 - a02, a01 - a10
    tr = a00 + a11 + a22
    h00, h11, h22 = tr - a00, tr - a11, tr - a22
    h01 = -0.5 * (a01 + a10)
    h02 = -0.5 * (a02 + a20)
    h12 = -0.5 * (a12 + a21)
    c00, c01, c02 = h11 * h22 - h12 * h12, h02 * h12 - h01 * h22, h01 * h12 - h02 * h11
    c11, c12, c22 = h00 * h22 - h02 * h02, h01 * h02 - h00 * h12, h00 * h11 - h01 * h01
    det = h00 * c00 + h01 * c01 + h02 * c02
    return (g0, g1, g2), h00, (c00, c01, c02, c11, c12, c22), det


def cayley_step(g, c, det):
    """The Newton step ``w = H^{-1} g`` as the Cayley rotation of ``v = w / 2``.

    ``Q = I + 2 ([v]x + [v]x^2) / (1 + |v|^2)`` agrees with ``exp([w]x)`` to second order (so
    convergence stays quadratic) and is exactly orthogonal.

    Parameters
    ----------
    g, c, det
        What :func:`newton_system` returns (floats or ``(m,)`` arrays).

    Returns
    -------
    q : nine-entry tuple
        ``Q`` row-major.
    n2 : ``|v|^2``
    """
    g0, g1, g2 = g
    c00, c01, c02, c11, c12, c22 = c
    inv = 0.5 / det
    v0 = (c00 * g0 + c01 * g1 + c02 * g2) * inv
    v1 = (c01 * g0 + c11 * g1 + c12 * g2) * inv
    v2 = (c02 * g0 + c12 * g1 + c22 * g2) * inv
    n2 = v0 * v0 + v1 * v1 + v2 * v2
    s = 2.0 / (1.0 + n2)
    sv0, sv1, sv2 = s * v0, s * v1, s * v2
    q = (1.0 - sv1 * v1 - sv2 * v2, sv0 * v1 - sv2, sv0 * v2 + sv1,
         sv0 * v1 + sv2, 1.0 - sv0 * v0 - sv2 * v2, sv1 * v2 - sv0,
         sv0 * v2 - sv1, sv1 * v2 + sv0, 1.0 - sv0 * v0 - sv1 * v1)
    return q, n2


#: the compiled kernels of this module, built by :func:`_compile_local_step` on the first use of
#: one of them: importing the module does not import numba
COMPILED = ("covariances", "refine_rotations", "add_rotation_rhs", "arap_residual")


__getattr__ = compiled_on_first_use(globals(), COMPILED, lambda: _compile_local_step())


# The kernels are defined inside functions, but as module globals (the ``global`` statements), so
# that they call each other and the inlined helpers as globals: numba caches a kernel on disk
# only when it is no closure.
def _import_numba():
    global _jit, _inline
    _jit, _inline = numba_decorators()


def _compile_local_step():
    global _mul3, _newton_system, _cayley_step, covariances, refine_rotations, add_rotation_rhs, arap_residual
    _import_numba()
    _mul3, _newton_system, _cayley_step = (_inline(mul3), _inline(newton_system),
                                           _inline(cayley_step))

    @_jit
    def covariances(indptr, indices, wE, X, P):  # pragma: no cover - compiled
        """Fill ``P (3, n, 3)`` with the covariances of ``X (n, 3)`` (see the module layouts)."""
        n = X.shape[0]
        for i in range(n):
            p00 = p01 = p02 = p10 = p11 = p12 = p20 = p21 = p22 = 0.0
            xi0, xi1, xi2 = X[i, 0], X[i, 1], X[i, 2]
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                d0, d1, d2 = xi0 - X[j, 0], xi1 - X[j, 1], xi2 - X[j, 2]
                e0, e1, e2 = wE[p, 0], wE[p, 1], wE[p, 2]
                p00 += e0 * d0
                p01 += e0 * d1
                p02 += e0 * d2
                p10 += e1 * d0
                p11 += e1 * d1
                p12 += e1 * d2
                p20 += e2 * d0
                p21 += e2 * d1
                p22 += e2 * d2
            P[0, i, 0], P[0, i, 1], P[0, i, 2] = p00, p01, p02
            P[1, i, 0], P[1, i, 1], P[1, i, 2] = p10, p11, p12
            P[2, i, 0], P[2, i, 1], P[2, i, 2] = p20, p21, p22

    @_jit
    def refine_rotations(P, T, tol, max_iter, ok):  # pragma: no cover - compiled
        """Newton iterations on SO(3) for ``max_R tr(R P[i])``, warm-started from ``T`` (in place).

        The same step as :func:`morphlib.solvers.rotations._newton_chunk` (:func:`newton_system`, then
        :func:`cayley_step`, then ``R <- Q R``). ``ok[i]`` is set when the step fell to ``tol``
        at a point with positive-definite ``H`` (the global maximum); the caller recomputes the
        others by SVD.
        """
        n = P.shape[1]
        half_tol2 = 0.25 * tol * tol
        for i in range(n):
            # row-major R[a, c] = T[c, i, a] and P[i][a, b] = P[a, i, b]
            r = (T[0, i, 0], T[1, i, 0], T[2, i, 0],
                 T[0, i, 1], T[1, i, 1], T[2, i, 1],
                 T[0, i, 2], T[1, i, 2], T[2, i, 2])
            q = (P[0, i, 0], P[0, i, 1], P[0, i, 2],
                 P[1, i, 0], P[1, i, 1], P[1, i, 2],
                 P[2, i, 0], P[2, i, 1], P[2, i, 2])
            converged = False
            pd = False
            for _ in range(max_iter):
                g, h00, c, det = _newton_system(_mul3(r, q))
                pd = h00 > 0.0 and c[5] > 0.0 and det > 0.0
                if not pd:
                    break
                m, n2 = _cayley_step(g, c, det)
                r = _mul3(m, r)  # R <- Q R
                if n2 <= half_tol2:
                    converged = True
                    break
            ok[i] = converged and pd
            T[0, i, 0], T[1, i, 0], T[2, i, 0] = r[0], r[1], r[2]
            T[0, i, 1], T[1, i, 1], T[2, i, 1] = r[3], r[4], r[5]
            T[0, i, 2], T[1, i, 2], T[2, i, 2] = r[6], r[7], r[8]

    @_jit
    def add_rotation_rhs(indptr, indices, wE, T, omega, b):  # pragma: no cover - compiled
        """``b[i] += omega * sum_j (R[i] + R[j]) wE_ij`` for rotations ``T (3, n, 3)``."""
        n = b.shape[0]
        for i in range(n):
            s0 = s1 = s2 = 0.0
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                e0, e1, e2 = wE[p, 0], wE[p, 1], wE[p, 2]
                # (R[i] + R[j])[a, c] = T[c, i, a] + T[c, j, a]
                s0 += ((T[0, i, 0] + T[0, j, 0]) * e0 + (T[1, i, 0] + T[1, j, 0]) * e1
                       + (T[2, i, 0] + T[2, j, 0]) * e2)
                s1 += ((T[0, i, 1] + T[0, j, 1]) * e0 + (T[1, i, 1] + T[1, j, 1]) * e1
                       + (T[2, i, 1] + T[2, j, 1]) * e2)
                s2 += ((T[0, i, 2] + T[0, j, 2]) * e0 + (T[1, i, 2] + T[1, j, 2]) * e1
                       + (T[2, i, 2] + T[2, j, 2]) * e2)
            b[i, 0] += omega * s0
            b[i, 1] += omega * s1
            b[i, 2] += omega * s2

    @_jit
    def arap_residual(indptr, indices, weights, S, X, R):  # pragma: no cover - compiled
        """``sum_i sum_j w_ij |(X[i] - X[j]) - R[i] (S[i] - S[j])|^2`` over the directed one-rings,
        for rest and deformed shapes ``S``, ``X (n, 3)`` and stacked (not transposed) rotations
        ``R (3, n, 3)``, ``R[a, i, b] = R_i[a, b]``. Returns float."""
        total = 0.0
        for i in range(X.shape[0]):
            r00, r01, r02 = R[0, i, 0], R[0, i, 1], R[0, i, 2]
            r10, r11, r12 = R[1, i, 0], R[1, i, 1], R[1, i, 2]
            r20, r21, r22 = R[2, i, 0], R[2, i, 1], R[2, i, 2]
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                e0, e1, e2 = S[i, 0] - S[j, 0], S[i, 1] - S[j, 1], S[i, 2] - S[j, 2]
                q0 = X[i, 0] - X[j, 0] - (r00 * e0 + r01 * e1 + r02 * e2)
                q1 = X[i, 1] - X[j, 1] - (r10 * e0 + r11 * e1 + r12 * e2)
                q2 = X[i, 2] - X[j, 2] - (r20 * e0 + r21 * e1 + r22 * e2)
                total += weights[p] * (q0 * q0 + q1 * q1 + q2 * q2)
        return total

"""Compiled kernels of space-time ARAP: covariances of consecutive frames, traces, L-BFGS, the gradient.

Layouts (the solver of :mod:`morphlib.evaluation.baselines.spacetime`): a stack of ``K`` frames is
vertex-major, ``X (n, 3 K)`` with ``X[i, 3 k + a]`` coordinate ``a`` of vertex ``i`` in frame ``k``, so
that a neighbour's row of every frame is contiguous; the rotations of the ``K - 1`` consecutive pairs
are stacked and transposed as for :func:`morphlib.solvers.kernels.local_step.refine_rotations`,
``T (3, (K-1) n, 3)`` with ``T[c, k n + i, a] = R_{k,i}[a, c]``, and so are the covariances,
``P (3, (K-1) n, 3)`` with ``P[a, k n + i, b] = P_{k,i}[a, b]``; ``R9 (n, 9 (K-1))`` holds the rotations
vertex-major, ``R9[i, 9 k + 3 a + c] = R_{k,i}[a, c]``. ``indptr``, ``indices``, ``weights`` are the directed
one-rings of :func:`morphlib.solvers.kernels.one_ring_csr`.
"""

import numpy as np

from morphlib.solvers.kernels import compiled_on_first_use, numba_decorators


#: the compiled kernels of this module, built by :func:`_compile_spacetime` on the first use of
#: one of them: importing the module does not import numba
COMPILED = ("spacetime_covariances", "spacetime_traces", "time_mix", "lbfgs_first_loop", "lbfgs_second_loop",
            "spacetime_vertex_rotations", "spacetime_gradient")


__getattr__ = compiled_on_first_use(globals(), COMPILED, lambda: _compile_spacetime())


# The kernels are defined inside functions, but as module globals (the ``global`` statements), so
# that they call each other and the inlined helpers as globals: numba caches a kernel on disk
# only when it is no closure.
def _import_numba():
    global _jit, _inline
    _jit, _inline = numba_decorators()


def _compile_spacetime():
    global spacetime_covariances, spacetime_traces, time_mix, lbfgs_first_loop, lbfgs_second_loop
    global spacetime_vertex_rotations, spacetime_gradient
    _import_numba()

    @_jit
    def spacetime_covariances(indptr, indices, weights, X, P, norms, motion):  # pragma: no cover
        """Covariances of consecutive frames, and the sums of Eq. ST that need no rotation.

        ``P_{k,i} = sum_j w_ij (X_{k,i} - X_{k,j}) (X_{k+1,i} - X_{k+1,j})^T`` into ``P``;
        ``norms[k] = sum_i sum_j w_ij |X_{k,i} - X_{k,j}|^2`` (every directed edge) and
        ``motion[k] = sum_i |X_{k+1,i} - X_{k,i}|^2``.
        """
        n, K = X.shape[0], X.shape[1] // 3
        d = np.empty(3 * K)
        acc = np.empty(9 * (K - 1))
        norms[:] = 0.0
        motion[:] = 0.0
        for i in range(n):
            acc[:] = 0.0
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                w = weights[p]
                for q in range(3 * K):
                    d[q] = X[i, q] - X[j, q]
                for k in range(K):
                    d0, d1, d2 = d[3 * k], d[3 * k + 1], d[3 * k + 2]
                    norms[k] += w * (d0 * d0 + d1 * d1 + d2 * d2)
                    if k + 1 < K:
                        d0, d1, d2 = w * d0, w * d1, w * d2
                        e0, e1, e2 = d[3 * k + 3], d[3 * k + 4], d[3 * k + 5]
                        o = 9 * k
                        acc[o] += d0 * e0
                        acc[o + 1] += d0 * e1
                        acc[o + 2] += d0 * e2
                        acc[o + 3] += d1 * e0
                        acc[o + 4] += d1 * e1
                        acc[o + 5] += d1 * e2
                        acc[o + 6] += d2 * e0
                        acc[o + 7] += d2 * e1
                        acc[o + 8] += d2 * e2
            for k in range(K - 1):
                q, o = k * n + i, 9 * k
                for a in range(3):
                    b = o + 3 * a
                    P[a, q, 0], P[a, q, 1], P[a, q, 2] = acc[b], acc[b + 1], acc[b + 2]
                    e = X[i, 3 * k + 3 + a] - X[i, 3 * k + a]
                    motion[k] += e * e

    @_jit
    def spacetime_traces(P, T, n, traces):  # pragma: no cover - compiled
        """``traces[k] = sum_i tr(R_{k,i} P_{k,i})`` for the stacked ``P`` and ``T``."""
        for k in range(len(traces)):
            total = 0.0
            for i in range(k * n, (k + 1) * n):
                for c in range(3):
                    total += T[c, i, 0] * P[c, i, 0] + T[c, i, 1] * P[c, i, 1] + T[c, i, 2] * P[c, i, 2]
            traces[k] = total

    @_jit
    def time_mix(M, r, out):  # pragma: no cover - compiled
        """``out[i, m, a] = sum_l M[m, l] r[i, l, a]`` for ``r, out (n, k, 3)``, ``M (k, k)``."""
        n, k = r.shape[0], r.shape[1]
        for i in range(n):
            for m in range(k):
                s0 = s1 = s2 = 0.0
                for l in range(k):
                    f = M[m, l]
                    s0 += f * r[i, l, 0]
                    s1 += f * r[i, l, 1]
                    s2 += f * r[i, l, 2]
                out[i, m, 0], out[i, m, 1], out[i, m, 2] = s0, s1, s2

    @_jit
    def lbfgs_first_loop(S, Y, rho, order, q, alphas):  # pragma: no cover - compiled
        """First loop of the L-BFGS two-loop recursion, in place on ``q (N,)``.

        ``S, Y (m, N)`` hold the steps and gradient changes, ``order`` their rows from the
        newest to the oldest; ``alphas[t] = rho_k s_k . q`` of row ``k = order[t]`` (with ``q``
        as updated by the newer rows), then ``q -= alphas[t] y_k``. Each update is fused with
        the next row's dot product (one pass over ``q`` per row).
        """
        h, N = len(order), len(q)
        if h == 0:
            return
        k = order[0]
        a = 0.0
        for p in range(N):
            a += S[k, p] * q[p]
        a *= rho[k]
        for t in range(h):
            k = order[t]
            alphas[t] = a
            if t + 1 < h:
                k2 = order[t + 1]
                acc = 0.0
                for p in range(N):
                    q[p] -= a * Y[k, p]
                    acc += S[k2, p] * q[p]
                a = rho[k2] * acc
            else:
                for p in range(N):
                    q[p] -= a * Y[k, p]

    @_jit
    def lbfgs_second_loop(S, Y, rho, order, alphas, d):  # pragma: no cover - compiled
        """Second loop of the two-loop recursion, in place on ``d (N,)`` (preconditioned ``q``):
        from the oldest row to the newest, ``d += (alphas[t] - rho_k y_k . d) s_k``."""
        h, N = len(order), len(d)
        if h == 0:
            return
        k = order[h - 1]
        b = 0.0
        for p in range(N):
            b += Y[k, p] * d[p]
        b *= rho[k]
        for t in range(h - 1, -1, -1):
            k = order[t]
            f = alphas[t] - b
            if t > 0:
                k2 = order[t - 1]
                acc = 0.0
                for p in range(N):
                    d[p] += f * S[k, p]
                    acc += Y[k2, p] * d[p]
                b = rho[k2] * acc
            else:
                for p in range(N):
                    d[p] += f * S[k, p]

    @_jit
    def spacetime_vertex_rotations(T, R9):  # pragma: no cover - compiled
        """``R9`` from the stacked transposed rotations ``T``."""
        n = R9.shape[0]
        K1 = R9.shape[1] // 9
        for i in range(n):
            for k in range(K1):
                for a in range(3):
                    for c in range(3):
                        R9[i, 9 * k + 3 * a + c] = T[c, k * n + i, a]

    @_jit
    def spacetime_gradient(indptr, indices, weights, X, R9, c, mu, out):  # pragma: no cover
        """Interior rows of ``Q X`` (half the gradient of Eq. ST) for fixed rotations, one pass.

        With ``d^k_ij = X_{k,i} - X_{k,j}``, interior frame ``m`` at vertex ``i`` gets

            c_{m-1} [sum_j w_ij (2 d^m_ij - (R_{m-1,i} + R_{m-1,j}) d^{m-1}_ij) + mu (X_{m,i} - X_{m-1,i})]
            + c_m [sum_j w_ij (2 d^m_ij - (R_{m,i} + R_{m,j})^T d^{m+1}_ij) + mu (X_{m,i} - X_{m+1,i})]

        into ``out (n, 3 (K-2))``, for ``X (n, 3 K)`` and ``R9 (n, 9 (K-1))``.
        """
        n, K = X.shape[0], X.shape[1] // 3
        sd = np.empty(3 * K)  # sum_j w d^k
        d = np.empty(3 * K)
        rb = np.empty(3 * K)  # rb[3 m + a]: sum_j w (R_{m-1,j} d^{m-1})[a]
        ra = np.empty(3 * K)  # ra[3 m + a]: sum_j w (R_{m,j}^T d^{m+1})[a]
        for i in range(n):
            sd[:] = 0.0
            rb[:] = 0.0
            ra[:] = 0.0
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                w = weights[p]
                for q in range(3 * K):
                    d[q] = w * (X[i, q] - X[j, q])
                    sd[q] += d[q]
                for m in range(1, K - 1):
                    o, u = 9 * (m - 1), 3 * (m - 1)
                    b0, b1, b2 = d[u], d[u + 1], d[u + 2]
                    rb[3 * m] += R9[j, o] * b0 + R9[j, o + 1] * b1 + R9[j, o + 2] * b2
                    rb[3 * m + 1] += R9[j, o + 3] * b0 + R9[j, o + 4] * b1 + R9[j, o + 5] * b2
                    rb[3 * m + 2] += R9[j, o + 6] * b0 + R9[j, o + 7] * b1 + R9[j, o + 8] * b2
                    o, u = 9 * m, 3 * (m + 1)
                    a0, a1, a2 = d[u], d[u + 1], d[u + 2]
                    ra[3 * m] += R9[j, o] * a0 + R9[j, o + 3] * a1 + R9[j, o + 6] * a2
                    ra[3 * m + 1] += R9[j, o + 1] * a0 + R9[j, o + 4] * a1 + R9[j, o + 7] * a2
                    ra[3 * m + 2] += R9[j, o + 2] * a0 + R9[j, o + 5] * a1 + R9[j, o + 8] * a2
            for m in range(1, K - 1):
                cl, cr = c[m - 1], c[m]
                ol, orr = 9 * (m - 1), 9 * m
                for a in range(3):
                    u, v = ol + 3 * a, orr + a
                    left = rb[3 * m + a] + (R9[i, u] * sd[3 * m - 3] + R9[i, u + 1] * sd[3 * m - 2]
                                            + R9[i, u + 2] * sd[3 * m - 1])
                    right = ra[3 * m + a] + (R9[i, v] * sd[3 * m + 3] + R9[i, v + 3] * sd[3 * m + 4]
                                             + R9[i, v + 6] * sd[3 * m + 5])
                    xm = X[i, 3 * m + a]
                    out[i, 3 * (m - 1) + a] = ((cl + cr) * 2.0 * sd[3 * m + a] - cl * left - cr * right
                                               + mu * (cl * (xm - X[i, 3 * m - 3 + a])
                                                       + cr * (xm - X[i, 3 * m + 3 + a])))

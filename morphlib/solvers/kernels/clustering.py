"""Compiled message passing of Affinity Propagation (the exemplars of the shape spaces)."""

import numpy as np

from morphlib.solvers.kernels import compiled_on_first_use, numba_decorators


#: the compiled kernels of this module, built by :func:`_compile_clustering` on the first use of
#: one of them: importing the module does not import numba
COMPILED = ("affinity_propagation_messages",)


__getattr__ = compiled_on_first_use(globals(), COMPILED, lambda: _compile_clustering())


# The kernels are defined inside functions, but as module globals (the ``global`` statements), so
# that they call each other and the inlined helpers as globals: numba caches a kernel on disk
# only when it is no closure.
def _import_numba():
    global _jit, _inline
    _jit, _inline = numba_decorators()


def _compile_clustering():
    global affinity_propagation_messages
    _import_numba()

    @_jit
    def affinity_propagation_messages(S, damping, max_iter, convergence_iter, E):  # pragma: no cover
        """Affinity Propagation's message passing [FD07] with the floating-point operations, in
        the order, of scikit-learn's ``_affinity_propagation``, in two passes over the matrices
        per iteration instead of a dozen.

        Parameters
        ----------
        S : (N, N) float64
            Similarities with the preferences on the diagonal (and scikit-learn's tie-breaking
            noise added).
        damping : float
        max_iter, convergence_iter : int
        E : (N,) bool
            Out: the exemplar decisions ``A_ii + R_ii > 0`` of the last iteration.

        Returns
        -------
        it : int
            The last iteration (0-based).
        converged : bool
            The decisions stayed unchanged for ``convergence_iter`` iterations.
        """
        N = S.shape[0]
        A = np.zeros((N, N))
        R = np.zeros((N, N))
        column = np.zeros(N)
        history = np.zeros((N, convergence_iter), dtype=np.bool_)
        keep = 1.0 - damping
        for it in range(max_iter):
            column[:] = 0.0
            for i in range(N):
                # responsibilities: the largest and second largest A_ik + S_ik over k
                first, second, top = -np.inf, -np.inf, 0
                for k in range(N):
                    v = A[i, k] + S[i, k]
                    if v > first:
                        first, second, top = v, first, k
                    elif v > second:
                        second = v
                for k in range(N):
                    new = S[i, k] - (second if k == top else first)
                    r = R[i, k] * damping + new * keep
                    R[i, k] = r
                    column[k] += r if k == i else max(r, 0.0)
            for i in range(N):
                # availabilities from the column sums of max(R, 0) (R_kk itself on the diagonal)
                for k in range(N):
                    r = R[i, k]
                    t = (r if k == i else max(r, 0.0)) - column[k]
                    if k != i and t < 0.0:
                        t = 0.0
                    A[i, k] = A[i, k] * damping - t * keep
            n_exemplars = 0
            for i in range(N):
                E[i] = A[i, i] + R[i, i] > 0.0
                history[i, it % convergence_iter] = E[i]
                n_exemplars += E[i]
            if it >= convergence_iter:
                stable = 0
                for i in range(N):
                    count = 0
                    for c in range(convergence_iter):
                        count += history[i, c]
                    if count == convergence_iter or count == 0:
                        stable += 1
                if stable == N and n_exemplars > 0:
                    return it, True
        return max_iter - 1, False

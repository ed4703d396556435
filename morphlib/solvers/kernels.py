"""Compiled (numba) kernels of the ARAP local step: one-ring covariances, warm-started rotations,
rotation right-hand sides.

These do exactly what :class:`morphlib.geometry.operators.ReferenceOperators` and
:func:`morphlib.solvers.rotations.refine_rotations_stacked` do with sparse products and vectorised numpy,
in one pass over the one-rings and without temporaries; they read and write the same stacked
layouts, so the two paths are interchangeable (the tests check they agree to round-off).
numba is optional: :data:`AVAILABLE` is False when it is not installed, and callers fall back
to the numpy path. numba is imported, and the kernels compiled (or loaded from the on-disk cache,
``cache=True``), on first use of a kernel.

Layouts (``n`` vertices, one-ring in CSR form ``indptr (n+1,)``, ``indices (nnz,)``):

* ``wE (nnz, 3)``: ``w_ij (S[i] - S[j])`` for the directed edge ``p`` from ``i`` to
  ``j = indices[p]`` of one rest shape ``S``;
* covariances ``P (3, n, 3)``: ``P[a, i, b] = P[i][a, b]``,
  ``P[i] = sum_j w_ij (S[i] - S[j]) (X[i] - X[j])^T``;
* rotations ``T (3, n, 3)``: transposed, ``T[c, i, a] = R[i][a, c]``.

The arithmetic of one Newton step on SO(3) (:func:`newton_system`, :func:`cayley_step`) is plain
Python on nine-entry sequences, shared by the compiled :func:`refine_rotations` (on scalars) and
:func:`morphlib.solvers.rotations._newton_chunk` (on arrays), so both run the same floating-point
operations. It lives in this file because numba's on-disk cache of a kernel is invalidated only
by edits to the kernel's own source file.
"""

import importlib.util

import numpy as np

#: True when the compiled kernels can be used
AVAILABLE = importlib.util.find_spec("numba") is not None


def one_ring_csr(E, w, n):
    """Directed one-ring structure of an undirected weighted edge list.

    Parameters
    ----------
    E : (e, 2) int
        Unique undirected edges.
    w : (e,) float
        Their weights.
    n : int
        Number of vertices.

    Returns
    -------
    indptr : (n + 1,) int64
    indices : (2 e,) int64
        Neighbour ``j`` of each directed edge, grouped by source vertex ``i``.
    weights : (2 e,) float64
        ``w_ij`` of each directed edge.
    """
    E = np.asarray(E, dtype=np.int64)
    src = np.concatenate([E[:, 0], E[:, 1]])
    dst = np.concatenate([E[:, 1], E[:, 0]])
    ww = np.concatenate([w, w]).astype(np.float64)
    order = np.lexsort((dst, src))
    src, dst, ww = src[order], dst[order], ww[order]
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=indptr[1:])
    return indptr, dst, ww


def weighted_rest_edges(indptr, indices, weights, S):
    """``wE (nnz, 3)`` of rest shape ``S (n, 3)``: ``w_ij (S[i] - S[j])`` per directed edge."""
    src = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    return np.ascontiguousarray(weights[:, None] * (S[src] - S[indices]))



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


def plane_side(a0, a1, a2, b0, b1, b2, rtol, d):
    """Where triangle ``b`` lies against the plane of triangle ``a``: 1 when every vertex is
    strictly on one side, 0 when it strictly straddles the plane, -1 when a vertex is within
    the margin. ``d (3,)`` receives ``n_a . (b_k - a_0)``, ``n_a = (a1 - a0) x (a2 - a0)``. The
    margin ``rtol |a1 - a0| |a2 - a0| |b_k - a0|`` bounds the products, so that round-off (below
    1e-15 of it) cannot have decided a side."""
    u0, u1, u2 = a1[0] - a0[0], a1[1] - a0[1], a1[2] - a0[2]
    v0, v1, v2 = a2[0] - a0[0], a2[1] - a0[1], a2[2] - a0[2]
    n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
    luv = np.sqrt((u0 * u0 + u1 * u1 + u2 * u2) * (v0 * v0 + v1 * v1 + v2 * v2))
    positive = negative = 0
    for k in range(3):
        b = b0 if k == 0 else (b1 if k == 1 else b2)
        w0, w1, w2 = b[0] - a0[0], b[1] - a0[1], b[2] - a0[2]
        d[k] = n0 * w0 + n1 * w1 + n2 * w2
        margin = rtol * luv * np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if d[k] > margin:
            positive += 1
        elif d[k] < -margin:
            negative += 1
    if positive == 3 or negative == 3:
        return 1
    return 0 if positive + negative == 3 else -1


def meet_interval(a0, a1, a2, b0, b1, b2, da, db, rtol, reach):
    """For two triangles that each strictly straddle the other's plane (:func:`plane_side`
    0, distances ``da``, ``db``): True when the intervals in which they cut the line where the
    planes meet are disjoint by a margin far above their round-off [Möller 1997], i.e. the
    triangles certainly do not intersect. ``reach`` bounds the vertices' distance from the
    origin."""
    ua = (a1[0] - a0[0], a1[1] - a0[1], a1[2] - a0[2])
    va = (a2[0] - a0[0], a2[1] - a0[1], a2[2] - a0[2])
    ub = (b1[0] - b0[0], b1[1] - b0[1], b1[2] - b0[2])
    vb = (b2[0] - b0[0], b2[1] - b0[1], b2[2] - b0[2])
    na = (ua[1] * va[2] - ua[2] * va[1], ua[2] * va[0] - ua[0] * va[2], ua[0] * va[1] - ua[1] * va[0])
    nb = (ub[1] * vb[2] - ub[2] * vb[1], ub[2] * vb[0] - ub[0] * vb[2], ub[0] * vb[1] - ub[1] * vb[0])
    D0 = na[1] * nb[2] - na[2] * nb[1]
    D1 = na[2] * nb[0] - na[0] * nb[2]
    D2 = na[0] * nb[1] - na[1] * nb[0]
    length = np.sqrt(D0 * D0 + D1 * D1 + D2 * D2)
    if not length > 0:
        return False
    lo_a, hi_a, size_a = _cut_interval(a0, a1, a2, da, D0, D1, D2)
    lo_b, hi_b, size_b = _cut_interval(b0, b1, b2, db, D0, D1, D2)
    # each distance is beyond its margin, so its relative error is below 1e-15 / rtol, and an
    # endpoint moves by at most about that times the spread of its triangle's projections; the
    # projections themselves round by a few ulps of length * reach
    margin = 1e8 * rtol * (size_a + size_b) + 1e-13 * length * reach
    return hi_a < lo_b - margin or hi_b < lo_a - margin


def cut_interval(p0, p1, p2, d, D0, D1, D2):
    """Interval ``(lo, hi)`` of the projections on ``D`` where a triangle (vertices ``p``, signed
    distances ``d`` to the other plane, one vertex alone on its side) crosses that plane, and
    the spread of its vertices' projections."""
    q0 = D0 * p0[0] + D1 * p0[1] + D2 * p0[2]
    q1 = D0 * p1[0] + D1 * p1[1] + D2 * p1[2]
    q2 = D0 * p2[0] + D1 * p2[1] + D2 * p2[2]
    if (d[0] > 0) == (d[1] > 0):  # vertex 2 alone
        qi, qj, qk, di, dj, dk = q2, q0, q1, d[2], d[0], d[1]
    elif (d[0] > 0) == (d[2] > 0):  # vertex 1 alone
        qi, qj, qk, di, dj, dk = q1, q0, q2, d[1], d[0], d[2]
    else:  # vertex 0 alone
        qi, qj, qk, di, dj, dk = q0, q1, q2, d[0], d[1], d[2]
    t1 = qj + (qi - qj) * dj / (dj - di)
    t2 = qk + (qi - qk) * dk / (dk - di)
    return min(t1, t2), max(t1, t2), max(q0, q1, q2) - min(q0, q1, q2)


_cut_interval = cut_interval  # the plain function; _compile_intersections binds the compiled one


#: the compiled kernels, built by :func:`_compile_local_step` and :func:`_compile_spacetime` on the
#: first use of one of them: importing this module (for the plain-Python helpers above or for
#: :data:`AVAILABLE`) does not import numba
COMPILED = ("covariances", "refine_rotations", "add_rotation_rhs", "arap_residual", "spacetime_covariances", "spacetime_traces",
            "time_mix", "lbfgs_first_loop", "lbfgs_second_loop", "spacetime_vertex_rotations", "spacetime_gradient",
            "affinity_propagation_messages", "intersection_candidates")


def __getattr__(name):
    if name in COMPILED and AVAILABLE:
        if name == "affinity_propagation_messages":
            _compile_clustering()
        elif name == "intersection_candidates":
            _compile_intersections()
        else:
            _compile_local_step()
            _compile_spacetime()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# The kernels are defined inside functions, but as module globals (the ``global`` statements), so
# that they call each other and the inlined helpers as globals: numba caches a kernel on disk
# only when it is no closure.
def _import_numba():
    global _jit, _inline
    try:
        import numba
    except ImportError as error:  # pragma: no cover - a broken numba installation
        from morphlib.errors import MorphlibError

        raise MorphlibError(f"numba is installed but cannot be imported ({error}); "
                            "reinstall it or uninstall it to use the numpy path") from error

    _jit = numba.njit(cache=True, nogil=True, fastmath=False)
    _inline = numba.njit(inline="always", nogil=True, fastmath=False)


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


def _compile_intersections():
    global _plane_side, _cut_interval, _meet_interval, intersection_candidates
    _import_numba()
    _plane_side, _cut_interval, _meet_interval = _jit(plane_side), _jit(cut_interval), _jit(meet_interval)

    @_jit
    def intersection_candidates(V, F, rtol, out):  # pragma: no cover - compiled
        """Mark in ``out (m,) bool`` both faces of every pair that might intersect: the pair
        shares no vertex, its bounding boxes overlap, and neither floating-point test clears it
        by a safe margin (:func:`plane_side`: one triangle's plane leaves the other strictly on
        one side; :func:`meet_interval`: the two triangles cut the line where their planes meet
        in disjoint intervals [Möller 1997]). Every other pair sharing no vertex certainly does
        not intersect, so an exact test of the marked faces among themselves finds every
        intersecting pair of the mesh that shares no vertex.

        Broad phase: a uniform grid of cells of 2.5 times the mean bounding-box extent of a
        face, each cell's faces in order of their boxes' low x (a sweep), and each pair examined
        only in the cell holding the low corner of the two boxes' overlap. Returns the number of
        pairs given the narrow tests, or -1 (nothing marked) when the faces would fill more than
        64 cells each on average (very uneven face sizes)."""
        m = F.shape[0]
        lo = np.empty((m, 3))
        hi = np.empty((m, 3))
        glo = np.full(3, np.inf)
        ghi = np.full(3, -np.inf)
        extent = 0.0
        for f in range(m):
            for c in range(3):
                x0, x1, x2 = V[F[f, 0], c], V[F[f, 1], c], V[F[f, 2], c]
                lo[f, c] = min(x0, x1, x2)
                hi[f, c] = max(x0, x1, x2)
                glo[c] = min(glo[c], lo[f, c])
                ghi[c] = max(ghi[c], hi[f, c])
                extent += hi[f, c] - lo[f, c]
        diag = np.sqrt((ghi[0] - glo[0]) ** 2 + (ghi[1] - glo[1]) ** 2 + (ghi[2] - glo[2]) ** 2)
        reach = 0.0
        for v in range(V.shape[0]):
            reach = max(reach, np.sqrt(V[v, 0] ** 2 + V[v, 1] ** 2 + V[v, 2] ** 2))
        h = max(2.5 * extent / (3.0 * max(m, 1)), diag / 128.0, 1e-300)
        dims = np.empty(3, np.int64)
        for c in range(3):
            dims[c] = int((ghi[c] - glo[c]) / h) + 1
        d0, d1, d2 = dims[0], dims[1], dims[2]
        box = np.empty((m, 6), np.int64)  # cell ranges, low x y z then high x y z
        total = 0
        for f in range(m):
            span = 1
            for c in range(3):
                box[f, c] = int((lo[f, c] - glo[c]) / h)
                box[f, 3 + c] = min(int((hi[f, c] - glo[c]) / h), dims[c] - 1)
                span *= box[f, 3 + c] - box[f, c] + 1
            total += span
        if total > 64 * m + 1024:
            return -1
        # the faces of every cell, contiguous (a counting sort by cell)
        start = np.zeros(d0 * d1 * d2 + 1, np.int64)
        for f in range(m):
            for x in range(box[f, 0], box[f, 3] + 1):
                for y in range(box[f, 1], box[f, 4] + 1):
                    for z in range(box[f, 2], box[f, 5] + 1):
                        start[(x * d1 + y) * d2 + z + 1] += 1
        for c in range(d0 * d1 * d2):
            start[c + 1] += start[c]
        fill = start[:-1].copy()
        faces = np.empty(total, np.int64)
        for f in range(m):
            for x in range(box[f, 0], box[f, 3] + 1):
                for y in range(box[f, 1], box[f, 4] + 1):
                    for z in range(box[f, 2], box[f, 5] + 1):
                        c = (x * d1 + y) * d2 + z
                        faces[fill[c]] = f
                        fill[c] += 1
        elo = np.empty((total, 3))
        ehi = np.empty((total, 3))
        da = np.empty(3)
        db = np.empty(3)
        examined = 0
        for x in range(d0):
            for y in range(d1):
                for z in range(d2):
                    c = (x * d1 + y) * d2 + z
                    s0, s1 = start[c], start[c + 1]
                    for p in range(s0 + 1, s1):  # insertion sort by the boxes' low x
                        f = faces[p]
                        q = p - 1
                        while q >= s0 and lo[faces[q], 0] > lo[f, 0]:
                            faces[q + 1] = faces[q]
                            q -= 1
                        faces[q + 1] = f
                    for p in range(s0, s1):
                        for a in range(3):
                            elo[p, a] = lo[faces[p], a]
                            ehi[p, a] = hi[faces[p], a]
                    for p in range(s0, s1):
                        f = faces[p]
                        for q in range(p + 1, s1):
                            if elo[q, 0] > ehi[p, 0]:
                                break
                            if (elo[p, 1] > ehi[q, 1] or elo[q, 1] > ehi[p, 1] or elo[p, 2] > ehi[q, 2]
                                    or elo[q, 2] > ehi[p, 2]):
                                continue
                            g = faces[q]
                            # the pair's own cell: the low corner of the overlap of the two boxes
                            if (max(box[f, 0], box[g, 0]) != x or max(box[f, 1], box[g, 1]) != y
                                    or max(box[f, 2], box[g, 2]) != z):
                                continue
                            shared = False
                            for i in range(3):
                                for j in range(3):
                                    shared = shared or F[f, i] == F[g, j]
                            if shared:
                                continue
                            examined += 1
                            a0, a1, a2 = V[F[f, 0]], V[F[f, 1]], V[F[f, 2]]
                            b0, b1, b2 = V[F[g, 0]], V[F[g, 1]], V[F[g, 2]]
                            side_b = _plane_side(a0, a1, a2, b0, b1, b2, rtol, db)
                            if side_b == 1:
                                continue
                            side_a = _plane_side(b0, b1, b2, a0, a1, a2, rtol, da)
                            if side_a == 1:
                                continue
                            if side_a == 0 and side_b == 0 and \
                                    _meet_interval(a0, a1, a2, b0, b1, b2, da, db, rtol, reach):
                                continue
                            out[f] = True
                            out[g] = True
        return examined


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


# ----------------------------------------------------------------------------------------------
# Space-time ARAP (:mod:`morphlib.evaluation.baselines.spacetime`). A stack of ``K`` frames is vertex-major,
# ``X (n, 3 K)`` with ``X[i, 3 k + a]`` coordinate ``a`` of vertex ``i`` in frame ``k``, so that a
# neighbour's row of every frame is contiguous; the rotations of the ``K - 1`` consecutive pairs
# are stacked and transposed as for :func:`refine_rotations`, ``T (3, (K-1) n, 3)`` with
# ``T[c, k n + i, a] = R_{k,i}[a, c]``, and so are the covariances, ``P (3, (K-1) n, 3)`` with
# ``P[a, k n + i, b] = P_{k,i}[a, b]``; ``R9 (n, 9 (K-1))`` holds the rotations vertex-major,
# ``R9[i, 9 k + 3 a + c] = R_{k,i}[a, c]``. ``indptr``, ``indices``, ``weights`` are the directed
# one-rings of :func:`one_ring_csr`.
def _compile_spacetime():
    global spacetime_covariances, spacetime_traces, time_mix, lbfgs_first_loop, lbfgs_second_loop
    global spacetime_vertex_rotations, spacetime_gradient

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

"""Compiled floating-point filter of the self-intersection search: face pairs that certainly do not meet."""

import numpy as np

from morphlib.solvers.kernels import compiled_on_first_use, numba_decorators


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


#: the compiled kernels of this module, built by :func:`_compile_intersections` on the first use of
#: one of them: importing the module does not import numba
COMPILED = ("intersection_candidates",)


__getattr__ = compiled_on_first_use(globals(), COMPILED, lambda: _compile_intersections())


# The kernels are defined inside functions, but as module globals (the ``global`` statements), so
# that they call each other and the inlined helpers as globals: numba caches a kernel on disk
# only when it is no closure.
def _import_numba():
    global _jit, _inline
    _jit, _inline = numba_decorators()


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

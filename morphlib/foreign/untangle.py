"""Untangling and coverage of a projected remeshing (Sec. 3.5, step 4).

A projection folds where the registration was not close enough (a template face pushed through a
neighbour). :func:`untangle` relaxes the vertices of self-intersecting and flipped faces and
projects them again; the relaxation shrinks thin parts and tips, which :func:`cover` gives back
by rounds of surface fit and projection taken per vertex only as far as they make no new flipped
or self-intersecting face (a flip-aware line search).

Both judge flips by the plain normal of the closest target face (what their schedules were set
with; :func:`~morphlib.foreign.surface_queries.flipped_on_target` with ``plain=True``).

Arrays: ``Vp (n, 3) float64`` the remeshing, ``F (m, 3) int64`` the template faces, ``avg (n, n)``
the uniform 1-ring averaging matrix (:func:`~morphlib.foreign.surface_fit.neighbour_average_matrix`);
``target`` a :class:`~morphlib.foreign.correspondence.CompatibleClosestPoints` of the target.
"""

import numpy as np

from morphlib.geometry.closest import closest_points
from morphlib.foreign.surface_queries import (flipped_on_target, geodesic_rows, own_intersections, surface_samples,
                                              target_closest_points)
from morphlib.geometry.mesh import vertex_normals


def untangle(Vp, face, ok, F, avg, target, *, iterations, patience, snap_distance, guard=False):
    """Rounds of moving the vertices of self-intersecting faces and of faces flipped against the
    target surface (and their neighbours) to their 1-ring average and back onto the target;
    keeps the round with the fewest such faces.

    Folds of the projection (a template face pushed through a neighbour where the registration
    was not close enough) unfold; intersections the template has itself stay, and so do faces on
    a self-intersecting face of the target
    (:func:`~morphlib.foreign.surface_queries.own_intersections`).

    Parameters
    ----------
    Vp : (n, 3) float64
    face : (n,) int64
        The target face of each vertex's closest point.
    ok : (n,) bool
        Whether each vertex lies on the target.
    F : (m, 3) int64
    avg : (n, n) sparse
    target : CompatibleClosestPoints
    iterations : int
        Most rounds (0: none).
    patience : int
        Stop after this many rounds without a new best.
    snap_distance : float
        Closest points nearer than this count as compatible whatever their normal.
    guard : bool
        For a carried remeshing (already untangled on the source: only the pose change folds it)
        and after a coverage round: a round whose relaxation uncovers the target (a target vertex
        farther from the mesh than ``max(1.25 d0, d0 + 0.001)``, d0 that distance before) is no
        candidate: relaxing shrinks thin parts and tips.

    Returns
    -------
    Vp : (n, 3) float64
    face : (n,) int64
    ok : (n,) bool
        Of the best round (the inputs themselves when there was nothing to untangle).
    """

    def uncovered(X):
        return float(closest_points(target.V, X, F)[0].max())

    def defects(X):
        mask = own_intersections(X, F, target)
        flipped = flipped_on_target(X, F, target, plain=True)
        return int(mask.sum()) + int(flipped.sum()), mask | flipped

    score, mask = defects(Vp)
    best = (score, Vp, face, ok)
    if iterations <= 0 or score == 0:
        return Vp, face, ok
    Vp, face, ok = Vp.copy(), face.copy(), ok.copy()
    d0 = uncovered(Vp) if guard else np.inf
    allowed = max(1.25 * d0, d0 + 0.001)
    worse = 0
    for _ in range(iterations):
        bad = np.zeros(len(Vp), dtype=bool)
        bad[F[mask].ravel()] = True
        bad |= (avg @ bad.astype(np.float64)) > 0  # and their 1-ring
        P_avg = (avg @ Vp)[bad]
        _, face[bad], C_b, ok[bad] = target.query(P_avg, vertex_normals(Vp, F)[bad],
                                                  near=snap_distance, G_P=geodesic_rows(target, bad))
        Vp[bad] = np.where(ok[bad][:, None], C_b, P_avg)
        score, mask = defects(Vp)
        if score < best[0] and (not guard or uncovered(Vp) <= allowed):
            best, worse = (score, Vp.copy(), face.copy(), ok.copy()), 0
        else:
            worse += 1
            if worse >= patience:
                break
    return best[1], best[2], best[3]


def cover(Vp, F, target, fit_round, *, rounds, snap_distance):
    """Rounds of surface fit + compatible projection from the untangled ``Vp``, each vertex moved
    along its step only as far as no new flipped or self-intersecting face appears (halving,
    then no move); the round nearest to the target (sampled two-way Hausdorff distance) is kept.

    Parameters
    ----------
    Vp : (n, 3) float64
    F : (m, 3) int64
    target : CompatibleClosestPoints
    fit_round : callable
        ``fit_round(X (n, 3)) -> (n, 3)``: the surface fit of one round from the positions ``X``
        (:func:`~morphlib.foreign.surface_fit.fit_surface` keeping their Laplacian).
    rounds : int
        Number of rounds (0: ``Vp`` back unchanged).
    snap_distance : float
        Closest points nearer than this count as compatible whatever their normal.

    Returns
    -------
    (n, 3) float64
    """
    if rounds <= 0:
        return Vp

    def defects(X):
        return flipped_on_target(X, F, target, plain=True) | own_intersections(X, F, target)

    def distance(X):
        d1, _, _ = target_closest_points(target, surface_samples(X, F))
        d2, _, _ = closest_points(surface_samples(target.V, target.F), X, F)
        return max(float(d1.max()), float(d2.max()))

    best = (distance(Vp), Vp)
    for _ in range(rounds):
        X = fit_round(Vp)
        _, _, C, ok = target.query(X, vertex_normals(X, F), near=snap_distance,
                                   G_P=geodesic_rows(target, slice(None)))
        X = np.where(ok[:, None], C, X)
        before = defects(Vp)
        t = np.ones(len(Vp))
        flipped = held = None
        for _ in range(40):
            Xm = Vp + t[:, None] * (X - Vp)
            if flipped is None:
                flipped = flipped_on_target(Xm, F, target, plain=True)
            else:  # only the faces of the vertices held back changed (a face's flip is its own)
                moved = np.flatnonzero(held[F].any(1))
                flipped[moved] = flipped_on_target(Xm, F[moved], target, plain=True)
            bad = flipped | own_intersections(Xm, F, target)
            if not (bad & ~before).any():
                break
            # hold back the vertices of every defective face (a new intersection can pair
            # with a face that intersected before), halving their step, then not moving them
            held = np.zeros(len(Vp), dtype=bool)
            held[F[bad].ravel()] = True
            t[held] = np.where(t[held] > 0.2, 0.5 * t[held], 0.0)
        else:
            Xm = Vp
        Vp = Xm
        d = distance(Vp)
        if d < best[0]:
            best = (d, Vp)
    return best[1]

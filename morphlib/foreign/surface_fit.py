"""Surface fit and projection of a registered template onto its target (Sec. 3.5, step 3-4).

:func:`fit_surface` moves the vertex positions (not the per-vertex affine maps of the
registration) by two-way closest points, regularised by the uniform Laplacian of the start: it
follows concavities the stiff affine registration spans. :func:`project_onto_target` then puts
every vertex on its compatible closest point of the target and relaxes the vertices of collapsed
faces and the unprojected ones (across a hole the relaxation spans it as a membrane).

Arrays: ``V (n, 3) float64`` template positions, ``F (m, 3) int64`` its faces, ``avg (n, n)``
the uniform 1-ring averaging matrix (:func:`neighbour_average_matrix`); ``target`` a
:class:`~morphlib.foreign.correspondence.CompatibleClosestPoints` of the target.
"""

import numpy as np
import scipy.sparse as sp

from morphlib.foreign.registration import two_way_correspondences
from morphlib.foreign.surface_queries import geodesic_rows
from morphlib.geometry.mesh import edges, face_areas, vertex_normals
from morphlib.solvers.factorization import PatternLDL


def neighbour_average_matrix(F, n):
    """(n, n) csr matrix: row i averages the edge neighbours of vertex i of ``F (m, 3)``
    (uniform weights 1 / degree)."""
    E = edges(F)
    ne = len(E)
    adj = sp.coo_matrix((np.ones(2 * ne), (E.ravel(), E[:, ::-1].ravel())), shape=(n, n))
    return (sp.diags(1.0 / np.asarray(adj.sum(1)).ravel()) @ adj).tocsr()


def fit_surface(V, F, boundary, avg, target, T_VN, T_samples, stiffness, iterations, *, symmetric_weight,
                max_distance, cos_normal):
    """Two-way closest-point fit of the vertex positions, regularised by the uniform Laplacian
    of ``V``.

    In stage k (weight ``mu = stiffness[k]``), ``iterations`` times: correspondences of the
    current positions (:func:`~morphlib.foreign.registration.two_way_correspondences`), then
    ``X`` minimising ``mu |L X - L V|^2 + sum_i w_i |x_i - c_i|^2 + sym sum_j ws_j |B_j X - t_j|^2``
    (``L = I - avg``, ``sym = symmetric_weight * n / s``).

    Parameters
    ----------
    V : (n, 3) float64
        Start positions; their Laplacian is kept.
    F : (m, 3) int64
    boundary : morphlib.foreign.correspondence.Boundary
        Of the template.
    avg : (n, n) sparse
        :func:`neighbour_average_matrix` of ``F``.
    target : CompatibleClosestPoints
    T_VN : (s, 3) float64
    T_samples : (s, 3) float64
        The target's vertex normals and vertices.
    stiffness : sequence of float
        Laplacian weight per stage.
    iterations : int
        Closest-point updates per stage.
    symmetric_weight, max_distance, cos_normal : float
        As in :class:`~morphlib.foreign.remesh.CorrespondenceRemesher`.

    Returns
    -------
    X : (n, 3) float64
    """
    n = len(V)
    Lap = (sp.eye(n, format="csr") - avg).tocsr()
    LtL = (Lap.T @ Lap).tocsr()
    rhs = Lap.T @ (Lap @ V)
    sym = symmetric_weight * n / len(T_samples)
    X = V.copy()
    # every matrix below lies in the 2-ring pattern of LtL (the closest points couple face corners)
    solver = PatternLDL(abs(Lap).T @ abs(Lap))
    for mu in stiffness:
        for _ in range(iterations):
            w, C, ws, Bs, _ = two_way_correspondences(X, F, boundary, target, T_VN, T_samples, max_distance,
                                                      cos_normal)
            Bw = Bs.multiply(ws[:, None] * sym).tocsr()
            A = mu * LtL + sp.diags(w) + Bs.T @ Bw
            X = solver.solve(A, mu * rhs + w[:, None] * C + Bw.T @ T_samples)
    return X


def project_onto_target(Vf, F, avg, target, *, snap_distance, repair_iterations, degenerate_area):
    """Every vertex onto its compatible closest point of the target, then rounds of relaxing the
    vertices of collapsed faces and the unprojected ones.

    A vertex without a compatible closest point (disagreeing normal, on the target's border, or
    another part by the geodesic restriction) keeps its fitted position. Each of up to
    ``repair_iterations`` rounds moves the vertices of faces with area below ``degenerate_area``
    and the unprojected vertices to their 1-ring average and back onto the target where it has a
    compatible point; the rounds stop when there are none.

    Parameters
    ----------
    Vf : (n, 3) float64
        The fitted template.
    F : (m, 3) int64
    avg : (n, n) sparse
        :func:`neighbour_average_matrix` of ``F``.
    target : CompatibleClosestPoints
    snap_distance : float
        Closest points nearer than this count as compatible whatever their normal.
    repair_iterations : int
    degenerate_area : float

    Returns
    -------
    Vp : (n, 3) float64
    face : (n,) int64
        The target face of each vertex's closest point.
    ok : (n,) bool
        Whether the vertex was projected (lies on the target).
    """
    _, face, C, ok = target.query(Vf, vertex_normals(Vf, F), near=snap_distance,
                                  G_P=geodesic_rows(target, slice(None)))
    Vp = np.where(ok[:, None], C, Vf)
    degenerate = face_areas(Vp, F) < degenerate_area
    for _ in range(repair_iterations):
        bad = ~ok
        bad[F[degenerate].ravel()] = True
        if not bad.any():
            break
        # move the vertices of collapsed faces and the unprojected ones to their 1-ring
        # average, then back onto the target surface where it has a compatible point (across
        # a hole the average spans it as a membrane)
        P_avg = (avg @ Vp)[bad]
        _, face[bad], C_b, ok[bad] = target.query(P_avg, vertex_normals(Vp, F)[bad],
                                                  near=snap_distance, G_P=geodesic_rows(target, bad))
        Vp[bad] = np.where(ok[bad][:, None], C_b, P_avg)
        degenerate = face_areas(Vp, F) < degenerate_area
    return Vp, face, ok

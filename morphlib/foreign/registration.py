"""Landmark alignment and non-rigid registration of a template to a target (Sec. 3.5, step 1-2).

Non-rigid ICP in the style of Amberg, Romdhani & Vetter 2007 ("Optimal step non-rigid ICP"): one
affine map per template vertex, edge stiffness ``alpha`` lowered over a schedule, landmarks as
soft constraints whose weight falls with the stiffness, and closest-point correspondences in both
directions (:func:`two_way_correspondences`) with outlier rejection by distance, by normal
disagreement, by closest points on the border of the other surface and, optionally, by geodesic
consistency with the landmarks.

Arrays are in the normalised coordinates of :class:`~morphlib.foreign.remesh.CorrespondenceRemesher`
(target bounding-box centre at the origin, diagonal 1): ``V (n, 3) float64`` the template,
``F (m, 3) int64`` its faces; ``target`` a :class:`~morphlib.foreign.correspondence.CompatibleClosestPoints`
of the target.
"""

import numpy as np
import scipy.sparse as sp

from morphlib.errors import RegistrationError, RemeshError
from morphlib.foreign.correspondence import barycentric, on_boundary
from morphlib.geometry.align import similarity_transform
from morphlib.geometry.closest import closest_points
from morphlib.geometry.mesh import edges, face_normals, vertex_normals
from morphlib.progress import progress

#: the initial landmark alignments :func:`landmark_alignment` knows
ALIGNMENTS = ("similarity", "affine", "rigid", "none")


def default_stiffness(n_stages=11, alpha_max=100.0, alpha_min=0.1):
    """Geometric stiffness schedule ``alpha_max ... alpha_min`` (Amberg et al. 2007): (n_stages,)."""
    return np.geomspace(alpha_max, alpha_min, n_stages)


def affine_transform(P, Q):
    """Least-squares affine map ``Q ≈ P @ A.T + t`` of points ``P (L, 3)`` onto ``Q (L, 3)``;
    returns a (4, 4) homogeneous matrix.

    Raises RemeshError when the points are (nearly) coplanar.
    """
    H = np.c_[P, np.ones(len(P))]
    sv = np.linalg.svd(H - H.mean(0) * [1, 1, 1, 0], compute_uv=False)
    if len(P) < 4 or sv[2] < 1e-6 * sv[0]:
        raise RemeshError("affine landmark alignment needs at least 4 non-coplanar landmarks")
    X, *_ = np.linalg.lstsq(H, Q, rcond=None)
    M = np.eye(4)
    M[:3, :] = X.T
    return M


def apply_transform(M, V):
    """Points ``V (n, 3)`` moved by the homogeneous matrix ``M (4, 4)``: (n, 3)."""
    return V @ M[:3, :3].T + M[:3, 3]


def landmark_alignment(P, Q, alignment):
    """(4, 4) matrix taking the template landmarks ``P (L, 3)`` onto the target's ``Q (L, 3)``.

    Parameters
    ----------
    alignment : {"similarity", "affine", "rigid", "none"}
        Similarity or rigid (:func:`~morphlib.geometry.align.similarity_transform`), affine
        (:func:`affine_transform`) or the identity.
    """
    if alignment == "similarity":
        return similarity_transform(P, Q)
    if alignment == "rigid":
        return similarity_transform(P, Q, scale=False)
    if alignment == "affine":
        return affine_transform(P, Q)
    return np.eye(4)


def edge_stiffness_matrix(F, n, gamma):
    """``K^T K`` (4n, 4n) of the stiffness term of Amberg et al., ``|| (M ⊗ G) X ||²``: M the
    edge-vertex incidence matrix of ``F (m, 3)`` on ``n`` vertices, ``G = diag(1, 1, 1, gamma)``
    (gamma weighs the translational part of the per-vertex affine maps)."""
    E = edges(F)
    ne = len(E)
    g = np.array([1.0, 1.0, 1.0, float(gamma)])
    rows = np.repeat(4 * np.arange(ne)[:, None] + np.arange(4), 2, axis=1).ravel()
    cols = np.stack([4 * E[:, [0]] + np.arange(4), 4 * E[:, [1]] + np.arange(4)],
                    axis=2).reshape(-1)
    vals = np.stack([np.broadcast_to(g, (ne, 4)), -np.broadcast_to(g, (ne, 4))],
                    axis=2).reshape(-1)
    K = sp.csr_matrix((vals, (rows, cols)), shape=(4 * ne, 4 * n))
    return (K.T @ K).tocsr()


def data_matrix(V0):
    """D (n, 4n) sparse: row i holds the homogeneous rest position of vertex i of ``V0 (n, 3)``
    in block i (``D @ X`` applies the per-vertex affine maps ``X (4n, 3)``)."""
    n = len(V0)
    Vh = np.c_[V0, np.ones(n)]
    return sp.csr_matrix((Vh.ravel(), (np.repeat(np.arange(n), 4),
                                       (4 * np.arange(n)[:, None] + np.arange(4)).ravel())),
                         shape=(n, 4 * n))


def solve_symmetric(A, B):
    """Solution (k, 3) of ``A X = B`` for a symmetric sparse ``A (k, k)`` (its upper triangle,
    LDL^T by qdldl) and ``B (k, 3)``, column by column."""
    import qdldl

    solver = qdldl.Solver(sp.triu(A, format="csc"))
    return np.stack([solver.solve(np.ascontiguousarray(B[:, k])) for k in range(3)], axis=1)


def two_way_correspondences(Vc, F, boundary, target, T_VN, T_samples, max_distance, cos_normal):
    """Accepted closest-point pairs in both directions for the current template.

    Template vertices only take target points with an agreeing normal, never a point on the
    target's border (``target.query``); target samples whose closest template point lies on the
    template's border are left out likewise; with ``target.geodesic``, both directions only pair
    points of the same part.

    Parameters
    ----------
    Vc : (n, 3) float64
        Current template positions.
    F : (m, 3) int64
    boundary : morphlib.foreign.correspondence.Boundary
        Of the template.
    target : CompatibleClosestPoints
    T_VN : (s, 3) float64
        Unit normals of the target samples (the target's vertex normals).
    T_samples : (s, 3) float64
        Target samples (the target's vertices).
    max_distance : float
        Pairs farther apart are rejected.
    cos_normal : float
        Target -> template pairs need normals agreeing by more than this cosine.

    Returns
    -------
    w : (n,) float64
        1 for template vertices with an accepted closest point, else 0.
    C : (n, 3) float64
        Their closest points on the target.
    ws : (s,) float64
        1 for target samples with an accepted closest point on the template, else 0.
    Bs : (s, n) scipy.sparse.csr_matrix
        Barycentric rows of those closest points on the template.
    residual : float
        Mean two-way closest-point distance.
    """
    n = len(Vc)
    # template vertex -> target surface
    Nv = vertex_normals(Vc, F)
    geo = target.geodesic
    dist, face, C, ok = target.query(Vc, Nv, G_P=None if geo is None else geo.G_template)
    w = ((dist < max_distance) & ok).astype(np.float64)
    # target samples -> current template surface, as barycentric rows
    dist_s, face_s, C_s = closest_points(T_samples, Vc, F)
    Nf = face_normals(Vc, F)
    tri = F[face_s]
    bary = barycentric(C_s, Vc[tri[:, 0]], Vc[tri[:, 1]], Vc[tri[:, 2]])
    ws = ((dist_s < max_distance)
          & (np.einsum("ij,ij->i", T_VN, Nf[face_s]) > cos_normal)
          & ~on_boundary(face_s, bary, F, boundary))
    if geo is not None:  # target vertices (the samples) only pull template points of their part
        ws &= geo.agree(geo.on_faces(geo.G_template, F, face_s, bary), geo.G_target[:len(T_samples)])
    ws = ws.astype(np.float64)
    Bs = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(len(tri)), 3), tri.ravel())),
                       shape=(len(tri), n))
    residual = 0.5 * (dist.mean() + dist_s.mean())
    return w, C, ws, Bs, residual


def register_nonrigid(V0, F, boundary, landmarks, Q, target, T_VN, T_samples, KtK, *, stiffness,
                      landmark_weights, symmetric_weight, max_distance, cos_normal, iterations, tol,
                      max_residual, name="target mesh", verbose=False):
    """Non-rigid ICP of the aligned template onto the target (Amberg et al. 2007).

    Per stage k, up to ``iterations`` times: correspondences (:func:`two_way_correspondences`),
    then the per-vertex affine maps ``X (4n, 3)`` minimising
    ``alpha_k² |K X|² + |W (D X - C)|² + sym |Ws (Bs D X - T_samples)|² + beta_k |D_L X - Q|²``
    (``sym = symmetric_weight * n / s``, ``beta_k = landmark_weights[k] * n / L``); a stage ends
    when the mean vertex step falls below ``tol``.

    Parameters
    ----------
    V0 : (n, 3) float64
        The template after the landmark alignment.
    F : (m, 3) int64
    boundary : morphlib.foreign.correspondence.Boundary
        Of the template.
    landmarks : (L, 2) int64
        Rows ``[template_index, target_index]``.
    Q : (L, 3) float64
        The target's landmark positions.
    target : CompatibleClosestPoints
    T_VN : (s, 3) float64
    T_samples : (s, 3) float64
        The target's vertex normals and vertices.
    KtK : (4n, 4n) sparse
        :func:`edge_stiffness_matrix` of the template.
    stiffness, landmark_weights : (S,) float64
        ``alpha`` and the landmark weight per stage.
    symmetric_weight, max_distance, cos_normal, iterations, tol
        As in :class:`~morphlib.foreign.remesh.CorrespondenceRemesher`.
    max_residual : float
        :class:`RegistrationError` when the final mean two-way distance exceeds this.
    name : str
        The target's role and file, named in error messages.
    verbose : bool
        Progress bar over the stages.

    Returns
    -------
    Vc : (n, 3) float64
        The registered template.
    stages : list of dict
        Per stage: ``alpha``, ``landmark_weight``, ``iterations``, ``residual``, ``inliers``,
        ``step``.
    residual : float
        Final mean two-way closest-point distance (target vertices to the template and back).

    Raises
    ------
    RegistrationError
    """
    n, L = len(V0), len(landmarks)
    D = data_matrix(V0)
    Dt = D.T.tocsr()
    DL = D[landmarks[:, 0]]
    DLtDL, DLtU = (DL.T @ DL).tocsr(), DL.T @ Q
    sym = symmetric_weight * n / len(T_samples)

    X = np.tile(np.vstack([np.eye(3), np.zeros((1, 3))]), (n, 1))  # identity maps
    Vc = V0.copy()
    stages = []
    residual = np.inf
    stage_iter = zip(stiffness, landmark_weights)
    if verbose:
        stage_iter = progress(list(stage_iter), desc="non-rigid ICP")
    for alpha, lw in stage_iter:
        beta = lw * n / L
        for it in range(1, iterations + 1):
            w, C, ws, Bs, residual = two_way_correspondences(Vc, F, boundary, target, T_VN, T_samples,
                                                             max_distance, cos_normal)
            Ds = (Bs @ D).tocsr()
            Dsw = Ds.multiply(ws[:, None] * sym).tocsr()
            Dw = D.multiply(w[:, None]).tocsr()
            A = alpha * alpha * KtK + Dt @ Dw + Ds.T @ Dsw + beta * DLtDL
            B = Dt @ (w[:, None] * C) + Dsw.T @ T_samples + beta * DLtU
            X = solve_symmetric(A.tocsc(), B)
            V_new = D @ X
            step = float(np.linalg.norm(V_new - Vc, axis=1).mean())
            Vc = V_new
            if not np.isfinite(step):
                raise RegistrationError(f"{name}: non-rigid registration diverged (non-finite "
                                        "vertex positions); check the landmarks")
            if step < tol:
                break
        stages.append(dict(alpha=float(alpha), landmark_weight=float(lw), iterations=it,
                           residual=float(residual), inliers=float(w.mean()), step=step))

    # final residual of the registered template, both ways
    d_t, _, _ = closest_points(Vc, target.V, target.F)
    d_s, _, _ = closest_points(T_samples, Vc, F)
    residual = 0.5 * (float(d_t.mean()) + float(d_s.mean()))
    if not residual <= max_residual:
        raise RegistrationError(
            f"{name}: non-rigid registration did not converge: mean two-way residual {residual:.4f} "
            f"bbox diagonals > max_residual {max_residual:.4f} after {len(stages)} "
            f"stages (inlier fraction {stages[-1]['inliers']:.2f}); check the landmarks")
    return Vc, stages, residual

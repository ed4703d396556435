"""Correspondence remeshing: give a new model the connectivity of the database (Sec. 3.5).

``remesh_to_template`` returns a mesh with the *template's* connectivity and the *target's*
geometry (the paper's \\hat N_S from N_S). Steps:

1. similarity (or affine) alignment of the template to the target from landmark pairs;
2. non-rigid ICP in the style of Amberg, Romdhani & Vetter 2007 ("Optimal step non-rigid ICP"):
   one affine map per template vertex, edge stiffness ``alpha`` lowered over a schedule, landmarks
   as soft constraints whose weight falls with the stiffness, closest-point correspondences in
   both directions (template vertex -> target surface and target vertex -> template surface) with
   outlier rejection by distance and by normal disagreement;
3. projection of every registered vertex onto its closest point of the target surface.

All work is done in normalised coordinates (target bounding-box centre at the origin, diagonal
1), so every distance reported in :class:`RemeshResult` is in bounding-box-diagonal units.
"""

import time
from dataclasses import dataclass, field

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from morphlib.align import similarity_transform
from morphlib.errors import MeshTopologyError, RegistrationError, RemeshError
from morphlib.geometry import (as_mesh_arrays, edge_face_counts, edges, face_areas, face_normals,
                               vertex_normals)
from morphlib.landmarks import validate_landmarks
from morphlib.progress import progress


# --------------------------------------------------------------------------------------------
# mesh checks and small geometry helpers


@dataclass
class MeshTopology:
    """Counts describing the topology of a triangle mesh."""

    n_components: int
    n_boundary_edges: int
    n_nonmanifold_edges: int
    n_unreferenced: int

    @property
    def closed_single_component(self):
        return (self.n_components == 1 and self.n_boundary_edges == 0
                and self.n_nonmanifold_edges == 0 and self.n_unreferenced == 0)


def mesh_topology(n_vertices, F):
    """Connected components (through edges) and edge-use counts of a triangle mesh.

    Parameters
    ----------
    n_vertices : int
    F : (m, 3) int

    Returns
    -------
    MeshTopology
        Unreferenced vertices are counted separately and not as components.
    """
    F = np.asarray(F, dtype=np.int64)
    E, counts, _ = edge_face_counts(F, n_vertices)
    used = np.zeros(n_vertices, dtype=bool)
    used[F.ravel()] = True
    adj = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n_vertices, n_vertices))
    _, labels = connected_components(adj, directed=False)
    return MeshTopology(n_components=len(np.unique(labels[used])),
                        n_boundary_edges=int(np.sum(counts == 1)),
                        n_nonmanifold_edges=int(np.sum(counts > 2)),
                        n_unreferenced=int(np.sum(~used)))


def check_mesh(V, F, what="mesh", require_closed=True):
    """Validate array shapes, index ranges and (optionally) closedness of one mesh.

    Parameters
    ----------
    V : (n, 3) array_like
    F : (m, 3) array_like of int
    what : str
        Name used in error messages ("template", "target").
    require_closed : bool
        Require a single closed edge-manifold component without unreferenced vertices.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64

    Raises
    ------
    RemeshError, MeshTopologyError
    """
    F = np.asarray(F)
    if F.dtype.kind not in "iu":
        raise RemeshError(f"{what} faces must be an integer array, got dtype {F.dtype}")
    V, F = as_mesh_arrays(V, F, what=what, error=RemeshError)
    if len(V) < 4 or len(F) == 0:
        raise RemeshError(f"{what} needs at least 4 vertices and one face, got {len(V)} and "
                          f"{len(F)}")
    if not np.all(np.isfinite(V)):
        raise RemeshError(f"{what} vertices contain NaN or infinite values")
    if require_closed:
        topo = mesh_topology(len(V), F)
        if not topo.closed_single_component:
            raise MeshTopologyError(
                f"{what} mesh is not a single closed component: {topo.n_components} connected "
                f"component(s), {topo.n_boundary_edges} boundary edge(s), "
                f"{topo.n_nonmanifold_edges} non-manifold edge(s), {topo.n_unreferenced} "
                f"unreferenced vertex(es)")
    return V, F


def _closest_points(P, V, F):
    """Closest points of the surface (V, F) to the points P.

    Returns
    -------
    dist : (k,) distances
    face : (k,) index of the face holding each closest point
    C : (k, 3) closest points
    """
    d2, face, C = igl.point_mesh_squared_distance(np.ascontiguousarray(P, dtype=np.float64),
                                                  np.ascontiguousarray(V, dtype=np.float64),
                                                  np.ascontiguousarray(F, dtype=np.int64))
    return np.sqrt(np.maximum(d2, 0.0)), face.astype(np.int64), C


def _barycentric(P, A, B, C):
    """Barycentric coordinates (k, 3) of points P in triangles (A, B, C) (rows), clipped to the
    triangle and renormalised (the points are closest points, so they lie in the triangle)."""
    v0, v1, v2 = B - A, C - A, P - A
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    den = np.where(np.abs(den) > 1e-300, den, 1.0)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    bary = np.clip(np.stack([1.0 - v - w, v, w], axis=1), 0.0, 1.0)
    s = bary.sum(axis=1, keepdims=True)
    return np.divide(bary, s, out=np.full_like(bary, 1.0 / 3.0), where=s > 0)


def _surface_samples(V, F):
    """Deterministic surface samples: vertices, face centroids and 3 interior points per face."""
    W = np.array([[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6],
                  [1 / 6, 1 / 6, 2 / 3]])
    T = V[F]  # (m, 3, 3)
    return np.concatenate([V, np.einsum("sk,mkd->msd", W, T).reshape(-1, 3)])


def affine_transform(P, Q):
    """Least-squares affine map ``Q ≈ P @ A.T + t``; returns a (4, 4) homogeneous matrix.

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


def _apply(M, V):
    return V @ M[:3, :3].T + M[:3, 3]


# --------------------------------------------------------------------------------------------
# result


@dataclass
class RemeshResult:
    """Outcome of :func:`remesh_to_template`.

    Distances are in units of the target's bounding-box diagonal.

    Attributes
    ----------
    V : (n, 3) float64
        Remeshed model: template connectivity, target geometry (projected onto the target).
    F : (m, 3) int64
        The template faces.
    V_registered : (n, 3) float64
        The non-rigidly registered template before the final projection.
    alignment : (4, 4) float64
        Initial landmark alignment of the template (original coordinates).
    mean_template_to_target, max_template_to_target : float
        Distance from samples of the remeshed surface (vertices, centroids, 3 interior points per
        face) to the target surface.
    mean_target_to_template, max_target_to_template : float
        Distance from the same kind of samples of the target surface to the remeshed surface.
    n_flipped : int
        Faces whose normal after projection points against their normal before projection.
    n_degenerate : int
        Faces with area below ``degenerate_area`` (diagonal² units).
    landmark_error : float
        Mean distance between remeshed template landmarks and their target vertices.
    residual : float
        Mean two-way closest-point distance of the registration before projection.
    stages : list of dict
        Per stiffness stage: ``alpha``, ``landmark_weight``, ``iterations``, ``residual``,
        ``inliers`` (fraction of template vertices with an accepted correspondence).
    time_s : float
        Wall time of the whole call.
    """

    V: np.ndarray
    F: np.ndarray
    V_registered: np.ndarray
    alignment: np.ndarray
    mean_template_to_target: float
    max_template_to_target: float
    mean_target_to_template: float
    max_target_to_template: float
    n_flipped: int
    n_degenerate: int
    landmark_error: float
    residual: float
    stages: list = field(default_factory=list)
    time_s: float = 0.0

    def summary(self):
        """One line with the quality numbers."""
        return (f"template->target mean {self.mean_template_to_target:.2e} max "
                f"{self.max_template_to_target:.2e}, target->template mean "
                f"{self.mean_target_to_template:.2e} max {self.max_target_to_template:.2e} "
                f"(bbox diagonals); {self.n_flipped} flipped, {self.n_degenerate} degenerate "
                f"faces; landmark error {self.landmark_error:.2e}; {self.time_s:.1f} s")


# --------------------------------------------------------------------------------------------
# non-rigid ICP


def default_stiffness(n_stages=11, alpha_max=100.0, alpha_min=0.1):
    """Geometric stiffness schedule ``alpha_max ... alpha_min`` (Amberg et al. 2007)."""
    return np.geomspace(alpha_max, alpha_min, n_stages)


class CorrespondenceRemesher:
    """Template-side precomputation for landmark-guided non-rigid ICP remeshing.

    Build once per database template, then :meth:`remesh` any number of targets (e.g. both the
    new source N_S and the new target N_T of Sec. 3.5).

    Parameters
    ----------
    template_V : (n, 3) array_like
    template_F : (m, 3) array_like of int
    stiffness : (S,) array_like of float, optional
        Edge stiffness ``alpha`` per stage, decreasing (default :func:`default_stiffness`).
    landmark_weight : float or (S,) array_like
        Landmark weight per stage relative to the data term: the landmark term is scaled by
        ``landmark_weight * n / L`` so that 1 gives the landmarks as much total weight as all
        vertex correspondences together. A scalar ``w`` gives the schedule
        ``w * (alpha / alpha_max) ** 0.5`` (falls with the stiffness). Default 1.0.
    symmetric_weight : float
        Weight of the target -> template correspondences (scaled by n / p). 0 gives one-way ICP.
    max_distance : float
        Reject correspondences farther than this (bounding-box-diagonal units).
    max_normal_angle : float
        Reject correspondences whose normals differ by more than this (degrees).
    gamma : float
        Weight of the translational part of the per-vertex affine maps in the stiffness term.
    iterations : int
        Most closest-point iterations per stage.
    tol : float
        A stage ends when the mean vertex displacement of an iteration is below ``tol``.
    max_residual : float
        :class:`RegistrationError` when the final mean two-way distance exceeds this.
    alignment : {"similarity", "affine", "rigid", "none"}
        Initial landmark alignment.
    degenerate_area : float
        Faces with area below this (diagonal² units) count as degenerate.
    repair_iterations : int
        After the projection, up to this many rounds of moving the vertices of degenerate
        (collapsed) faces to their 1-ring average and projecting them again (0: plain
        projection). Flipped faces are only reported: smoothing them made more folds.
    require_closed : bool
        Require both meshes to be single closed components.
    verbose : bool
        Print a progress bar over the stages.
    """

    def __init__(self, template_V, template_F, stiffness=None, landmark_weight=1.0,
                 symmetric_weight=1.0, max_distance=0.1, max_normal_angle=60.0, gamma=1.0,
                 iterations=10, tol=2e-4, max_residual=0.02, alignment="similarity",
                 degenerate_area=1e-10, repair_iterations=10, require_closed=True,
                 verbose=False):
        self.V, self.F = check_mesh(template_V, template_F, "template", require_closed)
        self.stiffness = np.asarray(default_stiffness() if stiffness is None else stiffness,
                                    dtype=np.float64).ravel()
        if len(self.stiffness) == 0 or np.any(self.stiffness <= 0):
            raise RemeshError("stiffness schedule must be a non-empty list of positive numbers")
        lw = np.asarray(landmark_weight, dtype=np.float64)
        if lw.ndim == 0:
            lw = float(lw) * np.sqrt(self.stiffness / self.stiffness[0])
        if lw.shape != self.stiffness.shape or np.any(lw < 0):
            raise RemeshError("landmark_weight must be a non-negative scalar or one per stage")
        if alignment not in ("similarity", "affine", "rigid", "none"):
            raise RemeshError(f"unknown alignment {alignment!r} "
                              f"(use similarity, affine, rigid or none)")
        self.landmark_weights = lw
        self.symmetric_weight = float(symmetric_weight)
        self.max_distance = float(max_distance)
        self.cos_normal = float(np.cos(np.radians(max_normal_angle)))
        self.iterations = int(iterations)
        self.tol = float(tol)
        self.max_residual = float(max_residual)
        self.alignment = alignment
        self.degenerate_area = float(degenerate_area)
        self.repair_iterations = int(repair_iterations)
        self.require_closed = require_closed
        self.verbose = verbose

        n = len(self.V)
        E = edges(self.F)
        ne = len(E)
        g = np.array([1.0, 1.0, 1.0, float(gamma)])
        # stiffness term of Amberg et al.: || (M ⊗ G) X ||², M the edge-vertex incidence matrix
        rows = np.repeat(4 * np.arange(ne)[:, None] + np.arange(4), 2, axis=1).ravel()
        cols = np.stack([4 * E[:, [0]] + np.arange(4), 4 * E[:, [1]] + np.arange(4)],
                        axis=2).reshape(-1)
        vals = np.stack([np.broadcast_to(g, (ne, 4)), -np.broadcast_to(g, (ne, 4))],
                        axis=2).reshape(-1)
        K = sp.csr_matrix((vals, (rows, cols)), shape=(4 * ne, 4 * n))
        self._KtK = (K.T @ K).tocsr()
        adj = sp.coo_matrix((np.ones(2 * ne), (E.ravel(), E[:, ::-1].ravel())), shape=(n, n))
        self._avg = (sp.diags(1.0 / np.asarray(adj.sum(1)).ravel()) @ adj).tocsr()

    # ---------------------------------------------------------------------------------------

    def _bad_faces(self, Vp, N_before):
        N_after = face_normals(Vp, self.F)
        return ((np.einsum("ij,ij->i", N_before, N_after) < 0),
                face_areas(Vp, self.F) < self.degenerate_area)

    def _data_matrix(self, V0):
        """D (n, 4n): row i holds the homogeneous rest position of vertex i in block i."""
        n = len(V0)
        Vh = np.c_[V0, np.ones(n)]
        return sp.csr_matrix((Vh.ravel(), (np.repeat(np.arange(n), 4),
                                           (4 * np.arange(n)[:, None] + np.arange(4)).ravel())),
                             shape=(n, 4 * n))

    def _solve(self, A, B):
        import qdldl

        solver = qdldl.Solver(sp.triu(A, format="csc"))
        return np.stack([solver.solve(np.ascontiguousarray(B[:, k])) for k in range(3)], axis=1)

    def _correspondences(self, Vc, T_V, T_F, T_N, T_VN, T_samples):
        """Accepted closest-point pairs in both directions for the current template Vc."""
        F = self.F
        n = len(Vc)
        # template vertex -> target surface
        dist, face, C = _closest_points(Vc, T_V, T_F)
        Nv = vertex_normals(Vc, F)
        w = ((dist < self.max_distance)
             & (np.einsum("ij,ij->i", Nv, T_N[face]) > self.cos_normal)).astype(np.float64)
        # target samples -> current template surface, as barycentric rows
        dist_s, face_s, C_s = _closest_points(T_samples, Vc, F)
        Nf = face_normals(Vc, F)
        tri = F[face_s]
        bary = _barycentric(C_s, Vc[tri[:, 0]], Vc[tri[:, 1]], Vc[tri[:, 2]])
        ws = ((dist_s < self.max_distance)
              & (np.einsum("ij,ij->i", T_VN, Nf[face_s]) > self.cos_normal)).astype(np.float64)
        Bs = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(len(tri)), 3), tri.ravel())),
                           shape=(len(tri), n))
        residual = 0.5 * (dist.mean() + dist_s.mean())
        return w, C, ws, Bs, residual

    def remesh(self, target_V, target_F, landmarks):
        """Remesh one target onto the template connectivity.

        Parameters
        ----------
        target_V : (p, 3) array_like
        target_F : (q, 3) array_like of int
        landmarks : (L, 2) array_like of int
            Rows ``[template_index, target_index]``, L >= 4.

        Returns
        -------
        RemeshResult

        Raises
        ------
        LandmarkError, MeshTopologyError, RegistrationError, RemeshError
        """
        t_start = time.perf_counter()
        T_V, T_F = check_mesh(target_V, target_F, "target", self.require_closed)
        lm = validate_landmarks(landmarks, len(self.V), len(T_V))
        # normalise: target bounding-box centre at 0, diagonal 1
        lo, hi = T_V.min(0), T_V.max(0)
        centre, diag = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
        if diag <= 0:
            raise RemeshError("target mesh has zero extent")
        T_V = (T_V - centre) / diag

        P, Q = self.V[lm[:, 0]], T_V[lm[:, 1]]
        P_norm = (P - centre) / diag
        if self.alignment == "similarity":
            M = similarity_transform(P_norm, Q)
        elif self.alignment == "rigid":
            M = similarity_transform(P_norm, Q, scale=False)
        elif self.alignment == "affine":
            M = affine_transform(P_norm, Q)
        else:
            M = np.eye(4)
        V0 = _apply(M, (self.V - centre) / diag)

        n, L = len(V0), len(lm)
        D = self._data_matrix(V0)
        Dt = D.T.tocsr()
        DL = D[lm[:, 0]]
        DLtDL, DLtU = (DL.T @ DL).tocsr(), DL.T @ Q
        T_N = face_normals(T_V, T_F)
        T_VN = vertex_normals(T_V, T_F)
        T_samples = T_V
        sym = self.symmetric_weight * n / len(T_samples)

        X = np.tile(np.vstack([np.eye(3), np.zeros((1, 3))]), (n, 1))  # identity maps
        Vc = V0.copy()
        stages = []
        residual = np.inf
        stage_iter = zip(self.stiffness, self.landmark_weights)
        if self.verbose:
            stage_iter = progress(list(stage_iter), desc="non-rigid ICP")
        for alpha, lw in stage_iter:
            beta = lw * n / L
            for it in range(1, self.iterations + 1):
                w, C, ws, Bs, residual = self._correspondences(Vc, T_V, T_F, T_N, T_VN,
                                                               T_samples)
                Ds = (Bs @ D).tocsr()
                Dsw = Ds.multiply(ws[:, None] * sym).tocsr()
                Dw = D.multiply(w[:, None]).tocsr()
                A = alpha * alpha * self._KtK + Dt @ Dw + Ds.T @ Dsw + beta * DLtDL
                B = Dt @ (w[:, None] * C) + Dsw.T @ T_samples + beta * DLtU
                X = self._solve(A.tocsc(), B)
                V_new = D @ X
                step = float(np.linalg.norm(V_new - Vc, axis=1).mean())
                Vc = V_new
                if not np.isfinite(step):
                    raise RegistrationError("non-rigid registration diverged (non-finite "
                                            "vertex positions)")
                if step < self.tol:
                    break
            stages.append(dict(alpha=float(alpha), landmark_weight=float(lw), iterations=it,
                               residual=float(residual), inliers=float(w.mean()), step=step))

        # final residual of the registered template, both ways
        d_t, _, _ = _closest_points(Vc, T_V, T_F)
        d_s, _, _ = _closest_points(T_samples, Vc, self.F)
        residual = 0.5 * (float(d_t.mean()) + float(d_s.mean()))
        if not residual <= self.max_residual:
            raise RegistrationError(
                f"non-rigid registration did not converge: mean two-way residual {residual:.4f} "
                f"bbox diagonals > max_residual {self.max_residual:.4f} after {len(stages)} "
                f"stages (inlier fraction {stages[-1]['inliers']:.2f}); check the landmarks")

        # projection onto the target surface, fold repair and quality report
        _, _, Vp = _closest_points(Vc, T_V, T_F)
        N_before = face_normals(Vc, self.F)
        flipped, degenerate = self._bad_faces(Vp, N_before)
        for _ in range(self.repair_iterations):
            bad = np.zeros(n, dtype=bool)
            bad[self.F[degenerate].ravel()] = True
            if not bad.any():
                break
            # move the vertices of collapsed faces to their 1-ring average, then back onto the
            # target surface
            _, _, Vp[bad] = _closest_points((self._avg @ Vp)[bad], T_V, T_F)
            flipped, degenerate = self._bad_faces(Vp, N_before)
        n_flipped, n_degenerate = int(flipped.sum()), int(degenerate.sum())
        d1, _, _ = _closest_points(_surface_samples(Vp, self.F), T_V, T_F)
        d2, _, _ = _closest_points(_surface_samples(T_V, T_F), Vp, self.F)
        lm_err = float(np.linalg.norm(Vp[lm[:, 0]] - Q, axis=1).mean())

        to_orig = lambda X_: X_ * diag + centre  # noqa: E731
        to_norm = np.diag([1 / diag, 1 / diag, 1 / diag, 1.0]) @ _translation(-centre)
        M_orig = np.linalg.inv(to_norm) @ M @ to_norm
        return RemeshResult(
            V=to_orig(Vp), F=self.F.copy(), V_registered=to_orig(Vc), alignment=M_orig,
            mean_template_to_target=float(d1.mean()), max_template_to_target=float(d1.max()),
            mean_target_to_template=float(d2.mean()), max_target_to_template=float(d2.max()),
            n_flipped=n_flipped, n_degenerate=n_degenerate, landmark_error=lm_err,
            residual=residual, stages=stages, time_s=time.perf_counter() - t_start)


def _translation(t):
    M = np.eye(4)
    M[:3, 3] = t
    return M


def remesh_to_template(template_V, template_F, target_V, target_F, landmarks, **options):
    """Give the target's geometry the template's connectivity (Sec. 3.5, \\hat N from N).

    Parameters
    ----------
    template_V : (n, 3) array_like
        A database model (its connectivity is kept).
    template_F : (m, 3) array_like of int
    target_V : (p, 3) array_like
        The new model (its geometry is kept); may differ in proportions and pose.
    target_F : (q, 3) array_like of int
    landmarks : (L, 2) array_like of int
        Rows ``[template_index, target_index]``, at least 4.
    **options
        Passed to :class:`CorrespondenceRemesher` (stiffness, landmark_weight, max_distance, ...).

    Returns
    -------
    RemeshResult
    """
    return CorrespondenceRemesher(template_V, template_F, **options).remesh(
        target_V, target_F, landmarks)

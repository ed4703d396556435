"""Correspondence remeshing: give a new model the connectivity of the database (Sec. 3.5).

``remesh_to_template`` returns a mesh with the *template's* connectivity and the *target's*
geometry (the paper's \\hat N_S from N_S). Steps:

1. similarity (or affine) alignment of the template to the target from landmark pairs;
2. non-rigid ICP in the style of Amberg, Romdhani & Vetter 2007 ("Optimal step non-rigid ICP"):
   one affine map per template vertex, edge stiffness ``alpha`` lowered over a schedule, landmarks
   as soft constraints whose weight falls with the stiffness, closest-point correspondences in
   both directions (template vertex -> target surface and target vertex -> template surface) with
   outlier rejection by distance, by normal disagreement and by closest points on the border of
   the other surface (open meshes: holes, borders);
   and, optionally on by default, geodesic consistency with the landmarks (a template point only
   takes target points whose geodesic distances to the landmarks agree with its own:
   :class:`~morphlib.foreign.correspondence.GeodesicConsistency`, so registration does not jump between
   two parts that come close);
3. a final surface fit of the vertex positions (two-way closest points, Laplacian-regularised)
   that follows concavities the affine registration spans;
4. projection of every fitted vertex onto its closest point of the target surface where
   that point is compatible (agreeing normal, not on the target's border; the others keep their
   fitted position, e.g. across a hole), then untangling: rounds of relaxing the vertices of
   self-intersecting and flipped faces and projecting them again; then coverage: rounds of the
   surface fit and projection taken per vertex only as far as they make no new flipped or
   self-intersecting face (flip-aware line search), which gives back the thin parts and tips
   the relaxation shrank;
5. a local repair of the faces still flipped (per patch: Tutte re-embedding on the target,
   local ARAP toward the template, or local relaxation, each taken only without new flips,
   intersections or lost coverage), single vertices pulled onto target tips still uncovered,
   and the repair again.

:meth:`CorrespondenceRemesher.carry` remeshes another pose of the same connectivity without a
second registration (barycentric correspondence, :mod:`morphlib.foreign.correspondence`).

All work is done in normalised coordinates (target bounding-box centre at the origin, diagonal
1), so every distance reported in :class:`RemeshResult` is in bounding-box-diagonal units.
"""

import time
from dataclasses import dataclass, field

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from morphlib.geometry.align import similarity_transform
from morphlib.foreign.correspondence import (CompatibleClosestPoints, GeodesicConsistency, barycentric, carry,
                                     correspondence, mesh_boundary, on_boundary)
from morphlib.errors import MeshTopologyError, RegistrationError, RemeshError
from morphlib.geometry.mesh import (as_mesh_arrays, edge_face_counts, edges, face_areas, face_normals,
                               vertex_normals)
from morphlib.foreign.landmarks import validate_landmarks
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


def check_mesh(V, F, what="mesh", require_closed=False):
    """Validate array shapes, index ranges and (optionally) closedness of one mesh.

    Parameters
    ----------
    V : (n, 3) array_like
    F : (m, 3) array_like of int
    what : str
        Name used in error messages: the mesh's role and file (``"source mesh lion0.obj"``).
    require_closed : bool
        Require a single closed edge-manifold component without unreferenced vertices (default
        off: remeshing, the Eq. 8 fit, transfer and interpolation all accept open meshes).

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
                f"{what} is not a single closed component: {topo.n_components} connected "
                f"component(s), {topo.n_boundary_edges} boundary edge(s), "
                f"{topo.n_nonmanifold_edges} non-manifold edge(s), {topo.n_unreferenced} "
                f"unreferenced vertex(es); leave require_closed off to remesh open meshes")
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
        Faces whose normal points against the target surface's normal where they lie
        (:func:`faces_against_surface`).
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
    correspondence : morphlib.foreign.correspondence.Correspondence
        Each template vertex on the target's faces (barycentric coordinates, normal offset): what
        :meth:`CorrespondenceRemesher.carry` evaluates on another pose of the target.
    n_unprojected : int
        Template vertices off the target surface (farther than 1e-9 diagonals): no compatible
        target point (across a hole of the target, or only surface of another part nearby), or
        held back by the flip-aware coverage step.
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
    correspondence: object = field(default=None, repr=False)
    n_unprojected: int = 0

    @property
    def hausdorff(self):
        """Two-way Hausdorff distance (sampled) between remeshed and target, bbox diagonals."""
        return max(self.max_template_to_target, self.max_target_to_template)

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
        (collapsed) faces and the unprojected vertices to their 1-ring average and projecting
        them again where compatible (0: plain projection); across a hole this relaxes the span.
    snap_distance : float
        The final projection takes a closest point nearer than this (bounding-box-diagonal units)
        whatever its normal (not on the target's border): a part that close is the surface the
        vertex belongs to. Farther incompatible vertices keep their registered position.
        Default 0 (off): 0.003 on lion -> cat left 70 instead of 267 vertices unprojected but
        doubled the self-intersections and did not lower the Hausdorff distance.
    untangle_iterations : int
        At most this many rounds of relaxing the vertices of self-intersecting faces and
        projecting them again (0: none); the round with the fewest intersecting pairs plus faces
        flipped against the target is kept.
    untangle_patience : int
        The untangling stops after this many rounds without a new best (150 rounds, patience 10:
        lion -> cat 39 instead of 266 flipped faces; most folds need tens of rounds to open).
    fit_stiffness : sequence of float
        Final surface fit between the registration and the projection (empty: none): per stage,
        the weight of keeping the registered shape's uniform Laplacian against the two-way
        closest-point data term (same acceptance as the registration, per-vertex positions
        instead of per-vertex affine maps), ``fit_iterations`` closest-point updates each. It
        pulls the template into concavities the stiff affine registration spans.
    fit_iterations : int
    cover_rounds : int
        After the untangling, rounds of that surface fit (weights ``cover_stiffness``, keeping the
        untangled shape's Laplacian) and projection, taken per vertex only as far as it makes no
        new flipped or self-intersecting face (a flip-aware line search): it restores the
        coverage the untangling's relaxation takes from thin parts and tips (ears, tail). The
        round nearest to the target (sampled two-way Hausdorff distance) is kept; 0: none.
    cover_stiffness : sequence of float
    finish_rounds : int
        Rounds of untangling + coverage after the projection (the later untanglings guarded).
    flip_repair_rounds : int
        After the finishing, passes of a local repair of the faces still flipped against the
        target (:meth:`_repair_flips`: per patch of flipped faces and its rings, a Tutte
        re-embedding on the target surface or a local ARAP toward the template's shape, taken
        only when it lowers the flipped faces without new intersecting pairs or lost coverage);
        0: none. The untangling and coverage steps keep judging flips by the plain normal of the
        closest face (what their schedules were set with); the repair and the reported count use
        the pseudo-normal (:func:`faces_against_surface`).
    tip_tolerance : float or None
        Between two flip repairs, target samples farther than this (bounding-box diagonals) from
        the remeshing pull single vertices onto them where that makes no new defect
        (:meth:`_reach_tips`); the first repair may lose coverage up to twice this, the second up
        to this. None: no tip step (the repairs keep coverage within 0.004).
    geodesic_tolerance : float or None
        Part-aware correspondences (:class:`~morphlib.foreign.correspondence.GeodesicConsistency`): a
        template point only takes target points whose geodesic distances to the landmarks agree
        with its own within this relative tolerance (plus ``geodesic_slack``, in units of the
        median landmark-to-landmark geodesic distance), so that registration does not jump
        between two parts that come close (a paw at the face, arms at the body). None: off.
    geodesic_slack : float
    require_closed : bool
        Require both meshes to be single closed components (default off). Open meshes (holes,
        borders) are remeshed: a closest point on the border of the other surface is no
        correspondence, so template vertices spanning a hole of the target follow their
        neighbours' affine maps (the stiffness term) and are not projected onto the hole's rim.
    verbose : bool
        Print a progress bar over the stages.
    """

    def __init__(self, template_V, template_F, stiffness=None, landmark_weight=1.0,
                 symmetric_weight=1.0, max_distance=0.1, max_normal_angle=60.0, gamma=1.0,
                 iterations=10, tol=2e-4, max_residual=0.02, alignment="similarity",
                 degenerate_area=1e-10, repair_iterations=10, require_closed=False,
                 untangle_iterations=150, untangle_patience=10, snap_distance=0.0, geodesic_tolerance=0.5,
                 geodesic_slack=0.15, fit_stiffness=(1.0, 0.1, 0.01), fit_iterations=3, cover_rounds=6,
                 cover_stiffness=(0.1, 0.01), finish_rounds=1, flip_repair_rounds=3, tip_tolerance=0.004,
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
        self.untangle_iterations = int(untangle_iterations)
        self.untangle_patience = int(untangle_patience)
        self.fit_stiffness = tuple(float(m) for m in fit_stiffness)
        self.fit_iterations = int(fit_iterations)
        self.cover_rounds = int(cover_rounds)
        self.finish_rounds = int(finish_rounds)
        self.flip_repair_rounds = int(flip_repair_rounds)
        self.tip_tolerance = None if tip_tolerance is None else float(tip_tolerance)
        self.cover_stiffness = tuple(float(m) for m in cover_stiffness)
        self.snap_distance = float(snap_distance)
        self.geodesic_tolerance = None if geodesic_tolerance is None else float(geodesic_tolerance)
        self.geodesic_slack = float(geodesic_slack)
        self.require_closed = require_closed
        self.verbose = verbose
        self.boundary = mesh_boundary(len(self.V), self.F)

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

    def _untangle(self, Vp, face, ok, target, guard=False):
        """Rounds of moving the vertices of self-intersecting faces and of faces flipped against
        the target surface (and their neighbours) to their 1-ring average and back onto the
        target; keeps the round with the fewest such faces. Folds of the projection (a template
        face pushed through a neighbour where the registration was not close enough) unfold;
        intersections the template has itself stay. With ``guard`` (a carried remeshing, already
        untangled on the source: only the pose change folds it), a round whose relaxation
        uncovers the target (a target vertex farther from the mesh than
        ``max(1.25 d0, d0 + 0.001)``, d0 that distance before) is no candidate: relaxing shrinks
        thin parts and tips."""

        def uncovered(X):
            return float(_closest_points(target.V, X, self.F)[0].max())

        def defects(X):
            mask = _own_intersections(X, self.F, target)
            flipped = _flipped_on(X, self.F, target, plain=True)
            return int(mask.sum()) + int(flipped.sum()), mask | flipped

        score, mask = defects(Vp)
        best = (score, Vp, face, ok)
        if self.untangle_iterations <= 0 or score == 0:
            return Vp, face, ok
        Vp, face, ok = Vp.copy(), face.copy(), ok.copy()
        d0 = uncovered(Vp) if guard else np.inf
        allowed = max(1.25 * d0, d0 + 0.001)
        worse = 0
        for _ in range(self.untangle_iterations):
            bad = np.zeros(len(Vp), dtype=bool)
            bad[self.F[mask].ravel()] = True
            bad |= (self._avg @ bad.astype(np.float64)) > 0  # and their 1-ring
            P_avg = (self._avg @ Vp)[bad]
            _, face[bad], C_b, ok[bad] = target.query(P_avg, vertex_normals(Vp, self.F)[bad],
                                                      near=self.snap_distance, G_P=_rows(target, bad))
            Vp[bad] = np.where(ok[bad][:, None], C_b, P_avg)
            score, mask = defects(Vp)
            if score < best[0] and (not guard or uncovered(Vp) <= allowed):
                best, worse = (score, Vp.copy(), face.copy(), ok.copy()), 0
            else:
                worse += 1
                if worse >= self.untangle_patience:
                    break
        return best[1], best[2], best[3]

    def _finish(self, Vp, face, ok, target, T_VN, T_samples, guard=False):
        """``finish_rounds`` rounds of untangling and coverage of a projected remeshing. The
        first untangling relaxes freely (a projection folds in places) unless ``guard`` (a carried
        remeshing); after a coverage round it is guarded (:meth:`_untangle`). Returns the
        vertices, their target faces and whether they lie on the target."""
        for k in range(max(self.finish_rounds, 1)):
            Vp, face, ok = self._untangle(Vp, face, ok, target, guard=guard or k > 0)
            Vp = self._cover(Vp, target, T_VN, T_samples)
            face, ok = self._faces_of(Vp, target)
        # local repair of the faces still flipped (coverage kept within twice the tip tolerance),
        # tips reached again, and a second repair that keeps the coverage within the tolerance
        tol = 0.004 if self.tip_tolerance is None else self.tip_tolerance
        if self.flip_repair_rounds > 0:
            Vp = self._repair_flips(Vp, target, 2 * tol, rounds=self.flip_repair_rounds)
        if self.tip_tolerance is not None:
            Vp = self._reach_tips(Vp, target, self.tip_tolerance, rounds=6)
        if self.flip_repair_rounds > 0:
            Vp = self._repair_flips(Vp, target, tol, rounds=self.flip_repair_rounds)
        if self.flip_repair_rounds > 0 or self.tip_tolerance is not None:
            face, ok = self._faces_of(Vp, target)
        return Vp, face, ok

    def _fit_surface(self, V, target, T_VN, T_samples, stiffness, iterations):
        """Two-way closest-point fit of the vertex positions, regularised by the uniform
        Laplacian of ``V`` (kept with weight ``stiffness[k]`` in stage k): minimises
        ``mu |L X - L V|^2 + sum_i w_i |x_i - c_i|^2 + sym sum_j ws_j |B_j X - t_j|^2`` with the
        accepted correspondences of :meth:`_correspondences`."""
        n = len(V)
        Lap = (sp.eye(n, format="csr") - self._avg).tocsr()
        LtL = (Lap.T @ Lap).tocsr()
        rhs = Lap.T @ (Lap @ V)
        sym = self.symmetric_weight * n / len(T_samples)
        X = V.copy()
        for mu in stiffness:
            for _ in range(iterations):
                w, C, ws, Bs, _ = self._correspondences(X, target, T_VN, T_samples)
                Bw = Bs.multiply(ws[:, None] * sym).tocsr()
                A = mu * LtL + sp.diags(w) + Bs.T @ Bw
                X = self._solve(A.tocsc(), mu * rhs + w[:, None] * C + Bw.T @ T_samples)
        return X

    def _cover(self, Vp, target, T_VN, T_samples):
        """Rounds of surface fit + compatible projection from the untangled ``Vp``, each vertex
        moved along its step only as far as no new flipped or self-intersecting face appears
        (halving, then no move); the round nearest to the target is kept (see ``cover_rounds``)."""
        if self.cover_rounds <= 0 or not self.cover_stiffness:
            return Vp
        F = self.F

        def defects(X):
            return _flipped_on(X, F, target, plain=True) | _own_intersections(X, F, target)

        def distance(X):
            d1, _, _ = _tree_closest(target, _surface_samples(X, F))
            d2, _, _ = _closest_points(_surface_samples(target.V, target.F), X, F)
            return max(float(d1.max()), float(d2.max()))

        best = (distance(Vp), Vp)
        for _ in range(self.cover_rounds):
            X = self._fit_surface(Vp, target, T_VN, T_samples, self.cover_stiffness, 2)
            _, _, C, ok = target.query(X, vertex_normals(X, F), near=self.snap_distance,
                                       G_P=_rows(target, slice(None)))
            X = np.where(ok[:, None], C, X)
            before = defects(Vp)
            t = np.ones(len(Vp))
            for _ in range(40):
                Xm = Vp + t[:, None] * (X - Vp)
                bad = defects(Xm)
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

    def _reach_tips(self, Vp, target, tolerance, rounds=3):
        """Moves single vertices onto the target samples (vertices, face points) still farther
        than ``tolerance`` from the remeshed surface (tips the template does not reach): per such
        sample, farthest first, the vertex of the nearest remeshed face nearest to it goes to the
        sample (or half-way, projected) when it is no farther than twice the sample's distance
        from it (the sample lies beyond it, not beside it) and that makes no new flipped face and no new
        intersecting face pair among its faces and keeps their samples within ``tolerance`` of the
        target (or no farther than before)."""
        F = self.F
        n = len(Vp)
        VF = sp.csr_matrix((np.ones(3 * len(F)), (F.ravel(), np.repeat(np.arange(len(F)), 3))),
                           shape=(n, len(F)))
        S = _surface_samples(target.V, target.F)
        Vp = Vp.copy()
        moved = np.zeros(n, dtype=bool)
        for _ in range(rounds):
            d2, face, C = _closest_points(S, Vp, F)
            tri = F[face]
            # not across a border of the template (a hole it has, the target has not)
            border = on_boundary(face, barycentric(C, Vp[tri[:, 0]], Vp[tri[:, 1]], Vp[tri[:, 2]]), F, self.boundary)
            far = np.flatnonzero((d2 > tolerance) & ~border)
            if len(far) == 0:
                break
            changed = False
            for s in far[np.argsort(-d2[far], kind="stable")]:
                dist, _, _ = _closest_points(S[s:s + 1], Vp, F)
                if dist[0] <= tolerance:
                    continue
                tri = F[face[s]]
                gap = np.linalg.norm(Vp[tri] - S[s], axis=1)
                v = tri[np.argmin(gap)]
                # a tip lies beyond its nearest vertex (about as far from it as from the surface);
                # a sample beside the vertices (the chord of a coarse mesh) is no tip
                if moved[v] or gap.min() > 2.0 * dist[0]:
                    continue
                faces = VF[v].indices
                fl0 = int(_flipped_on(Vp, F[faces], target).sum())
                si0 = _local_intersections(Vp, F, faces)
                e0 = _local_distance(Vp, F, faces, target)
                for goal in (S[s], None):
                    X = Vp.copy()
                    if goal is None:
                        X[v] = _tree_closest(target, 0.5 * (Vp[v] + S[s])[None])[2][0]
                    else:
                        X[v] = goal
                    if _flipped_on(X, F[faces], target).sum() > fl0:
                        continue
                    if _local_distance(X, F, faces, target) > max(e0, tolerance):
                        continue
                    if _local_intersections(X, F, faces) > si0:
                        continue
                    Vp, moved[v], changed = X, True, True
                    break
            if not changed:
                break
        return Vp

    def _repair_flips(self, Vp, target, tolerance, rings=(1, 2, 3, 4, 6), rounds=3, arap_iterations=6,
                      data_weight=0.1, margin=0.05):
        """Local repair of the faces still flipped against the target surface
        (:func:`faces_against_surface`).

        For each connected patch of flipped faces (sharing a vertex), its vertices dilated by
        ``r - 1`` vertex rings (r in ``rings``, smallest first) are solved for with their next
        ring fixed, by the first of these local problems whose result is accepted:
        :meth:`_local_flatten` (Tutte embedding on the plane of the target under the ring, lifted
        onto the target faces facing that way), :meth:`_local_arap` (ARAP toward the template's
        shape with a soft pull ``data_weight`` to the target, then compatible projection; again
        with plain closest-point projection), :meth:`_local_relax` (3, 10, 30 rounds of the
        untangling's 1-ring averaging on the patch). A result is accepted when the patch's faces
        have no more flipped faces, fewer flipped-or-nearly-on-edge ones (flipped counting twice;
        normal within ``margin`` cosine of the surface's tangent plane counting once), no more
        intersecting face pairs involving them (checked locally against the faces near them), and
        their two-way distance to the target near them stays within ``max(before, tolerance)``.
        ``rounds`` passes over the remaining flipped faces. Deterministic (patches in order of
        their smallest face index)."""
        F = self.F
        flipped = faces_against_surface(Vp, F, target.V, target.F, target.N)
        if not flipped.any():
            return Vp
        Vp = Vp.copy()
        n = len(Vp)
        adj = self._avg.copy()
        adj.data[:] = 1.0
        VF = sp.csr_matrix((np.ones(3 * len(F)), (F.ravel(), np.repeat(np.arange(len(F)), 3))),
                           shape=(n, len(F)))
        for _ in range(rounds):
            idx = np.flatnonzero(flipped)
            if len(idx) == 0:
                break
            # patches: flipped faces sharing a vertex
            FF = (VF[:, idx].T @ VF[:, idx]).tocsr()
            _, label = connected_components(FF, directed=False)
            changed = False
            for c in range(label.max() + 1):
                patch = idx[label == c]
                if not flipped[patch].any():
                    continue
                for r, method in ((r, m) for r in rings for m in ("flatten", "arap", "project", 3, 10, 30)):
                    free = np.zeros(n, dtype=bool)
                    free[F[patch].ravel()] = True
                    for _ in range(r - 1):
                        free |= (adj @ free.astype(np.float64)) > 0
                    faces = np.flatnonzero((VF[free].sum(0).A1) > 0)
                    if method == "flatten":
                        X = self._local_flatten(Vp, free, faces, target)
                    elif not isinstance(method, str):
                        X = self._local_relax(Vp, free, faces, target, method)
                    elif method == "arap":
                        X = self._local_arap(Vp, free, faces, target, arap_iterations, data_weight)
                    else:
                        X = self._local_arap(Vp, free, faces, target, arap_iterations, data_weight, compatible=False)
                    if X is None:
                        continue
                    # flipped faces count twice, faces standing nearly on edge once (a repair
                    # that leaves them barely turned over would not survive small changes)
                    before = int(_flipped_on(Vp, F[faces], target).sum())
                    new_fl = _flipped_on(X, F[faces], target)
                    if new_fl.sum() > before or (int(new_fl.sum()) + int(_flipped_on(X, F[faces], target, margin).sum())
                                                 >= before + int(_flipped_on(Vp, F[faces], target, margin).sum())):
                        continue
                    if _local_intersections(X, F, faces) > _local_intersections(Vp, F, faces):
                        continue
                    if _local_distance(X, F, faces, target) > max(_local_distance(Vp, F, faces, target), tolerance):
                        continue
                    Vp = X
                    flipped[faces] = new_fl
                    changed = True
                    break
            if not changed:
                break
        return Vp

    def _local_flatten(self, Vp, free, faces, target):
        """Positions with the ``free`` vertices of ``faces`` re-placed (see :meth:`_repair_flips`):
        the patch is flattened onto the plane of the target's mean normal under it, the free
        vertices placed by a uniform Tutte embedding with the others fixed, and lifted onto the
        target faces under them (the target faces near the patch facing that way, as a height
        field over the plane). None when the plane is undefined or a free vertex has no target
        face under it."""
        F = self.F
        sub = F[faces]
        verts = np.unique(sub)
        fi = verts[free[verts]]
        if len(fi) == 0:
            return None
        # the plane: the target's normal under the fixed ring (the free vertices may lie on the
        # wrong side of a thin part)
        ring = verts[~free[verts]]
        _, tf, _ = _tree_closest(target, Vp[ring if len(ring) else verts])
        nrm = target.N[tf].sum(0)
        length = np.linalg.norm(nrm)
        if length < 1e-12:
            return None
        nrm = nrm / length
        u = np.cross(nrm, [1.0, 0.0, 0.0] if abs(nrm[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(nrm, u)
        origin = Vp[verts].mean(0)
        E = edges(sub)
        E = E[free[E[:, 0]] | free[E[:, 1]]]
        loc = -np.ones(len(Vp), dtype=np.int64)
        loc[fi] = np.arange(len(fi))
        uv = np.stack([(Vp - origin) @ u, (Vp - origin) @ v], axis=1)
        nf = len(fi)
        # uniform Laplacian rows of the free vertices
        i_, j_ = np.concatenate([E[:, 0], E[:, 1]]), np.concatenate([E[:, 1], E[:, 0]])
        keep = loc[i_] >= 0
        i_, j_ = i_[keep], j_[keep]
        deg = np.bincount(loc[i_], minlength=nf).astype(np.float64)
        inner = loc[j_] >= 0
        L = sp.csr_matrix((np.r_[deg, -np.ones(inner.sum())],
                           (np.r_[np.arange(nf), loc[i_][inner]], np.r_[np.arange(nf), loc[j_][inner]])),
                          shape=(nf, nf))
        rhs = np.zeros((nf, 2))
        np.add.at(rhs, loc[i_][~inner], uv[j_[~inner]])
        from scipy.sparse.linalg import splu
        try:
            lu = splu(L.tocsc())
        except RuntimeError:
            return None
        P2 = np.stack([lu.solve(rhs[:, 0]), lu.solve(rhs[:, 1])], axis=1)
        # target faces under the patch: near it, facing along the plane normal
        T = target.V[target.F]
        lo, hi = Vp[verts].min(0), Vp[verts].max(0)
        pad = 0.5 * (hi - lo).max()
        cand = np.flatnonzero(((T.min(1) <= hi + pad) & (T.max(1) >= lo - pad)).all(1)
                              & (target.N @ nrm > 0.1))
        if len(cand) == 0:
            return None
        T2 = np.stack([(T[cand] - origin) @ u, (T[cand] - origin) @ v], axis=2)  # (c, 3, 2)
        a, b, c = T2[:, 0], T2[:, 1], T2[:, 2]
        d00 = ((b - a) * (b - a)).sum(1)
        d01 = ((b - a) * (c - a)).sum(1)
        d11 = ((c - a) * (c - a)).sum(1)
        den = d00 * d11 - d01 * d01
        ok_face = np.abs(den) > 1e-30
        Q = P2[:, None, :] - a[None]  # (nf, c, 2)
        d20 = (Q * (b - a)[None]).sum(2)
        d21 = (Q * (c - a)[None]).sum(2)
        with np.errstate(divide="ignore", invalid="ignore"):
            wb = (d11 * d20 - d01 * d21) / den
            wc = (d00 * d21 - d01 * d20) / den
        wa = 1 - wb - wc
        inside = (wa >= -1e-9) & (wb >= -1e-9) & (wc >= -1e-9) & ok_face[None]
        if not inside.any(axis=1).all():
            return None
        lift = (wa[..., None] * T[cand][None, :, 0] + wb[..., None] * T[cand][None, :, 1]
                + wc[..., None] * T[cand][None, :, 2])  # (nf, c, 3)
        dist = np.where(inside, np.linalg.norm(lift - Vp[fi][:, None], axis=2), np.inf)
        pick = dist.argmin(1)
        X = Vp.copy()
        X[fi] = lift[np.arange(nf), pick]
        return X

    def _local_relax(self, Vp, free, faces, target, iterations):
        """Positions after ``iterations`` rounds of moving the ``free`` vertices (of ``faces``, all
        faces around them) to their 1-ring average and onto the target where compatible (the
        untangling's step, on the patch)."""
        X = Vp.copy()
        idx = np.flatnonzero(free)
        G = _rows(target, idx)
        A = self._avg[idx]
        sub = self.F[faces]
        for _ in range(iterations):
            P = A @ X
            Nf = np.cross(X[sub[:, 1]] - X[sub[:, 0]], X[sub[:, 2]] - X[sub[:, 0]])
            Nv = np.zeros_like(X)
            for k in range(3):
                np.add.at(Nv, sub[:, k], Nf)
            Nv = Nv[idx]
            Nv /= np.maximum(np.linalg.norm(Nv, axis=1, keepdims=True), 1e-300)
            _, _, C, ok = target.query(P, Nv, near=self.snap_distance, G_P=G)
            X[idx] = np.where(ok[:, None], C, P)
        return X

    def _local_arap(self, Vp, free, faces, target, iterations, data_weight, compatible=True):
        """Positions with the ``free`` vertices of ``faces`` re-solved (see :meth:`_repair_flips`);
        None when the local problem is degenerate."""
        F = self.F
        sub = F[faces]
        E = edges(sub)
        verts = np.unique(sub)
        fi = np.flatnonzero(free[verts])
        if len(fi) == 0:
            return None
        loc = -np.ones(len(free), dtype=np.int64)
        loc[verts[fi]] = np.arange(len(fi))
        rest, cur = self.V[verts], Vp[verts]
        pos = -np.ones(len(free), dtype=np.int64)
        pos[verts] = np.arange(len(verts))
        a, b = pos[E[:, 0]], pos[E[:, 1]]
        # scale and rotation of the template patch onto the current one
        rc, cc = rest - rest.mean(0), cur - cur.mean(0)
        s = np.sqrt((cc ** 2).sum() / max((rc ** 2).sum(), 1e-300))
        U, _, Wt = np.linalg.svd(cc.T @ rc)
        R0 = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Wt))]) @ Wt
        R = np.repeat(R0[None], len(verts), axis=0)
        nf = len(fi)
        # edges with at least one free end: (x_a - x_b) = s R (t_a - t_b) (R the mean of both ends)
        use = free[E[:, 0]] | free[E[:, 1]]
        a, b = a[use], b[use]
        la, lb = loc[verts[a]], loc[verts[b]]
        rows = np.arange(len(a))
        Am = []
        for l_, sign in ((la, 1.0), (lb, -1.0)):
            m = l_ >= 0
            Am.append((rows[m], l_[m], np.full(m.sum(), sign)))
        A = sp.csr_matrix((np.concatenate([d[2] for d in Am]), (np.concatenate([d[0] for d in Am]),
                                                               np.concatenate([d[1] for d in Am]))),
                          shape=(len(a), nf))
        W = sp.eye(nf, format="csr") * data_weight
        M = (A.T @ A + W.T @ W).tocsc()
        try:
            from scipy.sparse.linalg import factorized
            solve = factorized(M)
        except RuntimeError:
            return None
        X = Vp.copy()
        fixed_a, fixed_b = la < 0, lb < 0
        for k in range(iterations + 1):
            xv = X[verts]
            if k > 0:  # per-vertex rotations of the template's edges onto the current ones
                S = np.zeros((len(verts), 3, 3))
                er, ec = rest[a] - rest[b], xv[a] - xv[b]
                outer = np.einsum("ei,ej->eij", ec, er)
                np.add.at(S, a, outer)
                np.add.at(S, b, outer)
                U, _, Wt = np.linalg.svd(S)
                d = np.sign(np.linalg.det(U @ Wt))
                U[:, :, 2] *= d[:, None]
                R = U @ Wt
            Re = 0.5 * (R[a] + R[b])
            rhs = s * np.einsum("eij,ej->ei", Re, rest[a] - rest[b])
            rhs[fixed_a] -= xv[a][fixed_a]
            rhs[fixed_b] += xv[b][fixed_b]
            _, _, C = _tree_closest(target, xv[fi])
            B = A.T @ rhs + data_weight ** 2 * C
            Y = np.stack([solve(np.ascontiguousarray(B[:, j])) for j in range(3)], axis=1)
            if not np.isfinite(Y).all():
                return None
            X[verts[fi]] = Y
        Pf = X[verts[fi]]
        Nv = vertex_normals(X, F)[verts[fi]]
        if compatible:
            _, _, C, ok = target.query(Pf, Nv)
        else:  # every free vertex onto its closest point, whatever the normal there
            _, _, C = _tree_closest(target, Pf)
            ok = np.ones(len(Pf), dtype=bool)
        X[verts[fi]] = np.where(ok[:, None], C, Pf)
        return X

    def _faces_of(self, Vp, target):
        """Faces of the target holding the closest point of each vertex, and whether the vertex
        lies on the target (unprojected vertices: farther than 1e-9 diagonals)."""
        dist, face, _ = _tree_closest(target, Vp)
        return face, dist < 1e-9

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

    def _correspondences(self, Vc, target, T_VN, T_samples):
        """Accepted closest-point pairs in both directions for the current template Vc.

        ``target`` is the :class:`~morphlib.foreign.correspondence.CompatibleClosestPoints` of the
        target: template vertices only take target points with an agreeing normal, never a point
        on the target's border; target samples whose closest template point lies on the
        template's border are left out likewise.
        """
        F = self.F
        n = len(Vc)
        # template vertex -> target surface
        Nv = vertex_normals(Vc, F)
        geo = target.geodesic
        dist, face, C, ok = target.query(Vc, Nv, G_P=None if geo is None else geo.G_template)
        w = ((dist < self.max_distance) & ok).astype(np.float64)
        # target samples -> current template surface, as barycentric rows
        dist_s, face_s, C_s = _closest_points(T_samples, Vc, F)
        Nf = face_normals(Vc, F)
        tri = F[face_s]
        bary = barycentric(C_s, Vc[tri[:, 0]], Vc[tri[:, 1]], Vc[tri[:, 2]])
        ws = ((dist_s < self.max_distance)
              & (np.einsum("ij,ij->i", T_VN, Nf[face_s]) > self.cos_normal)
              & ~on_boundary(face_s, bary, F, self.boundary))
        if geo is not None:  # target vertices (the samples) only pull template points of their part
            ws &= geo.agree(geo.on_faces(geo.G_template, F, face_s, bary), geo.G_target[:len(T_samples)])
        ws = ws.astype(np.float64)
        Bs = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(len(tri)), 3), tri.ravel())),
                           shape=(len(tri), n))
        residual = 0.5 * (dist.mean() + dist_s.mean())
        return w, C, ws, Bs, residual

    def remesh(self, target_V, target_F, landmarks, name="target mesh"):
        """Remesh one target onto the template connectivity.

        Parameters
        ----------
        target_V : (p, 3) array_like
        target_F : (q, 3) array_like of int
        landmarks : (L, 2) array_like of int
            Rows ``[template_index, target_index]``, L >= 4.
        name : str
            The target's role and file, named in error messages (``"source mesh lion0.obj"``).

        Returns
        -------
        RemeshResult

        Raises
        ------
        LandmarkError, MeshTopologyError, RegistrationError, RemeshError
        """
        t_start = time.perf_counter()
        T_V, T_F = check_mesh(target_V, target_F, name, self.require_closed)
        lm = validate_landmarks(landmarks, len(self.V), len(T_V))
        # normalise: target bounding-box centre at 0, diagonal 1
        lo, hi = T_V.min(0), T_V.max(0)
        centre, diag = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
        if diag <= 0:
            raise RemeshError(f"{name} has zero extent (all vertices coincide)")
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
        geodesic = None
        if self.geodesic_tolerance is not None:
            geodesic = GeodesicConsistency.of_meshes(self.V, self.F, T_V, T_F, lm, tolerance=self.geodesic_tolerance,
                                                     slack=self.geodesic_slack)
        target = CompatibleClosestPoints(T_V, T_F, self.cos_normal, geodesic=geodesic)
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
                w, C, ws, Bs, residual = self._correspondences(Vc, target, T_VN, T_samples)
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
                    raise RegistrationError(f"{name}: non-rigid registration diverged (non-finite "
                                            "vertex positions); check the landmarks")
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
                f"{name}: non-rigid registration did not converge: mean two-way residual {residual:.4f} "
                f"bbox diagonals > max_residual {self.max_residual:.4f} after {len(stages)} "
                f"stages (inlier fraction {stages[-1]['inliers']:.2f}); check the landmarks")

        # final surface fit (per-vertex positions, Laplacian-regularised), then projection onto
        # the target surface: compatible closest points (agreeing normal, not on the target's
        # border; the others keep their fitted position), fold repair, untangling, coverage
        Vf = Vc
        if self.fit_stiffness:
            Vf = self._fit_surface(Vc, target, T_VN, T_samples, self.fit_stiffness, self.fit_iterations)
        _, face, C, ok = target.query(Vf, vertex_normals(Vf, self.F), near=self.snap_distance,
                                      G_P=_rows(target, slice(None)))
        Vp = np.where(ok[:, None], C, Vf)
        N_before = face_normals(Vf, self.F)
        flipped, degenerate = self._bad_faces(Vp, N_before)
        for _ in range(self.repair_iterations):
            bad = ~ok
            bad[self.F[degenerate].ravel()] = True
            if not bad.any():
                break
            # move the vertices of collapsed faces and the unprojected ones to their 1-ring
            # average, then back onto the target surface where it has a compatible point (across
            # a hole the average spans it as a membrane)
            P_avg = (self._avg @ Vp)[bad]
            _, face[bad], C_b, ok[bad] = target.query(P_avg, vertex_normals(Vp, self.F)[bad],
                                                      near=self.snap_distance, G_P=_rows(target, bad))
            Vp[bad] = np.where(ok[bad][:, None], C_b, P_avg)
            flipped, degenerate = self._bad_faces(Vp, N_before)
        Vp, face, ok = self._finish(Vp, face, ok, target, T_VN, T_samples)
        degenerate = self._bad_faces(Vp, N_before)[1]
        corr = correspondence(Vp, T_V, T_F, face)
        # flipped: against the target surface (the registered positions, folded in places, are
        # no reference for the orientation)
        flipped = faces_against_surface(Vp, self.F, T_V, T_F, T_N)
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
            residual=residual, stages=stages, time_s=time.perf_counter() - t_start,
            correspondence=corr, n_unprojected=int(np.count_nonzero(~ok)))

    def carry(self, result, target_V, target_F, landmarks=None, name="target mesh"):
        """Remesh another pose of the mesh ``result`` was registered to, without registering.

        The template vertices of ``result`` are given by barycentric coordinates (and, off the
        surface, normal offsets) on the faces of the mesh it was registered to; the same
        coordinates on ``target_V`` (same faces) give the remeshed target, untangled like a
        registration's projection.

        Parameters
        ----------
        result : RemeshResult
            Of :meth:`remesh` on a mesh with faces ``target_F``.
        target_V : (p, 3) array_like
        target_F : (q, 3) array_like of int
            The faces ``result`` was registered to.
        landmarks : (L, 2) array_like of int, optional
            For the landmark error of the report.
        name : str

        Returns
        -------
        RemeshResult
            ``V_registered`` equals ``V``; ``stages`` is empty.
        """
        t_start = time.perf_counter()
        T_V, T_F = check_mesh(target_V, target_F, name, self.require_closed)
        corr = result.correspondence
        if corr is None or corr.face.max(initial=-1) >= len(T_F) or len(corr.face) != len(self.V):
            raise RemeshError(f"{name}: the remeshing carried to it was not registered to a mesh "
                              "with its connectivity")
        lo, hi = T_V.min(0), T_V.max(0)
        centre, diag = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
        if diag <= 0:
            raise RemeshError(f"{name} has zero extent (all vertices coincide)")
        T_V = (T_V - centre) / diag
        Vp = carry(corr, T_V, T_F)
        # the pose change can fold the carried mesh where the source's remeshing was off the
        # surface: the same untangling as after a registration
        target = CompatibleClosestPoints(T_V, T_F, self.cos_normal)
        Vp, face, _ = self._finish(Vp, corr.face.copy(), corr.offset == 0, target, vertex_normals(T_V, T_F), T_V,
                                   guard=True)
        corr = correspondence(Vp, T_V, T_F, face)
        T_N = target.N
        flipped = faces_against_surface(Vp, self.F, T_V, T_F, T_N)
        degenerate = face_areas(Vp, self.F) < self.degenerate_area
        d1, _, _ = _closest_points(_surface_samples(Vp, self.F), T_V, T_F)
        d2, _, _ = _closest_points(_surface_samples(T_V, T_F), Vp, self.F)
        lm_err = np.nan
        if landmarks is not None:
            lm = validate_landmarks(landmarks, len(self.V), len(T_V))
            lm_err = float(np.linalg.norm(Vp[lm[:, 0]] - T_V[lm[:, 1]], axis=1).mean())
        V = Vp * diag + centre
        return RemeshResult(
            V=V, F=self.F.copy(), V_registered=V.copy(), alignment=result.alignment,
            mean_template_to_target=float(d1.mean()), max_template_to_target=float(d1.max()),
            mean_target_to_template=float(d2.mean()), max_target_to_template=float(d2.max()),
            n_flipped=int(flipped.sum()), n_degenerate=int(degenerate.sum()), landmark_error=lm_err,
            residual=0.5 * float(d1.mean() + d2.mean()), stages=[], time_s=time.perf_counter() - t_start,
            correspondence=corr, n_unprojected=result.n_unprojected)


def faces_against_surface(V, F, S_V, S_F, S_N, pseudo=True):
    """(m,) bool: faces of the remeshed ``(V, F)`` whose normal points against the normal of the
    surface ``(S_V, S_F)`` (face normals ``S_N (q, 3)``) at the closest point of their centroid:
    the faces that are flipped on the surface they cover.

    The surface normal at a closest point on an edge or a vertex of the surface is its
    pseudo-normal (the sum of the two faces' normals, the angle-weighted vertex normal;
    Bærentzen & Aanæs 2005), not the normal of whichever incident face the closest-point query
    returns: that choice is arbitrary (tie-breaking of the search), and a centroid above a ridge
    or a crease would be counted flipped or not by it."""
    _, face, C = _closest_points(V[F].mean(axis=1), S_V, S_F)
    N = _pseudo_normals(S_V, S_F, S_N, face, C) if pseudo else S_N[face]
    return np.einsum("ij,ij->i", face_normals(V, F), N) < 0


def _pseudo_normals(S_V, S_F, S_N, face, C, tol=1e-9, cache=None):
    """Normals of the surface ``(S_V, S_F)`` (face normals ``S_N``) at the points ``C`` of the
    faces ``face``: the face normal inside a face, the sum of both faces' normals on an edge, the
    angle-weighted vertex normal at a vertex (not normalised: only their sign against a direction
    is used)."""
    S_V, S_F = np.asarray(S_V, dtype=np.float64), np.asarray(S_F, dtype=np.int64)
    tri = S_F[face]
    b = barycentric(C, S_V[tri[:, 0]], S_V[tri[:, 1]], S_V[tri[:, 2]])
    N = S_N[face].copy()
    low = b < tol
    k = low.sum(1)
    edge = np.flatnonzero(k == 1)
    if len(edge):
        # the edge opposite the vanishing coordinate; its other face by the sorted edge keys
        opp = np.argmax(low[edge], axis=1)
        a_, b_ = tri[edge, (opp + 1) % 3], tri[edge, (opp + 2) % 3]
        if cache is not None and "edge_keys" in cache:
            key, fof = cache["edge_keys"]
        else:
            E = np.concatenate([S_F[:, [0, 1]], S_F[:, [1, 2]], S_F[:, [2, 0]]])
            key = np.minimum(E[:, 0], E[:, 1]) * len(S_V) + np.maximum(E[:, 0], E[:, 1])
            fof = np.tile(np.arange(len(S_F)), 3)
            order = np.argsort(key, kind="stable")
            key, fof = key[order], fof[order]
            if cache is not None:
                cache["edge_keys"] = (key, fof)
        q = np.minimum(a_, b_) * len(S_V) + np.maximum(a_, b_)
        lo_, hi_ = np.searchsorted(key, q, "left"), np.searchsorted(key, q, "right")
        for i, (l_, h_) in enumerate(zip(lo_, hi_)):
            N[edge[i]] = S_N[fof[l_:h_]].sum(0)
    corner = np.flatnonzero(k >= 2)
    if len(corner):
        VN = None if cache is None else cache.get("vertex_normals")
        if VN is None:
            P = S_V[S_F]
            ang = np.stack([_corner_angle(P[:, j], P[:, (j + 1) % 3], P[:, (j + 2) % 3]) for j in range(3)], axis=1)
            VN = np.zeros_like(S_V)
            for j in range(3):
                np.add.at(VN, S_F[:, j], ang[:, j, None] * S_N)
            if cache is not None:
                cache["vertex_normals"] = VN
        which = np.argmax(b[corner], axis=1)
        N[corner] = VN[tri[corner, which]]
    return N


def _corner_angle(A, B, C):
    u, v = B - A, C - A
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))


def _own_intersections(X, F, target):
    """(m,) bool: faces of ``(X, F)`` in a self-intersection that is not the target's own (faces
    lying on a self-intersecting face of the target follow it, e.g. a hand through the body)."""
    from morphlib.evaluation.intersections import self_intersecting_faces

    own = getattr(target, "_self_intersecting", None)
    if own is None:
        own = target._self_intersecting = self_intersecting_faces(target.V, target.F)[1]
    mask = self_intersecting_faces(X, F)[1]
    if mask.any() and own.any():
        _, face, _ = _tree_closest(target, X[F[mask]].mean(axis=1))
        mask[np.flatnonzero(mask)[own[face]]] = False
    return mask


def _tree_closest(target, P):
    """Closest points of ``P`` on ``target``'s surface (its AABB tree built once and cached)."""
    tree = getattr(target, "_aabb", None)
    if tree is None:
        tree = target._aabb = igl.AABB()
        tree.init(target.V, target.F)
    d2, face, C = tree.squared_distance(target.V, target.F, np.ascontiguousarray(P, dtype=np.float64))
    return np.sqrt(np.maximum(d2, 0.0)), face.astype(np.int64), C


def _flipped_on(X, F, target, margin=None, plain=False):
    """:func:`faces_against_surface` of the faces ``F`` of ``X`` on ``target`` (cached tree); with
    ``margin``, the faces whose unit normal is not at least ``margin`` along the surface's (cosine:
    flipped or standing nearly on edge)."""
    _, face, C = _tree_closest(target, X[F].mean(axis=1))
    if plain:  # the normal of the face the search returns (the untangling's criterion)
        N = target.N[face]
    else:
        cache = getattr(target, "_pseudo_cache", None)
        if cache is None:
            cache = target._pseudo_cache = {}
        N = _pseudo_normals(target.V, target.F, target.N, face, C, cache=cache)
    dot = np.einsum("ij,ij->i", face_normals(X, F), N)
    if margin is None:
        return dot < 0
    return dot < margin * np.linalg.norm(N, axis=1)


def _local_distance(X, F, faces, target):
    """Two-way sampled distance between the faces ``faces`` of ``(X, F)`` and the target near
    them: their samples to the target, and the target's samples within their bounding box
    (padded by its size) to the whole of ``(X, F)``."""
    S = getattr(target, "_samples", None)
    if S is None:
        S = target._samples = _surface_samples(target.V, target.F)
    P = X[F[faces]].reshape(-1, 3)
    lo, hi = P.min(0), P.max(0)
    pad = (hi - lo).max()
    near = S[((S >= lo - pad) & (S <= hi + pad)).all(1)]
    d1 = _tree_closest(target, _surface_samples(X, F[faces])[len(X):])[0].max()
    d2 = _closest_points(near, X, F)[0].max() if len(near) else 0.0
    return max(float(d1), float(d2))


def _local_intersections(X, F, faces):
    """Intersecting face pairs (not sharing a vertex) of ``(X, F)`` with at least one face among
    ``faces``: those faces against every face whose bounding box meets theirs."""
    import igl.predicates

    T = X[F]
    lo, hi = T[faces].min(axis=(0, 1)), T[faces].max(axis=(0, 1))
    cand = np.flatnonzero(((T.min(1) <= hi) & (T.max(1) >= lo)).all(1))
    if len(cand) < 2:
        return 0
    _, pairs, _ = igl.predicates.find_self_intersections(np.ascontiguousarray(X, dtype=np.float64),
                                                         np.ascontiguousarray(F[cand]), False)
    pairs = cand[np.asarray(pairs, dtype=np.int64).reshape(-1, 2)]
    if len(pairs) == 0:
        return 0
    A, B = F[pairs[:, 0]], F[pairs[:, 1]]
    pairs = pairs[~(A[:, :, None] == B[:, None, :]).any(axis=(1, 2))]
    inside = np.zeros(len(F), dtype=bool)
    inside[faces] = True
    return int(np.count_nonzero(inside[pairs].any(axis=1)))


def _rows(target, which):
    """Template-side landmark geodesic distances of the vertices ``which`` for
    ``target.query`` (None when the target has no geodesic restriction)."""
    return None if target.geodesic is None else target.geodesic.G_template[which]


def _translation(t):
    M = np.eye(4)
    M[:3, 3] = t
    return M


def remesh_to_template(template_V, template_F, target_V, target_F, landmarks, name="target mesh", **options):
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
    name : str
        The target's role and file, named in error messages.
    **options
        Passed to :class:`CorrespondenceRemesher` (stiffness, landmark_weight, max_distance, ...).

    Returns
    -------
    RemeshResult
    """
    return CorrespondenceRemesher(template_V, template_F, **options).remesh(
        target_V, target_F, landmarks, name=name)


def remeshing_quality(input_V, input_F, remeshed_V, F, template_V):
    """The remeshing-quality figures of one input (report table, issue targets).

    Parameters
    ----------
    input_V : (p, 3), input_F : (q, 3)
        The input as read.
    remeshed_V : (n, 3), F : (m, 3)
        The remeshed input, in the input's frame (e.g. moved back by ``to_input`` of
        :func:`morphlib.foreign.inputs.remesh_inputs`).
    template_V : (n, 3)
        The database model whose connectivity ``F`` is.

    Returns
    -------
    dict
        ``self_intersections_input``, ``_template``, ``_remeshed`` (intersecting face pairs,
        :func:`morphlib.evaluation.metrics.self_intersections`), ``self_intersection_excess``: pairs of the
        remeshed input beyond the template's own, over the input's (at least 1), ``flipped_faces``
        (:func:`faces_against_surface`) and ``hausdorff``: the sampled two-way Hausdorff distance
        in units of the input's bounding-box diagonal.
    """
    from morphlib.evaluation.intersections import self_intersections

    input_V, input_F = check_mesh(input_V, input_F, "input")
    W = np.asarray(remeshed_V, dtype=np.float64)
    diag = float(np.linalg.norm(input_V.max(0) - input_V.min(0)))
    d1, _, _ = _closest_points(_surface_samples(W, F), input_V, input_F)
    d2, _, _ = _closest_points(_surface_samples(input_V, input_F), W, F)
    si_in, si_t, si_r = (self_intersections(input_V, input_F), self_intersections(template_V, F),
                         self_intersections(W, F))
    return {"self_intersections_input": si_in, "self_intersections_template": si_t,
            "self_intersections_remeshed": si_r,
            "self_intersection_excess": (si_r - si_t) / max(si_in, 1),
            "flipped_faces": int(faces_against_surface(W, F, input_V, input_F,
                                                       face_normals(input_V, input_F)).sum()),
            "hausdorff": max(float(d1.max()), float(d2.max())) / diag}

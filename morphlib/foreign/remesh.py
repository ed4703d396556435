"""Correspondence remeshing: give a new model the connectivity of the database (Sec. 3.5).

``remesh_to_template`` returns a mesh with the *template's* connectivity and the *target's*
geometry (the paper's \\hat N_S from N_S). Steps, each a module of its own that
:class:`CorrespondenceRemesher` calls in turn:

1. similarity (or affine) alignment of the template to the target from landmark pairs
   (:func:`~morphlib.foreign.registration.landmark_alignment`);
2. non-rigid ICP in the style of Amberg, Romdhani & Vetter 2007 ("Optimal step non-rigid ICP"):
   one affine map per template vertex, edge stiffness ``alpha`` lowered over a schedule, landmarks
   as soft constraints whose weight falls with the stiffness, closest-point correspondences in
   both directions (template vertex -> target surface and target vertex -> template surface) with
   outlier rejection by distance, by normal disagreement and by closest points on the border of
   the other surface (open meshes: holes, borders);
   and, optionally on by default, geodesic consistency with the landmarks (a template point only
   takes target points whose geodesic distances to the landmarks agree with its own:
   :class:`~morphlib.foreign.correspondence.GeodesicConsistency`, so registration does not jump between
   two parts that come close) (:mod:`morphlib.foreign.registration`);
3. a final surface fit of the vertex positions (two-way closest points, Laplacian-regularised)
   that follows concavities the affine registration spans (:mod:`morphlib.foreign.surface_fit`);
4. projection of every fitted vertex onto its closest point of the target surface where
   that point is compatible (agreeing normal, not on the target's border; the others keep their
   fitted position, e.g. across a hole) (:func:`~morphlib.foreign.surface_fit.project_onto_target`),
   then untangling: rounds of relaxing the vertices of
   self-intersecting and flipped faces and projecting them again; then coverage: rounds of the
   surface fit and projection taken per vertex only as far as they make no new flipped or
   self-intersecting face (flip-aware line search), which gives back the thin parts and tips
   the relaxation shrank (:mod:`morphlib.foreign.untangle`);
5. a local repair of the faces still flipped (per patch: Tutte re-embedding on the target,
   local ARAP toward the template, or local relaxation, each taken only without new flips,
   intersections or lost coverage), single vertices pulled onto target tips still uncovered and
   held-back vertices still far from the target pulled onto it, and the repair again
   (:mod:`morphlib.foreign.flip_repair`).

The closest-point queries and defect counts the stages share are in
:mod:`morphlib.foreign.surface_queries`, the mesh checks in :mod:`morphlib.foreign.mesh_checks`.

:meth:`CorrespondenceRemesher.carry` remeshes another pose of the same connectivity without a
second registration (barycentric correspondence, :mod:`morphlib.foreign.correspondence`).

All work is done in normalised coordinates (target bounding-box centre at the origin, diagonal
1), so every distance reported in :class:`RemeshResult` is in bounding-box-diagonal units.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from morphlib.errors import RemeshError
from morphlib.foreign.correspondence import (CompatibleClosestPoints, GeodesicConsistency, carry, correspondence,
                                             mesh_boundary)
from morphlib.foreign.flip_repair import pull_outliers, reach_tips, repair_flips
from morphlib.foreign.landmarks import validate_landmarks
from morphlib.foreign.mesh_checks import MeshTopology, check_mesh, mesh_topology
from morphlib.foreign.registration import (ALIGNMENTS, affine_transform, apply_transform, default_stiffness,
                                           edge_stiffness_matrix, landmark_alignment, register_nonrigid,
                                           two_way_correspondences)
from morphlib.foreign.surface_fit import fit_surface, neighbour_average_matrix, project_onto_target
from morphlib.foreign.surface_queries import faces_against_surface, faces_on_target, surface_samples
from morphlib.foreign.untangle import cover, untangle
from morphlib.geometry.closest import closest_points
from morphlib.geometry.mesh import face_areas, face_normals, vertex_normals

# the public names, importable from here as before the split into stages
__all__ = ["CorrespondenceRemesher", "MeshTopology", "RemeshResult", "affine_transform", "check_mesh",
           "default_stiffness", "faces_against_surface", "mesh_topology", "remesh_to_template", "remeshing_quality",
           "uncovered_area"]


#: a restart's move of the aligned template (normal per coordinate, target bounding-box diagonals)
RESTART_JITTER = 1e-6


@dataclass
class RemeshResult:
    """Outcome of :func:`remesh_to_template` (distances in target bounding-box diagonals).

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
    timings : dict of str -> float
        Seconds of each stage: ``registration_s`` (alignment and non-rigid ICP), ``fit_s`` (surface
        fit and projection; the carrying of :meth:`CorrespondenceRemesher.carry`), ``untangle_s``,
        ``cover_s``, ``repair_s`` (flip repair), ``tips_s`` and ``checks_s`` (the quality figures).
    correspondence : morphlib.foreign.correspondence.Correspondence
        Each template vertex on the target's faces (barycentric coordinates, normal offset): what
        :meth:`CorrespondenceRemesher.carry` evaluates on another pose of the target.
    n_unprojected : int
        Template vertices off the target surface: no compatible target point (across a hole of the
        target, or only surface of another part nearby), or held back by the coverage step.
    attempts : list of int
        Flipped faces of each remeshing :meth:`CorrespondenceRemesher.remesh` ran (its
        ``restarts``); empty for a carried remeshing.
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
    timings: dict = field(default_factory=dict)
    attempts: list = field(default_factory=list)

    @property
    def hausdorff(self):
        """Two-way Hausdorff distance (sampled) between remeshed and target, bbox diagonals."""
        return max(self.max_template_to_target, self.max_target_to_template)

    def summary(self):
        """One line with the quality numbers."""
        return (f"template->target mean {self.mean_template_to_target:.2e} max {self.max_template_to_target:.2e}, "
                f"target->template mean {self.mean_target_to_template:.2e} max {self.max_target_to_template:.2e} "
                f"(bbox diagonals); {self.n_flipped} flipped, {self.n_degenerate} degenerate faces; "
                f"landmark error {self.landmark_error:.2e}; {self.time_s:.1f} s"
                + (f" (registered {len(self.attempts)} times, flipped faces "
                   f"{' / '.join(map(str, self.attempts))}: the best kept)" if len(self.attempts) > 1 else ""))


class CorrespondenceRemesher:
    """Template-side precomputation for landmark-guided non-rigid ICP remeshing.

    Build once per database template, then :meth:`remesh` any number of targets (N_S, N_T of Sec. 3.5).

    Parameters
    ----------
    template_V : (n, 3) array_like
    template_F : (m, 3) array_like of int
    stiffness : (S,) array_like of float, optional
        Edge stiffness ``alpha`` per stage, decreasing (default
        :func:`~morphlib.foreign.registration.default_stiffness`).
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
        The final projection takes a closest point nearer than this (diagonals) whatever its
        normal (not on the target's border); farther incompatible vertices keep their registered
        position. Default 0 (off): 0.003 on lion -> cat left 70 instead of 267 vertices
        unprojected but doubled the self-intersections and did not lower the Hausdorff distance.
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
        target (:func:`~morphlib.foreign.flip_repair.repair_flips`: per patch of flipped faces and
        its rings, a Tutte re-embedding on the target surface or a local ARAP toward the
        template's shape, taken only when it lowers the flipped faces without new intersecting
        pairs or lost coverage); 0: none. The untangling and coverage steps keep judging flips by
        the plain normal of the closest face (what their schedules were set with); the repair and
        the reported count use the pseudo-normal (:func:`faces_against_surface`).
    tip_tolerance : float or None
        Between two flip repairs, target samples farther than this (diagonals) from the remeshing
        pull single vertices onto them (:func:`~morphlib.foreign.flip_repair.reach_tips`), and at
        the end vertices farther than this from the target go onto it (:func:`~morphlib.foreign.
        flip_repair.pull_outliers`), where that makes no new defect; the first repair may lose
        coverage up to twice this, the second up to this. None: neither (coverage within 0.004).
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
    restarts : int
        The non-rigid registration is chaotic: input changes of 1e-6 diagonals give another
        registration, and on lion -> cat 2 of 15 draws leave a fold of tens of faces that no
        local repair undoes (cat -> lion: 3 of 5). While a remeshing ends with more than
        ``restart_flipped`` flipped faces, it is run again, at most ``restarts`` times, each from
        the aligned template moved by :data:`RESTART_JITTER` diagonals (normal, seeded by the
        attempt: deterministic), and the remeshing with the fewest flipped faces is kept (the
        first on a tie). 0: never.
    restart_flipped : int
        Flipped faces a remeshing may end with before it is restarted (default 20: scattered
        flips of 11-12 faces were not lowered by a restart on lion -> cat; its folds had 35-57).
    verbose : bool
        A progress bar over the stages.
    """

    def __init__(self, template_V, template_F, stiffness=None, landmark_weight=1.0, symmetric_weight=1.0,
                 max_distance=0.1, max_normal_angle=60.0, gamma=1.0, iterations=10, tol=2e-4, max_residual=0.02,
                 alignment="similarity", degenerate_area=1e-10, repair_iterations=10, require_closed=False,
                 untangle_iterations=150, untangle_patience=10, snap_distance=0.0, geodesic_tolerance=0.5,
                 geodesic_slack=0.15, fit_stiffness=(1.0, 0.1, 0.01), fit_iterations=3, cover_rounds=6,
                 cover_stiffness=(0.1, 0.01), finish_rounds=1, flip_repair_rounds=3, tip_tolerance=0.004,
                 restarts=2, restart_flipped=20, verbose=False):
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
        if alignment not in ALIGNMENTS:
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
        self.restarts, self.restart_flipped = int(restarts), int(restart_flipped)
        if self.restarts < 0 or self.restart_flipped < 0:
            raise RemeshError("restarts and restart_flipped must be non-negative integers")
        self.verbose = verbose
        self.boundary = mesh_boundary(len(self.V), self.F)
        n = len(self.V)
        self._KtK = edge_stiffness_matrix(self.F, n, gamma)
        self._avg = neighbour_average_matrix(self.F, n)

    # ---------------------------------------------------------------------------------------
    # the stages with this remesher's settings (each a function of its own module)

    def _correspondences(self, Vc, target, T_VN, T_samples):
        """:func:`~morphlib.foreign.registration.two_way_correspondences` of the template
        positions ``Vc (n, 3)``: ``w (n,), C (n, 3), ws (s,), Bs (s, n), residual``."""
        return two_way_correspondences(Vc, self.F, self.boundary, target, T_VN, T_samples, self.max_distance,
                                       self.cos_normal)

    def _fit_surface(self, V, target, T_VN, T_samples, stiffness, iterations):
        """:func:`~morphlib.foreign.surface_fit.fit_surface` from ``V (n, 3)``: (n, 3)."""
        return fit_surface(V, self.F, self.boundary, self._avg, target, T_VN, T_samples, stiffness, iterations,
                           symmetric_weight=self.symmetric_weight, max_distance=self.max_distance,
                           cos_normal=self.cos_normal)

    def _untangle(self, Vp, face, ok, target, guard=False):
        """:func:`~morphlib.foreign.untangle.untangle` (``untangle_iterations``,
        ``untangle_patience``): ``Vp (n, 3), face (n,), ok (n,)``."""
        return untangle(Vp, face, ok, self.F, self._avg, target, iterations=self.untangle_iterations,
                        patience=self.untangle_patience, snap_distance=self.snap_distance, guard=guard)

    def _cover(self, Vp, target, T_VN, T_samples):
        """:func:`~morphlib.foreign.untangle.cover` (``cover_rounds`` rounds of the surface fit with
        ``cover_stiffness``, 2 iterations per stage; none without a schedule): (n, 3)."""
        rounds = self.cover_rounds if self.cover_stiffness else 0
        return cover(Vp, self.F, target,
                     lambda X: self._fit_surface(X, target, T_VN, T_samples, self.cover_stiffness, 2),
                     rounds=rounds, snap_distance=self.snap_distance)

    def _repair_flips(self, Vp, target, tolerance, **options):
        """:func:`~morphlib.foreign.flip_repair.repair_flips` toward the template's shape: (n, 3)."""
        return repair_flips(Vp, self.F, self.V, self._avg, target, tolerance, snap_distance=self.snap_distance,
                            **options)

    def _reach_tips(self, Vp, target, tolerance, rounds=3):
        """:func:`~morphlib.foreign.flip_repair.reach_tips` (not across the template's border): (n, 3)."""
        return reach_tips(Vp, self.F, self.boundary, target, tolerance, rounds=rounds)

    def _pull(self, Vp, target):
        """:func:`~morphlib.foreign.flip_repair.pull_outliers` beyond ``tip_tolerance`` (none without it)."""
        return Vp if self.tip_tolerance is None else pull_outliers(Vp, self.F, target, self.tip_tolerance,
                                                                  self.degenerate_area)

    def _finish(self, Vp, face, ok, target, T_VN, T_samples, guard=False, clock=None):
        """``finish_rounds`` rounds of untangling and coverage of a projected remeshing. The
        first untangling relaxes freely (a projection folds in places) unless ``guard`` (a carried
        remeshing); after a coverage round it is guarded (:meth:`_untangle`). Then the flip repair,
        the tips and the flip repair again. Returns the vertices (n, 3), their target faces (n,)
        and whether they lie on the target (n,); ``clock``: a :class:`Stopwatch`."""
        clock = clock or Stopwatch()
        for k in range(max(self.finish_rounds, 1)):
            Vp, face, ok = self._untangle(Vp, face, ok, target, guard=guard or k > 0)
            clock.lap("untangle_s")
            Vp = self._cover(Vp, target, T_VN, T_samples)
            face, ok = faces_on_target(Vp, target)
            clock.lap("cover_s")
        # local repair of the faces still flipped (coverage kept within twice the tip tolerance),
        # tips reached again, and a second repair that keeps the coverage within the tolerance
        tol = 0.004 if self.tip_tolerance is None else self.tip_tolerance
        if self.flip_repair_rounds > 0:
            Vp = self._repair_flips(Vp, target, 2 * tol, rounds=self.flip_repair_rounds)
            clock.lap("repair_s")
        if self.tip_tolerance is not None:
            Vp = self._reach_tips(Vp, target, self.tip_tolerance, rounds=6)
            clock.lap("tips_s")
        if self.flip_repair_rounds > 0:
            Vp = self._repair_flips(Vp, target, tol, rounds=self.flip_repair_rounds)
        if self.flip_repair_rounds > 0 or self.tip_tolerance is not None:
            face, ok = faces_on_target(Vp, target)
            clock.lap("repair_s")
        return Vp, face, ok

    # ---------------------------------------------------------------------------------------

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
            Its ``attempts`` lists the flipped faces of every remeshing run (more than one after a
            restart, ``restarts``); ``time_s`` and ``timings`` are those of all of them together.

        Raises
        ------
        LandmarkError, MeshTopologyError, RegistrationError, RemeshError
        """
        t_start = time.perf_counter()
        setup = {}  # made by the first attempt, the same for the restarts
        result = self._remesh_attempt(target_V, target_F, landmarks, name, 0, setup)
        seconds, flipped = dict(result.timings), [result.n_flipped]
        for attempt in range(1, self.restarts + 1):
            if result.n_flipped <= self.restart_flipped:
                break
            other = self._remesh_attempt(target_V, target_F, landmarks, name, attempt, setup)
            for key, value in other.timings.items():
                seconds[key] = seconds.get(key, 0.0) + value
            flipped.append(other.n_flipped)
            if other.n_flipped < result.n_flipped:
                result = other
        result.timings, result.time_s, result.attempts = seconds, time.perf_counter() - t_start, flipped
        return result

    def _target_setup(self, target_V, target_F, landmarks, name):
        """A dict of what every remeshing of one target starts from: the checked, normalised target
        (``T_V``, ``T_F``, ``centre``, ``diag``, normals ``T_N``, ``T_VN``), landmarks ``lm`` at ``Q``,
        the template's landmark alignment ``M`` and the ``target`` queries (caches shared by attempts)."""
        T_V, T_F = check_mesh(target_V, target_F, name, self.require_closed)
        lm = validate_landmarks(landmarks, len(self.V), len(T_V))
        T_V, centre, diag = _normalised(T_V, name)
        P, Q = self.V[lm[:, 0]], T_V[lm[:, 1]]
        M = landmark_alignment((P - centre) / diag, Q, self.alignment)
        geodesic = None
        if self.geodesic_tolerance is not None:
            geodesic = GeodesicConsistency.of_meshes(self.V, self.F, T_V, T_F, lm, tolerance=self.geodesic_tolerance,
                                                     slack=self.geodesic_slack)
        target = CompatibleClosestPoints(T_V, T_F, self.cos_normal, geodesic=geodesic)
        return dict(T_V=T_V, T_F=T_F, centre=centre, diag=diag, lm=lm, Q=Q, M=M, T_N=face_normals(T_V, T_F),
                    T_VN=vertex_normals(T_V, T_F), target=target)

    def _remesh_attempt(self, target_V, target_F, landmarks, name, attempt, setup=None):
        """One remeshing (:meth:`remesh`) from ``setup`` (:meth:`_target_setup`, filled in here when empty);
        ``attempt`` > 0 registers from the aligned template moved by :data:`RESTART_JITTER` (seeded by it)."""
        t_start = time.perf_counter()
        clock = Stopwatch()
        setup = {} if setup is None else setup
        if not setup:
            setup.update(self._target_setup(target_V, target_F, landmarks, name))
        T_V, T_F, centre, diag, lm, Q, M, T_N, T_VN, target = (
            setup[key] for key in ("T_V", "T_F", "centre", "diag", "lm", "Q", "M", "T_N", "T_VN", "target"))

        # 1. landmark alignment, 2. non-rigid registration
        V0 = apply_transform(M, (self.V - centre) / diag)
        if attempt:
            V0 = V0 + RESTART_JITTER * np.random.default_rng(attempt).standard_normal(V0.shape)
        T_samples = T_V
        Vc, stages, residual = register_nonrigid(
            V0, self.F, self.boundary, lm, Q, target, T_VN, T_samples, self._KtK, stiffness=self.stiffness,
            landmark_weights=self.landmark_weights, symmetric_weight=self.symmetric_weight,
            max_distance=self.max_distance, cos_normal=self.cos_normal, iterations=self.iterations, tol=self.tol,
            max_residual=self.max_residual, name=name, verbose=self.verbose)
        clock.lap("registration_s")

        # 3. final surface fit, 4. projection onto compatible closest points (agreeing normal, not
        # on the target's border), fold repair, untangling, coverage, 5. flip repair and tips
        Vf = Vc
        if self.fit_stiffness:
            Vf = self._fit_surface(Vc, target, T_VN, T_samples, self.fit_stiffness, self.fit_iterations)
        Vp, face, ok = project_onto_target(Vf, self.F, self._avg, target, snap_distance=self.snap_distance,
                                           repair_iterations=self.repair_iterations,
                                           degenerate_area=self.degenerate_area)
        clock.lap("fit_s")
        Vp, face, ok = self._finish(Vp, face, ok, target, T_VN, T_samples, clock=clock)
        corr = correspondence(Vp, T_V, T_F, face)  # carried before the outlier pull: the carry has its own
        Y = self._pull(Vp, target)
        moved = np.flatnonzero((Y != Vp).any(axis=1))
        Vp, ok[moved] = Y, faces_on_target(Y[moved], target)[1]  # a half-way move stays unprojected
        clock.lap("tips_s")
        degenerate = face_areas(Vp, self.F) < self.degenerate_area
        # flipped: against the target surface (the registered positions, folded in places, are
        # no reference for the orientation)
        flipped = faces_against_surface(Vp, self.F, T_V, T_F, T_N)
        n_flipped, n_degenerate = int(flipped.sum()), int(degenerate.sum())
        d1, _, _ = closest_points(surface_samples(Vp, self.F), T_V, T_F)
        d2, _, _ = closest_points(surface_samples(T_V, T_F), Vp, self.F)
        lm_err = float(np.linalg.norm(Vp[lm[:, 0]] - Q, axis=1).mean())
        clock.lap("checks_s")

        to_orig = lambda X_: X_ * diag + centre  # noqa: E731
        to_norm = np.diag([1 / diag, 1 / diag, 1 / diag, 1.0])
        to_norm[:3, 3] = (1 / diag) * -centre
        M_orig = np.linalg.inv(to_norm) @ M @ to_norm
        return RemeshResult(
            V=to_orig(Vp), F=self.F.copy(), V_registered=to_orig(Vc), alignment=M_orig,
            mean_template_to_target=float(d1.mean()), max_template_to_target=float(d1.max()),
            mean_target_to_template=float(d2.mean()), max_target_to_template=float(d2.max()),
            n_flipped=n_flipped, n_degenerate=n_degenerate, landmark_error=lm_err,
            residual=residual, stages=stages, time_s=time.perf_counter() - t_start,
            correspondence=corr, n_unprojected=int(np.count_nonzero(~ok)), timings=clock.seconds)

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
        clock = Stopwatch()
        T_V, T_F = check_mesh(target_V, target_F, name, self.require_closed)
        corr = result.correspondence
        if corr is None or corr.face.max(initial=-1) >= len(T_F) or len(corr.face) != len(self.V):
            raise RemeshError(f"{name}: the remeshing carried to it was not registered to a mesh "
                              "with its connectivity")
        T_V, centre, diag = _normalised(T_V, name)
        Vp = carry(corr, T_V, T_F)
        # the pose change can fold the carried mesh where the source's remeshing was off the
        # surface: the same untangling as after a registration
        target = CompatibleClosestPoints(T_V, T_F, self.cos_normal)
        clock.lap("fit_s")
        Vp, face, _ = self._finish(Vp, corr.face.copy(), corr.offset == 0, target, vertex_normals(T_V, T_F), T_V,
                                   guard=True, clock=clock)
        corr = correspondence(Vp, T_V, T_F, face)
        Vp = self._pull(Vp, target)
        clock.lap("tips_s")
        T_N = target.N
        flipped = faces_against_surface(Vp, self.F, T_V, T_F, T_N)
        degenerate = face_areas(Vp, self.F) < self.degenerate_area
        d1, _, _ = closest_points(surface_samples(Vp, self.F), T_V, T_F)
        d2, _, _ = closest_points(surface_samples(T_V, T_F), Vp, self.F)
        lm_err = np.nan
        if landmarks is not None:
            lm = validate_landmarks(landmarks, len(self.V), len(T_V))
            lm_err = float(np.linalg.norm(Vp[lm[:, 0]] - T_V[lm[:, 1]], axis=1).mean())
        clock.lap("checks_s")
        V = Vp * diag + centre
        return RemeshResult(
            V=V, F=self.F.copy(), V_registered=V.copy(), alignment=result.alignment,
            mean_template_to_target=float(d1.mean()), max_template_to_target=float(d1.max()),
            mean_target_to_template=float(d2.mean()), max_target_to_template=float(d2.max()),
            n_flipped=int(flipped.sum()), n_degenerate=int(degenerate.sum()), landmark_error=lm_err,
            residual=0.5 * float(d1.mean() + d2.mean()), stages=[], time_s=time.perf_counter() - t_start,
            correspondence=corr, n_unprojected=result.n_unprojected, timings=clock.seconds)


class Stopwatch:
    """Seconds per named stage: :meth:`lap` adds the time since the previous lap to a stage."""

    def __init__(self):
        self.seconds = {}
        self._last = time.perf_counter()

    def lap(self, stage):
        now = time.perf_counter()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - self._last
        self._last = now


def _normalised(T_V, name):
    """The target's vertices ``T_V (p, 3)`` with their bounding-box centre at the origin and
    diagonal 1, the centre (3,) and the diagonal (float); RemeshError for a zero extent."""
    lo, hi = T_V.min(0), T_V.max(0)
    centre, diag = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
    if diag <= 0:
        raise RemeshError(f"{name} has zero extent (all vertices coincide)")
    return (T_V - centre) / diag, centre, diag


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
        :func:`morphlib.evaluation.intersections.self_intersections`), ``self_intersection_excess``: pairs of the
        remeshed input beyond the template's own, over the input's (at least 1), ``flipped_faces``
        (:func:`faces_against_surface`), ``hausdorff``: the sampled two-way Hausdorff distance
        in units of the input's bounding-box diagonal, and ``uncovered_area``: the fraction of the
        input's area farther than :data:`UNCOVERED_TOLERANCE` diagonals from the remeshed input
        (:func:`uncovered_area`).
    """
    from morphlib.evaluation.intersections import self_intersections

    input_V, input_F = check_mesh(input_V, input_F, "input")
    W = np.asarray(remeshed_V, dtype=np.float64)
    diag = float(np.linalg.norm(input_V.max(0) - input_V.min(0)))
    d1, _, _ = closest_points(surface_samples(W, F), input_V, input_F)
    d2, _, _ = closest_points(surface_samples(input_V, input_F), W, F)
    uncovered = _uncovered(d2[len(input_V):], input_V, input_F, UNCOVERED_TOLERANCE * diag)
    si_in, si_t, si_r = (self_intersections(input_V, input_F), self_intersections(template_V, F),
                         self_intersections(W, F))
    return {"self_intersections_input": si_in, "self_intersections_template": si_t,
            "self_intersections_remeshed": si_r,
            "self_intersection_excess": (si_r - si_t) / max(si_in, 1),
            "flipped_faces": int(faces_against_surface(W, F, input_V, input_F,
                                                       face_normals(input_V, input_F)).sum()),
            "hausdorff": max(float(d1.max()), float(d2.max())) / diag,
            "uncovered_area": uncovered}


#: distance, in bounding-box diagonals of the input, beyond which a part of the input counts as
#: not covered by its remeshing (:func:`uncovered_area`)
UNCOVERED_TOLERANCE = 0.002


def uncovered_area(input_V, input_F, remeshed_V, F, tolerance=UNCOVERED_TOLERANCE):
    """Fraction of the input's area farther than ``tolerance`` bounding-box diagonals (of the
    input) from the remeshed surface.

    Each input face is sampled at its centroid and 3 interior points (:func:`surface_samples`);
    a face counts by the share of its samples beyond the tolerance, weighted by its area.

    Parameters
    ----------
    input_V : (p, 3), input_F : (q, 3)
        The input.
    remeshed_V : (n, 3), F : (m, 3)
        Its remeshing, in the input's frame.

    Returns
    -------
    float in [0, 1]
    """
    input_V = np.asarray(input_V, dtype=np.float64)
    input_F = np.asarray(input_F, dtype=np.int64)
    diag = float(np.linalg.norm(input_V.max(0) - input_V.min(0)))
    d, _, _ = closest_points(surface_samples(input_V, input_F)[len(input_V):], remeshed_V, F)
    return _uncovered(d, input_V, input_F, tolerance * diag)


def _uncovered(d, V, F, tolerance):
    """Area-weighted share of the face samples ``d (4 q,)`` (4 per face, face by face) beyond
    ``tolerance``: float."""
    area = face_areas(V, F)
    beyond = (np.asarray(d).reshape(len(F), 4) > tolerance).mean(axis=1)
    return float((beyond * area).sum() / max(area.sum(), 1e-300))

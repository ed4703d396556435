"""Reference-guided interpolation (Sec. 3.4, Eq. 5-6) and two-shape ARAP interpolation.

Derivation of the linear system (the printed Eq. 7 has typos). With one set of cotangent weights
``w_ij`` (taken from the mesh ``references[weights_from]``, by default the first reference, i.e.
the source) and ``e^k_ij = S_k[i] - S_k[j]``, Eq. 5 reads

    E_k = sum_i sum_{j in N_i} w_ij ||(X_i - X_j) - R_k[i] e^k_ij||^2 + gamma sum_i ||X_i - S_k[i]||^2

and Eq. 6 is ``E(t) = sum_k omega_k(t) E_k``. Each undirected edge appears twice (once from each
endpoint, with that endpoint's rotation), so for fixed rotations

    dE/dX_i = sum_k omega_k { sum_j 2 w_ij [2 (X_i - X_j) - (R_k[i] + R_k[j]) e^k_ij]
                              + 2 gamma (X_i - S_k[i]) }.

Setting it to zero and using ``sum_k omega_k = 1``:

    (2 L + gamma I) X = sum_k omega_k [ b_k + gamma S_k ],
    b_k[i] = sum_{j in N_i} w_ij (R_k[i] + R_k[j]) e^k_ij,

with ``L = diag(W 1) - W`` the cotangent Laplacian. The matrix is independent of ``t`` and of the
rotations, so it is factorised once for all frames and iterations; the gamma term is per vertex.
The rotations ``R_k[i]`` come from the SVD of ``P_k[i] = sum_j w_ij e^k_ij (X_i - X_j)^T``.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from morphlib import defaults
from morphlib.errors import MorphlibError
from morphlib.geometry.operators import ReferenceOperators
from morphlib.solvers import kernels
from morphlib.solvers.arap import ARAP_WEIGHT_CLAMP, ARAPSystem, rms_displacement
from morphlib.solvers.kernels import local_step as local_step_kernels
from morphlib.solvers.rotations import ROTATION_TOL, best_rotations_stacked, refine_rotations_stacked

#: references whose normalised weight is below this are skipped (and the rest renormalised)
WEIGHT_THRESHOLD = 1e-4


@dataclass
class FrameRecord:
    """What one call of :meth:`ReferenceGuidedInterpolator.frame` did.

    Attributes
    ----------
    t : float
    active : (K',) int
        Indices of the references used.
    omega : (K',) float
        Their normalised weights.
    displacement : list of float
        Eq. 1 form ``sqrt(mean ||X_new - X_old||^2)`` of each iteration.
    energy : list of float
        ``E(t)`` after each iteration (only when ``record_energy`` is set).
    iteration_s : list of float
        Wall-clock seconds of each iteration.
    """

    t: float
    active: np.ndarray
    omega: np.ndarray
    displacement: list = field(default_factory=list)
    energy: list = field(default_factory=list)
    iteration_s: list = field(default_factory=list)


def reference_times(references, time_spacing="uniform", power=1.0):
    """Times ``t_k`` of the references.

    Parameters
    ----------
    references : (K, n, 3)
    time_spacing : {"uniform", "distance"}
        ``"uniform"``: ``t_k = (k - 1) / (K - 1)`` (Sec. 3.4). ``"distance"``: proportional to
        the cumulative Eq. 1 distance between consecutive references, from 0 to 1.
    power : float
        With ``"distance"``: each step between consecutive references lasts ``d̄^power``
        (``1``: constant speed in Eq. 1 distance; ``0``: the uniform spacing). A power below 1
        gives a short step more time than its length: frames then linger where the path's
        references lie close together, i.e. where the database is dense in real poses, and cross
        the long steps (gaps that no database pose fills) faster.

    Returns
    -------
    (K,) float64
    """
    K = len(references)
    if K == 1:
        return np.zeros(1)
    if time_spacing == "uniform":
        return np.linspace(0.0, 1.0, K)
    if time_spacing == "distance":
        refs = np.asarray(references, dtype=np.float64)
        steps = np.sqrt(((refs[1:] - refs[:-1]) ** 2).sum(-1).mean(-1))
        if float(power) != 1.0:
            steps = steps ** float(power)
        total = steps.sum()
        if total <= 0:
            return np.linspace(0.0, 1.0, K)
        return np.concatenate([[0.0], np.cumsum(steps) / total])
    raise MorphlibError(f"unknown time_spacing {time_spacing!r} (use 'uniform' or 'distance')")


def bspline_knots(times):
    """Clamped knot vector of the C² weights of :func:`reference_weights` (``kind="bspline"``).

    Degree ``p = min(3, K - 1)``; the inner knots are averages of ``p`` consecutive reference
    times (de Boor's knot averaging), so that each basis function peaks near its reference's
    time. Returns ``(knots, p)``.
    """
    times = np.asarray(times, dtype=np.float64)
    K = len(times)
    p = min(3, K - 1)
    inner = [times[j:j + p].mean() for j in range(1, K - p)]
    return np.r_[np.zeros(p + 1), inner, np.ones(p + 1)], p


def bspline_basis(x, knots, p):
    """Values at ``x`` of every B-spline basis function of degree ``p`` on ``knots``.

    Cox-de Boor recursion on the knot span of ``x`` (Piegl and Tiller, algorithm A2.2), the
    values of ``scipy.interpolate.BSpline.design_matrix`` without importing scipy.interpolate
    (a quarter of a second of a command-line morph). ``x`` is clamped to the knot range; at its
    right end the last non-empty span is used, so a clamped basis gives its last function 1.

    Returns
    -------
    (len(knots) - p - 1,) float64
    """
    knots = np.asarray(knots, dtype=np.float64)
    n = len(knots) - p - 1
    x = min(max(float(x), knots[p]), knots[n])
    i = int(np.searchsorted(knots, x, side="right")) - 1
    i = min(max(i, p), n - 1)
    while i > p and knots[i] == knots[i + 1]:  # x at the right end: the last non-empty span
        i -= 1
    N = np.zeros(p + 1)
    N[0] = 1.0
    left, right = np.zeros(p + 1), np.zeros(p + 1)
    for j in range(1, p + 1):
        left[j] = x - knots[i + 1 - j]
        right[j] = knots[i + j] - x
        saved = 0.0
        for r in range(j):
            temp = N[r] / (right[r + 1] + left[j - r])
            N[r] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        N[j] = saved
    w = np.zeros(n)
    w[i - p:i + 1] = N
    return w


def reference_weights(t, times, eps=defaults.EPS, kind="gaussian", sharpen_endpoints=True,
                      threshold=WEIGHT_THRESHOLD):
    """Partition-of-unity weights ``omega_k(t)`` of Eq. 6, with small ones dropped.

    Parameters
    ----------
    t : float
    times : (K,) float, non-decreasing
    eps : float
        Gaussian width parameter: ``omega_k ~ exp(-eps |t - t_k|^2)``.
    kind : {"gaussian", "linear", "bspline"}
        ``"linear"``: piecewise-linear hat functions on ``times`` (interpolating).
        ``"bspline"``: the clamped cubic B-spline basis on :func:`bspline_knots`: non-negative, a
        partition of unity, C² in ``t`` (no kinks where a reference takes over), at most four
        references active at once, and exactly the source at ``t = 0`` and the target at
        ``t = 1``. ``eps`` and ``sharpen_endpoints`` do not apply.
    sharpen_endpoints : bool
        With Gaussian weights the source and target keep only about half the weight at
        ``t = 0`` and ``t = 1`` (for eps = 6 and several references), so the morph would not
        start at the source. When set, ``eps`` is replaced by ``eps / (4 t (1 - t))``: equal to
        ``eps`` at ``t = 1/2``, growing smoothly to infinity at the ends, so that
        ``omega(0)`` and ``omega(1)`` select the first and last reference alone.
    threshold : float
        Normalised weights below it are dropped and the rest renormalised.

    Returns
    -------
    active : (K',) int64
    omega : (K',) float64
        Sums to 1.
    """
    times = np.asarray(times, dtype=np.float64)
    t = float(t)
    if kind == "linear":
        K = len(times)
        if K == 1 or t <= times[0]:
            w = np.eye(K)[0]
        elif t >= times[-1]:
            w = np.eye(K)[-1]
        else:
            j = int(np.searchsorted(times, t, side="right"))
            a = (t - times[j - 1]) / max(times[j] - times[j - 1], 1e-300)
            w = np.zeros(K)
            w[j - 1], w[j] = 1.0 - a, a
    elif kind == "bspline":
        if len(times) == 1:
            w = np.ones(1)
        else:
            knots, p = bspline_knots(times)
            w = bspline_basis(min(max(t, 0.0), 1.0), knots, p)
    elif kind == "gaussian":
        e = float(eps)
        if sharpen_endpoints:
            s = 4.0 * t * (1.0 - t)
            e = np.inf if s <= 0 else e / s
        d2 = (t - times) ** 2
        if np.isinf(e):
            w = (d2 == d2.min()).astype(float)
        else:
            logits = -e * d2
            w = np.exp(logits - logits.max())
    else:
        raise MorphlibError(f"unknown weight kind {kind!r} (use 'gaussian', 'linear' or 'bspline')")
    w = w / w.sum()
    active = np.nonzero(w >= threshold)[0]
    omega = w[active] / w[active].sum()
    return active, omega


class ReferenceGuidedInterpolator:
    """In-between frames guided by a sequence of reference models (Sec. 3.4).

    Parameters
    ----------
    references : (K, n, 3) float
        ``S_1`` (source) ... ``S_K`` (target), same connectivity.
    F : (m, 3) int
    times : (K,) float, optional
        Reference times ``t_k``; default from ``time_spacing``.
    eps : float
        Gaussian weight parameter (paper: 6.0).
    gamma : float
        Per-vertex closeness weight of Eq. 5 (paper: 0.001).
    iterations : int
        Local/global iterations per frame (paper: 3 are enough).
    tol : float, optional
        Stop a frame early once an iteration moves the vertices by less than ``tol`` (Eq. 1
        form, in model units; in units of the first reference's bounding-box diagonal with
        ``relative_tol``).
    relative_tol : bool
    start : {"linear", "blend", "previous"}
        Initial positions of a frame: ``"linear"`` interpolation between the two references
        bracketing ``t`` (Sec. 3.4), the ``"blend"`` ``sum_k omega_k(t) S_k`` of the references
        weighted as in Eq. 6, or the ``"previous"`` frame computed (the blend for the first).
    time_spacing : {"uniform", "distance"}
    spacing_power : float
        Power of the step distances with ``time_spacing="distance"`` (see :func:`reference_times`).
    weight_threshold : float
        Normalised weights below it are skipped (default 1e-4).
    weights : {"gaussian", "linear", "bspline"}
        See :func:`reference_weights`.
    sharpen_endpoints : bool
        See :func:`reference_weights`; default True so that ``frame(0)`` is the source and
        ``frame(1)`` the target.
    weights_from : int
        Index of the reference whose cotangent weights define the (single) system matrix.
    clamp : float or None
        Lower bound on cotangent weights, see :class:`morphlib.solvers.arap.ARAPSystem`.
    record_energy : bool
        Also record ``E(t)`` after each iteration (costs an extra evaluation).
    warm_start : bool
        Keep each reference's rotations ``R_k`` from one local step to the next (across
        iterations and frames) and refine them by a few Newton steps
        (:func:`morphlib.solvers.rotations.refine_rotations_stacked`) instead of a fresh SVD. The rotations
        are the same optimal ones to ~1e-13, several times faster; a reference's first local
        step, and any vertex where Newton does not converge, uses the SVD. Results then depend
        on the order in which frames are computed only at round-off level.
    compiled : bool or None
        Run the local step (covariances, rotation refinement, right-hand side) with the numba
        kernels of :mod:`morphlib.solvers.kernels.local_step` instead of sparse products and vectorised
        numpy. Same results to round-off; several times faster. ``None`` (default): when numba is
        installed.

    Attributes
    ----------
    times : (K,) float64
    factor_s : float
        Seconds spent factorising ``2 L + gamma I``.
    history : list of FrameRecord
        One record per computed frame.
    """

    def __init__(self, references, F, times=None, eps=defaults.EPS, gamma=defaults.GAMMA,
                 iterations=defaults.ITERATIONS, tol=None, time_spacing=defaults.TIME_SPACING,
                 weight_threshold=WEIGHT_THRESHOLD, weights="gaussian", sharpen_endpoints=True, weights_from=0,
                 clamp=ARAP_WEIGHT_CLAMP, record_energy=False, backend="auto", warm_start=True, compiled=None,
                 relative_tol=False, start="linear", spacing_power=1.0):
        refs = np.asarray(references, dtype=np.float64)
        if refs.ndim != 3 or refs.shape[2] != 3 or len(refs) < 1:
            raise MorphlibError(f"references must have shape (K, n, 3), got {refs.shape}")
        self.references = refs
        self.K, self.n = refs.shape[:2]
        if times is None:
            self.times = reference_times(refs, time_spacing, spacing_power)
        else:
            self.times = np.asarray(times, dtype=np.float64)
            if self.times.shape != (self.K,):
                raise MorphlibError(f"times must have shape ({self.K},), got {self.times.shape}")
            if np.any(np.diff(self.times) < 0):
                raise MorphlibError("reference times must be non-decreasing")
        self.eps, self.gamma = float(eps), float(gamma)
        if start not in ("linear", "blend", "previous"):
            raise MorphlibError(f"unknown start {start!r} (use 'linear', 'blend' or 'previous')")
        self.iterations, self.start = int(iterations), start
        if tol is not None and relative_tol:
            from morphlib.geometry.mesh import bounding_box_diagonal

            tol = float(tol) * bounding_box_diagonal(refs[0])
        self.tol = tol
        self._previous = None
        self.weight_threshold, self.weights = weight_threshold, weights
        self.sharpen_endpoints = sharpen_endpoints
        self.record_energy = record_energy
        self.warm_start = bool(warm_start)
        self._rotations = {}  # reference index -> (3, n, 3) transposed stacked rotations
        self._last_reference = None  # the reference of the latest local step
        self.system = ARAPSystem(refs[weights_from], F, self.gamma, clamp=clamp, backend=backend)
        self.factor_s = self.system.factor_s
        self.compiled = kernels.AVAILABLE if compiled is None else bool(compiled)
        if self.compiled and not kernels.AVAILABLE:
            raise MorphlibError("compiled=True needs numba (pip install numba)")
        start = time.perf_counter()
        if self.compiled:
            self._ring = kernels.one_ring_csr(self.system.E, self.system.w, self.n)
            self._rest = [kernels.weighted_rest_edges(*self._ring, S) for S in refs]
            self.operators = None
        else:
            self.operators = ReferenceOperators(self.system, refs)
        self.operator_s = time.perf_counter() - start
        self.history = []

    # ------------------------------------------------------------------ weights and start
    def weights_at(self, t):
        """``(active, omega)`` of :func:`reference_weights` at time ``t``."""
        return reference_weights(t, self.times, self.eps, self.weights, self.sharpen_endpoints,
                                 self.weight_threshold)

    def blend_start(self, t):
        """``sum_k omega_k(t) S_k`` with the weights of Eq. 6. Returns (n, 3)."""
        active, omega = self.weights_at(t)
        return np.tensordot(omega, self.references[active], axes=1)

    def linear_start(self, t):
        """Linear interpolation between the two references bracketing ``t``. Returns (n, 3)."""
        T = self.times
        if self.K == 1 or t <= T[0]:
            return self.references[0].copy()
        if t >= T[-1]:
            return self.references[-1].copy()
        j = int(np.searchsorted(T, t, side="right"))
        a = (t - T[j - 1]) / max(T[j] - T[j - 1], 1e-300)
        return (1.0 - a) * self.references[j - 1] + a * self.references[j]

    # ------------------------------------------------------------------ solving
    def energy(self, X, R, active, omega):
        """``E(t)`` of Eq. 6 for positions ``X`` and stacked rotations ``R (3, K' n, 3)``."""
        Rk = R.reshape(3, len(active), self.n, 3).transpose(1, 2, 0, 3)
        rest = self.system.edge_vectors(self.references[active])
        return self.system.energy(X, Rk, rest, self.references[active], omega)

    def local_step(self, X, k):
        """Optimal rotations ``R_k[i]`` of reference ``k`` for positions ``X (n, 3)`` (Sec. 3.4).

        Maximise ``tr(R P_k[i])`` for ``P_k[i] = sum_j w_ij e^k_ij (X_i - X_j)^T``. Returns the
        ``(3, n, 3)`` transposed stacked layout ``[c, i, a] = R_k[i][a, c]`` (kept as the warm
        start of the next call when ``warm_start`` is set).
        """
        if self.compiled:
            P = np.empty((3, self.n, 3))
            local_step_kernels.covariances(self._ring[0], self._ring[1], self._rest[k], X, P)
        else:
            P = self.operators.covariance(X, k)
        R = self._rotations.get(k) if self.warm_start else None
        previous = self._rotations.get(self._last_reference) if R is None and self.compiled else None
        if previous is not None and self.warm_start:
            # a reference's first local step starts from the last reference solved (its neighbour
            # on the path, so near): Newton refinement, with SVD where it does not converge
            R = self._rotations[k] = previous.copy()
        if R is None:
            R = np.ascontiguousarray(best_rotations_stacked(P).transpose(2, 1, 0))
            self._rotations[k] = R
        elif self.compiled:
            ok = np.empty(self.n, dtype=np.bool_)
            local_step_kernels.refine_rotations(P, R, ROTATION_TOL, 8, ok)
            if not ok.all():
                bad = np.nonzero(~ok)[0]
                R[:, bad] = best_rotations_stacked(np.ascontiguousarray(P[:, bad])).transpose(2, 1, 0)
        else:
            refine_rotations_stacked(P, R, out=R)
        self._last_reference = k
        return R

    def _add_rotation_rhs(self, b, R, k, omega):
        """``b += omega * b_k(R)`` (Eq. 5-6 right-hand side of reference ``k``)."""
        if self.compiled:
            local_step_kernels.add_rotation_rhs(self._ring[0], self._ring[1], self._rest[k], R, omega, b)
        else:
            b += omega * self.operators.rotation_rhs_one(R, k)

    def frame(self, t, start=None):
        """The interpolated model at time ``t`` in [0, 1].

        Parameters
        ----------
        t : float
        start : (n, 3), optional
            Initial positions; default as set by the ``start`` option.

        Returns
        -------
        X : (n, 3) float64
            A :class:`FrameRecord` is appended to ``self.history``.
        """
        t = float(t)
        active, omega = self.weights_at(t)
        if start is not None:
            X = np.array(start, dtype=np.float64)
        elif self.start == "previous" and self._previous is not None:
            X = self._previous.copy()
        elif self.start == "linear":
            X = self.linear_start(t)
        else:
            X = self.blend_start(t)
        X = self.solve_weighted(X, active, omega, t)
        self._previous = X
        return X

    def solve_weighted(self, X, active, omega, t=float("nan")):
        """Minimise ``sum_k omega_k E_k`` (Eq. 6) over the references ``active (K',)`` with weights
        ``omega (K',)``, by local/global iterations from positions ``X (n, 3)``.

        Returns the positions (n, 3) float64; a :class:`FrameRecord` (with time ``t``) is appended
        to ``self.history``.
        """
        X = np.array(X, dtype=np.float64)
        active = np.asarray(active, dtype=np.int64)
        omega = np.asarray(omega, dtype=np.float64)
        anchor = self.gamma * np.tensordot(omega, self.references[active], axes=1)
        record = FrameRecord(t=float(t), active=active, omega=omega)
        for _ in range(self.iterations):
            tic = time.perf_counter()
            b = anchor.copy()
            for k, om in zip(active, omega):
                self._add_rotation_rhs(b, self.local_step(X, k), k, float(om))
            X_new = self.system.solve(b)
            record.iteration_s.append(time.perf_counter() - tic)
            step = rms_displacement(X_new, X)
            X = X_new
            record.displacement.append(step)
            if self.record_energy:
                R = np.concatenate([self._rotations[k].transpose(2, 1, 0) for k in active], 1)
                record.energy.append(self.energy(X, R, active, omega))
            if self.tol is not None and step < self.tol:
                break
        self.history.append(record)
        return X

    def frames(self, ts, start=None):
        """Frames at every time of ``ts`` (T,). Returns (T, n, 3) float64."""
        ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
        return np.stack([self.frame(t, start=start) for t in ts]) if len(ts) else \
            np.zeros((0, self.n, 3))

    @property
    def iterations_used(self):
        """Local/global iterations of every computed frame: list of int."""
        return [len(r.displacement) for r in self.history]

    @property
    def mean_iteration_s(self):
        """Mean wall-clock seconds of one local/global iteration over all recorded frames."""
        s = [x for r in self.history for x in r.iteration_s]
        return float(np.mean(s)) if s else float("nan")


def interpolate_references(references, F, ts, **kw):
    """One-call form: ``ReferenceGuidedInterpolator(references, F, **kw).frames(ts)``."""
    return ReferenceGuidedInterpolator(references, F, **kw).frames(ts)


def arap_interpolate_pair(V0, V1, F, t, weights="linear", **kw):
    """As-rigid-as-possible interpolation between two shapes (Eq. 5-6 with K = 2).

    Used for database upsampling (Sec. 3.2, step 1) and as the geometric ARAP baseline. By
    default the two references get the linear weights ``1 - t`` and ``t`` (pass
    ``weights="gaussian"`` for the Eq. 6 Gaussians); other keywords go to
    :class:`ReferenceGuidedInterpolator`.

    Parameters
    ----------
    V0, V1 : (n, 3) float
    F : (m, 3) int
    t : float or (T,) array

    Returns
    -------
    (n, 3) for scalar ``t``, else (T, n, 3).
    """
    interp = ReferenceGuidedInterpolator(np.stack([V0, V1]), F, weights=weights, **kw)
    if np.ndim(t) == 0:
        return interp.frame(float(t))
    return interp.frames(t)


class PairInterpolator:
    """Two-shape ARAP interpolation between any pair of one set of models, with one factorisation.

    Database upsampling (Sec. 3.2) interpolates every pair of a cluster. The models share their
    connectivity, so one system ``2 L + gamma I`` (cotangent weights of ``models[weights_from]``)
    and one set of weighted rest edges per model serve every pair; each pair then costs only its
    local/global iterations. Rotations of a model are warm-started from its previous pair
    (:class:`ReferenceGuidedInterpolator` ``warm_start``) until :meth:`reset` is called.

    Parameters
    ----------
    models : (N, n, 3) float
    F : (m, 3) int
    weights_from : int
        Model whose cotangent weights define the system.
    **kw
        ``gamma``, ``iterations``, ``tol``, ``clamp``, ``compiled``, ``backend`` of
        :class:`ReferenceGuidedInterpolator` (``eps`` and weights do not apply to a pair).
    """

    def __init__(self, models, F, weights_from=0, **kw):
        kw = {k: v for k, v in kw.items() if k not in ("eps", "weights", "time_spacing", "start")}
        self.interpolator = ReferenceGuidedInterpolator(models, F, weights_from=weights_from, **kw)
        self.factor_s = self.interpolator.factor_s

    def reset(self):
        """Forget the warm-start rotations (the next pair starts from SVD rotations)."""
        self.interpolator._rotations.clear()
        self.interpolator.history.clear()

    def pair(self, i, j, t=0.5):
        """Model ``i`` and model ``j`` interpolated at time ``t``: minimises
        ``(1 - t) E_i + t E_j`` (Eq. 5-6, two references) from the linear blend. Returns (n, 3)."""
        S = self.interpolator.references
        t = float(t)
        if t <= 0.0 or t >= 1.0:
            return S[i if t <= 0.0 else j].copy()
        return self.interpolator.solve_weighted((1.0 - t) * S[i] + t * S[j], [i, j], [1.0 - t, t], t)


def arap_interpolate_pairs(pairs_V0, pairs_V1, F, t=0.5, **kw):
    """Batch of pairwise interpolations (database upsampling): one frame per pair.

    Parameters
    ----------
    pairs_V0, pairs_V1 : (P, n, 3)
    F : (m, 3) int
    t : float

    Returns
    -------
    (P, n, 3) float64
    """
    A = np.asarray(pairs_V0, dtype=np.float64)
    B = np.asarray(pairs_V1, dtype=np.float64)
    if A.shape != B.shape:
        raise MorphlibError(f"pair stacks differ in shape: {A.shape} vs {B.shape}")
    return np.stack([arap_interpolate_pair(a, b, F, t, **kw) for a, b in zip(A, B)]) if len(A) \
        else np.zeros_like(A)

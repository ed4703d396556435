"""Space-time as-rigid-as-possible interpolation: all in-between frames solved jointly [HAWG08].

In the spirit of Huang, Adams, Wicke and Guibas 2008 [HAWG08] (the geometric baseline of the
paper's Fig. 4-10: "locally as rigid as possible and minimizes the overall movement of
vertices", with unknowns for every in-between frame). Frames ``X_0 = source``, ...,
``X_{K-1} = (aligned) target`` at times ``0 = t_0 < ... < t_{K-1} = 1`` (V (n, 3) float64,
F (m, 3) int64); the interior frames minimise (Eq. ST)

    E(X, R) = sum_{k=0}^{K-2} c_k [ sum_i sum_{j in N_i} w_ij ||(X_{k+1,i} - X_{k+1,j})
                                                      - R_{k,i} (X_{k,i} - X_{k,j})||^2
                                  + mu' sum_i ||X_{k+1,i} - X_{k,i}||^2 ]

over positions and per-(pair, vertex) rotations ``R_{k,i}``: as rigid as possible between
consecutive frames plus least vertex motion. ``w_ij`` are the cotangent weights of the source,
raised to :data:`morphlib.solvers.arap.ARAP_WEIGHT_CLAMP`; ``mu' = mu (h / l)^2`` with ``h`` the mean edge
length and ``l`` the bounding-box diagonal of the source
(:func:`morphlib.solvers.fit.relative_closeness_scale`), so that ``mu`` means the same on every mesh
resolution and scale; ``c_k = (1 / (K - 1)) / (t_{k+1} - t_k)`` (1 on a uniform grid) makes the
sum a discretisation of a time integral of squared rates, so that non-uniform times do not
reweight the path.

Time symmetry: ``||a - R b|| = ||b - R^T a||`` for a rotation ``R``, so the term with a rotation
acting from ``k + 1`` back to ``k`` has the optimal rotation ``R_{k,i}^T`` and the same value;
the energy minimised over the rotations is therefore invariant under reversing time (only the
weights ``w_ij``, taken from the source, are not) and adding the backward term would just
double it.

Local step: ``R_{k,i} = argmax tr(R P_{k,i})`` with ``P_{k,i} = sum_j w_ij (X_{k,i} - X_{k,j})
(X_{k+1,i} - X_{k+1,j})^T`` (:func:`morphlib.solvers.rotations.best_rotations_stacked`, then warm-started
Newton refinement). Global step: for fixed rotations ``E = <X, Q X>`` is quadratic in the
interior frames with a block-tridiagonal Hessian ``2 Q``. Its diagonal blocks
``2 (c_{k-1} + c_k) A``, ``A = 2 L + mu' I`` (``L`` the cotangent Laplacian), do not depend on
the rotations, but its off-diagonal blocks ``-2 c_k (D^T diag(w_e (R_{k,i} + R_{k,j})) D + mu' I)``
do (``D`` the edge-difference operator): the edges that ``R_{k,i}`` rotates are those of the
unknown frame ``k``, not of a fixed rest shape. So the joint system cannot be factorised once;
what can is its value at ``R = I``, the Kronecker product ``T (x) A`` with ``T`` the
``(K - 2) x (K - 2)`` time Laplacian of the path graph weighted by ``c_k`` (ends fixed). ``A``
is factorised once (:class:`morphlib.solvers.arap.ARAPSystem`, shared by every call and time grid),
``(T (x) A)^{-1} = T^{-1} (x) A^{-1}`` preconditions a conjugate-gradient solve of the exact
global system, warm-started at the current frames and cut after ``cg_iterations`` steps.
Every CG step lowers the quadratic, so each local/global iteration lowers the energy however
few steps are taken; the rotations between consecutive frames are close to the identity when
the frames are dense, so the preconditioner is close to the true matrix.

The local/global iterations converge linearly and slowly (as ARAP does). The default solver
(``accelerate="lbfgs"``) therefore minimises the reduced energy ``f(X) = min_R E(X, R)`` by
L-BFGS instead: by the envelope theorem its gradient is ``2 Q(R*) X`` at the optimal rotations
``R*`` (one local step and one product with ``Q``, no CG), the inverse Hessian starts from the
same rotation-free ``(2 T (x) A)^{-1}`` (one back substitution per iteration) and is corrected
from the last ``memory`` steps, as for projective dynamics [Liu, Bouaziz, Kavan 2017]; a step
is kept only when it passes an Armijo test (the full step almost always does), so the recorded
energies never increase. ``accelerate="anderson"`` keeps local/global iterations with Anderson
acceleration of the positions [Peng, Deng, Zhang, Zhang 2018] (window ``anderson``): the
extrapolated frames are kept only where their energy, with their own optimal rotations, is
below the current one (otherwise the plain iterate is taken). Both stop by the same rule: once
an accelerated step lowers the energy by less than ``tol`` times its value, a plain
local/global iteration follows, and the solve ends when that one does too.

With numba (``compiled``) the frame stacks are vertex-major inside the solver and the
covariances, rotation sums, products with ``Q`` and the L-BFGS recursion run as kernels of
:mod:`morphlib.solvers.kernels` (one pass over the one-rings each); the numpy path computes the same
quantities with sparse products.
"""

import numpy as np
import scipy.sparse as sp

from morphlib.errors import MorphlibError
from morphlib.evaluation.baselines._common import PairInterpolator
from morphlib.evaluation.baselines.poisson import start_interpolator
from morphlib.solvers import kernels
from morphlib.solvers.arap import ARAP_WEIGHT_CLAMP, ARAPSystem
from morphlib.solvers.fit import relative_closeness_scale
from morphlib.solvers.kernels import local_step as local_step_kernels
from morphlib.solvers.kernels import spacetime as spacetime_kernels
from morphlib.solvers.rotations import ROTATION_TOL, best_rotations_stacked, refine_rotations_stacked

#: times closer than this count as the same frame
_TIME_EPS = 1e-12


class SpacetimeInterpolator(PairInterpolator):
    """Space-time ARAP interpolation (Eq. ST of the module docstring) between two shapes.

    Parameters
    ----------
    source, target, F, align
        As :class:`~morphlib.evaluation.baselines._common.PairInterpolator`.
    n_frames : int, optional
        Solve the joint problem once, in ``__init__``, on the uniform grid
        ``linspace(0, 1, n_frames)``; :meth:`frames` and :meth:`frame` then return grid frames
        for times on the grid and, for any other time ``t``, solve the three-frame problem
        ``[g_lo, t, g_hi]`` between the two bracketing grid frames (started from their linear
        blend). Default: nothing is solved up front, :meth:`frames` solves its own times jointly.
    mu : float
        Weight of the vertex-motion term relative to the mesh (``mu' = mu (h / l)^2``).
    tol : float
        Stop when a plain (not extrapolated) local/global iteration lowers the energy by less
        than ``tol`` times its value.
    max_iterations : int
        At most this many local/global iterations per joint solve.
    start : {"poisson", "linear"} or interpolator
        Initial frames: :class:`~morphlib.evaluation.baselines.poisson.PoissonInterpolator` frames
        (rotation-aware, default), linear vertex interpolation, or the frames of a given
        interpolator of the same aligned pair (e.g. a shared
        :class:`~morphlib.evaluation.baselines._common.MemoizedFrames` of Poisson's).
    cg_iterations : int
        At most this many preconditioned CG steps per global step of a local/global iteration
        (2: the cheapest to convergence of the Anderson solver on a 10k-vertex morph).
    cg_tol : float
        A global step also stops once the preconditioned residual norm has fallen by this
        factor.
    anderson : int
        Window of the Anderson acceleration of ``accelerate="anderson"`` (0: plain
        local/global iterations).
    clamp : float or None
        Lower bound on the cotangent weights (see :class:`morphlib.solvers.arap.ARAPSystem`).
    backend : str
        :class:`morphlib.solvers.factorization.SparseCholesky` backend.
    compiled : bool or None
        Use the numba kernels of :mod:`morphlib.solvers.kernels` (default: when numba is installed) or
        numpy and sparse products (:func:`morphlib.solvers.rotations.refine_rotations_stacked` for the
        rotations): the same iterates to round-off.
    accelerate : {"lbfgs", "anderson"}
        L-BFGS on the reduced energy (default) or Anderson-accelerated local/global iterations
        (see the module docstring; same stopping rule).
    memory : int
        Step pairs kept by L-BFGS.

    Attributes
    ----------
    energies : list of float
        Eq. ST after each local step of the latest joint solve: ``energies[0]`` at the start
        frames (with their optimal rotations), then one value per iteration; non-increasing.
    iterations : int
        Iterations (L-BFGS steps or local/global iterations) used by the latest joint solve.
    cg_steps : int
        CG steps used by the latest joint solve (L-BFGS: only in its plain local/global
        iterations).
    accepted : int
        Iterations of the latest joint solve that kept the L-BFGS step or the Anderson
        extrapolation.
    closeness : float
        The raw motion weight ``mu'``.
    system : morphlib.solvers.arap.ARAPSystem
        Edges, clamped cotangent weights and the factorised ``A = 2 L + mu' I``.

    Notes
    -----
    :meth:`frames` returns ``ts[i] = 0`` as the source and ``ts[i] = 1`` as the (aligned) target
    exactly; times may be in any order and repeat (the solve is on the sorted distinct times
    with 0 and 1 added) but must lie in [0, 1]. :meth:`frame` ``(t)`` without ``n_frames`` is
    the three-frame problem ``[0, t, 1]``: the single frame closest to rigid from both ends, not
    the frame ``t`` of a dense joint solve (which, for a large motion, differs: rotations between
    frames far apart are poorly resolved). Ask :meth:`frames` for the whole sequence instead.
    """

    def __init__(self, source, target, F, align=True, n_frames=None, mu=0.1, tol=1e-6,
                 max_iterations=200, start="poisson", cg_iterations=2, cg_tol=1e-2,
                 anderson=5, clamp=ARAP_WEIGHT_CLAMP, backend="auto", compiled=None,
                 accelerate="lbfgs", memory=8):
        super().__init__(source, target, F, align)
        poisson = start_interpolator(start, self.source, self.target, self.F)
        if not mu > 0:
            raise MorphlibError(f"spacetime motion weight mu must be positive, got {mu}")
        if accelerate not in ("lbfgs", "anderson"):
            raise MorphlibError(f"unknown acceleration {accelerate!r} (use 'lbfgs' or 'anderson')")
        self.mu, self.tol = float(mu), float(tol)
        self.max_iterations = int(max_iterations)
        self.cg_iterations, self.cg_tol = int(cg_iterations), float(cg_tol)
        self.anderson = int(anderson)
        self.accelerate, self.memory = accelerate, int(memory)
        self.start = start if isinstance(start, str) else "given"
        self.n = len(self.source)
        self.closeness = self.mu * relative_closeness_scale(self.source, self.F)
        self.system = ARAPSystem(self.source, self.F, self.closeness, clamp=clamp, backend=backend)
        self.factor_s = self.system.factor_s
        self.compiled = kernels.AVAILABLE if compiled is None else bool(compiled)
        if self.compiled and not kernels.AVAILABLE:
            raise MorphlibError("compiled=True needs numba (pip install numba)")
        if self.compiled:  # directed one-rings of the kernels
            self._ring = kernels.one_ring_csr(self.system.E, self.system.w, self.n)
        else:  # sparse operators of the numpy path
            self._W = (sp.diags(self.system.L.diagonal()) - self.system.L).tocsr()  # weight matrix
            self._ends = abs(self.system.D).T.tocsr()  # (n, e): adds an edge quantity to both ends
        self._origin = self.source.mean(axis=0)
        self._poisson = poisson
        self.energies, self.iterations, self.cg_steps, self.accepted = [], 0, 0, 0
        self._last = None  # (grid, frames) of the latest joint solve
        self._grid = None
        if n_frames is not None:
            if int(n_frames) < 2:
                raise MorphlibError(f"n_frames must be at least 2, got {n_frames}")
            self._grid = np.linspace(0.0, 1.0, int(n_frames))
            self._grid_frames = self._solve(self._grid, self._start_frames(self._grid))

    # ------------------------------------------------------------------ interface
    def frame(self, t):
        """Frame at time ``t`` in [0, 1]: (n, 3) float64 (see the class notes)."""
        return self.frames([float(t)])[0]

    def frames(self, ts):
        """Frames at the times ``ts`` (T,), all interior times solved jointly: (T, n, 3) float64.

        Without ``n_frames`` the joint problem is solved on the distinct times of ``ts`` plus
        0 and 1; with it, see the class parameters.
        """
        ts = np.atleast_1d(np.asarray(ts, dtype=np.float64))
        if ts.ndim != 1:
            raise MorphlibError(f"times must be a 1-D sequence, got shape {ts.shape}")
        if len(ts) == 0:
            return np.empty((0,) + self.source.shape)
        if not (np.isfinite(ts).all() and ts.min() >= -_TIME_EPS and ts.max() <= 1 + _TIME_EPS):
            raise MorphlibError("spacetime interpolation needs times in [0, 1]")
        ts = np.clip(ts, 0.0, 1.0)
        if self._grid is not None:
            return np.stack([self._from_grid(t) for t in ts])
        grid = np.unique(np.concatenate([[0.0], ts, [1.0]]))
        grid = grid[np.concatenate([[True], np.diff(grid) > _TIME_EPS])]
        grid[-1] = 1.0
        if self._last is not None and np.array_equal(self._last[0], grid):
            X = self._last[1]
        else:
            X = self._solve(grid, self._start_frames(grid))
            self._last = (grid, X)
        return X[_nearest(grid, ts)].copy()

    def _from_grid(self, t):
        """Frame at ``t`` from the ``n_frames`` grid (a grid frame or a three-frame solve)."""
        g = self._grid
        k = _nearest(g, np.array([t]))[0]
        if abs(g[k] - t) <= _TIME_EPS:
            return self._grid_frames[k].copy()
        hi = int(np.searchsorted(g, t))
        lo = hi - 1
        a = (t - g[lo]) / (g[hi] - g[lo])
        X0 = np.stack([self._grid_frames[lo],
                       (1.0 - a) * self._grid_frames[lo] + a * self._grid_frames[hi],
                       self._grid_frames[hi]])
        return self._solve(np.array([g[lo], t, g[hi]]), X0)[1]

    def _start_frames(self, grid):
        """Start frames (K, n, 3) on ``grid``, with the exact source and target at the ends."""
        if self._poisson is not None:
            X = np.empty((len(grid),) + self.source.shape)
            X[1:-1] = self._poisson.frames(grid[1:-1])  # the ends are replaced anyway
        else:
            X = (1.0 - grid[:, None, None]) * self.source + grid[:, None, None] * self.target
        X[0], X[-1] = self.source, self.target
        return X

    # ------------------------------------------------------------------ the joint solve
    # Inside the solver a frame stack is component-major, (3, K, n), with the source centroid
    # at the origin: per-vertex 3x3 products then run over rows of length n, and sparse
    # operators act along the last (vertex) axis (:meth:`_along`).
    def _solve(self, grid, X):
        """:meth:`_minimise` with single-threaded BLAS.

        The only BLAS calls are tiny, memory-bound products (dot products, the ``K x K`` time
        mixing of the preconditioner on the numpy path, the Anderson Gram matrix); threading
        them only costs, up to 30 times on a busy two-core machine.
        """
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
            return self._minimise(grid, X)
        with threadpool_limits(limits=1, user_api="blas"):
            return self._minimise(grid, X)

    def _minimise(self, grid, X):
        """Minimise Eq. ST on the times ``grid`` (K,) from start frames ``X (K, n, 3)``.

        With :attr:`accelerate` ``"lbfgs"`` (:meth:`_lbfgs`) or ``"anderson"``
        (:meth:`_anderson`); either way the recorded energies never increase and the solve
        stops only after a plain local/global iteration lowered the energy by less than ``tol``
        times its value (or after ``max_iterations``).
        """
        K = len(grid)
        dt = np.diff(grid)
        if np.any(dt <= 0):
            raise MorphlibError("spacetime grid times must be strictly increasing")
        c = (grid[-1] - grid[0]) / (K - 1) / dt
        first, last = np.array(X[0], dtype=np.float64), np.array(X[-1], dtype=np.float64)
        X = np.asarray(X, dtype=np.float64) - self._origin
        X = np.ascontiguousarray(X.transpose(1, 0, 2) if self.compiled else X.transpose(2, 0, 1))
        T, E = self._local_step(X, None, c)
        self.energies = [E]
        self.iterations = self.cg_steps = self.accepted = 0
        if K > 2:
            # time Laplacian of the interior frames (path graph weighted by c, ends fixed)
            Tm = np.diag(c[:-1] + c[1:]) - np.diag(c[1:-1], 1) - np.diag(c[1:-1], -1)
            Tinv = np.linalg.inv(Tm)
            if self.accelerate == "lbfgs":
                X = self._lbfgs(X, T, E, c, Tinv)
            else:
                X = self._anderson(X, T, E, c, Tinv)
        X = (X.transpose(1, 0, 2) if self.compiled else X.transpose(1, 2, 0)) + self._origin
        X[0], X[-1] = first, last  # exactly, not up to the centring round-off
        return X

    def _plain_step(self, X, T, c, Tinv, apply_Q=None):
        """One local/global iteration from ``X`` with its optimal rotations ``T``: (X, T, E)."""
        Xg = self._global_step(X, T, c, Tinv, apply_Q)
        Tg, Eg = self._local_step(Xg, T.copy(), c)
        return Xg, Tg, Eg

    def _record(self, previous, E):
        """Append ``E`` to :attr:`energies`; True when it is below ``previous`` by ``tol``."""
        self.energies.append(E)
        self.iterations += 1
        return previous - E <= self.tol * abs(previous)

    def _lbfgs(self, X, T, E, c, Tinv):
        """L-BFGS on ``f(X) = min_R E(X, R)`` over the interior frames, from ``X`` (solver layout).

        ``f`` has the gradient ``2 Q(R*) X`` (the rotations are optimal, so their variation does
        not enter), one :meth:`_q_operator` product; the inverse Hessian starts from the
        preconditioner ``(2 T (x) A)^{-1}`` (one back substitution per iteration) and is updated
        from the last ``memory`` steps (two-loop recursion, curvature pairs with ``s . y > 0``
        only). A step is taken when it satisfies the Armijo condition, halving it otherwise
        (the full step almost always passes). When a step lowers the energy by less than
        ``tol``, a plain local/global iteration follows and the solve stops if that lowers it
        by less than ``tol`` too: the stopping rule of :meth:`_anderson`.
        """
        shape = X[:, 1:-1].shape
        N = X[:, 1:-1].size
        m = max(self.memory, 0)
        S, Y, rho = np.empty((m, N)), np.empty((m, N)), np.zeros(m)
        order = []  # rows of S, Y from the newest to the oldest
        Q = self._q_operator(T, c)
        g = 2.0 * Q(X)
        check = False
        while self.iterations < self.max_iterations:
            if check:  # judge convergence on a plain local/global iteration
                Xn, Tn, En = self._plain_step(X, T, c, Tinv, Q)
            else:
                d = self._lbfgs_direction(g, Tinv, S, Y, rho, order)
                gd = float(np.vdot(g, d))
                if not gd < 0:  # not a descent direction: restart from the preconditioner
                    order = []
                    d = self._lbfgs_direction(g, Tinv, S, Y, rho, order)
                    gd = float(np.vdot(g, d))
                step = 1.0
                for _ in range(30):
                    Xn = X.copy()
                    Xn[:, 1:-1] += step * d.reshape(shape)
                    Tn, En = self._local_step(Xn, T.copy(), c)
                    if En <= E + 1e-4 * step * gd:
                        break
                    step *= 0.5
                else:  # no decrease along d (round-off level): fall back to a plain step
                    order = []
                    check = True
                    continue
                self.accepted += 1
            Qn = self._q_operator(Tn, c)
            gn = 2.0 * Qn(Xn)
            if m:
                # the oldest row, or a free one
                slot = order[-1] if len(order) == m else min(set(range(m)) - set(order))
                order = [k for k in order if k != slot]
                s_, y_ = S[slot].reshape(shape), Y[slot].reshape(shape)
                np.subtract(Xn[:, 1:-1], X[:, 1:-1], out=s_)
                np.subtract(gn, g, out=y_)
                sy = float(np.vdot(s_, y_))
                if sy > 1e-12 * np.sqrt(float(np.vdot(s_, s_)) * float(np.vdot(y_, y_))):
                    rho[slot] = 1.0 / sy
                    order = [slot] + order
            previous = E
            X, T, E, g, Q = Xn, Tn, En, gn, Qn
            small = self._record(previous, E)
            if check and small:
                break
            check = small
        return X

    def _lbfgs_direction(self, g, Tinv, S, Y, rho, order):
        """L-BFGS direction ``-H g`` (two-loop recursion) for the gradient ``g`` (interior stack).

        ``H`` starts from ``(2 T (x) A)^{-1}`` and is updated with the pairs ``S[k], Y[k]``,
        ``rho[k] = 1 / (s_k . y_k)`` for the rows ``order`` (newest first). Returns (N,).
        """
        q = g.ravel().copy()
        alphas = np.empty(len(order))
        idx = np.array(order, dtype=np.int64)
        if self.compiled:
            spacetime_kernels.lbfgs_first_loop(S, Y, rho, idx, q, alphas)
        else:
            for t, k in enumerate(order):
                alphas[t] = rho[k] * float(np.dot(S[k], q))
                q -= alphas[t] * Y[k]
        d = self._precondition(q.reshape(g.shape), Tinv).ravel()
        d *= -0.5
        # -H g: the recursion on -q, so the signs of the alphas flip
        alphas = -alphas
        if self.compiled:
            spacetime_kernels.lbfgs_second_loop(S, Y, rho, idx, alphas, d)
        else:
            for t in range(len(order) - 1, -1, -1):
                k = order[t]
                d += (alphas[t] - rho[k] * float(np.dot(Y[k], d))) * S[k]
        return d

    def _anderson(self, X, T, E, c, Tinv):
        """Local/global iterations with Anderson acceleration [Peng et al. 2018] of the positions.

        The extrapolated frames are kept only when their energy (with their optimal rotations)
        is lower than the current one, otherwise the plain local/global iterate is taken.
        """
        m = self.anderson
        dF, dG = np.empty((m, X[:, 1:-1].size)), np.empty((m, X[:, 1:-1].size))
        gram = np.zeros((m, m))
        count = 0  # differences in the history
        f_old = g_old = None
        for _ in range(self.max_iterations):
            Xg = self._global_step(X, T, c, Tinv)
            g = Xg[:, 1:-1].ravel()
            f = g - X[:, 1:-1].ravel()
            accelerated = False
            if m and f_old is not None:
                slot = count % m
                np.subtract(f, f_old, out=dF[slot])
                np.subtract(g, g_old, out=dG[slot])
                count += 1
                h = min(count, m)
                gram[slot, :h] = gram[:h, slot] = dF[:h] @ dF[slot]
                reg = 1e-12 * np.trace(gram[:h, :h]) * np.eye(h)  # rank-deficient history
                theta = np.linalg.solve(gram[:h, :h] + reg, dF[:h] @ f)
                Xa = Xg.copy()
                Xa[:, 1:-1] -= (theta @ dG[:h]).reshape(Xa[:, 1:-1].shape)
                Ta, Ea = self._local_step(Xa, T.copy(), c)
                if Ea < E:
                    X, T, accelerated = Xa, Ta, True
                    self.accepted += 1
                else:
                    count = 0
            f_old, g_old = f, g
            if not accelerated:
                X = Xg
                T, Ea = self._local_step(X, T, c)
            previous, E = E, Ea
            if self._record(previous, E):
                if not accelerated:
                    break
                count, f_old = 0, None  # judge convergence on a plain local/global step
        return X

    def _along(self, M, Y):
        """Sparse ``M (r, s)`` applied along the last (vertex or edge) axis of ``Y (..., s)``.

        Returns (..., r).
        """
        out = M @ Y.reshape(-1, M.shape[1]).T
        return np.ascontiguousarray(out.T).reshape(Y.shape[:-1] + (M.shape[0],))

    def _local_step(self, X, T, c):
        """Optimal rotations of every pair of consecutive frames ``X (3, K, n)``, and Eq. ST.

        ``R_{k,i}`` maximises ``tr(R P_{k,i})``, ``P_{k,i} = sum_j w_ij b_ij a_ij^T`` with ``b``,
        ``a`` the edge vectors of frames ``k`` and ``k + 1``; then per pair
        ``sum_i sum_j w_ij ||a_ij - R_{k,i} b_ij||^2 = 2 sum_e w_e (|a_e|^2 + |b_e|^2)
        - 2 sum_i tr(R_{k,i} P_{k,i})`` (each undirected edge ``e`` counted from both ends).

        Parameters
        ----------
        X : (3, K, n), or (n, K, 3) when compiled
        T : (3, (K-1) n, 3) or None
            Rotations to refine in place (warm start); ``None``: fresh (by SVD, or compiled by
            Newton from the identity with SVD where that does not converge).
        c : (K-1,)

        Returns
        -------
        T : (3, (K-1) n, 3)
            Transposed stacked rotations ``T[c, k n + i, a] = R_{k,i}[a, c]``.
        E : float
            Eq. ST of ``X`` with these rotations.
        """
        K1 = X.shape[1] - 1
        if self.compiled:
            P = np.empty((3, K1 * self.n, 3))
            norms, motion = np.empty(K1 + 1), np.empty(K1)
            spacetime_kernels.spacetime_covariances(*self._ring, X.reshape(self.n, -1), P, norms, motion)
        else:
            w = self.system.w
            d = self._along(self.system.D, X)  # (3, K, e) edge vectors
            wd = w * d
            # an undirected edge gives the same outer product w b a^T to both its endpoints
            outer = wd[:, None, :-1] * d[None, :, 1:]  # (3, 3, K-1, e)
            P = self._along(self._ends, outer)  # P[a, b, k, i] = P_{k,i}[a, b]
            P = np.ascontiguousarray(P.transpose(0, 2, 3, 1)).reshape(3, K1 * self.n, 3)
            norms = 2.0 * np.einsum("ake,ake->k", wd, d)
            motion = ((X[:, 1:] - X[:, :-1]) ** 2).sum(axis=(0, 2))
        if T is None and self.compiled:
            # Newton from the identity (consecutive frames are close), SVD where that fails
            T = np.zeros(P.shape)
            T[0, :, 0] = T[1, :, 1] = T[2, :, 2] = 1.0
        if T is None:
            T = np.ascontiguousarray(best_rotations_stacked(P).transpose(2, 1, 0))
        elif self.compiled:
            ok = np.empty(P.shape[1], dtype=np.bool_)
            local_step_kernels.refine_rotations(P, T, ROTATION_TOL, 8, ok)
            if not ok.all():
                bad = np.nonzero(~ok)[0]
                R = best_rotations_stacked(np.ascontiguousarray(P[:, bad]))
                T[:, bad] = R.transpose(2, 1, 0)
        else:
            refine_rotations_stacked(P, T, out=T)
        if self.compiled:
            trace = np.empty(K1)
            spacetime_kernels.spacetime_traces(P, T, self.n, trace)
        else:
            trace = np.einsum("ckia,ckia->k", T.reshape(3, K1, self.n, 3),
                              P.reshape(3, K1, self.n, 3))
        arap = norms[1:] + norms[:-1] - 2.0 * trace
        return T, float(np.dot(c, np.maximum(arap, 0.0) + self.closeness * motion))

    def _apply_Q(self, X, R, G, c):
        """Interior rows of ``Q X`` (half the gradient of ``E = <X, Q X>``) for fixed rotations.

        With ``B_k(Y)_i = sum_j w_ij (R_{k,i} + R_{k,j}) (Y_i - Y_j) = R_{k,i} (L Y)_i
        + G_{k,i} Y_i - (W (R_k Y))_i``, ``G_{k,i} = sum_j w_ij R_{k,j}``, ``W`` the weight
        matrix, interior frame ``m`` gets

            c_{m-1} [2 L X_m - B_{m-1}(X_{m-1}) + mu' (X_m - X_{m-1})]
            + c_m [2 L X_m - B_m^T(X_{m+1}) + mu' (X_m - X_{m+1})].

        Parameters
        ----------
        X : (3, K, n)
            Full frame stack.
        R, G : (3, 3, K-1, n)
            ``R[a, b, k, i] = R_{k,i}[a, b]`` and the same for ``G``.
        c : (K-1,)

        Returns
        -------
        (3, K-2, n)
        """
        K2 = X.shape[1] - 2
        LX = self._along(self.system.L, X)
        Xa, Xb = X[:, :-2], X[:, 2:]
        ka, kb = slice(0, K2), slice(1, K2 + 1)
        u = _rotate(R, LX[:, :-2], ka) + _rotate(G, Xa, ka)
        v = _rotate(R, LX[:, 2:], kb, transpose=True) + _rotate(G, Xb, kb, transpose=True)
        Z = np.concatenate([_rotate(R, Xa, ka), _rotate(R, Xb, kb, transpose=True)], axis=1)
        WZ = self._along(self._W, Z)
        cl, cr = c[:-1, None], c[1:, None]  # pairs (m-1, m) and (m, m+1) of interior frame m
        out = (cl + cr) * (2.0 * LX[:, 1:-1] + self.closeness * X[:, 1:-1])
        out -= self.closeness * (cl * Xa + cr * Xb)
        out -= cl * (u - WZ[:, :K2]) + cr * (v - WZ[:, K2:])
        return out

    def _precondition(self, r, Tinv):
        """``(T (x) A)^{-1} r`` for interior residuals ``r (3, K-2, n)`` (``(n, K-2, 3)`` when
        compiled): ``A^{-1}`` along the vertices, ``T^{-1}`` along the frames."""
        if self.compiled:  # r (n, K-2, 3)
            z = np.empty(r.shape)
            spacetime_kernels.time_mix(Tinv, np.ascontiguousarray(r), z)
            return self.system.solve(z.reshape(self.n, -1)).reshape(r.shape)
        z = np.matmul(Tinv, r)  # T is symmetric
        z = self.system.solve(z.reshape(-1, self.n).T)
        return np.ascontiguousarray(z.T).reshape(r.shape)

    def _q_operator(self, T, c):
        """``Y -> interior rows of Q Y`` for the rotations ``T (3, (K-1) n, 3)``.

        ``Y`` a full frame stack in the solver layout, ``(3, K, n)`` or, compiled, ``(n, K, 3)``
        (:func:`morphlib.solvers.kernels.spacetime.spacetime_gradient`, one pass over the one-rings);
        the result has the same layout without the ends.
        """
        K1 = len(c)
        if self.compiled:
            R9 = np.empty((self.n, 9 * K1))
            spacetime_kernels.spacetime_vertex_rotations(T, R9)

            def apply_Q(Y):
                out = np.empty((self.n, K1 - 1, 3))
                spacetime_kernels.spacetime_gradient(*self._ring, Y.reshape(self.n, -1), R9, c, self.closeness,
                                                     out.reshape(self.n, -1))
                return out
        else:
            R = np.ascontiguousarray(T.reshape(3, K1, self.n, 3).transpose(3, 0, 1, 2))
            G = self._along(self._W, R)

            def apply_Q(Y):
                return self._apply_Q(Y, R, G, c)
        return apply_Q

    def _global_step(self, X, T, c, Tinv, apply_Q=None):
        """Preconditioned CG on the interior frames for fixed rotations, warm-started at ``X``.

        ``apply_Q``: :meth:`_q_operator` of ``T``, if already built.
        """
        if apply_Q is None:
            apply_Q = self._q_operator(T, c)
        X = X.copy()
        r = -apply_Q(X)
        z = self._precondition(r, Tinv)
        p = z
        rz = rz0 = float(np.vdot(r, z))
        padded = np.zeros(X.shape)  # search direction with zero ends
        for step in range(self.cg_iterations):
            if not (rz > 0 and rz > self.cg_tol ** 2 * rz0):
                break
            padded[:, 1:-1] = p
            q = apply_Q(padded)
            pq = float(np.vdot(p, q))
            if not pq > 0:
                break
            alpha = rz / pq
            X[:, 1:-1] += alpha * p
            self.cg_steps += 1
            if step + 1 == self.cg_iterations:
                break  # the next residual and direction would not be used
            r -= alpha * q
            z = self._precondition(r, Tinv)
            rz, rz_old = float(np.vdot(r, z)), rz
            p = z + (rz / rz_old) * p
        return X


def _rotate(R, Y, ks, transpose=False):
    """Per-vertex products ``R_{k,i} Y_i`` (or ``R_{k,i}^T Y_i``) for the pairs ``ks``.

    ``R (3, 3, K', n)`` component-major, ``Y (3, k, n)`` with ``k`` the length of ``ks``.
    Returns (3, k, n).
    """
    out = np.empty(Y.shape)
    for a in range(3):
        if transpose:
            out[a] = R[0, a, ks] * Y[0] + R[1, a, ks] * Y[1] + R[2, a, ks] * Y[2]
        else:
            out[a] = R[a, 0, ks] * Y[0] + R[a, 1, ks] * Y[1] + R[a, 2, ks] * Y[2]
    return out


def _nearest(grid, ts):
    """Index of the grid time nearest to each of ``ts`` (grid sorted): (T,) int64."""
    k = np.clip(np.searchsorted(grid, ts), 1, len(grid) - 1)
    return np.where(np.abs(grid[k - 1] - ts) <= np.abs(grid[k] - ts), k - 1, k)


def spacetime_interpolate(source, target, F, ts, align=True, **options):
    """One call: (T, n, 3) frames of :class:`SpacetimeInterpolator` at times ``ts``."""
    return SpacetimeInterpolator(source, target, F, align=align, **options).frames(ts)

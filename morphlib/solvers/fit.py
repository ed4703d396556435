"""Eq. 8 of the paper: deform a rest shape as-rigidly-as-possible towards target positions.

:class:`ARAPFit` (and the one-call :func:`arap_fit`) minimises, for a rest shape V_rest (n, 3)
float64 with faces F (m, 3) int64 and targets T (n, 3) float64,

    sum_i sum_{j in N_i} w_ij ||(X_i - X_j) - R[i] (S[i] - S[j])||^2 + c sum_i ||X_i - T_i||^2

by local/global iterations (rotations: :mod:`morphlib.solvers.rotations`, system ``2 L + c I``:
:class:`morphlib.solvers.arap.ARAPSystem`), with ``c = lambda (h / l)^2`` relative to the mesh
(:func:`relative_closeness_scale`) or the raw ``c = lambda``.
"""

import numpy as np

from morphlib import defaults
from morphlib.errors import MorphlibError
from morphlib.geometry.operators import ReferenceOperators
from morphlib.solvers.arap import ARAP_WEIGHT_CLAMP, ARAPSystem, rms_displacement
from morphlib.solvers.rotations import best_rotations_stacked, refine_rotations_stacked


class ARAPFit:
    """Eq. 8: deform a rest shape as-rigidly-as-possible towards target positions.

    Minimises ``sum_i sum_{j in N_i} w_ij ||(X_i - X_j) - R[i] (S[i] - S[j])||^2
    + c sum_i ||X_i - T_i||^2`` by local/global iterations, with the cotangent weights of the
    rest shape ``S`` and one factorisation of ``2 L + c I``.

    The closeness weight is relative to the mesh (``relative=True``, default): the two terms
    are compared as ``sum w ||strain||^2 / h^2`` against ``lam sum ||X - T||^2 / l^2`` with ``h``
    the mean edge length and ``l`` the bounding-box diagonal of the rest shape, i.e.
    ``c = lam (h / l)^2``. The paper's range ``lam in [0.2, 1]`` then means the same on every
    mesh: the fit follows the target's pose but keeps the rest shape's proportions. With the raw
    weight (``relative=False``, ``c = lam``) closeness dominates on fine meshes, because a
    change of proportions costs little strain per edge but moves vertices far: the fit copies
    the target's proportions (on the stocky character, 28% more volume than the database model
    at ``lam = 0.5``), and deformation transfer would then carry that change into every
    reference.

    Parameters
    ----------
    V_rest : (n, 3) float
    F : (m, 3) int
    lam : float
        Closeness weight lambda of Eq. 8; the paper picks it in [0.2, 1]; default 0.5.
    relative : bool
        Measure ``lam`` relative to the mesh as above (default) or use it as the raw weight.
    clamp, backend : see :class:`morphlib.solvers.arap.ARAPSystem`.

    Attributes
    ----------
    closeness : float
        The raw weight ``c`` used in the system.
    """

    def __init__(self, V_rest, F, lam=defaults.FIT_LAMBDA, relative=True, clamp=ARAP_WEIGHT_CLAMP, backend="auto"):
        self.V_rest = np.asarray(V_rest, dtype=np.float64)
        self.lam = float(lam)
        self.closeness = self.lam * relative_closeness_scale(self.V_rest, F) if relative else self.lam
        self.system = ARAPSystem(self.V_rest, F, self.closeness, clamp=clamp, backend=backend)
        self.rest_edges = self.system.edge_vectors(self.V_rest)[None]
        self.operators = ReferenceOperators(self.system, self.V_rest)
        self.history = []

    def fit(self, V_target, iterations=10, tol=None, V_init=None):
        """Run the local/global iterations.

        Parameters
        ----------
        V_target : (n, 3)
        iterations : int
            Maximum number of local/global iterations.
        tol : float, optional
            Stop when the Eq. 1 displacement of an iteration falls below ``tol``.
        V_init : (n, 3), optional
            Starting positions for the first rotation estimate; default ``V_target``.

        Returns
        -------
        X : (n, 3) float64
            Also records the per-iteration displacements in ``self.history``.
        """
        T = np.asarray(V_target, dtype=np.float64)
        if T.shape != self.V_rest.shape:
            raise MorphlibError(f"target shape {T.shape} differs from rest shape {self.V_rest.shape}")
        X = T.copy() if V_init is None else np.asarray(V_init, dtype=np.float64).copy()
        self.history = []
        R = None  # transposed stacked rotations, warm start of the next local step
        for _ in range(int(iterations)):
            P = self.operators.covariance(X, 0)
            if R is None:
                R = np.ascontiguousarray(best_rotations_stacked(P).transpose(2, 1, 0))
            else:
                refine_rotations_stacked(P, R, out=R)
            b = self.operators.rotation_rhs_one(R, 0) + self.closeness * T
            X_new = self.system.solve(b)
            step = rms_displacement(X_new, X)
            X = X_new
            self.history.append(step)
            if tol is not None and step < tol:
                break
        return X


def relative_closeness_scale(V, F):
    """``(h / l)^2``: squared mean edge length over squared bounding-box diagonal of ``V (n, 3)``."""
    from morphlib.geometry.mesh import edges

    V = np.asarray(V, dtype=np.float64)
    E = edges(F)
    h = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean()
    diag = np.linalg.norm(V.max(0) - V.min(0))
    if not diag > 0:
        raise MorphlibError("ARAP fit: the rest shape has zero extent")
    return float((h / diag) ** 2)


def arap_fit(V_rest, F, V_target, lam=defaults.FIT_LAMBDA, iterations=defaults.FIT_ITERATIONS, tol=None, V_init=None, relative=True):
    """One-call form of :class:`ARAPFit` (Eq. 8). Returns the deformed ``(n, 3)`` positions.

    ``lam`` is the closeness weight lambda of Eq. 8 (paper: [0.2, 1]; default 0.5), relative to
    the mesh unless ``relative=False`` (see :class:`ARAPFit`); large ``lam`` reproduces
    ``V_target``, ``V_target == V_rest`` returns ``V_rest``.
    """
    return ARAPFit(V_rest, F, lam=lam, relative=relative).fit(V_target, iterations=iterations, tol=tol,
                                                              V_init=V_init)

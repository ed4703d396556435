"""Poisson shape interpolation [Xu, Zhang, Wang, Bao 2006] (the paper's baseline [XZWB06]).

Per face, the deformation gradient ``J`` from the source to the (rigidly aligned) target is
computed from the triangle's two edges plus its scaled normal [Sumner-Popovic 2004], polar
decomposed into ``J = R S``; at time ``t`` the rotation is ``exp(t log R)`` and the stretch
``(1 - t) I + t S``. The axis-angle logarithms are made consistent over the face adjacency graph
(breadth-first from a seed face, each face taking the branch ``theta + 2 pi k`` along its axis
closest to its parent's), so that rotations near pi do not jump between neighbouring faces. The
frame is the least-squares fit of the interpolated gradient field (Poisson equation with the
per-face gradient operator of the source and face areas as weights), a back substitution with a
matrix factorised once; translation is fixed per connected component by the linearly
interpolated centroid of source and aligned target.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
from scipy.spatial.transform import Rotation

from morphlib.errors import MorphlibError
from morphlib.evaluation.baselines._common import PairInterpolator
from morphlib.geometry.gradients import face_frames, gradient_operator
from morphlib.geometry.mesh import _unique_pairs, face_areas
from morphlib.solvers.factorization import SparseCholesky


def deformation_gradients(V0, V1, F, degenerate=None):
    """Per-face affine map taking each source triangle (plus scaled normal) onto the target's.

    Parameters
    ----------
    V0, V1 : (n, 3) float64
        Source and target vertices.
    F : (m, 3) int64
    degenerate : (m,) bool, optional
        Faces to give the identity (default: source faces of zero area).

    Returns
    -------
    J : (m, 3, 3) float64
        ``J[f] @ [e1, e2, n0] = [e1', e2', n1]`` with ``n = (e1 x e2) / sqrt|e1 x e2|``.
    """
    X0, X1 = face_frames(V0, F), face_frames(V1, F)
    if degenerate is None:
        degenerate = face_areas(V0, F) <= 0.0
    X0[degenerate] = np.eye(3)
    J = np.linalg.solve(np.transpose(X0, (0, 2, 1)), np.transpose(X1, (0, 2, 1)))
    J = np.transpose(J, (0, 2, 1))  # J X0 = X1  <=>  X0^T J^T = X1^T
    J[degenerate] = np.eye(3)
    return J


def polar_decomposition(J):
    """Batched polar decomposition ``J = R S`` with ``R`` a proper rotation, ``S`` symmetric.

    Parameters
    ----------
    J : (m, 3, 3) float64

    Returns
    -------
    R : (m, 3, 3) float64
        ``det R = +1`` (for ``det J < 0`` the smallest singular direction is flipped, so ``S``
        then has one negative eigenvalue).
    S : (m, 3, 3) float64
    """
    from morphlib.solvers.rotations import best_rotations

    # R maximises tr(Rᵀ J) = tr(R Jᵀ): the best rotation of the covariance Jᵀ (the SVD's R = U Vᵀ,
    # its smallest singular direction flipped when det J < 0), and S = Rᵀ J
    J = np.asarray(J, dtype=np.float64)
    R = best_rotations(np.transpose(J, (0, 2, 1)))
    S = np.transpose(R, (0, 2, 1)) @ J
    return R, 0.5 * (S + np.transpose(S, (0, 2, 1)))


def face_adjacency(F):
    """Faces sharing an edge, as a symmetric sparse (m, m) matrix of ones.

    Non-manifold edges connect every pair of consecutive faces around them.
    """
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    half.sort(axis=1)
    face = np.tile(np.arange(m), 3)
    edge_id = _unique_pairs(half)[1]
    order = np.argsort(edge_id, kind="stable")
    same = edge_id[order][1:] == edge_id[order][:-1]
    a, b = face[order][:-1][same], face[order][1:][same]
    keep = a != b
    a, b = a[keep], b[keep]
    A = sp.coo_matrix((np.ones(2 * len(a)), (np.concatenate([a, b]), np.concatenate([b, a]))),
                      shape=(m, m)).tocsr()
    A.data[:] = 1.0
    return A


def consistent_rotation_logs(R, F, seed_face=None):
    """Axis-angle logarithms of per-face rotations, on consistent branches over the mesh.

    Each face's rotation vector ``omega = theta a`` (principal ``theta`` in [0, pi]) may be
    replaced by ``(theta + 2 pi k) a`` for any integer ``k``: same rotation, different
    interpolation path ``exp(t omega)``. Starting at a seed face per connected component (the face
    with the smallest rotation angle unless ``seed_face`` is given), faces are visited breadth-
    first over the edge-adjacency graph and each takes the ``k`` that puts its vector closest to
    its parent's.

    Parameters
    ----------
    R : (m, 3, 3) float64
        Proper rotations.
    F : (m, 3) int64
    seed_face : int, optional
        Seed of the component containing it (others use the smallest-angle rule).

    Returns
    -------
    omega : (m, 3) float64
    """
    omega = Rotation.from_matrix(R).as_rotvec()
    theta = np.linalg.norm(omega, axis=1)
    axis = np.divide(omega, theta[:, None], out=np.zeros_like(omega), where=theta[:, None] > 0)
    m = len(R)
    A = face_adjacency(F)
    n_comp, labels = csgraph.connected_components(A, directed=False)
    seeds = np.full(n_comp, -1)
    order = np.lexsort((theta, labels))  # by component, then by angle
    first = np.ones(m, dtype=bool)
    first[1:] = labels[order][1:] != labels[order][:-1]
    seeds[labels[order][first]] = order[first]
    if seed_face is not None:
        if not 0 <= int(seed_face) < m:
            raise MorphlibError(f"seed face {seed_face} out of range for {m} faces")
        seeds[labels[int(seed_face)]] = int(seed_face)
    # A virtual root (index m) joined to every seed turns the forest into one BFS tree.
    root = sp.coo_matrix((np.ones(n_comp), (np.full(n_comp, m), seeds)), shape=(m + 1, m + 1))
    G = sp.bmat([[A, None], [None, sp.csr_matrix((1, 1))]]).tocsr() + root + root.T
    depth, parent = csgraph.shortest_path(G, method="D", unweighted=True, directed=False,
                                          indices=m, return_predecessors=True)
    depth = depth[:m].astype(np.int64)
    parent = parent[:m]
    out = omega.copy()
    by_depth = np.argsort(depth, kind="stable")
    bounds = np.searchsorted(depth[by_depth], np.arange(2, depth.max() + 2))
    for lo, hi in zip(bounds[:-1], bounds[1:]):  # levels 2, 3, ...: seeds (level 1) keep theta
        f = by_depth[lo:hi]
        proj = np.einsum("ij,ij->i", axis[f], out[parent[f]])
        k = np.round((proj - theta[f]) / (2.0 * np.pi))
        out[f] = axis[f] * (theta[f] + 2.0 * np.pi * k)[:, None]
    return out


class PoissonInterpolator(PairInterpolator):
    """Poisson shape interpolation between a source and a (rigidly aligned) target.

    Parameters
    ----------
    source, target, F, align
        As :class:`~morphlib.evaluation.baselines._common.PairInterpolator`.
    seed_face : int, optional
        Seed face of the rotation-branch propagation (default: smallest rotation angle).

    Notes
    -----
    The setup factorises the reduced Poisson matrix ``G^T M G`` (one vertex per connected
    component removed; symmetric positive definite) once
    (:class:`morphlib.solvers.factorization.SparseCholesky`); :meth:`frame` costs ``m`` matrix
    exponentials, one sparse product and one back substitution.
    """

    def __init__(self, source, target, F, align=True, seed_face=None):
        super().__init__(source, target, F, align)
        V0, V1, F = self.source, self.target, self.F
        n = len(V0)
        area = face_areas(V0, F)
        scale = max(float(np.linalg.norm(V0.max(0) - V0.min(0))), 1e-300)
        degenerate = area <= 1e-14 * scale**2
        if degenerate.all():
            raise MorphlibError("every source face is degenerate (zero area)")
        J = deformation_gradients(V0, V1, F, degenerate)
        R, self._S = polar_decomposition(J)
        self._omega = consistent_rotation_logs(R, F, seed_face)
        self._G = gradient_operator(V0, F, degenerate)
        self._GtM = (self._G.T @ sp.diags(np.repeat(np.where(degenerate, 0.0, area), 3))).tocsr()
        self._GX = (self._G @ V0).reshape(-1, 3, 3)  # tangent projector P_f of each source face
        L = (self._GtM @ self._G).tocsr()
        # Vertex components (isolated vertices are components of their own).
        n_comp, self._labels = csgraph.connected_components(L + sp.eye(n), directed=False)
        self._counts = np.bincount(self._labels, minlength=n_comp).astype(np.float64)
        pinned = np.zeros(n, dtype=bool)
        pinned[np.unique(self._labels, return_index=True)[1]] = True
        self._free = np.nonzero(~pinned)[0]
        self._n_comp = n_comp
        self._c0 = self._centroids(V0)
        self._c1 = self._centroids(V1)
        if len(self._free):
            self._lu = SparseCholesky(L[self._free][:, self._free])

    def _centroids(self, X):
        return np.stack([np.bincount(self._labels, weights=X[:, d], minlength=self._n_comp)
                         for d in range(3)], axis=1) / self._counts[:, None]

    def gradients(self, t):
        """Interpolated per-face maps ``J(t) = exp(t log R) ((1 - t) I + t S)``: (m, 3, 3)."""
        t = float(t)
        Rt = Rotation.from_rotvec(t * self._omega).as_matrix()
        St = (1.0 - t) * np.eye(3) + t * self._S
        return Rt @ St

    def frame(self, t):
        """Frame at time ``t``: (n, 3) float64 (``t = 0`` source, ``t = 1`` aligned target)."""
        J = self.gradients(t)
        # Target gradient of the coordinate functions on face f: P_f J_f^T (Eq. of [YZX*04]).
        B = (self._GX @ np.transpose(J, (0, 2, 1))).reshape(-1, 3)
        rhs = self._GtM @ B
        X = np.zeros_like(self.source)
        if len(self._free):
            X[self._free] = self._lu.solve(np.ascontiguousarray(rhs[self._free]))
        t = float(t)
        shift = (1.0 - t) * self._c0 + t * self._c1 - self._centroids(X)
        return X + shift[self._labels]


def poisson_interpolate(source, target, F, ts, align=True, seed_face=None):
    """One call: (T, n, 3) frames of :class:`PoissonInterpolator` at times ``ts``."""
    return PoissonInterpolator(source, target, F, align=align, seed_face=seed_face).frames(ts)


def start_interpolator(start, source, target, F):
    """The start-frame interpolator of ARAP and space-time: a new
    :class:`PoissonInterpolator` for ``start="poisson"``, None for
    ``"linear"``, or ``start`` itself when it is an interpolator of the same pair (its ``.frame``
    gives the start frames). Raises MorphlibError for anything else."""
    if isinstance(start, str):
        if start == "linear":
            return None
        if start == "poisson":
            return PoissonInterpolator(source, target, F, align=False)
        raise MorphlibError(f"unknown start {start!r} (use 'poisson', 'linear' or an interpolator)")
    if not (hasattr(start, "frame") and hasattr(start, "frames")):
        raise MorphlibError(f"start must be 'poisson', 'linear' or an interpolator, not {type(start).__name__}")
    same = (np.shape(start.source) == source.shape and np.array_equal(start.source, source)
            and np.array_equal(start.target, target) and np.array_equal(start.F, F))
    if not same:
        raise MorphlibError("the start interpolator interpolates another pair (source, target or faces differ)")
    return start

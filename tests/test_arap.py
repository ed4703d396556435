import numpy as np
import pytest
import scipy.sparse as sp

from morphlib import synthetic
from morphlib.errors import MorphlibError
from morphlib.geometry import mesh as geometry, operators
from morphlib.solvers import arap, factorization, fit, rotations

METHODS = ["svd", "igl"]


def spd(rng, k=3):
    A = rng.normal(size=(k, k))
    return A @ A.T + 0.5 * np.eye(k)


@pytest.mark.parametrize("method", METHODS)
def test_best_rotations_recovers_random_rotation(method):
    rng = np.random.default_rng(0)
    Q = np.stack([synthetic.random_rotation(rng) for _ in range(50)])
    # P = sum_j w_j e_j d_j^T with d_j = Q e_j  ->  P = C Q^T
    C = np.stack([spd(rng) for _ in range(50)])
    P = C @ np.swapaxes(Q, 1, 2)
    R = rotations.best_rotations(P, method=method)
    np.testing.assert_allclose(R, Q, atol=1e-10)


@pytest.mark.parametrize("method", METHODS)
def test_best_rotations_never_reflection_and_optimal(method):
    rng = np.random.default_rng(1)
    P = rng.normal(size=(400, 3, 3))
    assert np.any(np.linalg.det(P) < 0)
    R = rotations.best_rotations(P, method=method)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-10)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-10)
    best = np.einsum("nij,nji->n", R, P)
    for _ in range(20):
        Q = synthetic.random_rotation(rng)
        assert np.all(np.einsum("ij,nji->n", Q, P) <= best + 1e-10)


@pytest.mark.parametrize("method", METHODS)
def test_reflection_fixed_by_smallest_singular_vector(method):
    P = np.diag([3.0, 2.0, -1.0])[None]
    np.testing.assert_allclose(rotations.best_rotations(P, method=method)[0], np.eye(3), atol=1e-12)
    P = np.diag([-1.0, 3.0, 2.0])[None]
    np.testing.assert_allclose(rotations.best_rotations(P, method=method)[0], np.eye(3), atol=1e-12)


def test_best_rotations_methods_agree_and_stacked_layout():
    rng = np.random.default_rng(2)
    P = rng.normal(size=(7, 3, 3))
    R = rotations.best_rotations(P, method="svd")
    np.testing.assert_allclose(rotations.best_rotations(P, method="igl"), R, atol=1e-12)
    Rs = rotations.best_rotations_stacked(P.transpose(1, 0, 2))
    np.testing.assert_allclose(Rs.transpose(1, 0, 2), R, atol=1e-12)
    with pytest.raises(MorphlibError):
        rotations.best_rotations(np.zeros((3, 2, 2)))


@pytest.mark.parametrize("backend", ["cholespy", "qdldl", "splu", "auto"])
def test_sparse_cholesky_backends(backend):
    if backend == "cholespy":
        pytest.importorskip("cholespy")
    V, F = synthetic.icosphere(2)
    A = 2 * geometry.cotangent_laplacian(V, F) + 1e-3 * sp.identity(len(V))
    rng = np.random.default_rng(3)
    B = rng.normal(size=(len(V), 3))
    S = factorization.SparseCholesky(A, backend=backend)
    np.testing.assert_allclose(A @ S.solve(B), B, atol=1e-9)
    np.testing.assert_allclose(A @ S.solve(B[:, 0]), B[:, 0], atol=1e-9)
    assert S.factor_s >= 0


def test_pattern_ldl_solves_each_matrix_of_its_pattern_as_a_direct_solve():
    pytest.importorskip("qdldl")
    import scipy.sparse.linalg as sla

    from morphlib.foreign.surface_fit import neighbour_average_matrix

    V, F = synthetic.icosphere(1)
    n = len(V)
    rng = np.random.default_rng(5)
    Lap = (sp.eye(n) - neighbour_average_matrix(F, n)).tocsr()
    LtL = Lap.T @ Lap
    solver = factorization.PatternLDL(abs(Lap).T @ abs(Lap))  # the surface fit's pattern
    for mu in (10.0, 1.0, 0.1):  # a new matrix every time, with other nonzeros: closest faces, weights
        faces = rng.integers(0, len(F), 2 * n)
        bary = rng.dirichlet(np.ones(3), 2 * n)
        Bs = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(2 * n), 3), F[faces].ravel())), shape=(2 * n, n))
        w = (rng.random(n) > 0.3).astype(np.float64)
        A = mu * LtL + sp.diags(w) + Bs.T @ Bs
        B = rng.normal(size=(n, 3))
        X = solver.solve(A, B)
        np.testing.assert_allclose(X, sla.spsolve(A.tocsc(), B), rtol=0, atol=1e-9 * np.abs(X).max())
        np.testing.assert_allclose(solver.solve(A, B[:, 0]), X[:, 0], rtol=0, atol=1e-12 * np.abs(X).max())
    assert solver.factorisations == 6
    far = int(np.argmax(((V - V[0]) ** 2).sum(1)))  # the antipode: not within two rings of vertex 0
    outside = sp.csc_matrix(([1.0, 1.0], ([0, far], [far, 0])), shape=(n, n))
    with pytest.raises(MorphlibError, match="outside the factorisation's pattern"):
        solver.solve(A + outside, B)


def test_system_laplacian_matches_geometry():
    V, F = synthetic.icosphere(2)
    system = arap.ARAPSystem(V, F, 0.5, clamp=None)
    assert abs(system.L - geometry.cotangent_laplacian(V, F)).max() < 1e-12
    clamped = arap.ARAPSystem(V, F, 0.5)
    assert clamped.w.min() >= arap.ARAP_WEIGHT_CLAMP


def test_operators_match_edge_formulas():
    refs, F = synthetic.bent_cylinder_database(np.linspace(0, 1.2, 3))
    system = arap.ARAPSystem(refs[0], F, 1e-3)
    ops = operators.ReferenceOperators(system, refs)
    rng = np.random.default_rng(4)
    X = refs[1] + 0.01 * rng.normal(size=refs[1].shape)
    rest = system.edge_vectors(refs)
    P = system.covariances(rest, X)  # (K, n, 3, 3), edge-by-edge formula
    n = system.n
    # brute force for one vertex
    i = 5
    nbrs = np.nonzero(geometry.cotangent_weights(refs[0], F, clamp=1e-3)[i].toarray()[0])[0]
    W = system.L.toarray()
    Pi = sum(-W[i, j] * np.outer(refs[2][i] - refs[2][j], X[i] - X[j]) for j in nbrs)
    np.testing.assert_allclose(P[2, i], Pi, atol=1e-12)
    S = ops.covariance_stack(X, [0, 1, 2])
    np.testing.assert_allclose(S.reshape(3, 3, n, 3).transpose(1, 2, 0, 3), P, atol=1e-12)
    R = rotations.best_rotations(P)
    omega = np.array([0.2, 0.5, 0.3])
    Rs = R.transpose(2, 0, 1, 3).reshape(3, 3 * n, 3)
    np.testing.assert_allclose(ops.rotation_rhs(Rs, [0, 1, 2], omega),
                               system.rotation_rhs(R, rest, omega), atol=1e-12)


def test_global_step_zeroes_gradient_of_energy():
    """For fixed rotations the solved positions are a stationary point of sum_k omega_k E_k."""
    refs, F = synthetic.bent_cylinder_database(np.linspace(0, 1.0, 3), n_around=6, n_along=6)
    gamma = 1e-2
    system = arap.ARAPSystem(refs[0], F, gamma)
    rest = system.edge_vectors(refs)
    rng = np.random.default_rng(5)
    R = np.stack([[synthetic.random_rotation(rng) for _ in range(system.n)] for _ in refs])
    omega = np.array([0.3, 0.3, 0.4])
    b = system.rotation_rhs(R, rest, omega) + gamma * np.tensordot(omega, refs, axes=1)
    X = system.solve(b)

    def energy(Y):
        return system.energy(Y, R, rest, refs, omega)

    h = 1e-6
    grad = np.zeros_like(X)
    for i in range(system.n):
        for c in range(3):
            Yp, Ym = X.copy(), X.copy()
            Yp[i, c] += h
            Ym[i, c] -= h
            grad[i, c] = (energy(Yp) - energy(Ym)) / (2 * h)
    # analytic gradient (2 (2L + gamma I) X - 2 b) vanishes; finite differences agree
    assert np.abs(grad).max() < 1e-6 * max(1.0, energy(X))
    Y = X + 1e-3 * rng.normal(size=X.shape)
    assert energy(Y) > energy(X)
    # and the analytic gradient formula is right away from the solution
    g_analytic = 2 * (2 * system.L @ Y + gamma * Y) - 2 * b
    Yp = Y.copy()
    Yp[3, 1] += h
    Ym = Y.copy()
    Ym[3, 1] -= h
    assert (energy(Yp) - energy(Ym)) / (2 * h) == pytest.approx(g_analytic[3, 1], rel=1e-5)


def test_arap_fit_target_equal_rest_returns_rest():
    V, F = synthetic.icosphere(2)
    np.testing.assert_allclose(fit.arap_fit(V, F, V), V, atol=1e-10)


def test_arap_fit_large_lambda_returns_target():
    V, F = synthetic.icosphere(2)
    T = V * np.array([1.3, 0.8, 1.0])
    np.testing.assert_allclose(fit.arap_fit(V, F, T, lam=1e8), T, atol=1e-6)


def test_arap_fit_rigid_target_reproduced_exactly():
    V, F = synthetic.icosphere(2)
    rng = np.random.default_rng(6)
    T = V @ synthetic.random_rotation(rng).T + np.array([0.3, -1.0, 2.0])
    np.testing.assert_allclose(fit.arap_fit(V, F, T, lam=0.5), T, atol=1e-9)


def test_arap_fit_prefers_rigidity_over_stretch():
    """With lam in [0.2, 1] a stretched target is pulled back towards rest edge lengths."""
    refs, F = synthetic.bent_cylinder_database([0.0, 0.8], n_around=8, n_along=10)
    rest = refs[0]
    target = refs[1] * np.array([1.25, 1.0, 1.0])
    fitter = fit.ARAPFit(rest, F, lam=0.5)
    X = fitter.fit(target, iterations=20)
    E = geometry.edges(F)

    def stretch(Y):
        lengths = np.linalg.norm(Y[E[:, 0]] - Y[E[:, 1]], axis=1)
        rest_lengths = np.linalg.norm(rest[E[:, 0]] - rest[E[:, 1]], axis=1)
        return np.abs(lengths / rest_lengths - 1).mean()

    assert stretch(X) < 0.5 * stretch(target)
    assert np.sqrt(((X - target) ** 2).sum(1).mean()) < 0.2
    assert len(fitter.history) == 20
    assert fitter.history[-1] < fitter.history[0]


def test_arap_fit_bad_shape():
    V, F = synthetic.icosphere(1)
    with pytest.raises(MorphlibError):
        fit.arap_fit(V, F, V[:-1])
    with pytest.raises(MorphlibError):
        arap.ARAPSystem(V, F, 0.0)


def test_arap_fit_keeps_the_rest_proportions_of_a_fine_mesh():
    """Relative lambda: a uniformly fattened target changes the pose-free fit only a little;
    the raw weight lets closeness win on a fine mesh and copies the new proportions."""
    V, F = synthetic.icosphere(4)
    T = 1.2 * V  # 1.728 x the volume, no change of pose
    vol = geometry.mesh_volume
    relative = fit.arap_fit(V, F, T, lam=0.5, iterations=10)
    raw = fit.arap_fit(V, F, T, lam=0.5, iterations=10, relative=False)
    assert vol(relative, F) / vol(V, F) < 1.05
    assert vol(raw, F) / vol(V, F) > 1.5
    assert fit.relative_closeness_scale(V, F) == pytest.approx(
        fit.relative_closeness_scale(7.0 * V, F))

"""Path optimisation (Sec. 3.3): simplex QP, Dijkstra, alternating optimisation, cvxpy reference."""

import sys
from itertools import permutations

import numpy as np
import pytest

from morphlib.errors import MorphlibError
from morphlib.offline.shape_space import cluster_shapes
from morphlib.offline.upsample import upsample_database
from morphlib.online.path import ReferencePathFinder, find_reference_path
from morphlib.solvers.graph import dijkstra_dense
from morphlib.solvers.qp import kkt_residual, simplex_qp
from morphlib.synthetic import bent_cylinder_database
from tests.conftest import real_dataset


def cvxpy_simplex_qp(Q, c):
    import cvxpy as cp

    w = cp.Variable(len(c), nonneg=True)
    L = np.linalg.cholesky(Q + 1e-12 * np.eye(len(c)) * np.trace(Q))
    prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(L.T @ w) - c @ w), [cp.sum(w) == 1])
    prob.solve(solver="CLARABEL")
    return np.asarray(w.value)


def objective(Q, c, w):
    return 0.5 * w @ Q @ w - c @ w


# ------------------------------------------------------------------ simplex QP

def test_qp_projection_onto_triangle_edge():
    P = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    m = np.array([1.0, 1.0])  # nearest point of the triangle is (0.5, 0.5)
    w, info = simplex_qp(P @ P.T, P @ m)
    assert np.allclose(w, [0.0, 0.5, 0.5], atol=1e-12)
    assert info["kkt"] < 1e-12


def test_qp_interior_and_vertex_solutions():
    P = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    w, _ = simplex_qp(P @ P.T, P @ np.array([0.2, 0.3]))  # inside: barycentric coordinates
    assert np.allclose(w, [0.5, 0.2, 0.3], atol=1e-12)
    w, _ = simplex_qp(P @ P.T, P @ np.array([-1.0, -2.0]))  # beyond the vertex (0, 0)
    assert np.allclose(w, [1.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_qp_matches_cvxpy_random(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(3, 12))
    rank = k if seed % 2 == 0 else max(1, k // 2)  # odd seeds: singular Q
    A = rng.normal(size=(rank, k))
    Q = A.T @ A
    c = rng.normal(size=k) * 2.0
    w, info = simplex_qp(Q, c)
    ref = cvxpy_simplex_qp(Q, c)
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0, abs=1e-14)
    assert info["kkt"] < 1e-10
    assert objective(Q, c, w) <= objective(Q, c, ref) + 1e-7 * (1 + abs(objective(Q, c, ref)))
    assert objective(Q, c, w) == pytest.approx(objective(Q, c, ref), rel=1e-6, abs=1e-7)


@pytest.mark.parametrize("seed", range(4))
def test_qp_matches_cvxpy_with_active_bounds(seed):
    """Nearest point of a cloud's hull to an outside point: most weights are zero."""
    rng = np.random.default_rng(100 + seed)
    P = rng.normal(size=(15, 6))
    m = 4.0 * rng.normal(size=6)
    w, info = simplex_qp(P @ P.T, P @ m)
    ref = cvxpy_simplex_qp(P @ P.T, P @ m)
    assert np.sum(w == 0) >= 8  # exact zeros on the inactive models
    assert info["kkt"] < 1e-10
    assert np.allclose(w @ P, ref @ P, atol=1e-5)
    assert np.linalg.norm(w @ P - m) <= np.linalg.norm(ref @ P - m) + 1e-9


def test_qp_duplicated_points():
    P = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    w, info = simplex_qp(P @ P.T, np.zeros(4))  # min-norm point of the segment: (0.5, 0.5)
    assert np.allclose(w @ P, [0.5, 0.5], atol=1e-12) and info["kkt"] < 1e-12


def test_kkt_residual_detects_suboptimal():
    P = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    Q, c = P @ P.T, P @ np.array([1.0, 1.0])
    assert kkt_residual(Q, c, np.array([0.0, 0.5, 0.5])) < 1e-14
    assert kkt_residual(Q, c, np.full(3, 1 / 3)) > 0.1


# ------------------------------------------------------------------ Dijkstra

def brute_force_shortest(W, s, t):
    others = [v for v in range(len(W)) if v not in (s, t)]
    best, best_path = np.inf, None
    for r in range(len(others) + 1):
        for mid in permutations(others, r):
            path = (s,) + mid + (t,)
            length = sum(W[a, b] for a, b in zip(path[:-1], path[1:]))
            if length < best:
                best, best_path = length, list(path)
    return best_path, best


@pytest.mark.parametrize("seed", range(5))
def test_dijkstra_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(7, 3))
    W = np.sum((X[:, None] - X[None]) ** 2, axis=2)  # squared distances (Eq. 4): not a metric
    if seed % 2:
        W = W + rng.random(W.shape)  # asymmetric weights
    np.fill_diagonal(W, np.inf)
    path, length = dijkstra_dense(W, 0, 6)
    ref_path, ref_length = brute_force_shortest(W, 0, 6)
    assert path == ref_path and length == pytest.approx(ref_length, rel=1e-12)


def test_dijkstra_squared_distances_prefer_midpoints():
    X = np.array([[0.0], [2.0], [1.0]])  # squared: 0→2→1 costs 1 + 1 < 4
    W = (X - X.T) ** 2
    np.fill_diagonal(W, np.inf)
    assert dijkstra_dense(W, 0, 1) == ([0, 2, 1], 2.0)


# ------------------------------------------------------------------ path optimisation

@pytest.fixture(scope="module")
def database():
    angles = np.linspace(0.0, np.pi / 2, 9)
    V, F = bent_cylinder_database(angles=angles, twist=0.6 * np.sin(2 * angles), n_around=8,
                                  n_along=10)
    up = upsample_database(V, F, interpolate=lambda a, b, F, t: (1 - t) * a + t * b,
                           show_progress=False)
    labels = cluster_shapes(up.vertices).labels
    return V, up.vertices, labels


def test_lengths_non_increasing_and_converged(database):
    V, U, labels = database
    r = find_reference_path(V[0], V[-1], U, labels)
    assert r.converged and r.iterations >= 1
    assert np.all(np.diff(r.lengths) <= 1e-12 * r.lengths[0])
    assert r.lengths[-1] < r.lengths[0]  # the weights step helps
    direct = np.mean(np.sum((V[0] - V[-1]) ** 2, axis=1))
    assert r.length < direct
    assert np.array_equal(r.references[0], V[0]) and np.array_equal(r.references[-1], V[-1])
    assert len(set(r.clusters.tolist())) == len(r.clusters)  # at most one node per cluster


def test_references_are_convex_combinations_and_length_consistent(database):
    V, U, labels = database
    r = find_reference_path(V[0], V[-1], U, labels)
    for ref, members, w, k in zip(r.references[1:-1], r.members, r.weights, r.clusters):
        assert np.all(w >= 0) and w.sum() == pytest.approx(1.0, abs=1e-12)
        assert np.all(labels[members] == k)
        assert np.allclose(ref, np.tensordot(w, U[members], axes=1), atol=1e-12)
    steps = np.sum((r.references[1:] - r.references[:-1]) ** 2, axis=(1, 2)) / U.shape[1]
    assert steps.sum() == pytest.approx(r.length, rel=1e-9)


def test_fast_matches_cvxpy(database):
    V, U, labels = database
    finder = ReferencePathFinder(U, labels)
    for s, t in [(1, -2), (0, -1)]:
        fast = finder.find(V[s], V[t], solver="fast")
        ref = finder.find(V[s], V[t], solver="cvxpy")
        assert fast.paths == ref.paths and fast.converged and ref.converged
        # the same optimum, iteration by iteration (the bar is 1e-6 on the final length)
        assert np.allclose(fast.lengths, ref.lengths, rtol=1e-9, atol=0.0)
        assert np.all(np.diff(ref.lengths) <= 1e-12 * ref.lengths[0])
        assert np.allclose(fast.references, ref.references, rtol=0.0, atol=1e-9)


def test_cvxpy_solver_without_cvxpy_says_how_to_install(database, monkeypatch):
    V, U, labels = database
    finder = ReferencePathFinder(U, labels)
    monkeypatch.setitem(sys.modules, "cvxpy", None)  # "import cvxpy" now raises ImportError
    with pytest.raises(MorphlibError, match=r"pip install 'morphlib\[reference\]'"):
        finder.find(V[0], V[-1], solver="cvxpy")
    assert finder.find(V[0], V[-1]).converged  # the fast solver does not need it


def test_optimal_weights_satisfy_block_optimality(database):
    """At convergence each reference is the projection of its neighbours' midpoint."""
    V, U, labels = database
    r = find_reference_path(V[0], V[-1], U, labels, tol=1e-14, max_iterations=400)
    n = U.shape[1]
    for p in range(1, len(r.references) - 1):
        Y = U[r.members[p - 1]].reshape(len(r.members[p - 1]), -1)
        mid = 0.5 * (r.references[p - 1] + r.references[p + 1]).ravel()
        w, _ = simplex_qp(Y @ Y.T, Y @ mid)
        best = np.sum((w @ Y - mid) ** 2) / n
        mine = np.sum((r.weights[p - 1] @ Y - mid) ** 2) / n
        assert mine <= best + 1e-6 * r.length


def test_discrete_path_uses_database_members(database):
    V, U, labels = database
    r = find_reference_path(V[0], V[-1], U, labels, local_spaces=False)
    assert len(r.clusters) >= 1 and len(r.lengths) == 1
    for ref, members, w, k in zip(r.references[1:-1], r.members, r.weights, r.clusters):
        assert len(members) == 1 and np.array_equal(w, [1.0])
        assert np.array_equal(ref, U[members[0]]) and labels[members[0]] == k
    steps = np.sum((r.references[1:] - r.references[:-1]) ** 2, axis=(1, 2)) / U.shape[1]
    assert steps.sum() == pytest.approx(r.length, rel=1e-9)
    # the source is a database member: its copy must not appear as a zero-length detour
    assert not any(np.array_equal(ref, V[0]) for ref in r.references[1:-1])


def test_external_source_and_target(database):
    V, U, labels = database
    rng = np.random.default_rng(0)
    S = V[0] + 1e-3 * rng.normal(size=V[0].shape)
    T = V[-1] + 1e-3 * rng.normal(size=V[0].shape)
    r = find_reference_path(S, T, U, labels)
    assert np.array_equal(r.references[0], S) and np.array_equal(r.references[-1], T)
    assert np.all(np.diff(r.lengths) <= 1e-12 * r.lengths[0]) and r.n_references >= 1


def test_far_database_gives_direct_path(database):
    V, U, labels = database
    r = find_reference_path(V[0], V[-1], U + 100.0, labels)
    assert r.n_references == 0 and len(r.references) == 2
    assert r.length == pytest.approx(np.mean(np.sum((V[0] - V[-1]) ** 2, axis=1)), rel=1e-9)


def test_precomputed_gram_gives_same_path(database):
    V, U, labels = database
    X = U.reshape(len(U), -1)
    a = find_reference_path(V[0], V[-1], U, labels)
    b = find_reference_path(V[0], V[-1], U, labels, gram=X @ X.T)
    assert a.paths == b.paths and np.allclose(a.lengths, b.lengths, rtol=1e-9)


def test_deterministic(database):
    V, U, labels = database
    a = find_reference_path(V[0], V[-1], U, labels)
    b = find_reference_path(V[0], V[-1], U, labels)
    assert a.paths == b.paths and np.array_equal(a.lengths, b.lengths)
    assert np.array_equal(a.references, b.references)


def test_bad_input_raises(database):
    V, U, labels = database
    with pytest.raises(MorphlibError):
        find_reference_path(V[0], V[-1], U, labels, solver="gurobi")
    with pytest.raises(MorphlibError):
        find_reference_path(V[0][:-1], V[-1], U, labels)
    with pytest.raises(MorphlibError):
        find_reference_path(V[0], V[-1], U, labels[:-1])


@pytest.fixture(scope="module")
def horse_finder():
    V = np.load(real_dataset("sumner_horse_gallop"))["vertices"].astype(np.float64)
    return V, ReferencePathFinder(V, cluster_shapes(V).labels)


@pytest.mark.realdata
def test_horse_path_fast(horse_finder):
    V, finder = horse_finder
    r = finder.find(V[0], V[24])
    assert r.converged and np.all(np.diff(r.lengths) <= 1e-12 * r.lengths[0])
    discrete = finder.find(V[0], V[24], local_spaces=False)
    assert discrete.length <= np.mean(np.sum((V[0] - V[24]) ** 2, axis=1)) + 1e-15


@pytest.mark.realdata
def test_horse_path_cvxpy_reaches_the_same_optimum(horse_finder):
    # 3n = 25293 rows: with the two-term objective, Clarabel stopped 9e-8 above one cluster's
    # optimum, and the alternation ended 1.6e-5 (relative) longer than the exact solver's
    V, finder = horse_finder
    fast = finder.find(V[6], V[12])
    ref = finder.find(V[6], V[12], solver="cvxpy")
    assert fast.paths == ref.paths and fast.converged and ref.converged
    assert np.allclose(fast.lengths, ref.lengths, rtol=1e-9, atol=0.0)
    assert np.abs(fast.references - ref.references).max() < 1e-9

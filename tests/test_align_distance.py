import numpy as np
import pytest

from morphlib.geometry.align import align_database, align_to, procrustes, rigid_align
from morphlib.offline.distance import distance_matrix, pairwise_sq_distance, rank_fit, rank_function
from morphlib.synthetic import bent_cylinder_database, icosphere, random_rotation


def test_procrustes_recovers_random_rigid_motion():
    rng = np.random.default_rng(42)
    for _ in range(20):
        X = rng.normal(size=(40, 3))
        R, t = random_rotation(rng), rng.normal(scale=5, size=3)
        R_est, t_est = procrustes(X, X @ R.T + t)
        assert np.abs(R_est - R).max() < 1e-10
        assert np.abs(t_est - t).max() < 1e-10
        assert np.linalg.det(R_est) > 0


def test_procrustes_never_reflects():
    V, _ = icosphere(1)
    mirrored = V * np.array([-1.0, 1.0, 1.0])
    R, _ = procrustes(V, mirrored)
    assert np.isclose(np.linalg.det(R), 1.0)


def test_procrustes_does_not_scale():
    V, _ = icosphere(1)
    aligned = rigid_align(V, 2.0 * V)
    np.testing.assert_allclose(np.linalg.norm(aligned, axis=1), 1.0, atol=1e-12)


def test_align_database_undoes_rigid_motions():
    rng = np.random.default_rng(3)
    models, _ = bent_cylinder_database()
    moved = np.stack([m @ random_rotation(rng).T + rng.normal(size=3) for m in models])
    moved[0] = models[0]
    aligned, R, t = align_database(moved, reference=0)
    np.testing.assert_allclose(aligned, align_to(moved, models[0]), atol=1e-12)
    # Each model goes back to its unmoved pose up to the rigid motion that best fits model 0,
    # which is the identity for the unmoved database: compare against aligning the originals.
    np.testing.assert_allclose(aligned, align_to(models, models[0]), atol=1e-9)
    np.testing.assert_allclose(np.einsum("kij,kil->kjl", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)


def brute_force_dbar(vertices):
    N = len(vertices)
    out = np.zeros((N, N))
    for i in range(N):
        for j in range(N):
            out[i, j] = np.sqrt(np.sum((vertices[i] - vertices[j]) ** 2) / vertices.shape[1])
    return out


def test_distance_matrix_equals_brute_force():
    rng = np.random.default_rng(0)
    vertices = rng.normal(size=(9, 50, 3)) + 10.0  # offset: cancellation in the Gram form
    np.testing.assert_allclose(distance_matrix(vertices), brute_force_dbar(vertices), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(distance_matrix(vertices, squared=True), brute_force_dbar(vertices) ** 2,
                               rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(pairwise_sq_distance(vertices[:3], vertices), brute_force_dbar(vertices)[:3] ** 2,
                               rtol=1e-9, atol=1e-9)


def test_rank_fit_of_exact_quadratic_is_exact():
    # distances whose rank function is exactly F(d) = d² / d_max²: d_k = sqrt(k / P)
    N = 12
    P = N * (N - 1) // 2
    d = np.sqrt(np.arange(1, P + 1) / P)
    dbar = np.zeros((N, N))
    dbar[np.triu_indices(N, 1)] = np.random.default_rng(0).permutation(d)
    dbar = dbar + dbar.T
    sorted_d, rank = rank_function(dbar)
    np.testing.assert_allclose(sorted_d, d)
    fit = rank_fit(dbar, fit_fraction=1.0)
    assert fit["a"] == pytest.approx(1.0)
    assert fit["rmse"] < 1e-12 and fit["pairs"] == P

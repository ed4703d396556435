"""The numba local-step kernels against the sparse/numpy operators they replace."""

import numpy as np
import pytest

from morphlib import synthetic
from morphlib.geometry.operators import ReferenceOperators
from morphlib.solvers.arap import ARAPSystem
from morphlib.solvers.kernels import local_step as local_step_kernels
from morphlib.solvers.rotations import best_rotations_stacked

kernels = pytest.importorskip("morphlib.solvers.kernels")
if not kernels.AVAILABLE:
    pytest.skip("numba is not installed", allow_module_level=True)


def test_numba_is_imported_on_the_first_kernel_use_not_with_the_modules():
    import subprocess
    import sys

    code = ("import sys\n"
            "import morphlib.solvers.kernels, morphlib.solvers.rotations, morphlib.evaluation.metrics, morphlib.output.render, morphlib.geometry.align\n"
            "import morphlib.solvers.kernels.local_step, morphlib.solvers.kernels.spacetime\n"
            "import morphlib.solvers.kernels.intersections, morphlib.solvers.kernels.clustering\n"
            "import morphlib.evaluation.intersections, morphlib.evaluation.distortion\n"
            "import morphlib.evaluation.protocols, morphlib.offline.shape_space\n"
            "import morphlib.online.interpolate, morphlib.evaluation.baselines.spacetime, morphlib.online.morph\n"
            "assert 'numba' not in sys.modules, 'numba imported with the modules'\n"
            "kernel = morphlib.solvers.kernels.local_step.covariances\n"
            "assert 'numba' in sys.modules and hasattr(kernel, 'py_func')\n"
            "assert morphlib.solvers.kernels.spacetime.spacetime_gradient.py_func.__qualname__ == 'spacetime_gradient'\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


@pytest.fixture(scope="module")
def setting():
    refs, F = synthetic.bent_cylinder_database(np.linspace(0, 1.5, 3), n_around=10, n_along=12)
    system = ARAPSystem(refs[0], F, 1e-3)
    ring = kernels.one_ring_csr(system.E, system.w, system.n)
    rng = np.random.default_rng(4)
    X = refs[2] + 0.02 * rng.normal(size=refs[2].shape)
    return refs, system, ring, X


def test_one_ring_csr_lists_every_edge_both_ways(setting):
    _, system, (indptr, indices, weights), _ = setting
    assert indptr[-1] == len(indices) == 2 * len(system.E)
    pairs = {(i, j): w for (i, j), w in zip(system.E.tolist(), system.w)}
    for i in range(system.n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            assert pairs.get((i, j), pairs.get((j, i))) == weights[p]


def test_covariances_match_sparse_operator(setting):
    refs, system, ring, X = setting
    ops = ReferenceOperators(system, refs[1])
    P = np.empty((3, system.n, 3))
    local_step_kernels.covariances(*ring[:2], kernels.weighted_rest_edges(*ring, refs[1]), X, P)
    np.testing.assert_allclose(P, ops.covariance(X, 0), atol=1e-13)


def test_rotation_rhs_matches_sparse_operator(setting):
    refs, system, ring, X = setting
    ops = ReferenceOperators(system, refs[1])
    P = ops.covariance(X, 0)
    T = np.ascontiguousarray(best_rotations_stacked(P).transpose(2, 1, 0))
    b = np.full((system.n, 3), 0.5)
    local_step_kernels.add_rotation_rhs(*ring[:2], kernels.weighted_rest_edges(*ring, refs[1]), T, 0.3, b)
    np.testing.assert_allclose(b, 0.5 + 0.3 * ops.rotation_rhs_one(T, 0), atol=1e-12)


def test_refine_rotations_reaches_the_svd_optimum():
    rng = np.random.default_rng(7)
    M = 500
    P = rng.normal(size=(3, M, 3))
    exact = np.ascontiguousarray(best_rotations_stacked(P).transpose(2, 1, 0))
    # start from the optimum rotated by up to ~0.3 rad about random axes
    axis = rng.normal(size=(M, 3))
    axis *= (0.3 * rng.random(M) / np.linalg.norm(axis, axis=1))[:, None]
    K = np.zeros((M, 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    K -= K.transpose(0, 2, 1)
    from scipy.linalg import expm

    Q = np.stack([expm(k) for k in K])
    R_exact = exact.transpose(1, 2, 0)  # [r, a, c] = R_r[a, c]
    T = np.ascontiguousarray(np.matmul(Q, R_exact).transpose(2, 0, 1))
    ok = np.empty(M, dtype=np.bool_)
    local_step_kernels.refine_rotations(P, T, 1e-7, 8, ok)
    good = ok
    assert good.mean() > 0.9
    np.testing.assert_allclose(T[:, good], exact[:, good], atol=1e-10)
    # rotations stay proper
    R = T.transpose(1, 2, 0)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_refine_rotations_flags_a_start_near_the_wrong_stationary_point():
    # P = I: the optimum is the identity; a start rotated by pi about z is a saddle
    P = np.eye(3)[:, None, :].repeat(1, axis=1)  # [a, 0, b] = I[a, b]
    T = np.diag([-1.0, -1.0, 1.0])[:, None, :].copy()  # R = rot_z(pi), symmetric
    ok = np.empty(1, dtype=np.bool_)
    local_step_kernels.refine_rotations(np.ascontiguousarray(P), T, 1e-7, 8, ok)
    assert not ok[0]

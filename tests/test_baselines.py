"""Baseline interpolators: linear, Poisson [XZWB06], geometric ARAP."""

import numpy as np
import pytest

from morphlib.evaluation.baselines import (LinearInterpolator, PoissonInterpolator, interpolate_pair,
                                make_interpolator)
from morphlib.evaluation.baselines.poisson import (consistent_rotation_logs, deformation_gradients,
                                        face_adjacency, polar_decomposition)
from morphlib.errors import MorphlibError
from morphlib.evaluation.distortion import DistortionMetrics
from morphlib.geometry.gradients import gradient_operator
from morphlib.geometry.mesh import face_normals
from morphlib.synthetic import (cylinder, icosphere, random_rotation, rotation_matrix,
                                single_triangle, unit_cube)
from tests.conftest import real_dataset


def twist(V, angle):
    """Twist about the x axis, linearly from 0 at the left end to ``angle`` at the right end."""
    x = V[:, 0]
    a = angle * (x - x.min()) / (x.max() - x.min())
    out = V.copy()
    out[:, 1] = np.cos(a) * V[:, 1] - np.sin(a) * V[:, 2]
    out[:, 2] = np.sin(a) * V[:, 1] + np.cos(a) * V[:, 2]
    return out


def adjacent_normal_angles(V, F, adj):
    N = face_normals(V, F)
    i, j = adj.nonzero()
    return np.arccos(np.clip(np.einsum("ij,ij->i", N[i], N[j]), -1, 1))


@pytest.fixture(scope="module")
def sphere_pair():
    V, F = icosphere(2)
    rng = np.random.default_rng(3)
    W = V * [1.4, 0.8, 1.0] + 0.03 * rng.normal(size=V.shape)
    W = W @ random_rotation(rng).T + [1.0, -2.0, 0.5]
    return V, W, F


# --------------------------------------------------------------------------- interface
def test_make_interpolator_and_errors(sphere_pair):
    V, W, F = sphere_pair
    for name, cls in (("linear", LinearInterpolator), ("Poisson", PoissonInterpolator)):
        assert isinstance(make_interpolator(name, V, W, F), cls)
    with pytest.raises(MorphlibError):
        make_interpolator("spline", V, W, F)
    with pytest.raises(MorphlibError):
        make_interpolator("linear", V, W[:-1], F)
    with pytest.raises(MorphlibError):
        make_interpolator("poisson", V, W, F + len(V))
    out = interpolate_pair("linear", V, W, F, [0.0, 0.5, 1.0])
    assert out.shape == (3,) + V.shape


# --------------------------------------------------------------------------- linear
def test_linear_equals_formula_after_alignment(sphere_pair):
    V, W, F = sphere_pair
    interp = LinearInterpolator(V, W, F)
    # the target is moved rigidly onto the source: same shape, best fit
    D = DistortionMetrics(W, F)
    assert D.edge_length_distortion(interp.target) < 1e-12
    assert np.linalg.norm(interp.target - V) < np.linalg.norm(W - V)
    ts = np.array([0.0, 0.3, 1.0, 1.5])
    frames = interp.frames(ts)
    for t, X in zip(ts, frames):
        np.testing.assert_allclose(X, (1 - t) * V + t * interp.target, atol=1e-14)
        np.testing.assert_allclose(interp.frame(t), X, atol=1e-14)
    np.testing.assert_array_equal(frames[0], V)
    raw = LinearInterpolator(V, W, F, align=False).frames([0.25])[0]
    np.testing.assert_allclose(raw, 0.75 * V + 0.25 * W, atol=1e-14)


def test_linear_rigid_target_gives_constant_frames():
    V, F = unit_cube()
    W = V @ rotation_matrix([1, 2, 3], 2.5).T + 4.0
    frames = LinearInterpolator(V, W, F).frames(np.linspace(0, 1, 5))
    np.testing.assert_allclose(frames, np.broadcast_to(V, frames.shape), atol=1e-12)


# ------------------------------------------------------------------- Poisson building blocks
def test_gradient_operator_reproduces_tangent_projector():
    V, F = icosphere(1)
    GX = (gradient_operator(V, F) @ V).reshape(-1, 3, 3)
    N = face_normals(V, F)
    np.testing.assert_allclose(GX, np.eye(3) - N[:, :, None] * N[:, None, :], atol=1e-12)
    # gradient of a linear function a.x is the tangential part of a
    a = np.array([0.3, -1.0, 2.0])
    g = (gradient_operator(V, F) @ (V @ a)).reshape(-1, 3)
    np.testing.assert_allclose(g, a - (N @ a)[:, None] * N, atol=1e-12)


def test_deformation_gradients_and_polar_decomposition():
    V, F = single_triangle()
    A = np.array([[1.2, 0.3, 0.0], [-0.2, 0.9, 0.1], [0.05, 0.0, 1.1]])
    W = V @ A.T + 1.0
    J = deformation_gradients(V, W, F)
    e = V[F[0, 1:]] - V[F[0, 0]]
    np.testing.assert_allclose(J[0] @ e.T, (W[F[0, 1:]] - W[F[0, 0]]).T, atol=1e-12)
    rng = np.random.default_rng(0)
    M = rng.normal(size=(50, 3, 3))
    M[np.linalg.det(M) < 0, :, 0] *= -1
    R, S = polar_decomposition(M)
    np.testing.assert_allclose(R @ S, M, atol=1e-12)
    np.testing.assert_allclose(S, np.transpose(S, (0, 2, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    assert (np.linalg.eigvalsh(S) > 0).all()


def test_rotation_logs_stay_on_one_branch_across_pi():
    V, F = cylinder(n_around=8, n_along=30)
    # each face rotates about x by an angle growing from 0 to 1.9 pi along the cylinder
    x = V[F].mean(axis=1)[:, 0]
    angles = 1.9 * np.pi * (x - x.min()) / (x.max() - x.min())
    R = np.stack([rotation_matrix([1, 0, 0], a) for a in angles])
    omega = consistent_rotation_logs(R, F)
    np.testing.assert_allclose(omega[:, 0], angles, atol=1e-9)
    np.testing.assert_allclose(omega[:, 1:], 0.0, atol=1e-9)
    adj = face_adjacency(F)
    i, j = adj.nonzero()
    assert np.linalg.norm(omega[i] - omega[j], axis=1).max() < 0.5


# --------------------------------------------------------------------------- Poisson
def test_poisson_reproduces_end_shapes(sphere_pair):
    V, W, F = sphere_pair
    interp = PoissonInterpolator(V, W, F)
    frames = interp.frames([0.0, 0.5, 1.0])
    np.testing.assert_allclose(frames[0], V, atol=1e-10)
    np.testing.assert_allclose(frames[-1], interp.target, atol=1e-8)
    np.testing.assert_allclose(interp.frame(0.5), frames[1], atol=1e-14)
    # translation is pinned by the interpolated centroid
    np.testing.assert_allclose(frames[1].mean(0), 0.5 * (V.mean(0) + interp.target.mean(0)),
                               atol=1e-12)


@pytest.mark.parametrize("angle", [0.7, 2.9, 3.3])
def test_poisson_rigid_motion_gives_rigid_frames(angle):
    V, F = icosphere(2)
    R1 = rotation_matrix([0.3, 1.0, -0.4], angle)
    W = V @ R1.T + [2.0, 0.0, -1.0]
    # aligned: every frame is the source
    frames = PoissonInterpolator(V, W, F).frames(np.linspace(0, 1, 4))
    np.testing.assert_allclose(frames, np.broadcast_to(V, frames.shape), atol=1e-9)
    # not aligned: every frame is a rigid motion of the source, turning about one axis
    interp = PoissonInterpolator(V, W, F, align=False)
    D = DistortionMetrics(V, F)
    omega = np.array([0.3, 1.0, -0.4]) / np.linalg.norm([0.3, 1.0, -0.4])
    omega = omega * (angle if angle <= np.pi else angle - 2 * np.pi)
    for t in np.linspace(0, 1, 5):
        X = interp.frame(t)
        assert D.arap_energy(X) < 1e-16
        assert D.edge_length_distortion(X) < 1e-9
        Rt = rotation_matrix(omega, t * np.linalg.norm(omega)) if t > 0 else np.eye(3)
        expect = (V - V.mean(0)) @ Rt.T + (1 - t) * V.mean(0) + t * W.mean(0)
        np.testing.assert_allclose(X, expect, atol=1e-9)


@pytest.mark.parametrize("degrees", [170.0, 190.0])
@pytest.mark.parametrize("align", [False, True])
def test_poisson_large_twist_keeps_consistent_branches(degrees, align):
    V, F = cylinder(n_around=12, n_along=24)
    W = twist(V, np.deg2rad(degrees))
    interp = PoissonInterpolator(V, W, F, align=align)
    adj = face_adjacency(F)
    bound = max(adjacent_normal_angles(V, F, adj).max(), adjacent_normal_angles(W, F, adj).max())
    ts = np.linspace(0, 1, 9)
    frames = interp.frames(ts)
    np.testing.assert_allclose(frames[-1], interp.target, atol=1e-8)
    D = DistortionMetrics(V, F)
    for X in frames:
        # normals vary continuously in every frame: no face flips mid-way
        assert adjacent_normal_angles(X, F, adj).max() < bound + 0.05
        assert D.edge_length_distortion(X) < 0.05
    if not align:
        # the twist is interpolated along the short path through 0 to the stated angle
        ring = frames[4][(24 - 1) * 12:24 * 12]
        v = ring[0] - ring.mean(0)
        mid = np.rad2deg(np.arctan2(v[2], v[1])) % 360.0
        assert abs(mid - degrees / 2) < 3.0


def test_poisson_two_components_each_pinned():
    V1, F1 = unit_cube()
    V2, F2 = icosphere(1)
    V = np.concatenate([V1, V2 + [3.0, 0, 0]])
    F = np.concatenate([F1, F2 + len(V1)])
    W = V.copy()
    W[:8] = V1 @ rotation_matrix([0, 0, 1], 0.4).T * 1.1
    W[8:] = V2 * [1.0, 1.3, 0.8] + [3.0, 1.0, 0.0]
    interp = PoissonInterpolator(V, W, F, align=False)
    frames = interp.frames([0.0, 0.5, 1.0])
    np.testing.assert_allclose(frames[0], V, atol=1e-10)
    np.testing.assert_allclose(frames[-1], W, atol=1e-8)
    np.testing.assert_allclose(frames[1][8:].mean(0), 0.5 * (V[8:] + W[8:]).mean(0), atol=1e-12)


def test_poisson_ignores_degenerate_source_faces(sphere_pair):
    V, W, F = sphere_pair
    Fd = np.concatenate([F, [[0, 1, 0]]])  # a zero-area face (repeated vertex)
    interp = PoissonInterpolator(V, W, Fd)
    frames = interp.frames([0.0, 0.5, 1.0])
    assert np.isfinite(frames).all()
    np.testing.assert_allclose(frames[-1], interp.target, atol=1e-8)
    np.testing.assert_allclose(frames[1], PoissonInterpolator(V, W, F).frame(0.5), atol=1e-10)


# --------------------------------------------------------------------------- ARAP (two references)
def test_arap_baseline_rigid_motion_and_ends():
    pytest.importorskip("morphlib.online.interpolate", reason="morphlib.online.interpolate (issue 4) not present")
    V, F = cylinder(n_around=8, n_along=10)
    W = V @ rotation_matrix([0, 1, 1], 1.0).T + [0.5, 0.0, 0.0]
    frames = make_interpolator("arap", V, W, F).frames(np.linspace(0, 1, 5))
    assert frames.shape == (5,) + V.shape
    D = DistortionMetrics(V, F)
    for X in frames:
        assert D.arap_energy(X) < 1e-10
        assert D.edge_length_distortion(X) < 1e-6
    W2 = twist(V, 1.2)
    interp = make_interpolator("arap", V, W2, F)
    ends = interp.frames([0.0, 1.0])
    np.testing.assert_allclose(ends[0], V, atol=1e-6)
    np.testing.assert_allclose(ends[1], interp.target, atol=1e-6)


# --------------------------------------------------------------------------- real data
@pytest.mark.realdata
def test_poisson_on_scape_pair():
    data = np.load(real_dataset("scape_convmesh_2161"))
    V = data["vertices"].astype(np.float64)
    F = data["faces"].astype(np.int64)
    interp = PoissonInterpolator(V[0], V[35], F)
    frames = interp.frames(np.linspace(0, 1, 5))
    scale = np.linalg.norm(V[0].max(0) - V[0].min(0))
    np.testing.assert_allclose(frames[0], V[0], atol=1e-9 * scale)
    np.testing.assert_allclose(frames[-1], interp.target, atol=1e-8 * scale)
    D = DistortionMetrics(V[0], F)
    lin = LinearInterpolator(V[0], V[35], F).frame(0.5)
    # gradient-domain interpolation is more rigid mid-way than straight vertex paths
    assert D.arap_energy(frames[2]) < D.arap_energy(lin)

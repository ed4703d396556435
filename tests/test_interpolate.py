import numpy as np
import pytest

from morphlib import synthetic
from morphlib.errors import MorphlibError
from morphlib.geometry import mesh as geometry
from morphlib.online.interpolate import (ReferenceGuidedInterpolator, arap_interpolate_pair,
                                  arap_interpolate_pairs, interpolate_references,
                                  reference_times, reference_weights)
from tests.conftest import real_dataset


@pytest.fixture(scope="module")
def bent():
    return synthetic.bent_cylinder_database(np.linspace(0, np.pi / 2, 5), n_around=10, n_along=12)


def test_reference_times():
    refs = np.zeros((4, 3, 3))
    refs[1] += 1.0
    refs[2] += 3.0
    refs[3] += 4.0
    np.testing.assert_allclose(reference_times(refs), [0, 1 / 3, 2 / 3, 1])
    np.testing.assert_allclose(reference_times(refs, "distance"), [0, 0.25, 0.75, 1.0])
    with pytest.raises(MorphlibError):
        reference_times(refs, "bogus")


def test_reference_times_spacing_power():
    """Steps of d̄ = 1, 2, 1 (in Eq. 1 units): power p gives step k the share d_k^p / sum d^p, so
    p = 0 is the uniform spacing, p = 1 the plain distance one, and in between a short step gets
    more time than its length (the long middle step less)."""
    refs = np.zeros((4, 3, 3))
    refs[1] += 1.0 / np.sqrt(3.0)
    refs[2] += 3.0 / np.sqrt(3.0)
    refs[3] += 4.0 / np.sqrt(3.0)
    np.testing.assert_allclose(reference_times(refs, "distance", power=1.0), [0, 0.25, 0.75, 1.0])
    np.testing.assert_allclose(reference_times(refs, "distance", power=0.0), reference_times(refs, "uniform"))
    r = np.sqrt(2.0)
    np.testing.assert_allclose(reference_times(refs, "distance", power=0.5), [0, 1 / (2 + r), (1 + r) / (2 + r), 1])
    middle = np.diff(reference_times(refs, "distance", power=0.5))[1]
    assert 1 / 3 < middle < 0.5
    interp = ReferenceGuidedInterpolator(np.eye(3)[None] + refs, np.array([[0, 1, 2]]), spacing_power=0.5,
                                         time_spacing="distance")
    np.testing.assert_allclose(interp.times, reference_times(refs, "distance", power=0.5))


def test_weights_partition_of_unity_and_threshold():
    times = np.linspace(0, 1, 5)
    for t in [0.0, 0.1, 0.37, 0.5, 0.9, 1.0]:
        active, omega = reference_weights(t, times, sharpen_endpoints=False)
        assert omega.sum() == pytest.approx(1.0)
        assert np.all(omega >= 1e-4)
    # plain Gaussian weights of the paper: omega_k ~ exp(-eps (t - t_k)^2)
    active, omega = reference_weights(0.3, times, eps=6.0, sharpen_endpoints=False, threshold=0)
    g = np.exp(-6.0 * (0.3 - times) ** 2)
    np.testing.assert_allclose(omega, g / g.sum())
    # symmetric in t -> 1 - t
    _, a = reference_weights(0.2, times, threshold=0)
    _, b = reference_weights(0.8, times, threshold=0)
    np.testing.assert_allclose(a, b[::-1])
    # sharpening leaves t = 1/2 alone and selects one reference at the ends
    _, s = reference_weights(0.5, times, threshold=0)
    _, p = reference_weights(0.5, times, sharpen_endpoints=False, threshold=0)
    np.testing.assert_allclose(s, p)
    active, omega = reference_weights(0.0, times)
    assert active.tolist() == [0] and omega.tolist() == [1.0]
    # a large eps drops far references
    active, omega = reference_weights(0.5, times, eps=200.0, sharpen_endpoints=False)
    assert active.tolist() == [2]
    # linear hat weights
    active, omega = reference_weights(0.3, times, kind="linear")
    assert active.tolist() == [1, 2]
    np.testing.assert_allclose(omega, [0.8, 0.2])


def test_endpoints_return_source_and_target(bent):
    refs, F = bent
    interp = ReferenceGuidedInterpolator(refs, F)
    np.testing.assert_allclose(interp.frame(0.0), refs[0], atol=1e-8)
    np.testing.assert_allclose(interp.frame(1.0), refs[-1], atol=1e-8)


def test_single_reference_is_reproduced(bent):
    refs, F = bent
    interp = ReferenceGuidedInterpolator(refs[2:3], F, iterations=4)
    for t in [0.0, 0.4, 1.0]:
        np.testing.assert_allclose(interp.frame(t), refs[2], atol=1e-8)


def test_reference_with_all_weight_is_reproduced(bent):
    refs, F = bent
    # eps so large that only the middle reference keeps weight at its own time
    interp = ReferenceGuidedInterpolator(refs, F, eps=1e4)
    np.testing.assert_allclose(interp.frame(0.5), refs[2], atol=1e-8)
    assert interp.history[-1].active.tolist() == [2]


def test_rigidly_moved_references_reproduced(bent):
    refs, F = bent
    rng = np.random.default_rng(0)
    Q = synthetic.random_rotation(rng)
    moved = refs[3] @ Q.T + np.array([1.0, -2.0, 0.5])
    stack = np.stack([moved] * 4)
    interp = ReferenceGuidedInterpolator(stack, F)
    out = interp.frames([0.0, 0.3, 0.5, 0.8, 1.0])
    np.testing.assert_allclose(out, np.broadcast_to(moved, out.shape), atol=1e-8)


def test_energy_non_increasing_and_history(bent):
    refs, F = bent
    interp = ReferenceGuidedInterpolator(refs, F, iterations=6, record_energy=True)
    for t in [0.3, 0.55]:
        interp.frame(t)
        rec = interp.history[-1]
        assert rec.t == t
        assert len(rec.energy) == len(rec.displacement) == len(rec.iteration_s) == 6
        assert np.all(np.diff(rec.energy) <= 1e-12 * rec.energy[0])
        assert rec.displacement[-1] < rec.displacement[0]
        assert rec.omega.sum() == pytest.approx(1.0)
    assert interp.factor_s > 0 and interp.mean_iteration_s > 0


def test_tolerance_stops_early(bent):
    refs, F = bent
    interp = ReferenceGuidedInterpolator(refs, F, iterations=50, tol=1e-3)
    interp.frame(0.4)
    rec = interp.history[-1]
    assert len(rec.displacement) < 50
    assert rec.displacement[-1] < 1e-3


def test_solved_frame_is_stationary_for_its_rotations(bent):
    """Finite-difference gradient of E(t) at the solved frame (rotations fixed) is ~0."""
    refs, F = synthetic.bent_cylinder_database(np.linspace(0, 1.2, 4), n_around=6, n_along=6)
    interp = ReferenceGuidedInterpolator(refs, F, gamma=1e-2, compiled=False)
    from morphlib.solvers.rotations import best_rotations_stacked

    active, omega = interp.weights_at(0.4)
    X0 = interp.linear_start(0.4)
    R = best_rotations_stacked(interp.operators.covariance_stack(X0, list(active)))
    b = interp.operators.rotation_rhs(R, list(active), omega)
    X = interp.system.solve(b + interp.gamma * np.tensordot(omega, refs[active], axes=1))
    e0 = interp.energy(X, R, active, omega)
    h = 1e-6
    rng = np.random.default_rng(1)
    for _ in range(10):
        i, c = rng.integers(interp.n), rng.integers(3)
        Yp, Ym = X.copy(), X.copy()
        Yp[i, c] += h
        Ym[i, c] -= h
        fd = (interp.energy(Yp, R, active, omega) - interp.energy(Ym, R, active, omega)) / (2 * h)
        assert abs(fd) < 1e-6 * max(1.0, e0)
    # the first iteration of frame() lands on exactly this X
    np.testing.assert_allclose(ReferenceGuidedInterpolator(refs, F, gamma=1e-2,
                                                           iterations=1).frame(0.4), X, atol=1e-12)


@pytest.mark.parametrize("warm_start", [True, False])
def test_compiled_local_step_matches_numpy_path(warm_start):
    pytest.importorskip("numba")
    refs, F = synthetic.bent_cylinder_database(np.linspace(0, 2.0, 5), n_around=12, n_along=16)
    ts = np.linspace(0, 1, 9)
    kw = dict(iterations=4, warm_start=warm_start, record_energy=True)
    fast = ReferenceGuidedInterpolator(refs, F, compiled=True, **kw)
    slow = ReferenceGuidedInterpolator(refs, F, compiled=False, **kw)
    np.testing.assert_allclose(fast.frames(ts), slow.frames(ts), atol=1e-10)
    scale = max(max(r.energy) for r in slow.history)
    for a, b in zip(fast.history, slow.history):
        np.testing.assert_allclose(a.energy, b.energy, rtol=1e-9, atol=1e-12 * scale)


def test_interpolation_is_more_rigid_than_linear(bent):
    refs, F = bent
    E = geometry.edges(F)
    rest_len = np.linalg.norm(refs[0][E[:, 0]] - refs[0][E[:, 1]], axis=1)

    def stretch(Y):
        return np.abs(np.linalg.norm(Y[E[:, 0]] - Y[E[:, 1]], axis=1) / rest_len - 1).mean()

    mid = arap_interpolate_pair(refs[0], refs[-1], F, 0.5, iterations=10)
    linear = 0.5 * (refs[0] + refs[-1])
    assert stretch(mid) < 0.5 * stretch(linear)
    # halfway between a straight and a 90-degree-bent arm: the chord from the left end ring to
    # the right cap turns by about 22.5 degrees (an elbow of ~45 degrees)
    right = mid[-1] - mid[0:10].mean(0)
    angle = np.degrees(np.arctan2(right[1], right[0]))
    assert 10 < angle < 40


def test_pair_endpoints_and_batch(bent):
    refs, F = bent
    out = arap_interpolate_pair(refs[0], refs[1], F, [0.0, 0.5, 1.0])
    assert out.shape == (3,) + refs[0].shape
    np.testing.assert_allclose(out[0], refs[0], atol=1e-8)
    np.testing.assert_allclose(out[2], refs[1], atol=1e-8)
    batch = arap_interpolate_pairs(refs[:2], refs[1:3], F, 0.5)
    np.testing.assert_allclose(batch[0], out[1], atol=1e-12)
    frames = interpolate_references(refs, F, [0.0, 1.0])
    np.testing.assert_allclose(frames[1], refs[-1], atol=1e-8)


def test_distance_spacing_and_given_times(bent):
    refs, F = bent
    interp = ReferenceGuidedInterpolator(refs, F, time_spacing="distance")
    assert interp.times[0] == 0 and interp.times[-1] == 1
    assert np.all(np.diff(interp.times) > 0)
    with pytest.raises(MorphlibError):
        ReferenceGuidedInterpolator(refs, F, times=[0, 0.5, 0.2, 0.8, 1])
    with pytest.raises(MorphlibError):
        ReferenceGuidedInterpolator(refs, F, times=[0, 1])
    with pytest.raises(MorphlibError):
        ReferenceGuidedInterpolator(refs[0], F)


@pytest.mark.realdata
def test_horse_gallop_endpoints_and_convergence():
    data = np.load(real_dataset("sumner_horse_gallop"))
    refs = data["vertices"][[0, 12, 24, 36]].astype(np.float64)
    F = data["faces"].astype(np.int64)
    interp = ReferenceGuidedInterpolator(refs, F, iterations=3)
    np.testing.assert_allclose(interp.frame(0.0), refs[0], atol=1e-8)
    np.testing.assert_allclose(interp.frame(1.0), refs[-1], atol=1e-8)
    X = interp.frame(0.45)
    assert np.isfinite(X).all()
    d = interp.history[-1].displacement
    assert d[-1] < d[0]


def test_bspline_basis_equals_scipy_design_matrix():
    from scipy.interpolate import BSpline

    from morphlib.online.interpolate import bspline_basis, bspline_knots

    rng = np.random.default_rng(3)
    for K in (2, 3, 4, 7, 12):
        times = np.r_[0.0, np.sort(rng.random(K - 2)), 1.0]
        if K == 7:
            times[3] = times[2]  # repeated reference times give repeated inner knots
        knots, p = bspline_knots(times)
        for x in np.r_[0.0, 1.0, rng.random(25), times]:
            expected = BSpline.design_matrix(np.array([x]), knots, p).toarray()[0]
            np.testing.assert_allclose(bspline_basis(x, knots, p), expected, atol=1e-14)

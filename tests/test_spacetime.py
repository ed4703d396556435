"""Space-time ARAP baseline [HAWG08] and the Poisson start of the two-reference ARAP baseline."""

import numpy as np
import pytest

from morphlib.solvers.arap import ARAP_WEIGHT_CLAMP
from morphlib.evaluation.baselines import (ARAPInterpolator, LinearInterpolator, PoissonInterpolator,
                                SpacetimeInterpolator, make_interpolator)
from morphlib.errors import MorphlibError
from morphlib.evaluation.distortion import DistortionMetrics
from morphlib.geometry.mesh import edge_weights, edges
from morphlib.solvers.factorization import SparseCholesky
from morphlib.solvers.fit import relative_closeness_scale
from morphlib.solvers.rotations import best_rotations
from morphlib.synthetic import bent_cylinder_database, cylinder, icosphere, rotation_matrix


def edge_stretch(X, V, F):
    """Largest relative edge-length change of ``X`` against ``V``."""
    E = edges(F)
    l0 = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    return float(np.abs(np.linalg.norm(X[E[:, 0]] - X[E[:, 1]], axis=1) / l0 - 1.0).max())


def spacetime_energy(frames, V, F, ts, mu):
    """Eq. ST written out directly: optimal rotations by SVD, every directed edge summed."""
    E, w = edge_weights(V, F, clamp=ARAP_WEIGHT_CLAMP)
    i = np.concatenate([E[:, 0], E[:, 1]])
    j = np.concatenate([E[:, 1], E[:, 0]])
    w = np.concatenate([w, w])
    c = (1.0 / (len(ts) - 1)) / np.diff(ts)
    closeness = mu * relative_closeness_scale(V, F)
    total = 0.0
    for k in range(len(frames) - 1):
        b = frames[k][i] - frames[k][j]
        a = frames[k + 1][i] - frames[k + 1][j]
        P = np.zeros((len(V), 3, 3))
        np.add.at(P, i, w[:, None, None] * b[:, :, None] * a[:, None, :])
        R = best_rotations(P, method="svd")
        r = a - np.einsum("eab,eb->ea", R[i], b)
        total += c[k] * (np.dot(w, (r * r).sum(1))
                         + closeness * ((frames[k + 1] - frames[k]) ** 2).sum())
    return total


def consecutive_arap(frames, F):
    """Sum over consecutive pairs of the ARAP energy of frame k+1 against frame k."""
    return sum(DistortionMetrics(frames[k], F).arap_energy(frames[k + 1])
               for k in range(len(frames) - 1))


@pytest.fixture(scope="module")
def quarter_turn():
    V, F = icosphere(1)
    W = V @ rotation_matrix([0.0, 0.0, 1.0], np.pi / 2).T + [0.3, 0.0, 0.0]
    return V, W, F


@pytest.fixture(scope="module")
def bend():
    Vs, F = bent_cylinder_database()
    return Vs[0], Vs[-1], F


def non_increasing(energies):
    e = np.asarray(energies)
    return bool(np.all(np.diff(e) <= 1e-12 * e[0]))


# --------------------------------------------------------------------------- rigid motion
@pytest.mark.parametrize("start", ["poisson", "linear"])
def test_rigid_motion_gives_rigid_frames(quarter_turn, start):
    V, W, F = quarter_turn
    interp = SpacetimeInterpolator(V, W, F, align=False, start=start)
    ts = np.linspace(0, 1, 9)
    frames = interp.frames(ts)
    assert non_increasing(interp.energies)
    assert interp.iterations == len(interp.energies) - 1 < interp.max_iterations
    for X in frames:
        assert edge_stretch(X, V, F) < 1e-3
    # straight vertex paths cut the corner: the middle frame shrinks by cos(45 deg)
    assert edge_stretch(LinearInterpolator(V, W, F, align=False).frame(0.5), V, F) > 0.25
    # the middle frame is turned half-way
    mid = frames[4] - frames[4].mean(0)
    half = (V - V.mean(0)) @ rotation_matrix([0, 0, 1], np.pi / 4).T
    assert np.abs(mid - half).max() < 0.02


def test_rigid_motion_from_linear_start_reaches_the_poisson_optimum(quarter_turn):
    V, W, F = quarter_turn
    ts = np.linspace(0, 1, 9)
    a = SpacetimeInterpolator(V, W, F, align=False, start="poisson", tol=1e-10)
    b = SpacetimeInterpolator(V, W, F, align=False, start="linear", tol=1e-10)
    fa, fb = a.frames(ts), b.frames(ts)
    assert b.energies[0] > 50 * a.energies[0]  # the shrunk start is far from rigid
    assert b.energies[-1] == pytest.approx(a.energies[-1], rel=1e-6)
    np.testing.assert_allclose(fb, fa, atol=1e-4)


def test_rigid_motion_is_symmetric_in_time(quarter_turn):
    V, W, F = quarter_turn
    ts = np.linspace(0, 1, 7)
    forward = SpacetimeInterpolator(V, W, F, align=False, tol=1e-12).frames(ts)
    backward = SpacetimeInterpolator(W, V, F, align=False, tol=1e-12).frames(ts)
    np.testing.assert_allclose(backward[::-1], forward, atol=1e-6)


# --------------------------------------------------------------------------- ends and times
def test_ends_are_exactly_source_and_target(bend):
    V, W, F = bend
    W = W @ rotation_matrix([1.0, 2.0, 0.5], 0.8).T + [0.2, -1.0, 3.0]
    interp = SpacetimeInterpolator(V, W, F)  # align=True: target moved onto the source
    frames = interp.frames(np.linspace(0, 1, 6))
    np.testing.assert_array_equal(frames[0], V)
    np.testing.assert_array_equal(frames[-1], interp.target)
    assert not np.allclose(interp.target, W)
    np.testing.assert_array_equal(interp.frame(0.0), V)
    np.testing.assert_array_equal(interp.frame(1.0), interp.target)
    raw = SpacetimeInterpolator(V, W, F, align=False).frames([0.0, 0.5, 1.0])
    np.testing.assert_array_equal(raw[0], V)
    np.testing.assert_array_equal(raw[-1], W)


def test_times_any_order_repeats_and_spacing(bend):
    V, W, F = bend
    interp = SpacetimeInterpolator(V, W, F)
    grid = interp.frames([0.0, 0.25, 0.5, 0.75, 1.0])
    again = interp.frames([0.5, 1.0, 0.75, 0.25, 0.5])  # same grid once 0 is added
    np.testing.assert_array_equal(again, grid[[2, 4, 3, 1, 2]])
    uneven = interp.frames([0.0, 0.1, 0.5, 1.0])
    assert uneven.shape == (4,) + V.shape
    assert non_increasing(interp.energies)
    # the middle frame hardly depends on how the rest of the path is sampled
    assert np.abs(uneven[2] - grid[2]).max() < 0.05 * np.linalg.norm(np.ptp(V, axis=0))
    with pytest.raises(MorphlibError):
        interp.frames([0.5, 1.5])
    assert interp.frames([]).shape == (0,) + V.shape


def test_single_frame_and_precomputed_grid(bend):
    V, W, F = bend
    interp = SpacetimeInterpolator(V, W, F)
    np.testing.assert_array_equal(interp.frame(0.5), interp.frames([0.0, 0.5, 1.0])[1])
    grid = SpacetimeInterpolator(V, W, F, n_frames=5)
    dense = interp.frames(np.linspace(0, 1, 5))
    np.testing.assert_allclose(grid.frames(np.linspace(0, 1, 5)), dense, atol=1e-12)
    np.testing.assert_array_equal(grid.frame(0.25), grid.frames([0.25])[0])
    # off the grid: the three-frame problem between the two bracketing grid frames
    X = grid.frame(0.3)
    assert non_increasing(grid.energies)
    scale = np.linalg.norm(np.ptp(V, axis=0))
    assert np.abs(X - 0.5 * (dense[1] + dense[2])).max() < 0.05 * scale


# --------------------------------------------------------------------------- the iterations
def test_energy_non_increasing_and_matches_direct_evaluation(bend):
    V, W, F = bend
    ts = np.linspace(0, 1, 7)
    for options in ({}, {"anderson": 0, "max_iterations": 40}, {"compiled": False},
                    {"cg_iterations": 6}):
        interp = SpacetimeInterpolator(V, W, F, **options)
        frames = interp.frames(ts)
        assert non_increasing(interp.energies), options
        assert interp.energies[-1] < 0.5 * interp.energies[0]
        assert interp.energies[-1] == pytest.approx(
            spacetime_energy(frames, V, F, ts, interp.mu), rel=1e-9)


def test_numpy_and_compiled_rotations_agree(bend):
    V, W, F = bend
    ts = np.linspace(0, 1, 5)
    a = SpacetimeInterpolator(V, W, F, compiled=True).frames(ts)
    b = SpacetimeInterpolator(V, W, F, compiled=False).frames(ts)
    np.testing.assert_allclose(a, b, atol=1e-8)


def test_global_matrix_factorised_once(bend, monkeypatch):
    V, W, F = bend
    calls = []
    original = SparseCholesky._factor

    def counting(self, name, A):
        calls.append(A.shape)
        return original(self, name, A)

    monkeypatch.setattr(SparseCholesky, "_factor", counting)
    interp = SpacetimeInterpolator(V, W, F)
    interp.frames(np.linspace(0, 1, 9))
    interp.frames([0.0, 0.2, 0.7, 1.0])
    interp.frame(0.4)
    # once the space-time matrix, once the Poisson start's (one vertex pinned), nothing per solve
    assert sorted(calls) == [(len(V) - 1, len(V) - 1), (len(V), len(V))]
    assert interp.iterations > 1


def test_lower_consecutive_arap_energy_than_linear_and_poisson(bend):
    V, W, F = bend
    ts = np.linspace(0, 1, 9)
    st = make_interpolator("spacetime", V, W, F)
    assert isinstance(st, SpacetimeInterpolator)
    frames = st.frames(ts)
    linear = LinearInterpolator(V, W, F).frames(ts)
    poisson = PoissonInterpolator(V, W, F).frames(ts)
    assert consecutive_arap(frames, F) < 0.8 * consecutive_arap(linear, F)
    assert consecutive_arap(frames, F) < consecutive_arap(poisson, F)
    # and each frame is closer to rigid against the source than the linear one
    D = DistortionMetrics(V, F)
    assert np.mean([D.edge_length_distortion(X) for X in frames]) < \
        0.5 * np.mean([D.edge_length_distortion(X) for X in linear])


def test_bad_options(bend):
    V, W, F = bend
    with pytest.raises(MorphlibError):
        SpacetimeInterpolator(V, W, F, start="spline")
    with pytest.raises(MorphlibError):
        SpacetimeInterpolator(V, W, F, mu=0.0)
    with pytest.raises(MorphlibError):
        SpacetimeInterpolator(V, W, F, n_frames=1)


# --------------------------------------------------------------------------- ARAP baseline start
def test_arap_poisson_start_ends_and_difference():
    pytest.importorskip("morphlib.online.interpolate", reason="morphlib.online.interpolate not present")
    from morphlib.online.interpolate import arap_interpolate_pair

    V, F = cylinder(n_around=10, n_along=16)
    W = V @ rotation_matrix([0.0, 1.0, 0.2], 2.6).T + [1.0, 0.0, 0.0]
    ts = np.linspace(0, 1, 5)
    linear = ARAPInterpolator(V, W, F, align=False, start="linear")
    poisson = ARAPInterpolator(V, W, F, align=False)
    a, b = linear.frames(ts), poisson.frames(ts)
    # the linear start is that of arap_interpolate_pair; the default is the Poisson start
    np.testing.assert_array_equal(a, arap_interpolate_pair(V, W, F, ts))
    same = ARAPInterpolator(V, W, F, align=False, start="poisson").frames(ts)
    np.testing.assert_array_equal(same, b)
    np.testing.assert_allclose(b[0], V, atol=1e-8)
    np.testing.assert_allclose(b[-1], W, atol=1e-8)
    np.testing.assert_allclose(poisson.frame(0.5), b[2], atol=1e-12)
    assert np.abs(a[2] - b[2]).max() > 1e-2
    # a rigid turn of 150 degrees: from the rotation-aware start the frame stays far closer to
    # rigid than from the shrunk linear blend (three iterations each)
    D = DistortionMetrics(V, F)
    assert D.arap_energy(b[2]) < 0.05 * D.arap_energy(a[2])
    assert edge_stretch(b[2], V, F) < 0.6 * edge_stretch(a[2], V, F)
    with pytest.raises(MorphlibError):
        ARAPInterpolator(V, W, F, start="spline")


# --------------------------------------------------------------------------- L-BFGS solver
def test_lbfgs_and_anderson_reach_the_same_optimum(bend):
    V, W, F = bend
    ts = np.linspace(0, 1, 7)
    scale = np.linalg.norm(np.ptp(V, axis=0))
    tight = {"tol": 1e-13, "max_iterations": 3000}
    a = SpacetimeInterpolator(V, W, F, **tight)
    b = SpacetimeInterpolator(V, W, F, accelerate="anderson", **tight)
    fa, fb = a.frames(ts), b.frames(ts)
    assert non_increasing(a.energies) and non_increasing(b.energies)
    # the same minimum (both creep along its soft directions at the end)
    assert a.energies[-1] == pytest.approx(b.energies[-1], rel=1e-8)
    np.testing.assert_allclose(fa, fb, atol=2e-4 * scale)
    # at the default tolerance the L-BFGS stop is no worse than the Anderson one, and ends exact
    c = SpacetimeInterpolator(V, W, F)
    d = SpacetimeInterpolator(V, W, F, accelerate="anderson")
    fc = c.frames(ts)
    d.frames(ts)
    assert c.energies[-1] <= d.energies[-1] * (1 + 1e-6)
    assert c.energies[-1] == pytest.approx(spacetime_energy(fc, V, F, ts, c.mu), rel=1e-9)
    np.testing.assert_array_equal(fc[0], V)
    np.testing.assert_array_equal(fc[-1], c.target)
    # the last iteration is a plain local/global one that lowered the energy by less than tol
    assert c.energies[-2] - c.energies[-1] <= c.tol * c.energies[-2]
    with pytest.raises(MorphlibError):
        SpacetimeInterpolator(V, W, F, accelerate="newton")


def test_compiled_kernels_match_the_numpy_operators(bend):
    V, W, F = bend
    a = SpacetimeInterpolator(V, W, F, compiled=True)
    b = SpacetimeInterpolator(V, W, F, compiled=False)
    if not a.compiled:  # pragma: no cover - numba missing
        pytest.skip("numba not installed")
    X = a._start_frames(np.linspace(0, 1, 6)) - a._origin
    Xa = np.ascontiguousarray(X.transpose(1, 0, 2))  # compiled layout (n, K, 3)
    Xb = np.ascontiguousarray(X.transpose(2, 0, 1))  # numpy layout (3, K, n)
    c = np.linspace(0.8, 1.3, 5)
    # fresh rotations: Newton from the identity (compiled) against SVD (numpy)
    Ta, Ea = a._local_step(Xa, None, c)
    Tb, Eb = b._local_step(Xb, None, c)
    np.testing.assert_allclose(Ta, Tb, atol=1e-6)
    assert Ea == pytest.approx(Eb, rel=1e-12)
    Qa = a._q_operator(Tb, c)(Xa)
    Qb = b._q_operator(Tb, c)(Xb)
    np.testing.assert_allclose(Qa.transpose(2, 1, 0), Qb, atol=1e-12 * np.abs(Qb).max())


# --------------------------------------------------------------------------- shared Poisson start
def test_baselines_of_one_pair_share_the_poisson_frames(bend, monkeypatch):
    from morphlib.evaluation.baselines._common import MemoizedFrames
    from morphlib.evaluation.baselines.run import baseline, baselines

    V, W, F = bend
    methods = ["linear", "poisson", "arap", "spacetime"]
    alone = {m: baseline(m, V, W, F, n_frames=6).frames for m in methods}
    calls = []
    frame = PoissonInterpolator.frame
    monkeypatch.setattr(PoissonInterpolator, "frame", lambda self, t: calls.append(t) or frame(self, t))
    together = baselines(methods, V, W, F, n_frames=6)
    assert list(together) == methods
    for m in methods:  # the same frames, bit for bit, as each method run alone
        np.testing.assert_array_equal(together[m].frames, alone[m])
        assert together[m].timings["total_s"] >= together[m].timings["setup_s"] > 0
    assert sorted(calls) == list(np.linspace(0.0, 1.0, 6))  # each Poisson frame solved once
    # ARAP and space-time are charged the Poisson frames they start from
    assert together["arap"].timings["total_s"] > together["poisson"].timings["total_s"]
    # a start interpolator of another pair is refused
    other = MemoizedFrames(PoissonInterpolator(V, V + 0.1, F, align=False))
    with pytest.raises(MorphlibError, match="another pair"):
        ARAPInterpolator(V, W, F, align=False, start=other)
    with pytest.raises(MorphlibError, match="another pair"):
        SpacetimeInterpolator(V, W, F, align=False, start=other)

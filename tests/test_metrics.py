"""Morph metrics on hand-built cases."""

import numpy as np
import pytest

from morphlib.errors import MorphlibError
from morphlib.geometry.mesh import bounding_box_diagonal
from morphlib.evaluation.distortion import (DistortionMetrics, area_distortion, arap_energy, conformal_distortion,
                                            edge_length_distortion, volume_change, volume_change_symmetric)
from morphlib.evaluation.intersections import self_intersecting_faces, self_intersections
from morphlib.evaluation.metrics import MorphMetrics, frame_metrics, morph_metrics
from morphlib.evaluation.plausibility import ShapePool, _aligned_sq_residuals, nearest_distance, sequence_distance
from morphlib.evaluation.trajectories import normalised_roughness, trajectory_smoothness
from morphlib.synthetic import (bend_cylinder, cylinder, icosphere, random_rotation,
                                rotation_matrix, single_triangle, unit_cube)


# --------------------------------------------------------------------------- self-intersections
def test_two_crossing_triangles_count_one():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],
                  [0.2, 0.2, -0.5], [0.2, 0.2, 0.5], [0.8, 0.8, 0.0]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    count, mask = self_intersecting_faces(V, F)
    assert count == 1 and mask.tolist() == [True, True]
    V2 = V.copy()
    V2[3:, 2] += 2.0  # lifted clear of the first triangle
    assert self_intersections(V2, F) == 0


def test_adjacent_triangles_count_none():
    # sharing an edge, with a dihedral angle
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0.3]], float)
    assert self_intersections(V, np.array([[0, 1, 2], [1, 0, 3]])) == 0
    # sharing an edge, folded flat onto each other: libigl reports it, the default ignores it
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 1, 0]], float)
    F = np.array([[0, 1, 2], [1, 0, 3]])
    assert self_intersections(V, F) == 0
    assert self_intersections(V, F, adjacent=True) == 1
    # sharing a vertex, the second piercing the first
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.3, -0.5], [0.3, 0.3, 0.5]], float)
    F = np.array([[0, 1, 2], [0, 3, 4]])
    assert self_intersections(V, F) == 0
    assert self_intersections(V, F, adjacent=True) == 1


def test_closed_meshes_have_none_and_folded_cylinder_has_some():
    for V, F in (unit_cube(), icosphere(2), cylinder()):
        assert self_intersections(V, F) == 0
    V, F = cylinder(n_around=12, n_along=16)
    folded = bend_cylinder(V, np.deg2rad(200.0))  # right half folds back through the left
    count, mask = self_intersecting_faces(folded, F)
    assert count > 0 and 0 < mask.sum() < len(F)


def _libigl_pairs(V, F):
    """Every intersecting face pair sharing no vertex, by libigl alone (the reference)."""
    import igl.predicates

    _, pairs, _ = igl.predicates.find_self_intersections(V, F, False)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    shares = (F[pairs[:, 0]][:, :, None] == F[pairs[:, 1]][:, None, :]).any(axis=(1, 2))
    return pairs[~shares]


def _hard_cases():
    rng = np.random.default_rng(3)
    # a soup of triangles of very different sizes in a box: many crossings, no shared vertices
    centres = rng.uniform(0, 1, (300, 1, 3))
    soup = (centres + rng.normal(0, 1, (300, 3, 3)) * rng.uniform(0.01, 0.2, (300, 1, 1))).reshape(-1, 3)
    yield soup, np.arange(900, dtype=np.int64).reshape(-1, 3)
    # two interpenetrating spheres as one mesh
    V, F = icosphere(3)
    yield np.concatenate([V, V + [0.7, 0.2, 0.1]]), np.concatenate([F, F + len(V)])
    # a sphere with vertices pushed through the far side, far from the origin
    W = V.copy()
    W[rng.choice(len(V), 40, replace=False)] *= -0.5
    yield W + [1e6, -2e6, 5e5], F
    # coplanar overlap and touching without a shared vertex: a flat grid over a copy of itself
    # shifted in its plane, and a triangle whose vertex lies on a face
    g = np.stack(np.meshgrid(np.arange(6.0), np.arange(6.0), indexing="ij"), -1).reshape(-1, 2)
    grid = np.c_[g, np.zeros(len(g))]
    quads = np.array([[i * 6 + j, i * 6 + j + 1, (i + 1) * 6 + j] for i in range(5) for j in range(5)]
                     + [[i * 6 + j + 1, (i + 1) * 6 + j + 1, (i + 1) * 6 + j] for i in range(5) for j in range(5)])
    touch = np.array([[2.2, 2.3, 0.0], [2.2, 2.3, 1.0], [3.0, 2.0, 1.0]])
    yield (np.concatenate([grid, grid + [0.37, 0.21, 0.0], touch]),
           np.concatenate([quads, quads + 36, [[72, 73, 74]]]))


def test_filtered_search_finds_exactly_libigls_pairs():
    from morphlib.solvers import kernels
    from morphlib.solvers.kernels import intersections as intersections_kernels

    if not kernels.AVAILABLE:
        pytest.skip("numba not installed: the filter is not used")
    for V, F in _hard_cases():
        expected = _libigl_pairs(V, F)
        count, mask = self_intersecting_faces(V, F)
        assert count == len(expected) > 0
        assert np.array_equal(np.flatnonzero(mask), np.unique(expected))
        # the filter leaves every face of an intersecting pair to the exact search, and clears
        # most of the others
        marked = np.zeros(len(F), dtype=bool)
        assert intersections_kernels.intersection_candidates(np.ascontiguousarray(V - V.mean(0)), F, 1e-10, marked) > 0
        assert marked[np.unique(expected)].all()
    # a smooth closed mesh: nothing left for the exact search
    V, F = icosphere(3)
    marked = np.zeros(len(F), dtype=bool)
    assert intersections_kernels.intersection_candidates(V, F, 1e-10, marked) > 0 and not marked.any()


# --------------------------------------------------------------------------- distortion
def test_unit_cube_volume_and_scaling():
    V, F = unit_cube()
    D = DistortionMetrics(V, F)
    assert D.vol_ref == pytest.approx(1.0)
    assert volume_change(2.0 * V, V, F) == pytest.approx(7.0)
    assert edge_length_distortion(2.0 * V, V, F) == pytest.approx(1.0)
    assert area_distortion(2.0 * V, V, F) == pytest.approx(3.0)
    # squash z by half: volume halves, faces of the two z-caps keep their area
    S = V * [1.0, 1.0, 0.5]
    assert volume_change(S, V, F) == pytest.approx(-0.5)
    assert area_distortion(S, V, F) == pytest.approx(8 * 0.5 / 12)


def test_rigid_motion_has_zero_distortion():
    rng = np.random.default_rng(7)
    V, F = icosphere(2)
    W = V @ random_rotation(rng).T + rng.normal(size=3) * 5
    D = DistortionMetrics(V, F)
    assert D.arap_energy(W) < 1e-20
    assert D.edge_length_distortion(W) < 1e-12
    assert D.area_distortion(W) < 1e-12
    assert abs(D.volume_change(W)) < 1e-12


def test_compiled_arap_energy_is_the_numpy_one():
    from morphlib.solvers import kernels

    if not kernels.AVAILABLE:
        pytest.skip("numba not installed")
    V, F = cylinder(n_around=10, n_along=12)
    compiled, plain = DistortionMetrics(V, F), DistortionMetrics(V, F)
    plain._prepare_edges()
    plain._ring = None  # the vectorised numpy path
    for W in (bend_cylinder(V, 1.2) * [1.0, 1.3, 1.0], V * [1.0, 1.1, 1.0], bend_cylinder(V, 2.5)):
        assert compiled.arap_energy(W) == pytest.approx(plain.arap_energy(W), rel=1e-12)
    assert compiled._ring is not None


def test_arap_energy_positive_and_scale_invariant():
    V, F = cylinder(n_around=10, n_along=12)
    W = bend_cylinder(V, 1.2) * [1.0, 1.3, 1.0]
    e = arap_energy(W, V, F)
    assert e > 1e-6
    assert arap_energy(3.0 * W, 3.0 * V, F) == pytest.approx(e, rel=1e-10)
    # more stretch, more energy
    assert 0 < arap_energy(V * [1.0, 1.1, 1.0], V, F) < arap_energy(V * [1.0, 1.3, 1.0], V, F)
    # a single triangle rotated per vertex rigidly: zero; stretched: positive
    T = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    FT = np.array([[0, 1, 2]])
    assert arap_energy(T @ rotation_matrix([1, 1, 0], 0.7).T, T, FT) < 1e-20
    assert arap_energy(T * [2.0, 1.0, 1.0], T, FT) > 1e-3


# --------------------------------------------------------------------------- trajectories
def test_trajectory_smoothness():
    V, _ = unit_cube()
    K = 6
    lin = np.stack([V + k * np.array([0.3, 0.0, 0.1]) for k in range(K)])
    assert trajectory_smoothness(lin) == pytest.approx(0.0, abs=1e-15)
    quad = np.stack([V + k**2 * np.array([0.0, 0.5, 0.0]) for k in range(K)])
    # second difference of k^2 is 2, times 0.5 -> 1; bbox diagonal of the cube is sqrt(3)
    assert trajectory_smoothness(quad) == pytest.approx(1.0 / np.sqrt(3.0))
    assert trajectory_smoothness(quad[:2]) == 0.0


# --------------------------------------------------------------------------- scale-free comparisons
def test_conformal_distortion_single_triangle():
    V, F = single_triangle()
    rng = np.random.default_rng(3)
    R = random_rotation(rng)
    # a similarity (rotation, uniform scale, translation): no angle distortion
    assert conformal_distortion(2.5 * V @ R.T + [1.0, -2.0, 0.3], V, F) == pytest.approx([0.0],
                                                                                         abs=1e-12)
    # stretch x by 2 in the triangle's plane: sigma = 2, 1 -> 2 + 1/2 - 2
    assert conformal_distortion(V * [2.0, 1.0, 1.0], V, F) == pytest.approx([0.5])
    # the same after rotating and scaling the stretched triangle (angle distortion only)
    assert conformal_distortion(3.0 * (V * [2.0, 1.0, 1.0]) @ R.T, V, F) == pytest.approx([0.5])
    # a shear x += k y: sigma1 / sigma2 + sigma2 / sigma1 - 2 = k^2 (det = 1, trace = 2 + k^2)
    k = 0.7
    sheared = V.copy()
    sheared[:, 0] += k * V[:, 1]
    assert conformal_distortion(sheared, V, F) == pytest.approx([k**2])
    # a collapsed face gets the clamp; a strong stretch is clamped
    assert conformal_distortion(V * [1.0, 0.0, 1.0], V, F) == pytest.approx([10.0])
    assert conformal_distortion(V * [100.0, 1.0, 1.0], V, F, clamp=4.0) == pytest.approx([4.0])


def test_conformal_distortion_matches_in_plane_singular_values():
    V, F = icosphere(2)
    rng = np.random.default_rng(4)
    W = V + 0.05 * rng.normal(size=V.shape)
    c = conformal_distortion(W, V, F)
    P, Q = V[F], W[F]
    for f in range(0, len(F), 17):
        E = np.stack([P[f, 1] - P[f, 0], P[f, 2] - P[f, 0]], axis=1)
        Ed = np.stack([Q[f, 1] - Q[f, 0], Q[f, 2] - Q[f, 0]], axis=1)
        s1, s2 = np.linalg.svd(Ed @ np.linalg.pinv(E), compute_uv=False)[:2]
        assert c[f] == pytest.approx(s1 / s2 + s2 / s1 - 2.0, rel=1e-9, abs=1e-12)


def test_conformal_distortion_of_cube():
    V, F = unit_cube()
    R = rotation_matrix([1.0, 2.0, 0.5], 0.9)
    np.testing.assert_allclose(conformal_distortion(0.3 * V @ R.T + 4.0, V, F), 0.0, atol=1e-12)
    # stretch x by 2: the x = 0 / x = 1 faces keep their angles, the other eight get 0.5
    c = conformal_distortion(V * [2.0, 1.0, 1.0], V, F)
    np.testing.assert_allclose(np.sort(c), [0.0] * 4 + [0.5] * 8, atol=1e-12)
    D = DistortionMetrics(V, F)
    assert D.conformal_distortion_mean(V * [2.0, 1.0, 1.0]) == pytest.approx(8 * 0.5 / 12)
    assert D.conformal_distortion_mean(V) == pytest.approx(0.0, abs=1e-12)


def test_volume_change_symmetric():
    V, F = unit_cube()
    for s in (0.5, 1.0, 1.7, 3.0):
        assert volume_change_symmetric(s * V, V, F) == pytest.approx(s**3 + s**-3 - 2.0)
    # shrinking and growing by the same factor score the same
    assert volume_change_symmetric(0.5 * V, V, F) == pytest.approx(
        volume_change_symmetric(2.0 * V, V, F))
    assert volume_change_symmetric(V * [1.0, 1.0, 0.5], V, F) == pytest.approx(0.5 + 2.0 - 2.0)
    rng = np.random.default_rng(8)
    assert volume_change_symmetric(V @ random_rotation(rng).T + 3.0, V, F) == pytest.approx(
        0.0, abs=1e-12)
    assert volume_change_symmetric(-V, V, F) == np.inf  # turned inside out
    T, FT = single_triangle()  # open, encloses nothing
    assert np.isnan(volume_change_symmetric(2.0 * T, T, FT))
    assert DistortionMetrics(V, F).volume_change_symmetric(2.0 * V) == pytest.approx(6.125)


def _stretch_path(s):
    """Cube stretched linearly along x by ``s_k`` and translated: no rotation in the increments."""
    V, _ = unit_cube()
    return np.stack([V * [1.0 + 0.8 * t, 1.0 - 0.3 * t, 1.0] + t * np.array([0.4, 0.0, -0.2])
                     for t in s])


def test_normalised_roughness_linear_path_and_rigid_motions():
    even = _stretch_path(np.linspace(0.0, 1.0, 7))
    assert normalised_roughness(even) == pytest.approx(0.0, abs=1e-12)
    assert normalised_roughness(even[:2]) == 0.0
    # a purely rigid path (constant rotation, translation): nothing left after alignment
    V, _ = unit_cube()
    spin = np.stack([V @ rotation_matrix([0, 0, 1], 0.3 * k).T + k for k in range(6)])
    assert normalised_roughness(spin) == 0.0
    # stop-and-go timing along the same straight line is rough
    stop_go = _stretch_path([0.0, 0.05, 0.1, 0.5, 0.55, 0.6, 1.0])
    assert normalised_roughness(stop_go) > 0.1
    # a kink: along x, then along y
    Vc = V - 0.5
    kink = np.stack([Vc * [1.0 + 0.2 * min(k, 3), 1.0 + 0.2 * max(k - 3, 0), 1.0]
                     for k in range(7)])
    assert normalised_roughness(kink) > 0.1


def test_normalised_roughness_invariances():
    V, _ = cylinder(n_around=8, n_along=10)
    frames = np.stack([bend_cylinder(V, a) for a in [0.0, 0.2, 0.3, 0.7, 0.8, 1.3]])
    r = normalised_roughness(frames)
    assert r > 0
    rng = np.random.default_rng(12)
    R, t = random_rotation(rng), rng.normal(size=3)
    assert normalised_roughness(frames @ R.T + t) == pytest.approx(r, rel=1e-9)
    moved = np.stack([X @ random_rotation(rng).T + 3.0 * rng.normal(size=3) for X in frames])
    assert normalised_roughness(moved) == pytest.approx(r, rel=1e-9)
    assert normalised_roughness(7.5 * frames) == pytest.approx(r, rel=1e-9)
    assert normalised_roughness(1e-3 * moved) == pytest.approx(r, rel=1e-9)
    # trajectory_smoothness, in contrast, sees the per-frame rigid motions
    assert trajectory_smoothness(moved) > 10 * trajectory_smoothness(frames)


# --------------------------------------------------------------------------- plausibility distances
@pytest.fixture(scope="module")
def pool():
    rng = np.random.default_rng(11)
    V, F = cylinder(n_around=8, n_along=10)
    shapes = np.stack([bend_cylinder(V, a) for a in np.linspace(0, 1.5, 6)])
    return shapes + 0.01 * rng.normal(size=shapes.shape), F


def test_nearest_distance_of_pool_members_is_zero_after_rigid_motion(pool):
    shapes, _ = pool
    rng = np.random.default_rng(5)
    moved = np.stack([X @ random_rotation(rng).T + rng.normal(size=3) for X in shapes])
    d, idx = nearest_distance(moved, shapes, return_index=True)
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    np.testing.assert_array_equal(idx, np.arange(len(shapes)))
    # without alignment the rigid motion counts
    assert (nearest_distance(moved, shapes, align=False) > 0.05).all()
    np.testing.assert_allclose(nearest_distance(shapes, shapes, align=False), 0.0, atol=1e-12)


def test_nearest_distance_matches_explicit_definition(pool):
    from morphlib.geometry.align import rigid_align

    shapes, _ = pool
    frames, others = shapes[:2], shapes[2:]
    scale = 0.7
    d, idx = nearest_distance(frames, others, scale=scale, return_index=True)
    for k, X in enumerate(frames):
        explicit = [np.sqrt(np.mean(np.sum((X - rigid_align(Y, X)) ** 2, 1))) / scale
                    for Y in others]
        assert idx[k] == int(np.argmin(explicit))
        assert d[k] == pytest.approx(min(explicit), rel=1e-9)
    sq = _aligned_sq_residuals(frames, others, chunk=2)
    for k, X in enumerate(frames):
        for p, Y in enumerate(others):
            assert sq[k, p] == pytest.approx(np.sum((X - rigid_align(Y, X)) ** 2), rel=1e-8)
    # a pool prepared once gives the same answers, chunk by chunk and for every stack of frames
    prepared = ShapePool(others)
    np.testing.assert_array_equal(_aligned_sq_residuals(frames, prepared, chunk=2), sq)
    for stack in (frames, shapes[::-1]):
        d1, i1 = nearest_distance(stack, prepared, scale=scale, return_index=True)
        d2, i2 = nearest_distance(stack, others, scale=scale, return_index=True)
        np.testing.assert_array_equal(i1, i2)
        np.testing.assert_array_equal(d1, d2)


def test_sequence_distance(pool):
    shapes, _ = pool
    assert sequence_distance(shapes, shapes[::-1]) == pytest.approx(0.0, abs=1e-12)
    a, b = shapes[:3], shapes[2:]
    ab = sequence_distance(a, b, scale=1.0)
    assert ab > 0 and ab == pytest.approx(sequence_distance(b, a, scale=1.0))
    # known first-half distances are used as given
    near = nearest_distance(a, b, scale=1.0)
    assert sequence_distance(a, b, scale=1.0, ab=near) == ab
    assert sequence_distance(a, b, scale=1.0, ab=near + 1.0) == pytest.approx(ab + 0.5)
    with pytest.raises(MorphlibError, match="nearest distances"):
        sequence_distance(a, b, scale=1.0, ab=near[:2])


# --------------------------------------------------------------------------- tables
def test_frame_and_morph_metrics(pool):
    shapes, F = pool
    V, W = shapes[0], bend_cylinder(cylinder(n_around=8, n_along=10)[0], np.deg2rad(200))
    frames = np.stack([(1 - t) * V + t * W for t in np.linspace(0, 1, 5)])
    table = frame_metrics(frames, F, V, database=shapes, heldout=shapes[:3])
    assert list(table.columns) == ["frame", "t", "self_intersections", "arap_energy",
                                   "edge_distortion", "area_distortion", "volume_change",
                                   "volume_change_sym", "conformal_distortion",
                                   "db_distance", "heldout_distance"]
    assert table["volume_change_sym"].iloc[0] == pytest.approx(0.0, abs=1e-12)
    assert table["conformal_distortion"].iloc[0] == pytest.approx(0.0, abs=1e-12)
    assert (table["volume_change_sym"] >= 0).all() and (table["conformal_distortion"] >= 0).all()
    assert len(table) == 5 and table["t"].iloc[-1] == 1.0
    assert table["self_intersections"].iloc[0] == 0 and table["self_intersections"].iloc[-1] > 0
    assert table["arap_energy"].iloc[0] < 1e-20 and table["db_distance"].iloc[0] < 1e-12
    summary = morph_metrics(frames, F, V, database=shapes, heldout=shapes[:3], table=table)
    assert summary["n_frames"] == 5
    assert summary["source_self_intersections"] == 0
    assert summary["frames_with_self_intersections"] == int((table["self_intersections"] > 0).sum())
    assert summary["self_intersections_total"] == int(table["self_intersections"].sum())
    assert summary["target_self_intersections"] == table["self_intersections"].iloc[-1]
    assert summary["self_intersections_excess_max"] == 0  # the folded target has the most
    assert summary["arap_energy_max"] == pytest.approx(table["arap_energy"].max())
    assert summary["db_distance_mean"] == pytest.approx(table["db_distance"].mean())
    edge = table["edge_distortion"].to_numpy()
    assert summary["edge_distortion_excess_max"] == pytest.approx(
        max(edge.max() - max(edge[0], edge[-1]), 0.0))
    # straight vertex paths between a cylinder and its fold shrink the middle frames
    assert summary["volume_change_excess_max_abs"] > 0
    assert summary["heldout_sequence_distance"] > 0
    # the table's nearest distances are reused, the result is the direct measurement
    assert summary["heldout_sequence_distance"] == pytest.approx(
        sequence_distance(frames, shapes[:3], scale=bounding_box_diagonal(V)), rel=1e-12)
    vsym = table["volume_change_sym"].to_numpy()
    assert summary["volume_change_sym_max"] == pytest.approx(vsym.max())
    assert summary["volume_change_sym_excess_max"] == pytest.approx(
        max(vsym.max() - max(vsym[0], vsym[-1]), 0.0))
    assert summary["volume_change_sym_excess_max"] > 0  # the middle frames shrink
    conf = table["conformal_distortion"].to_numpy()
    assert summary["conformal_distortion_max"] == pytest.approx(conf.max())
    assert summary["conformal_distortion_excess_max"] == pytest.approx(
        max(conf.max() - max(conf[0], conf[-1]), 0.0))
    assert summary["roughness"] == pytest.approx(normalised_roughness(frames))
    plain = morph_metrics(frames, F, V)
    assert "db_distance_max" not in plain and plain["smoothness"] >= 0


def test_prepared_metrics_of_several_morphs_equal_the_one_call_functions(pool, monkeypatch):
    # two morphs of one source, measured by one MorphMetrics: the tables and summaries of the
    # one-call functions, with each distinct shape's self-intersections counted once
    import morphlib.evaluation.metrics as metrics

    shapes, F = pool
    V, W = shapes[0], bend_cylinder(cylinder(n_around=8, n_along=10)[0], np.deg2rad(200))
    straight = np.stack([(1 - t) * V + t * W for t in np.linspace(0, 1, 5)])
    bent = straight.copy()
    bent[1:-1] += 0.05 * np.sin(np.arange(1, 4))[:, None, None]
    expected = [(frame_metrics(m, F, V, database=shapes, heldout=shapes[:3]),
                 morph_metrics(m, F, V, database=shapes, heldout=shapes[:3])) for m in (straight, bent)]
    counted = []
    direct = metrics.self_intersections
    monkeypatch.setattr(metrics, "self_intersections", lambda X, F, adjacent=False: counted.append(1) or direct(X, F, adjacent))
    measure = MorphMetrics(F, V, database=shapes, heldout=shapes[:3])
    for frames, (table, summary) in zip((straight, bent), expected):
        got = measure.frame_table(frames)
        assert got.equals(table)
        assert measure.summary(frames, table=got) == summary
    # source = first frames, target = last frames: 2 + 3 + 3 distinct shapes, not 2 x (5 + 1)
    assert len(counted) == 8
    with pytest.raises(MorphlibError, match="do not match source"):
        measure.frame_table(straight[:, :5])


def test_morph_metrics_new_keys_on_a_uniform_scaling():
    # source -> source scaled by 2 at constant speed: no excess, zero roughness and angle distortion
    V, F = unit_cube()
    frames = np.stack([(1.0 + t) * (V - 0.5) for t in np.linspace(0.0, 1.0, 5)])
    out = morph_metrics(frames, F, frames[0])
    assert out["roughness"] == pytest.approx(0.0, abs=1e-12)
    assert out["volume_change_sym_max"] == pytest.approx(6.125)
    assert out["volume_change_sym_excess_max"] == 0.0
    assert out["conformal_distortion_max"] == pytest.approx(0.0, abs=1e-12)
    assert out["conformal_distortion_excess_max"] == 0.0
    # a cube that stays put but passes through a squashed one: excess beyond both ends
    squash = np.stack([V - 0.5] * 5)
    squash[2] *= [1.0, 1.0, 0.3]
    out = morph_metrics(squash, F, squash[0])
    assert out["volume_change_sym_excess_max"] == pytest.approx(0.3 + 1 / 0.3 - 2.0)
    # eight faces (x = const, y = const) get sigma = 1, 0.3; the z caps keep their angles
    assert out["conformal_distortion_excess_max"] == pytest.approx(8 / 12 * (0.3 + 1 / 0.3 - 2.0))
    assert out["roughness"] > 0.1

"""Realism: C² reference weights, reference placement, small local spaces, path variants and the
visible plausibility protocol."""

import numpy as np
import pytest

from morphlib import synthetic
from morphlib.evaluation import realism
from morphlib.geometry.align import place_chain, procrustes
from morphlib.offline.prepare import variant_space_db, variant_spaces
from morphlib.offline.shape_space import neighbourhood_shapes
from morphlib.online.interpolate import ReferenceGuidedInterpolator, reference_weights
from morphlib.online.morph import interpolate, morph
from morphlib.online.plan import find_path, rigid_references
from morphlib.online.variants import PATH_VARIANTS, variant_options, variant_spec


@pytest.fixture(scope="module")
def sequence():
    """A bending cylinder: 13 frames of one motion (a sequence with a natural order)."""
    V, F = synthetic.bent_cylinder_database(angles=np.linspace(0.0, 1.6, 13))
    return V, F


# ----------------------------------------------------------------------------- B-spline weights
@pytest.mark.parametrize("K", [2, 3, 4, 7])
def test_bspline_weights_are_a_c2_partition_of_unity_with_exact_ends(K):
    times = np.sort(np.r_[0.0, np.random.default_rng(K).uniform(0.05, 0.95, K - 2), 1.0])
    ts = np.linspace(0, 1, 2001)
    W = np.zeros((len(ts), K))
    for row, t in enumerate(ts):
        active, omega = reference_weights(t, times, kind="bspline", threshold=0.0)
        W[row, active] = omega
        assert np.count_nonzero(omega > 0) <= 4
    assert np.all(W >= -1e-15)
    np.testing.assert_allclose(W.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(W[0], np.eye(K)[0], atol=1e-12)
    np.testing.assert_allclose(W[-1], np.eye(K)[-1], atol=1e-12)
    # C²: the second difference is O(h²) everywhere (a kink in the first derivative would leave a
    # second difference of O(h), as the piecewise-linear hat weights do)
    h = ts[1] - ts[0]
    second = np.abs(W[2:] - 2 * W[1:-1] + W[:-2]).max()
    assert second < 200 * h * h
    hats = np.array([np.eye(K)[reference_weights(t, times, kind="linear")[0]].T
                     @ reference_weights(t, times, kind="linear")[1] for t in ts])
    if K > 2:
        assert np.abs(hats[2:] - 2 * hats[1:-1] + hats[:-2]).max() > 10 * second


@pytest.mark.parametrize("K", [3, 4, 8])
def test_bspline_weights_change_more_evenly_than_sharpened_gaussians(K):
    """The end-point sharpening eps / (4 t (1 - t)) bunches the change of the weights into the
    first and last frames; the B-spline weights spread it (largest second difference, 22 frames)."""
    times, ts = np.linspace(0, 1, K), np.linspace(0, 1, 22)

    def largest_second_difference(kind):
        W = np.zeros((len(ts), K))
        for row, t in enumerate(ts):
            active, omega = reference_weights(t, times, kind=kind, threshold=0.0)
            W[row, active] = omega
        return np.abs(W[2:] - 2 * W[1:-1] + W[:-2]).sum(1).max()

    assert largest_second_difference("bspline") < 0.6 * largest_second_difference("gaussian")


# ------------------------------------------------------------------ interpolator starts, tolerance
def test_blend_start_and_tolerance_record_iterations(sequence):
    V, F = sequence
    refs = V[[0, 4, 8, 12]]
    interp = ReferenceGuidedInterpolator(refs, F, weights="bspline", start="blend", iterations=40, tol=1e-7,
                                         relative_tol=True, time_spacing="distance")
    frames = interp.frames(np.linspace(0, 1, 9))
    np.testing.assert_allclose(frames[0], refs[0], atol=1e-10)
    np.testing.assert_allclose(frames[-1], refs[-1], atol=1e-10)
    used = interp.iterations_used
    assert len(used) == 9 and all(1 <= u <= 40 for u in used) and max(used) > 3
    for record in interp.history:
        if len(record.displacement) > 1:
            assert record.displacement[-1] < record.displacement[0]
    with pytest.raises(Exception, match="unknown start"):
        ReferenceGuidedInterpolator(refs, F, start="nowhere")


def test_previous_start_warm_starts_from_the_last_frame(sequence):
    V, F = sequence
    refs = V[[0, 6, 12]]
    a = ReferenceGuidedInterpolator(refs, F, start="previous", iterations=1, warm_start=False)
    first = a.frame(0.4)
    b = ReferenceGuidedInterpolator(refs, F, iterations=1, warm_start=False)
    np.testing.assert_allclose(a.frame(0.45), b.frame(0.45, start=first), atol=1e-12)
    assert not np.allclose(a.frame(0.5), b.frame(0.5))


# ---------------------------------------------------------------------------- reference placement
def jittered(V, seed):
    """The inner shapes of ``V`` each moved by a random rigid motion."""
    rng = np.random.default_rng(seed)
    out = V.copy()
    for k in range(1, len(V) - 1):
        out[k] = V[k] @ synthetic.random_rotation(rng).T + rng.normal(scale=0.2, size=3)
    return out


def test_place_chain_removes_rigid_jitter_and_never_increases_the_energy(sequence):
    V, _ = sequence
    moved = jittered(V, 1)
    placed, energies = place_chain(moved)
    assert np.all(np.diff(energies) <= 1e-12 * energies[0])
    np.testing.assert_array_equal(placed[0], moved[0])
    np.testing.assert_array_equal(placed[-1], moved[-1])
    assert energies[-1] <= ((V[1:] - V[:-1]) ** 2).sum() * (1 + 1e-6)
    assert energies[-1] < 0.1 * energies[0]
    # the 3×3 bookkeeping of the passes is the placement returned: its sum of squared steps, and
    # every inner shape is a rigid motion of its input
    np.testing.assert_allclose(energies[-1], ((placed[1:] - placed[:-1]) ** 2).sum(), rtol=1e-9)
    for k in range(1, len(V) - 1):
        R, t = procrustes(moved[k], placed[k])
        np.testing.assert_allclose(moved[k] @ R.T + t, placed[k], atol=1e-10)


def test_place_chain_ends_where_each_inner_shape_sits_best_on_its_neighbours_midpoint(sequence):
    # the fixed point of the passes: Procrustes of every inner shape onto the midpoint of its
    # placed neighbours, on the full point sets, leaves it where it is
    V, _ = sequence
    moved = jittered(V, 2)
    placed, energies = place_chain(moved, sweeps=500, tol=1e-14)
    scale = np.abs(V).max()
    for k in range(1, len(V) - 1):
        R, t = procrustes(moved[k], 0.5 * (placed[k - 1] + placed[k + 1]))
        np.testing.assert_allclose(moved[k] @ R.T + t, placed[k], atol=1e-6 * scale)
    # and the passes are those of one shape at a time: from the same start, the first pass moves
    # the inner shapes in order, the second the odd ones and then the even ones
    two, _ = place_chain(moved, sweeps=2, tol=0.0)
    ref = moved.copy()
    for k in [*range(1, len(V) - 1), *range(1, len(V) - 1, 2), *range(2, len(V) - 1, 2)]:
        R, t = procrustes(moved[k], 0.5 * (ref[k - 1] + ref[k + 1]))
        ref[k] = moved[k] @ R.T + t
    np.testing.assert_allclose(two, ref, atol=1e-10 * scale)


# ----------------------------------------------------------------------------- small local spaces
def test_neighbourhood_groups_hold_only_mutually_near_models(sequence):
    V, _ = sequence
    spaces = neighbourhood_shapes(V, scale=2.0)
    dbar = np.sqrt(((V[:, None] - V[None]) ** 2).sum(-1).mean(-1))
    for members in spaces.members:
        assert dbar[np.ix_(members, members)].max() <= spaces.preference + 1e-12
    assert 1 < spaces.n_clusters < len(V)
    np.testing.assert_array_equal(neighbourhood_shapes(V, scale=2.0).labels, spaces.labels)


def test_rigid_references_keep_edge_lengths_of_the_main_member(sequence):
    from morphlib.geometry.mesh import edges

    V, F = sequence
    space_db = variant_spaces(V[::3], F, "neighbourhood")
    path = find_path(space_db, V[0], V[12], local_spaces=True)
    blended = [k for k, w in enumerate(path.weights) if np.count_nonzero(np.asarray(w) > 1e-9) > 1]
    if not blended:
        pytest.skip("the path blended no references on this database")
    rigid = rigid_references(path, space_db, F)
    E = edges(F)
    length = lambda X: np.linalg.norm(X[E[:, 0]] - X[E[:, 1]], axis=1)  # noqa: E731
    for k in blended:
        main = space_db.vertices[np.asarray(path.members[k])[np.argmax(path.weights[k])]]
        before = np.abs(length(path.references[k + 1]) / length(main) - 1).mean()
        after = np.abs(length(rigid[k + 1]) / length(main) - 1).mean()
        assert after < before


# -------------------------------------------------------------------------------- path variants
@pytest.mark.parametrize("variant", sorted(PATH_VARIANTS))
def test_every_path_variant_morphs_end_to_end(sequence, variant):
    from morphlib.io.database import MeshDatabase

    V, F = sequence
    database = MeshDatabase(V[::2], F, [f"bend{i}" for i in range(0, 13, 2)])
    result, space_db = morph(database, 0, 6, n_frames=7, variant=variant, show_progress=False)
    np.testing.assert_allclose(result.frames[0], database.vertices[0], atol=1e-7)
    assert result.summary(space_db)["n_references"] == result.path.n_references
    with pytest.raises(Exception, match="unknown path variant"):
        variant_spec("shortcut")


def test_chain_reference_times_give_short_steps_more_time_than_their_length(sequence):
    """The chain variant gives every step between consecutive references the same time (the
    paper's uniform t_k): a short step lasts longer than its share of the path length, a long one
    shorter; an explicit ``time_spacing`` still overrides it."""
    from morphlib.online.interpolate import reference_times

    V, F = sequence
    refs = V[[0, 1, 2, 6, 7]]  # short steps around one long jump
    _, interp = variant_options("chain")
    times = interpolate(refs, F, 5, interp).reference_times
    np.testing.assert_allclose(times, np.linspace(0.0, 1.0, 5))
    plain = reference_times(refs, "distance")
    assert np.diff(times)[0] > np.diff(plain)[0] and np.diff(times)[2] < np.diff(plain)[2]
    _, by_distance = variant_options("chain", interpolation={"time_spacing": "distance"})
    np.testing.assert_allclose(interpolate(refs, F, 5, by_distance).reference_times, plain)


# ------------------------------------------------------------------------------------- protocol
def test_sequence_split_and_pairs_are_even_deterministic_and_spread():
    split = realism.split_sequence(1, 24)
    assert set(split.database) == set(range(2, 25, 2)) and set(split.heldout) == set(range(1, 24, 2))
    pairs = realism.sequence_pairs(0, 174)
    assert len(pairs) == 21 and pairs == realism.sequence_pairs(0, 174)
    # one gallop cycle is short: the long class borrows neighbouring gaps to stay distinct
    cycle = realism.sequence_pairs(1, 24)
    assert len({(a, b) for a, b, _ in cycle}) == 21
    assert all(a % 2 == 0 and b % 2 == 0 and b - a >= 4 and 1 <= a < b <= 24 for a, b, _ in cycle)
    assert all(a % 2 == 0 and b % 2 == 0 and b - a >= 4 and 0 <= a < b <= 174 for a, b, _ in pairs)
    gaps = {kind: {b - a for a, b, k in pairs if k == kind} for kind in realism.DISTANCE_CLASSES}
    assert max(gaps["short"]) < min(gaps["medium"]) < max(gaps["medium"]) < min(gaps["long"]) or \
        max(gaps["short"]) < min(gaps["medium"]) <= min(gaps["long"])


def test_ratios_are_relative_to_the_best_geometric_method_of_each_pair():
    import pandas as pd

    table = pd.DataFrame({"source": [0, 0, 0, 2, 2, 2], "target": [4] * 3 + [8] * 3,
                          "method": ["linear", "arap", "discrete"] * 2,
                          "mean": [2.0, 1.0, 0.5, 3.0, 4.0, 3.0], "worst": [2.0, 4.0, 1.0, 1.0, 2.0, 0.5]})
    out = realism.add_ratios(table)
    np.testing.assert_allclose(out["mean_ratio"], [2.0, 1.0, 0.5, 1.0, 4 / 3, 1.0])
    np.testing.assert_allclose(out["worst_ratio"], [1.0, 2.0, 0.5, 1.0, 2.0, 0.5])


def test_protocol_on_a_bending_sequence_data_driven_beats_linear(sequence):
    V, F = sequence
    split = realism.split_sequence(0, 12)
    pairs = [(0, 12, "long"), (2, 10, "medium")]
    space = variant_space_db(variant_spaces(V[split.database], F, "discrete"), "discrete")
    methods = realism.protocol_methods(V, F, {"discrete": space}, ["discrete"], ["linear"], n_frames=7)
    table = realism.run_pairs(V, F, pairs, V[split.heldout], methods, n_frames=7, say=lambda *_: None)
    ours = table[table["method"] == "discrete"]
    assert (ours["mean_ratio"] < 1.0).all() and (ours["n_references"] > 0).all()
    assert {"roughness", "volume_change", "conformal"} <= set(table.columns)


# ---------------------------------------------------------------------------- captured motion
def test_captured_frames_pass_through_the_captured_frames_and_reproduce_a_quadratic_motion():
    rng = np.random.default_rng(3)
    A, D, E = rng.normal(size=(3, 20, 3))
    t = np.arange(11.0)[:, None, None]
    quadratic = A + t * D + t**2 * E
    frames = realism.captured_frames(quadratic, (0, 10), 2, 6, 9)
    times = np.linspace(2, 6, 9)[:, None, None]
    # central-difference tangents are exact for a quadratic, so the cubic Hermite reproduces it
    np.testing.assert_allclose(frames, A + times * D + times**2 * E, rtol=0, atol=1e-12)
    assert np.array_equal(frames[0], quadratic[2]) and np.array_equal(frames[-1], quadratic[6])
    # a constant-velocity motion, up to the ends of the sequence (one-sided tangents)
    straight = realism.captured_frames(A + t * D, (0, 10), 0, 10, 21)
    np.testing.assert_allclose(straight, A + np.linspace(0, 10, 21)[:, None, None] * D, rtol=0, atol=1e-12)


def test_captured_frames_at_whole_times_are_the_captured_poses_and_stay_inside_the_sequence(sequence):
    V, _ = sequence
    frames = realism.captured_frames(V, (0, 12), 4, 10, 7)      # times 4, 5, ..., 10
    np.testing.assert_allclose(frames, V[4:11], rtol=0, atol=1e-13)
    with pytest.raises(realism.MorphlibError, match="not inside the sequence 0..12"):
        realism.captured_frames(V, (0, 12), 8, 14, 5)


def test_protocol_runs_the_captured_motion_as_a_reference_not_a_baseline(sequence):
    V, F = sequence
    split = realism.split_sequence(0, 12)
    methods = realism.protocol_methods(V, F, {}, [], ["linear", realism.CAPTURED], n_frames=7, sequence=(0, 12))
    table = realism.run_pairs(V, F, [(0, 12, "long"), (2, 8, "short")], V[split.heldout], methods, n_frames=7,
                              say=lambda *_: None)
    captured = table[table["method"] == realism.CAPTURED]
    # a captured frame at an odd time is a held-out pose: distance 0 at (0, 12)'s every other frame
    assert captured["mean"].iloc[0] < 0.5 * table[table["method"] == "linear"]["mean"].iloc[0]
    assert list(captured["n_references"]) == [11, 5]
    # the ratios are to the geometric methods only: linear stays at 1 although captured is closer
    np.testing.assert_allclose(table[table["method"] == "linear"]["mean_ratio"], 1.0)
    # without a sequence (a procedural held-out set) there is no captured motion
    assert realism.CAPTURED not in realism.protocol_methods(V, F, {}, [], ["linear", realism.CAPTURED])


def test_realism_report_sets_the_targets_beside_the_captured_motion(tmp_path):
    import pandas as pd

    from morphlib.stages.report import realism_tables

    rows = []
    for source, target in ((0, 8), (2, 10)):
        for method, mean, rough, volume in (("linear", 2.0, 0.01, 0.002), ("poisson", 1.5, 0.1, 0.001),
                                            ("chain", 0.6, 0.5, 0.003), ("captured", 0.1, 1.0, 0.004)):
            rows.append({"dataset": "seq", "source": source, "target": target, "distance_class": "short",
                         "method": method, "mean": mean, "worst": mean, "n_references": 1, "seconds": 0.0,
                         "roughness": rough, "volume_change": volume, "conformal": 0.0})
    path = tmp_path / "seq.csv"
    realism.add_ratios(pd.DataFrame(rows)).to_csv(path, index=False)
    md, lines = realism_tables([str(path)], "chain")
    checks = md.split("## Targets")[1]
    assert "| seq | roughness_ratio_rot |  | 5 |  | 10 |" in checks
    assert "| seq | volume_ratio | <= 1.5 | 3 | **missed** | 4 |" in checks
    assert "captured motion itself has 10x the roughness" in lines[0] and "`chain`: 5x" in lines[0]


def test_tables_without_rows_add_nothing(tmp_path):
    import pandas as pd

    header = "dataset,source,target,distance_class,method,mean,worst\n"
    (tmp_path / "linear.csv").write_text(header + "d,0,4,short,linear,1.0,2.0\n")
    (tmp_path / "captured.csv").write_text(header)
    table = realism.read_tables([tmp_path / "linear.csv", tmp_path / "captured.csv"])
    assert list(table["method"]) == ["linear"] and table["mean"].dtype == np.float64
    assert realism.read_tables([tmp_path / "captured.csv"]).empty
    assert isinstance(table, pd.DataFrame)

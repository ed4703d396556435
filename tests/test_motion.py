"""Motion: the protocols that see motion (sparse, gap, cross), their measures, and the ``follow``
path variant (references along the geometric morph, the real poses next to it)."""

import numpy as np
import pandas as pd
import pytest

from morphlib import synthetic
from morphlib.evaluation import protocol_summary, protocols, realism_measures
from morphlib.evaluation.baselines.arap import ARAPInterpolator
from morphlib.evaluation.baselines.run import baseline
from morphlib.evaluation.plausibility import ShapePool
from morphlib.io.database import MeshDatabase
from morphlib.offline.prepare import variant_spaces
from morphlib.online.follow import (FOLLOW_DEFAULTS, data_covers_route, database_spacing, follow_references,
                                    geometric_route)
from morphlib.online.morph import guided_morph, interpolate
from morphlib.online.plan import plan_path


@pytest.fixture(scope="module")
def bending():
    """A cylinder bending in its plane: 41 frames of one motion."""
    V, F = synthetic.bent_cylinder_database(angles=np.linspace(0.0, 2.0, 41))
    return V, F


def rotation_about(axis, angle):
    from scipy.spatial.transform import Rotation

    axis = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()


def sequence_database(V, F):
    return MeshDatabase(V, F, np.array([f"f{i}" for i in range(len(V))]), {}, None)


# ------------------------------------------------------------------------------------ set-ups
def test_motion_pairs_are_distinct_deterministic_and_inside_their_sequence():
    seqs = [np.arange(0, 30), np.arange(40, 52)]
    pairs = protocols.motion_pairs(seqs, (4, 6, 8), 20)
    assert pairs == protocols.motion_pairs(seqs, (4, 6, 8), 20)
    assert len({(a, b) for a, b, _, _ in pairs}) == len(pairs) == 20
    for a, b, s, i in pairs:
        seq = seqs[s]
        assert seq[i] == a and b in seq and b - a in (4, 6, 8)
    assert {s for _, _, s, _ in pairs} == {0, 1}


def test_gap_protocol_removes_the_real_motion_and_two_frames_around_it(bending):
    V, F = bending
    db = sequence_database(V, F)
    setup = protocols.motion_protocol(db, {"sequence": [0, 40]}, "gap", count=12, dbar=None)
    assert len(setup["pairs"]) == 12 and not setup["external"]
    for (a, b, cls), keep, truth in zip(setup["pairs"], setup["keep"], setup["truth"]):
        keep = np.asarray(keep)
        assert cls == f"g{b - a}" and 8 <= b - a <= 24
        assert truth == list(range(a, b + 1))
        assert np.all(keep % 2 == 0)
        assert not np.any((keep >= a - 2) & (keep <= b + 2))
        outside = [f for f in range(0, 41, 2) if f < a - 2 or f > b + 2]
        assert keep.tolist() == outside


def test_cross_protocol_searches_the_other_recording_only(bending):
    V, F = bending
    db = sequence_database(V, F)
    other = V[::5] + 0.0
    setup = protocols.motion_protocol(db, {"sequence": [0, 40]}, "cross", count=5, other=other)
    assert setup["external"]
    assert all(keep == list(range(len(other))) for keep in setup["keep"])
    with pytest.raises(protocols.MorphlibError, match="another recording"):
        protocols.motion_protocol(db, {"sequence": [0, 40]}, "cross", count=5)


def test_sparse_protocol_keeps_every_fourth_frame_and_holds_out_the_rest(bending):
    V, F = bending
    db = sequence_database(V, F)
    from morphlib.offline.distance import distance_matrix

    setup = protocols.sparse_protocol(db, {"sequence": [0, 40]}, distance_matrix(V), per_class=2)
    kept = np.setdiff1d(np.arange(41), setup["exclude"])
    assert kept.tolist() == list(range(0, 41, 4))
    assert sorted(setup["heldout"]) == [f for f in range(41) if f % 4]
    assert all(a in kept and b in kept for a, b, _ in setup["pairs"])


def test_other_recording_is_brought_to_this_scale_and_frame(bending):
    V, _ = bending
    R = rotation_about(np.array([0.3, 1.0, 0.2]), 1.1)
    other = 2.5 * V[::4] @ R.T + np.array([3.0, -1.0, 7.0])
    moved = protocols.other_recording(V, V[0], other)
    # the scale and placement undone: the models as this recording's, each aligned onto model 0
    from morphlib.geometry.align import align_to

    np.testing.assert_allclose(moved, align_to(V[::4], V[0]), atol=1e-9)


# ------------------------------------------------------------------------------------ measures
def test_motion_measures_are_zero_for_the_real_motion_and_see_a_detour(bending):
    V, F = bending
    truth = V[10:19]  # nine real frames
    scale = 1.0
    same = realism_measures.motion_measures(truth, truth, truth, scale)
    assert same["set"] == pytest.approx(0.0, abs=1e-12) and same["timed"] == pytest.approx(0.0, abs=1e-12)
    # the same poses played backwards and forwards again: each frame is a real pose, but the
    # time-matched distance sees the motion is wrong
    wrong = np.concatenate([truth[:1], truth[1:8][::-1], truth[-1:]])
    measured = realism_measures.motion_measures(wrong, truth, truth, scale)
    assert measured["set"] < 1e-12 < measured["timed"]
    # an out-of-plane detour is far from the real frames
    detour, _ = synthetic.bent_cylinder_database(angles=np.linspace(0.5, 0.9, 9),
                                                 twist=0.6 * np.sin(np.linspace(0, np.pi, 9)))
    assert realism_measures.motion_measures(detour, truth, truth, scale)["set"] > 10 * measured["set"] + 1e-3


def test_reversed_references():
    assert realism_measures.reversed_references([9, 7, 5, 3])
    assert not realism_measures.reversed_references([3, 5, 7])
    assert not realism_measures.reversed_references([4])
    assert realism_measures.reversed_references([8, 2, 6, 1])
    assert not realism_measures.reversed_references([5, 5])


def test_timed_distance_ignores_a_rigid_motion_of_each_frame(bending):
    V, _ = bending
    frames = V[:5].copy()
    for k in range(5):
        frames[k] = frames[k] @ rotation_about(np.array([0.0, 0.0, 1.0]), 0.3 * k).T + k
    assert realism_measures.timed_distance(frames, V[:5], 1.0) == pytest.approx(0.0, abs=1e-9)


# ------------------------------------------------------------------------------------ follow
def test_database_spacing_is_the_median_nearest_distance_without_copies():
    dbar = np.array([[0, 1, 4, 0], [1, 0, 2, 1], [4, 2, 0, 4], [0, 1, 4, 0]], dtype=float)
    # model 3 repeats model 0 (distance 0): nearest distances 1, 1, 2, 1
    assert database_spacing(dbar) == 1.0


def test_follow_takes_the_poses_on_the_route_in_order_and_at_their_times(bending):
    V, F = bending
    S, T = V[0], V[16]
    times = np.linspace(0.0, 1.0, 9)
    G = ARAPInterpolator(S, T, F, align=False).frames(times)
    # the database: the geometric frames themselves, shuffled and each moved rigidly, plus far poses
    far, _ = synthetic.bent_cylinder_database(angles=np.full(4, 0.3), twist=np.linspace(1.0, 1.6, 4))
    inner = [G[k] @ rotation_about(np.array([1.0, 0.2, 0.0]), 0.2 * k).T + k for k in range(1, 8)]
    pool = ShapePool(np.concatenate([np.stack(inner)[::-1], far]))
    route = geometric_route(pool, S, T, F, samples=9)
    np.testing.assert_allclose(route.frames, G, atol=1e-12)
    assert np.all(route.distances < 1e-9)
    followed = follow_references(route, pool, 1.0, S, T, radius=0.5)
    np.testing.assert_array_equal(followed.members, np.arange(6, -1, -1))
    np.testing.assert_allclose(followed.times, times)
    np.testing.assert_allclose(followed.references[1:-1], G[1:-1], atol=1e-9)
    np.testing.assert_array_equal(followed.references[0], S)
    # a pose past the target is never used, however near the route's last samples it lies
    beyond = ShapePool(V[[18, 20]])
    past = follow_references(geometric_route(beyond, S, T, F, samples=9), beyond, 1e3, S, T, relative=1e3)
    assert len(past.members) == 0
    # a pose met again later along the route is used once, at its first sample
    repeated = ShapePool(np.stack([inner[2], far[0]]))
    again = follow_references(geometric_route(repeated, S, T, F, samples=9), repeated, 1e3, S, T)
    assert again.members.tolist() == [0] and len(again.references) == 3


def test_data_covers_route_needs_data_at_the_ends_and_along_the_geometric_morph(bending):
    V, F = bending
    S, T = V[0], V[16]
    route = geometric_route(ShapePool(V[::2]), S, T, F, samples=9)
    spacing = database_spacing(np.sqrt(((V[::2, None] - V[None, ::2]) ** 2).sum(-1).mean(-1)))
    short = np.full(8, spacing)
    assert data_covers_route(short, route, spacing)
    jump = 1.5 * FOLLOW_DEFAULTS["trust"] * spacing
    assert not data_covers_route(np.r_[jump, short], route, spacing)  # a jump from the source
    assert not data_covers_route(np.r_[short, jump], route, spacing)  # a jump onto the target
    assert data_covers_route(np.r_[short[:4], jump, short[4:]], route, spacing)  # inside: the data's own
    far = geometric_route(ShapePool(V[30:]), S, T, F, samples=9)  # no data along the route
    assert not data_covers_route(short, far, spacing)


def test_follow_without_poses_near_the_route_is_the_geometric_morph(bending):
    V, F = bending
    S, T = V[0], V[16]
    far, _ = synthetic.bent_cylinder_database(angles=np.full(6, 0.4), twist=np.linspace(0.9, 1.6, 6))
    space_db = variant_spaces(far, F, "follow")
    plan = plan_path(space_db, S, T, F, "follow", n_frames=9)
    assert plan.followed and plan.path.n_references == 0
    result = guided_morph(space_db, S, T, F, 9, "follow")
    arap = baseline("arap", S, T, F, 9)
    # the same solves, warm-started in another order (the baseline also solves the ends): rounding
    np.testing.assert_allclose(result.frames[1:-1], arap.frames[1:-1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(result.frames[0], S)
    np.testing.assert_array_equal(result.frames[-1], T)


def test_the_route_test_and_the_frames_share_one_geometric_morph(bending):
    V, F = bending
    far, _ = synthetic.bent_cylinder_database(angles=np.full(6, 0.4), twist=np.linspace(0.9, 1.6, 6))
    space_db = variant_spaces(far, F, "follow")
    S, T = V[0], V[16]
    for n_frames, solves in ((9, 7), (22, 7 + 20)):  # 9 frames: the route's own times, solved once
        plan = plan_path(space_db, S, T, F, "follow", n_frames=n_frames)
        solved = dict(plan.geometric._frames)
        assert sorted(solved) == np.linspace(0.0, 1.0, 9)[1:-1].tolist()  # the route test's times
        result = interpolate(plan.references, F, n_frames, {"start": "geometric"}, times=plan.times,
                             geometric=plan.geometric)
        frame_times = np.linspace(0.0, 1.0, n_frames)
        for t, X in solved.items():
            if t in frame_times:  # a frame at a time the route test solved is that solve
                np.testing.assert_array_equal(result.frames[int(np.flatnonzero(frame_times == t)[0])], X)
        assert len(plan.geometric._frames) == solves


def test_follow_is_the_chain_path_when_the_data_covers_the_route_from_the_ends(bending):
    V, F = bending
    space_db = variant_spaces(V[::2], F, "follow")
    S, T = V[4], V[30]
    plan = plan_path(space_db, S, T, F, "follow", n_frames=9)
    assert not plan.followed
    chain = guided_morph(variant_spaces(V[::2], F, "chain"), S, T, F, 9, "chain")
    follow = guided_morph(space_db, S, T, F, 9, "follow")
    np.testing.assert_allclose(follow.frames, chain.frames, atol=1e-12)


def test_follow_never_detours_where_chain_does(bending):
    """The gap protocol in miniature: the real in-plane bend between the ends is not in the
    database, an out-of-plane arc of poses is. ``chain`` walks the arc; ``follow`` stays on the
    geometric route and is as close to the real motion as ARAP."""
    V, F = bending
    S, T = V[8], V[24]
    k = np.linspace(0.0, 1.0, 17)
    arc, _ = synthetic.bent_cylinder_database(angles=0.4 + 0.4 * k, twist=0.9 * np.sin(np.pi * k))
    rest = V[np.r_[0:5, 28:41]]
    database = np.concatenate([arc[1:-1], rest])
    truth = V[8:25]
    scores = {}
    for variant in ("chain", "follow"):
        space_db = variant_spaces(database, F, variant)
        frames = guided_morph(space_db, S, T, F, 9, variant).frames
        scores[variant] = realism_measures.motion_measures(frames, truth, truth[::2], 1.0)["set"]
    scores["arap"] = realism_measures.motion_measures(baseline("arap", S, T, F, 9).frames, truth, truth[::2],
                                                      1.0)["set"]
    assert scores["chain"] > 2 * scores["arap"]
    assert scores["follow"] <= 1.05 * scores["arap"]


def test_interpolate_from_the_geometric_morph_keeps_the_ends_and_takes_given_times(bending):
    V, F = bending
    refs = V[[0, 6, 16]]
    result = interpolate(refs, F, 9, {"start": "geometric", "weights": "bspline"},
                         times=np.array([0.0, 0.25, 1.0]))
    np.testing.assert_array_equal(result.reference_times, [0.0, 0.25, 1.0])
    np.testing.assert_array_equal(result.frames[0], refs[0])
    np.testing.assert_array_equal(result.frames[-1], refs[-1])
    # the frame at the middle reference's time comes close to it (B-spline weights peak there)
    at = interpolate(refs, F, 5, {"start": "geometric", "weights": "bspline"},
                     times=np.array([0.0, 0.25, 1.0])).frames[1]
    assert np.sqrt(((at - refs[1]) ** 2).sum(1).mean()) < 0.5 * np.sqrt(((refs[0] - refs[1]) ** 2).sum(1).mean())


@pytest.mark.parametrize("start", ["blend", "linear", "previous"])
def test_interpolate_hands_any_other_start_to_the_solver(bending, start):
    from morphlib.online.interpolate import ReferenceGuidedInterpolator

    V, F = bending
    refs = V[[0, 6, 16]]
    options = {"weights": "bspline", "iterations": 4, "start": start}
    result = interpolate(refs, F, 7, dict(options))
    solver = ReferenceGuidedInterpolator(refs, F, **options)
    np.testing.assert_array_equal(result.frames, solver.frames(np.linspace(0.0, 1.0, 7)))


def test_protocol_ratios_are_per_dataset_and_protocol():
    import pandas as pd

    rows = []
    for dataset, scale in (("a", 1.0), ("b", 10.0)):
        for method, value in (("linear", 2.0), ("arap", 1.0), ("follow", 0.5)):
            rows.append({"dataset": dataset, "protocol": "gap", "source": 0, "target": 8, "method": method,
                         "set": scale * value, "timed": scale * value, "roughness": 1.0,
                         "captured_roughness": 2.0, "reversed": False, "n_references": 0})
    table = protocol_summary.add_protocol_ratios(pd.DataFrame(rows))
    follow = table[table["method"] == "follow"]
    np.testing.assert_allclose(follow["set_ratio"], [0.5, 0.5])
    np.testing.assert_allclose(follow["rough_ratio"], [0.5, 0.5])
    summary = protocol_summary.summarise_protocols(table)
    assert summary[(summary["method"] == "follow")]["median_set"].tolist() == [0.5, 0.5]


def test_protocol_runner_on_a_bending_sequence(bending):
    """The runner end to end on gap and sparse: every pair has every method, the best geometric
    method of each pair has ratio 1, and follow does not leave the geometric route for poses
    beyond the ends."""
    V, F = bending
    db = sequence_database(V, F)
    runner = protocols.ProtocolRunner("bend", db, {"sequence": [0, 40]}, n_frames=7, per_class=2, count=4,
                                      say=lambda *a: None)
    assert runner.applies("gap") and runner.applies("sparse") and not runner.applies("cross")
    table = protocol_summary.add_protocol_ratios(pd.concat([runner.run("gap", ["follow"], ["linear", "arap"]),
                                                            runner.run("sparse", ["follow"], ["linear", "arap"])]))
    assert set(table["protocol"]) == {"gap", "sparse"}
    gap = table[table["protocol"] == "gap"]
    assert len(gap) == 4 * 3 and set(gap["method"]) == {"follow", "linear", "arap"}
    best = gap[gap["method"] != "follow"].groupby(["source", "target"])["set_ratio"].min()
    np.testing.assert_allclose(best, 1.0)
    # the bend between the ends and around it is cut out, and every other pose lies beyond the
    # ends: follow is the ARAP morph there, never worse
    ratios = gap.pivot_table(index=["source", "target"], columns="method", values="set_ratio")
    assert np.all(ratios["follow"] <= ratios["arap"] * (1 + 1e-9))
    assert table[table["protocol"] == "sparse"]["mean"].notna().all()

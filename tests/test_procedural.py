"""Tests of the embedded procedural character database (morphlib.procedural)."""

import json

import igl
import igl.predicates
import numpy as np
import pytest

from morphlib.errors import MorphlibError
from morphlib.geometry.mesh import mesh_volume
from morphlib.procedural import (
    character_landmarks,
    experiment_poses,
    generate_character,
    generate_database,
    plot_database_grid,
    save_database_npz,
)
from morphlib.procedural import motion
from morphlib.procedural import skeleton as sk
from morphlib.procedural.skinning import dual_quaternion_skinning, quat_from_matrix
from morphlib.synthetic import cylinder, random_rotation, rotation_matrix

N_SMALL = 30


@pytest.fixture(scope="module")
def data():
    return generate_database(seed=0, n_models=N_SMALL, n_heldout=12)


@pytest.fixture(scope="module")
def default():
    return generate_character("default")


@pytest.fixture(scope="module")
def stocky():
    return generate_character("stocky")


# ----------------------------------------------------------------- analytic pieces


def test_quaternion_of_rotation_matrices():
    rng = np.random.default_rng(3)
    R = np.array([random_rotation(rng) for _ in range(20)] + [rotation_matrix((1, 0, 0), np.pi)])
    q = quat_from_matrix(R)
    w, v = q[:, :1], q[:, 1:]
    x = rng.normal(size=3)
    # rotate x with the quaternion: x + 2 v × (v × x + w x)
    rotated = x + 2 * np.cross(v, np.cross(v, x) + w * x)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.allclose(rotated, R @ x)


def test_dqs_reproduces_a_common_rigid_motion():
    V, _ = cylinder()
    rng = np.random.default_rng(0)
    W = rng.random((len(V), 3))
    W /= W.sum(axis=1, keepdims=True)
    R0, t0 = random_rotation(rng), rng.normal(size=3)
    out = dual_quaternion_skinning(V, W, np.repeat(R0[None], 3, 0), np.repeat(t0[None], 3, 0))
    assert np.allclose(out, V @ R0.T + t0)


def test_dqs_twist_keeps_the_radius():
    # two bones along a cylinder (axis z), the second twisted by 170 degrees: LBS would collapse
    # the middle ("candy wrapper"), DQS keeps every vertex at its distance from the axis
    V, _ = cylinder(radius=0.15, length=2.0)
    s = np.clip((V[:, 2] - V[:, 2].min()) / np.ptp(V[:, 2]), 0, 1)
    W = np.stack([1 - s, s], axis=1)
    R = np.array([np.eye(3), rotation_matrix((0, 0, 1), np.deg2rad(170))])
    out = dual_quaternion_skinning(V, W, R, np.zeros((2, 3)))
    assert np.allclose(np.linalg.norm(out[:, :2], axis=1), np.linalg.norm(V[:, :2], axis=1))


def test_local_rotations_are_rotations_and_mirror():
    rng = np.random.default_rng(1)
    a = rng.uniform(sk.LIMITS[..., 0], sk.LIMITS[..., 1])
    R = sk.local_rotations(a)
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    # the mirrored pose of the mirrored pose is the pose itself
    assert np.allclose(sk.mirror_angles(sk.mirror_angles(a)), a)
    assert np.allclose(sk.local_rotations(np.zeros((sk.J, 3))), np.eye(3))


def test_limits_make_hinges_one_way():
    for name in ("l_knee", "r_knee", "l_elbow", "r_elbow"):
        lo, hi = np.rad2deg(sk.LIMITS[sk.INDEX[name]]).T
        assert lo[0] == 0 and hi[0] >= 120          # flexion one way only
        assert lo[1] == hi[1] == 0 and lo[2] == hi[2] == 0


def test_walk_half_cycle_is_the_mirror_stride():
    a0, a1 = motion.action_angles("walk", 0.0), motion.action_angles("walk", 0.5)
    assert np.allclose(sk.mirror_angles(a0), a1, atol=1e-9)
    assert a0[sk.INDEX["l_hip"], 0] > np.deg2rad(20) and a1[sk.INDEX["r_hip"], 0] > np.deg2rad(20)


def test_twist_turns_the_shoulders_past_90_degrees(default):
    G0, _ = default.skeleton.forward(motion.action_angles("twist", 0.0))
    G1, _ = default.skeleton.forward(motion.action_angles("twist", 1.0))
    c = sk.INDEX["chest"]
    forward0, forward1 = G0[c] @ [0, 0, 1.0], G1[c] @ [0, 0, 1.0]
    assert np.degrees(np.arccos(np.clip(forward0 @ forward1, -1, 1))) > 90


# ----------------------------------------------------------------- the character mesh


def _check_closed_oriented_manifold(V, F):
    assert igl.is_edge_manifold(F)[0]
    assert np.all(igl.is_vertex_manifold(F))
    directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    # closed and consistently oriented: every directed edge once, and its reverse exists
    assert len(np.unique(directed, axis=0)) == len(directed)
    key = directed[:, 0] * len(V) + directed[:, 1]
    rev = directed[:, 1] * len(V) + directed[:, 0]
    assert np.all(np.isin(rev, key))
    assert len(V) - len(directed) // 2 + len(F) == 2       # one sphere-like component
    assert mesh_volume(V, F) > 0                            # outward normals


@pytest.mark.parametrize("name", ["default", "stocky"])
def test_rest_mesh_is_a_clean_closed_surface(name):
    c = generate_character(name)
    V, F = c.vertices, c.faces
    assert V.dtype == np.float64 and F.dtype == np.int64
    assert 3000 <= len(V) <= 8000
    _check_closed_oriented_manifold(V, F)
    found, _, _ = igl.predicates.find_self_intersections(V, F, True)
    assert not found
    assert V[:, 1].min() == pytest.approx(0.0, abs=1e-12)
    assert 1.7 < V[:, 1].max() < 2.0
    # faces +z: the feet point forward, the nose is in front
    feet = V[V[:, 1] < 0.03]
    assert feet[:, 2].max() > -2 * feet[:, 2].min()
    # triangle quality after isotropic remeshing: no slivers
    angles = igl.internal_angles(V, F)
    assert np.degrees(angles.min()) > 5.0 and np.degrees(np.median(angles.min(axis=1))) > 40.0


def test_default_mesh_resolution(default):
    assert 3200 <= len(default.vertices) <= 3800


def test_skinning_weights(default):
    W = default.weights
    assert W.shape == (len(default.vertices), sk.J)
    assert W.min() >= 0
    assert np.allclose(W.sum(axis=1), 1.0)
    assert np.count_nonzero(W, axis=1).max() <= 4
    # each joint moves some vertices, and the weights vary smoothly along edges
    assert np.all(W.max(axis=0) > 0.5)
    E = igl.edges(default.faces)
    assert np.abs(W[E[:, 0]] - W[E[:, 1]]).max() < 0.6


# ----------------------------------------------------------------- the database


def test_database_layout(data, default):
    N, n = N_SMALL, len(default.vertices)
    assert data["vertices"].shape == (N, n, 3) and data["vertices"].dtype == np.float64
    assert np.array_equal(data["faces"], default.faces)
    assert data["joint_angles"].shape == (N, sk.J, 3)
    assert data["names"].shape == data["action"].shape == data["frame"].shape == (N,)
    assert len(set(data["names"])) == N
    assert set(data["action"]) == set(motion.ACTIONS)
    for a in motion.ACTIONS:  # consecutive frames 0..K-1 of every action
        assert np.array_equal(data["frame"][data["action"] == a], np.arange(np.sum(data["action"] == a)))
    assert data["heldout_vertices"].shape == (12, n, 3)
    assert data["heldout_joint_angles"].shape == (12, sk.J, 3)
    assert np.all(data["vertices"][:, :, 1].min(axis=1) == 0.0)  # feet on the ground


def test_posing_matches_skinning(data, default):
    again = default.pose(data["joint_angles"][3])
    assert np.allclose(again, data["vertices"][3])


def test_same_seed_same_database(data):
    again = generate_database(seed=0, n_models=N_SMALL, n_heldout=12)
    for key in ("vertices", "faces", "joint_angles", "heldout_vertices", "heldout_joint_angles"):
        assert np.array_equal(again[key], data[key]), key
    assert again["experiments"] == data["experiments"]
    assert np.array_equal(again["names"], data["names"])


def test_different_seed_different_poses(data):
    other = generate_database(seed=1, n_models=N_SMALL, n_heldout=12)
    assert np.array_equal(other["faces"], data["faces"])
    assert not np.allclose(other["joint_angles"], data["joint_angles"])
    assert np.abs(other["vertices"] - data["vertices"]).max() > 1e-3


def test_joint_angles_within_limits(data):
    assert np.all(sk.within_limits(data["joint_angles"]))
    assert np.all(sk.within_limits(data["heldout_joint_angles"]))
    knees = [sk.INDEX[k] for k in ("l_knee", "r_knee", "l_elbow", "r_elbow")]
    assert data["joint_angles"][:, knees, 0].min() >= 0


def test_heldout_poses_are_not_database_poses(data):
    A = data["joint_angles"].reshape(len(data["joint_angles"]), -1)
    H = data["heldout_joint_angles"].reshape(len(data["heldout_joint_angles"]), -1)
    gap = np.sqrt(((H[:, None] - A[None]) ** 2).sum(-1)).min(axis=1)
    assert gap.min() > 1e-3
    assert set(data["heldout_action"]) <= set(motion.ACTIONS)


def test_volume_is_nearly_preserved(data, default):
    v0 = mesh_volume(default.vertices, default.faces)
    ratio = np.array([mesh_volume(V, data["faces"]) for V in data["vertices"]]) / v0
    # worst seen on the default database (80 models, seed 0): -0.5 % .. +4.7 % (arms overhead)
    assert np.abs(ratio - 1).max() < 0.06


def test_posed_models_stay_manifold_and_mostly_free_of_self_intersections(data):
    F = data["faces"]
    hits = sum(igl.predicates.find_self_intersections(V, F, True)[0] for V in data["vertices"])
    assert hits <= 1


def test_experiments(data):
    exps = json.loads(str(data["experiments"]))
    names = {e["name"] for e in exps}
    assert {"arms_down_to_overhead", "stride_to_mirror", "twist_past_90"} <= names
    assert sum(e["kind"] == "large" for e in exps) >= 3
    seqs = [e for e in exps if e["kind"] == "sequence"]
    assert seqs
    N = len(data["vertices"])
    for e in exps:
        assert 0 <= e["source"] < N and 0 <= e["target"] < N and e["source"] != e["target"]
        assert e["kind"] in ("large", "sequence") and e["description"]
    for e in seqs:
        chain = [e["source"], *e["between"], e["target"]]
        assert len(set(data["action"][chain])) == 1
        assert np.all(np.diff(data["frame"][chain]) == 1)
    big = [e for e in exps if e["name"] == "arms_down_to_overhead"][0]
    hand = sk.INDEX["l_wrist"]
    ang = data["joint_angles"]
    c = generate_character("default")
    (_, P0), (_, P1) = c.skeleton.forward(ang[big["source"]]), c.skeleton.forward(ang[big["target"]])
    assert P0[hand, 1] < 1.0 < 1.8 < P1[hand, 1]


def test_too_small_database_is_an_error():
    with pytest.raises(MorphlibError):
        generate_database(n_models=10)
    with pytest.raises(MorphlibError):
        generate_database(character="nobody")


# ----------------------------------------------------------------- second character, landmarks


def test_second_character(data, default, stocky):
    assert len(stocky.vertices) != len(default.vertices)
    assert stocky.vertices[:, 1].max() > default.vertices[:, 1].max()
    assert mesh_volume(stocky.vertices, stocky.faces) > 1.2 * mesh_volume(default.vertices, default.faces)
    e = experiment_poses(data, "arms_down_to_overhead", character="stocky")
    assert e["vertices"].shape == (2, len(stocky.vertices), 3)
    assert np.array_equal(e["faces"], stocky.faces)
    _check_closed_oriented_manifold(e["vertices"][1], e["faces"])


def test_stocky_database_has_its_own_connectivity():
    other = generate_database(seed=0, n_models=N_SMALL, n_heldout=0, character="stocky")
    assert other["vertices"].shape[1] == len(generate_character("stocky").vertices)
    assert other["heldout_vertices"].shape[0] == 0


def test_landmarks(default, stocky):
    lm = character_landmarks()
    assert 15 <= len(lm) <= 25
    L = np.array(list(lm.values()))
    assert L.shape == (len(lm), 2)
    assert L[:, 0].max() < len(default.vertices) and L[:, 1].max() < len(stocky.vertices) and L.min() >= 0
    assert len(np.unique(L[:, 0])) == len(L) and len(np.unique(L[:, 1])) == len(L)
    for name, (i, j) in lm.items():
        a, b = default.vertices[i], stocky.vertices[j]
        if name == "head_top":
            assert a[1] == default.vertices[:, 1].max() and b[1] == stocky.vertices[:, 1].max()
        if name.startswith("l_"):
            assert a[0] > 0.05 and b[0] > 0.05
        if name.startswith("r_"):
            assert a[0] < -0.05 and b[0] < -0.05
        # same anatomical point: normalised heights agree
        assert abs(a[1] / default.vertices[:, 1].max() - b[1] / stocky.vertices[:, 1].max()) < 0.06, name


# ----------------------------------------------------------------- files


def test_save_database_npz_roundtrip(tmp_path, data):
    path = save_database_npz(tmp_path / "sub" / "db.npz", data)
    with np.load(path) as f:
        assert np.array_equal(f["vertices"], data["vertices"])
        assert np.array_equal(f["faces"], data["faces"])
        assert list(f["names"]) == list(data["names"])
        assert json.loads(str(f["experiments"])) == json.loads(data["experiments"])
    assert sorted(p.name for p in path.parent.iterdir()) == ["db.npz"]


def test_plot_database_grid(tmp_path, data):
    from PIL import Image

    path = tmp_path / "grid.png"
    img = plot_database_grid(data, path, n=8, columns=4)
    assert path.exists() and img.ndim == 3
    with Image.open(path) as im:
        arr = np.asarray(im.convert("RGB"))
    assert arr.std() > 5  # not blank

"""Keyframe placement (issue 25): the first frame is the source as given, the last the target as
given, the motion between them interpolated without jumps; ``placement="source"`` is the old
behaviour."""

import json

import numpy as np
import pytest

from morphlib import defaults
from morphlib.foreign.inputs import remesh_inputs
from morphlib.foreign.morph import morph_foreign
from morphlib.online.morph import morph, morph_pair
from morphlib.geometry.align import (align_database, interpolate_similarity, inverse_rigid, rigid_matrix, rotation_angle,
                            split_similarity, transform_points)
from morphlib.errors import MorphlibError
from morphlib.io.database import MeshDatabase
from morphlib.io.meshfiles import read_mesh, write_mesh
from morphlib.synthetic import bent_cylinder_database, random_rotation

BASELINES = ("arap", "poisson", "linear", "spacetime")


def diag(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


def axis_rotation(axis, angle):
    """Rotation (3, 3) by ``angle`` radians about ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


# -------------------------------------------------------------------------------- the primitive
def test_interpolated_similarity_halfway_is_half_the_rotation_the_mean_log_scale_and_the_midpoint():
    Rz = axis_rotation([0, 0, 1], np.pi / 2)
    M0, M1 = np.eye(4), rigid_matrix(4.0 * Rz, [10.0, -2.0, 3.0])
    c = np.array([1.0, 0.0, 0.0])
    M = interpolate_similarity(M0, M1, np.array([0.0, 0.5, 1.0]), c)
    assert np.array_equal(M[0], M0) and np.array_equal(M[-1], M1)
    s, R, _ = split_similarity(M[1])
    assert s == pytest.approx(2.0, rel=1e-14)  # sqrt(1 * 4)
    np.testing.assert_allclose(R, axis_rotation([0, 0, 1], np.pi / 4), atol=1e-14)
    # the centre moves on the straight line: half-way between its two images
    np.testing.assert_allclose(transform_points(c, M[1]), 0.5 * (c + transform_points(c, M1)), atol=1e-13)


def test_split_similarity_refuses_a_shear_or_a_reflection():
    for A in (np.diag([1.0, 2.0, 1.0]), np.diag([-1.0, 1.0, 1.0])):
        with pytest.raises(MorphlibError, match="not a similarity"):
            split_similarity(rigid_matrix(A, np.zeros(3)))


def test_inverse_rigid_undoes_an_alignment():
    rng = np.random.default_rng(1)
    V, R, t = rng.normal(size=(9, 3)), random_rotation(rng), rng.normal(size=3)
    np.testing.assert_allclose(transform_points(V @ R.T + t, inverse_rigid(R, t)), V, atol=1e-13)


# --------------------------------------------------------------------------- database models
@pytest.fixture(scope="module")
def keyframe_db():
    """Bent cylinders far from the origin: the source model 0 moved by one rigid motion, the
    target model 7 by a quarter turn about a slanted axis and a translation; the others at random."""
    rng = np.random.default_rng(3)
    vertices, faces = bent_cylinder_database(angles=np.linspace(0, 1.4, 8))
    moved = np.stack([V @ random_rotation(rng).T + rng.normal(size=3) for V in vertices])
    moved[0] = vertices[0] @ axis_rotation([0, 1, 0], 0.3).T + [20.0, 0.0, 0.0]
    moved[7] = vertices[7] @ axis_rotation([1, 2, -1], np.pi / 2).T + [20.0, 15.0, -5.0]
    return MeshDatabase(moved, faces, [f"bend{i}" for i in range(8)])


@pytest.mark.parametrize("method", ("datadriven",) + BASELINES)
def test_keyframes_hit_the_given_source_and_target(keyframe_db, method):
    db = keyframe_db
    result, _ = morph(db, 0, 7, n_frames=6, method=method, show_progress=False, max_size=10)
    for frame, given in ((result.frames[0], db.vertices[0]), (result.frames[-1], db.vertices[7])):
        assert np.abs(frame - given).max() <= 1e-9 * diag(given)
    if method == "datadriven":  # the references' ends are placed at their times 0 and 1 too
        assert np.abs(result.references[0] - db.vertices[0]).max() <= 1e-9 * diag(db.vertices[0])
        assert np.abs(result.references[-1] - db.vertices[7]).max() <= 1e-9 * diag(db.vertices[7])


def test_keyframe_placement_has_no_jump_and_no_swing(keyframe_db):
    db = keyframe_db
    K = 9
    result, _ = morph(db, 0, 7, n_frames=K, show_progress=False)
    P = result.placement
    assert P.shape == (K, 4, 4)
    R = np.stack([split_similarity(M)[1] for M in P])
    total = rotation_angle(R[-1] @ R[0].T)
    assert total > 1.0  # the ends really differ in orientation
    steps = rotation_angle(R[1:] @ np.swapaxes(R[:-1], 1, 2))
    assert steps.max() <= total / (K - 1) * (1 + 1e-9)
    assert steps.sum() == pytest.approx(total, rel=1e-9)  # the geodesic: no detour
    # no swing: every frame's centroid stays by the straight line between the ends' centroids (an
    # interpolation about the origin, 20 diagonals away, would swing it along an arc)
    c0, c1 = result.frames[0].mean(0), result.frames[-1].mean(0)
    line = (1 - result.times)[:, None] * c0 + result.times[:, None] * c1
    drift = np.linalg.norm(result.frames.mean(1) - line, axis=1).max()
    assert drift < 0.05 * diag(db.vertices[0]), drift
    # the frames are the aligned-frame morph moved by these placements
    aligned = align_database(db.vertices)[0]
    moved_back = transform_points(result.frames, np.linalg.inv(P))
    np.testing.assert_allclose(moved_back[0], aligned[0], atol=1e-9 * diag(aligned[0]))
    np.testing.assert_allclose(moved_back[-1], aligned[7], atol=1e-9 * diag(aligned[0]))


@pytest.mark.parametrize("method", ("datadriven", "linear"))
def test_source_placement_is_the_old_behaviour(keyframe_db, method):
    """``placement="source"``: the aligned-frame morph moved by the inverse of the source's
    alignment, bit for bit (the formula of the earlier releases)."""
    db = keyframe_db
    result, space_db = morph(db, 0, 7, n_frames=5, method=method, show_progress=False,
                             placement="source")
    aligned, R, t = align_database(db.vertices)
    plain = morph_pair(method, space_db, aligned[0], aligned[7], db.faces, 5,
                       variant=defaults.PATH_VARIANT)
    assert np.array_equal(result.frames, (plain.frames - t[0]) @ R[0])
    assert np.array_equal(result.placement, np.tile(inverse_rigid(R[0], t[0]), (5, 1, 1)))
    # the target's own motion is removed: the last frame is the target in the source's placement
    assert np.abs(result.frames[-1] - db.vertices[7]).max() > 0.1 * diag(db.vertices[7])


def test_unknown_placement_is_refused(keyframe_db):
    with pytest.raises(MorphlibError, match="unknown placement 'target'"):
        morph(keyframe_db, 0, 7, method="linear", placement="target")


def test_cli_placement_option(tmp_path, keyframe_db, capsys):
    from morphlib.cli import main

    db_path = tmp_path / "db.npz"
    keyframe_db.save_npz(db_path)
    frames = {}
    for placement in ("keyframes", "source", None):
        out = tmp_path / str(placement)
        extra = ["--placement", placement] if placement else []
        assert main(["morph", "--database", str(db_path), "--source", "0", "--target", "7", "--frames", "4",
                     "--method", "linear", "--out", str(out), "--quiet", *extra]) == 0
        with np.load(out / "frames.npz") as data:
            frames[placement] = data["vertices"]
        assert json.loads((out / "summary.json").read_text())["placement"] == (placement or "keyframes")
        V, _ = read_mesh(out / "frame_003.obj")  # the meshes are the placed frames
        np.testing.assert_allclose(V, frames[placement][-1], atol=1e-9 * diag(V))
    assert np.array_equal(frames[None], frames["keyframes"])
    np.testing.assert_allclose(frames["keyframes"][-1], keyframe_db.vertices[7], atol=1e-9 * 20)
    api, _ = morph(keyframe_db, 0, 7, n_frames=4, method="linear", placement="source")
    assert np.array_equal(frames["source"], api.frames)
    with pytest.raises(SystemExit) as exit_info:
        main(["morph", "--database", str(db_path), "--source", "0", "--target", "7",
              "--out", str(tmp_path / "bad"), "--placement", "target"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'target'" in capsys.readouterr().err


# ---------------------------------------------------------------------------- foreign meshes
@pytest.fixture(scope="module")
def foreign_pair(tmp_path_factory):
    """The tubes of test_foreign written as files: the source at scale 2, turned and moved; the
    bent target at scale 2.6 (its own size), a further quarter turn and another translation."""
    from tests.test_foreign import tubes

    database, ends, H, lm = tubes.__wrapped__()
    folder = tmp_path_factory.mktemp("foreign")
    rng = np.random.default_rng(8)
    Ra = random_rotation(rng)
    Rb = axis_rotation([0.3, -1.0, 0.5], np.pi / 2) @ Ra
    paths = [str(write_mesh(folder / "source.obj", 2.0 * ends[0] @ Ra.T + [5.0, -3.0, 1.0], H)),
             str(write_mesh(folder / "target.obj", 2.6 * ends[1] @ Rb.T + [12.0, 4.0, -6.0], H))]
    np.savetxt(folder / "lm.csv", lm, fmt="%d", delimiter=",", header="template,target", comments="")
    return database, paths, str(folder / "lm.csv"), lm


def quiet(*_):
    pass


def expected_ends(database, inputs, lm):
    """The remeshed inputs moved by their own similarity (``to_input``): (len(inputs), n, 3)."""
    aligned = align_database(database.vertices)[0]
    remeshed, quality = remesh_inputs(aligned, database.faces, inputs, [lm] * len(inputs), say=quiet)
    return np.stack([transform_points(V, np.asarray(q["to_input"])) for V, q in zip(remeshed, quality)])


@pytest.mark.parametrize("method", ["datadriven", "linear"])
def test_foreign_keyframes_are_the_remeshed_inputs_in_their_own_scale_and_placement(foreign_pair, method):
    """After remeshing to the database connectivity the target is not the input mesh: the last
    frame is compared with the remeshed target moved by the target's own similarity (its scale,
    rotation and translation), the first with the remeshed source moved by the source's."""
    from morphlib.geometry.closest import closest_points

    database, paths, lm_file, lm = foreign_pair
    result, summary = morph_foreign(database, paths[0], paths[1], landmarks=lm_file, n_frames=4,
                                    method=method, say=quiet, show_progress=False, max_size=10)
    inputs = [read_mesh(p) for p in paths]
    expected = expected_ends(database, inputs, lm)
    for frame, want in zip((result.frames[0], result.frames[-1]), expected):
        assert np.abs(frame - want).max() <= 1e-9 * diag(want)
    # ... which lie on the inputs as given, at their own size (the target 1.3 times the source)
    for frame, (V, F_in) in zip((result.frames[0], result.frames[-1]), inputs):
        assert closest_points(frame, V, F_in)[0].max() < 0.01 * diag(V)
        assert diag(frame) == pytest.approx(diag(V), rel=0.01)
    # remesh_inputs gives the target the source's similarity scale (its own size is a shape change
    # in the database frame): one scale throughout
    s = np.array([split_similarity(M)[0] for M in result.placement])
    np.testing.assert_allclose(s, s[0], rtol=1e-12)


def test_foreign_target_with_a_database_source_and_the_source_placement(foreign_pair):
    database, paths, lm_file, lm = foreign_pair
    options = dict(landmarks=lm_file, n_frames=4, method="linear", say=quiet, show_progress=False)
    result, _ = morph_foreign(database, 1, paths[1], **options)
    want = expected_ends(database, [read_mesh(paths[1])], lm)[0]
    assert np.abs(result.frames[-1] - want).max() <= 1e-9 * diag(want)
    assert np.abs(result.frames[0] - database.vertices[1]).max() <= 1e-9 * diag(database.vertices[1])
    # from the database's scale to the target file's: log-linear, so no frame jumps in size
    s = np.array([split_similarity(M)[0] for M in result.placement])
    assert s[0] == pytest.approx(1.0, abs=1e-12) and s[-1] > 2.0
    np.testing.assert_allclose(np.diff(np.log(s)), np.log(s[-1] / s[0]) / 3, rtol=1e-9)
    # placement="source": every frame moved by the source's motion only (first placement everywhere)
    old, _ = morph_foreign(database, 1, paths[1], placement="source", **options)
    assert np.abs(old.frames[0] - result.frames[0]).max() <= 1e-12 * diag(want)
    back = transform_points(transform_points(result.frames, np.linalg.inv(result.placement)), old.placement[0])
    np.testing.assert_allclose(old.frames, back, atol=1e-9 * diag(want))
    assert np.abs(old.frames[-1] - want).max() > 0.1 * diag(want)


def test_database_models_are_placed_rigidly(keyframe_db):
    """Database models have no scale: every placement is a rigid motion (scale 1)."""
    result, _ = morph(keyframe_db, 0, 7, n_frames=5, method="poisson")
    np.testing.assert_allclose([split_similarity(M)[0] for M in result.placement], 1.0, atol=1e-12)

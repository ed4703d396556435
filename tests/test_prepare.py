"""Prepared shape spaces (prepare once, morph many times) and the shared-factorisation upsampling."""

import json
from itertools import combinations

import numpy as np
import pytest

from morphlib import defaults
from morphlib.cli import main
from morphlib.errors import MorphlibError
from morphlib.foreign.morph import morph_foreign
from morphlib.io import results
from morphlib.io.database import load_database
from morphlib.offline.prepare import content_hash, prepare
from morphlib.offline.upsample import pair_tiles, upsample_database
from morphlib.online.interpolate import PairInterpolator, arap_interpolate_pair
from morphlib.online.morph import morph
from morphlib.synthetic import bent_cylinder_database


# ------------------------------------------------------------------------------ pair interpolation
def test_pair_interpolator_equals_the_two_shape_interpolation_with_the_same_weights():
    V, F = bent_cylinder_database()
    shared = PairInterpolator(V, F, weights_from=2)
    for j in (0, 4, 6):
        # weights_from=2: the same system as arap_interpolate_pair(V[2], ...), which takes the
        # cotangent weights of its first shape
        expected = arap_interpolate_pair(V[2], V[j], F, 0.5)
        assert np.allclose(shared.pair(2, j, 0.5), expected, atol=1e-10)
    assert np.array_equal(shared.pair(1, 3, 0.0), V[1]) and np.array_equal(shared.pair(1, 3, 1.0), V[3])


@pytest.mark.parametrize("size", [1, 2, 7, 8, 9, 17, 30])
def test_pair_tiles_cover_every_pair_once(size):
    tiles = pair_tiles(size, tile=4)
    pairs = [tuple(p) for tile in tiles for p in tile.tolist()]
    assert sorted(pairs) == list(combinations(range(size), 2))


def test_upsampling_does_not_depend_on_the_number_of_workers():
    V, F = bent_cylinder_database()
    one = upsample_database(V, F, show_progress=False, workers=1)
    two = upsample_database(V, F, show_progress=False, workers=2)
    assert np.array_equal(one.vertices, two.vertices)
    assert np.array_equal(one.provenance, two.provenance)
    # each new model is the ARAP interpolation of its pair, with its cluster's weights
    members = {int(c): np.flatnonzero(one.labels == c) for c in np.unique(one.labels)}
    for row, (i, j) in zip(one.vertices[len(V):], one.provenance[len(V):]):
        assert one.labels[i] == one.labels[j]
        diag = np.linalg.norm(V[i].max(0) - V[i].min(0))
        reference = arap_interpolate_pair(V[i], V[j], F, 0.5)
        assert np.sqrt(((row - reference) ** 2).sum(1).mean()) < 0.02 * diag
        assert i in members[int(one.labels[i])]


# ---------------------------------------------------------------------------------- prepared files
@pytest.fixture(scope="module")
def database():
    V, F = bent_cylinder_database()
    rng = np.random.default_rng(3)
    # every model somewhere else, so that the alignment is not the identity
    moved = []
    for k, model in enumerate(V):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        moved.append(model @ R.T + rng.normal(size=3))
    from morphlib.io.database import MeshDatabase

    return MeshDatabase(np.stack(moved), F, [f"bend{k}" for k in range(len(V))], path="bend.npz")


@pytest.mark.parametrize("variant", ["chain", "paper", "neighbourhood"])
@pytest.mark.parametrize("mmap", [False, True])
def test_prepared_spaces_round_trip_and_give_the_same_morph(tmp_path, database, variant, mmap):
    prepared = prepare(database, variant=variant, show_progress=False, exclude=[3])
    path = results.save_spaces(tmp_path / "spaces.npz", prepared)
    back = results.load_spaces(path, mmap=mmap)
    for name in ("vertices", "provenance", "labels", "exemplars"):
        assert np.array_equal(getattr(back.space_db, name), getattr(prepared.space_db, name)), name
    assert np.array_equal(back.kept, [0, 1, 2, 4, 5, 6])
    assert back.meta["variant"] == variant and back.meta["config"]["exclude"] == [3]
    assert back.meta["content_hash"] == content_hash(database)
    fresh, _ = morph(database, 0, 6, n_frames=6, variant=variant, exclude=[3], show_progress=False)
    reused, _ = morph(database, 0, 6, n_frames=6, variant=variant, prepared=back, show_progress=False)
    assert np.array_equal(fresh.frames, reused.frames)
    assert np.allclose(reused.frames[0], database.vertices[0], atol=1e-9)


def test_paper_spaces_serve_the_variants_of_the_original_models(database):
    prepared = prepare(database, variant="paper", show_progress=False)
    chain = prepared.spaces_for("chain")
    assert chain.n_models == database.n_models and len(chain.exemplars) == database.n_models
    with pytest.raises(MorphlibError, match="prepare --path-variant paper"):
        prepare(database, variant="chain", show_progress=False).spaces_for("paper")


def test_a_file_that_is_not_prepared_spaces_is_a_one_line_error(tmp_path):
    other = tmp_path / "other.npz"
    np.savez(other, vertices=np.zeros((2, 3, 3)))
    with pytest.raises(MorphlibError, match="not a prepared-spaces file"):
        results.load_spaces(other)
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(MorphlibError, match="junk.npz: damaged prepared spaces or not an npz file"):
        results.load_spaces(tmp_path / "junk.npz")


def test_another_format_version_is_refused(tmp_path, database):
    path = results.save_spaces(tmp_path / "spaces.npz", prepare(database, show_progress=False))
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    meta["version"] = 99
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)
    with pytest.raises(MorphlibError, match="version 99"):
        results.load_spaces(path)


# ----------------------------------------------------------------------------------------- CLI
def test_cli_prepare_then_morph_equals_one_call(tmp_path, tiny_database, capsys):
    spaces = tmp_path / "tiny_spaces.npz"
    assert main(["prepare", "--database", str(tiny_database), "--out", str(spaces), "--quiet"]) == 0
    assert main(["morph", "--spaces", str(spaces), "--source", "0", "--target", "bend5", "--frames", "5",
                 "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert main(["morph", "--database", str(tiny_database), "--source", "0", "--target", "5", "--frames", "5",
                 "--out", str(tmp_path / "b"), "--quiet"]) == 0
    a = np.load(tmp_path / "a" / "frames.npz")["vertices"]
    b = np.load(tmp_path / "b" / "frames.npz")["vertices"]
    assert np.array_equal(a, b)
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["spaces"] == str(spaces) and summary["path_variant"] == defaults.PATH_VARIANT
    # the database the spaces came from passes the content check
    assert main(["morph", "--spaces", str(spaces), "--database", str(tiny_database), "--source", "0",
                 "--target", "5", "--frames", "3", "--out", str(tmp_path / "c"), "--quiet"]) == 0


def test_cli_spaces_refuse_another_database_and_other_offline_options(tmp_path, tiny_database, capsys):
    spaces = tmp_path / "tiny_spaces.npz"
    assert main(["prepare", "--database", str(tiny_database), "--out", str(spaces), "--quiet"]) == 0
    with np.load(tiny_database) as data:
        vertices, faces, names = data["vertices"].copy(), data["faces"], data["names"]
    vertices[3] *= 1.01
    other = tmp_path / "other.npz"
    np.savez(other, vertices=vertices, faces=faces, names=names)
    capsys.readouterr()
    cases = [(["--database", str(other)], "prepared from another database"),
             (["--seed", "4"], "prepared with --seed 0, not 4"),
             (["--exclude", "2"], "prepared excluding no models"),
             (["--path-variant", "paper"], "prepare --path-variant paper")]
    for extra, message in cases:
        code = main(["morph", "--spaces", str(spaces), "--source", "0", "--target", "5", "--out",
                     str(tmp_path / "x"), "--quiet", *extra])
        err = capsys.readouterr().err
        assert code == 2 and message in err and err.count("\n") == 1, (extra, err)
        assert not (tmp_path / "x").exists()


def test_cli_prepare_refuses_a_bad_output_name(tmp_path, tiny_database, capsys):
    assert main(["prepare", "--database", str(tiny_database), "--out", str(tmp_path / "spaces.txt")]) == 2
    assert "written as .npz" in capsys.readouterr().err
    assert not (tmp_path / "spaces.txt").exists()


def test_database_loader_reads_the_spaces_database_by_name(tmp_path, tiny_database):
    spaces = tmp_path / "s.npz"
    assert main(["prepare", "--database", str(tiny_database), "--out", str(spaces), "--quiet"]) == 0
    prepared = results.load_spaces(spaces)
    original = load_database(tiny_database)
    assert prepared.aligned.index("bend4") == original.index("bend4") == 4


# ------------------------------------------------------------------------------ scalable spaces
def test_scalable_prepared_spaces_round_trip_and_find_the_dense_chain(tmp_path, database):
    prepared = prepare(database, variant="chain", show_progress=False, scalable=True)
    assert prepared.space_db.graph is not None and prepared.meta["config"]["scalable"]
    path = results.save_spaces(tmp_path / "scalable.npz", prepared)
    back = results.load_spaces(path, mmap=True)
    assert (back.space_db.graph != prepared.space_db.graph).nnz == 0
    assert back.space_db.finder.reduction is not None
    a, _ = morph(database, 0, 6, n_frames=5, prepared=prepared, show_progress=False)
    b, _ = morph(database, 0, 6, n_frames=5, prepared=back, show_progress=False)
    assert np.array_equal(a.frames, b.frames)
    # seven models, ten neighbours each: the graph is complete, and the path is the dense one
    dense, _ = morph(database, 0, 6, n_frames=5, show_progress=False)
    assert [r["members"] for r in a.summary()["references"]] == [r["members"] for r in dense.summary()["references"]]
    diag = np.linalg.norm(np.ptp(database.vertices[0], axis=0))
    assert np.abs(a.frames - dense.frames).max() < 1e-4 * diag  # float32 storage of the models


def test_scalable_paper_spaces_upsample_as_the_dense_ones_and_round_trip(tmp_path, database):
    dense = prepare(database, variant="paper", show_progress=False, exclude=[3])
    prepared = prepare(database, variant="paper", show_progress=False, exclude=[3], scalable=True)
    space_db = prepared.space_db
    assert prepared.meta["config"]["scalable"] and space_db.graph is not None
    # the small database is upsampled as by the dense stage: same models, provenance, clusters
    assert space_db.n_models == dense.space_db.n_models > len(prepared.kept)
    assert prepared.meta["models_after_interp"] == dense.meta["models_after_interp"]
    for name in ("provenance", "upsample_labels", "labels", "exemplars"):
        assert np.array_equal(getattr(space_db, name), getattr(dense.space_db, name)), name
    assert np.allclose(space_db.vertices, dense.space_db.vertices, atol=1e-5)  # float32 alignment
    assert prepared.meta["timings"]["upsample_s"] > 0
    path = results.save_spaces(tmp_path / "scalable_paper.npz", prepared)
    back = results.load_spaces(path, mmap=True)
    for name in ("vertices", "provenance", "upsample_labels", "labels", "exemplars"):
        assert np.array_equal(getattr(back.space_db, name), getattr(space_db, name)), name
    assert (back.space_db.graph != space_db.graph).nnz == 0
    a, _ = morph(database, 0, 6, n_frames=5, variant="paper", prepared=prepared, show_progress=False)
    b, _ = morph(database, 0, 6, n_frames=5, variant="paper", prepared=back, show_progress=False)
    assert np.array_equal(a.frames, b.frames)
    # the path through the local spaces is the dense one (interpolated members included)
    c, _ = morph(database, 0, 6, n_frames=5, variant="paper", prepared=dense, show_progress=False)
    refs, expected = a.summary(space_db)["references"], c.summary(dense.space_db)["references"]
    assert [r["members"] for r in refs] == [r["members"] for r in expected]
    assert [r["provenance"] for r in refs] == [r["provenance"] for r in expected]
    diag = np.linalg.norm(np.ptp(database.vertices[0], axis=0))
    assert np.abs(a.frames - c.frames).max() < 1e-4 * diag
    # the variants of the original models come from them too (the dense finder of the originals)
    chain, _ = morph(database, 0, 6, n_frames=5, prepared=back, show_progress=False)
    fresh, _ = morph(database, 0, 6, n_frames=5, exclude=[3], show_progress=False)
    assert np.abs(chain.frames - fresh.frames).max() < 1e-4 * diag


def test_cli_prepare_scalable(tmp_path, tiny_database):
    spaces = tmp_path / "big.npz"
    assert main(["prepare", "--database", str(tiny_database), "--out", str(spaces), "--scalable", "--quiet"]) == 0
    assert results.load_spaces(spaces).meta["config"]["scalable"] is True
    assert main(["morph", "--spaces", str(spaces), "--source", "0", "--target", "6", "--frames", "4",
                 "--out", str(tmp_path / "m"), "--quiet"]) == 0


def test_foreign_inputs_morph_the_same_from_prepared_spaces(tmp_path):
    from tests.test_foreign import quiet, tubes, write_inputs  # noqa: F401 (the fixture's function)

    database, ends, H, lm = tubes.__wrapped__()
    paths, lm_file = write_inputs(tmp_path, ends, H, lm, 2.0, np.eye(3), np.zeros(3))
    options = dict(landmarks=lm_file, n_frames=4, say=quiet, show_progress=False, max_size=10)
    fresh, summary = morph_foreign(database, paths[0], paths[1], **options)
    prepared = prepare(database, max_size=10, show_progress=False)
    reused, reused_summary = morph_foreign(database, paths[0], paths[1], prepared=prepared, **options)
    assert reused_summary["closest_models"] == summary["closest_models"]
    assert np.array_equal(reused.frames, fresh.frames)

import json

import numpy as np
import pytest

from morphlib.cli import main
from morphlib.geometry.align import procrustes
from morphlib.io.database import MeshDatabase
from morphlib.io.meshfiles import read_mesh, write_mesh
from morphlib.online.morph import morph
from morphlib.synthetic import bent_cylinder_database, random_rotation


@pytest.fixture(scope="module")
def moved_db():
    """Bent cylinders, each moved by its own random rigid motion (alignment must undo them)."""
    rng = np.random.default_rng(5)
    vertices, faces = bent_cylinder_database(angles=np.linspace(0, 1.5, 12))
    moved = np.stack([V @ random_rotation(rng).T + rng.normal(size=3) for V in vertices])
    return MeshDatabase(moved, faces, [f"bend{i:02d}" for i in range(12)])


def test_morph_ends_are_source_and_rigidly_moved_target(moved_db):
    result, space_db = morph(moved_db, 0, 11, n_frames=7, show_progress=False, variant="paper")
    assert result.frames.shape == (7, moved_db.n_vertices, 3)
    np.testing.assert_allclose(result.frames[0], moved_db.vertices[0], atol=1e-7)
    R, t = procrustes(moved_db.vertices[11], result.frames[-1])
    np.testing.assert_allclose(moved_db.vertices[11] @ R.T + t, result.frames[-1], atol=1e-7)
    lengths = np.asarray(result.path.lengths)
    assert np.all(np.diff(lengths) <= 1e-12)
    assert space_db.n_models > moved_db.n_models  # 12 < 200 models: upsampled


@pytest.mark.parametrize("method", ["linear", "poisson", "arap"])
def test_baselines_behind_the_same_interface(moved_db, method):
    result, space_db = morph(moved_db, 2, 9, n_frames=5, method=method)
    assert space_db is None and result.method == method
    np.testing.assert_allclose(result.frames[0], moved_db.vertices[2], atol=1e-7)


def test_exclude_keeps_models_out_of_the_references(moved_db):
    excluded = list(range(3, 9))
    result, space_db = morph(moved_db, 2, 9, n_frames=5, exclude=excluded, show_progress=False)
    assert space_db.n_original == moved_db.n_models - len(excluded)
    with pytest.raises(Exception, match="removes the source or the target"):
        morph(moved_db, 2, 9, exclude=[2], show_progress=False)


def test_cli_morph_writes_frames_meshes_and_summary(tmp_path, moved_db, capsys):
    db_path = tmp_path / "db.npz"
    moved_db.save_npz(db_path)
    out = tmp_path / "out"
    assert main(["morph", "--database", str(db_path), "--source", "bend00", "--target", "11", "--frames", "6",
                 "--out", str(out), "--exclude", "4-6", "--quiet"]) == 0
    with np.load(out / "frames.npz") as data:
        frames, faces = data["vertices"], data["faces"]
    assert frames.shape == (6, moved_db.n_vertices, 3)
    np.testing.assert_array_equal(faces, moved_db.faces)
    V, F = read_mesh(out / "frame_005.obj")
    np.testing.assert_allclose(V, frames[5], atol=1e-12)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["source"] == "bend00" and summary["target"] == "bend11"
    assert set(summary["timings"]) >= {"path_s", "factor_s", "iteration_s"}
    lengths = summary["path_length_per_iteration"]
    assert all(b <= a + 1e-12 for a, b in zip(lengths, lengths[1:]))
    for ref in summary["references"]:
        assert abs(sum(ref["weights"]) - 1) < 1e-9 and 0 < ref["time"] < 1
    # the same folder again is replaced; a foreign folder is refused
    assert main(["morph", "--database", str(db_path), "--source", "0", "--target", "1", "--frames", "3",
                 "--out", str(out), "--method", "linear", "--quiet"]) == 0
    assert len(list(out.glob("frame_*.obj"))) == 3
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    assert main(["morph", "--database", str(db_path), "--source", "0", "--target", "1", "--out", str(other)]) == 2
    assert "not an earlier morph output" in capsys.readouterr().err
    assert (other / "keep.txt").read_text() == "mine"


@pytest.mark.parametrize("variant", ["paper", "discrete", "neighbourhood", "chain"])
def test_cli_path_variants(tmp_path, moved_db, variant):
    db_path = tmp_path / "db.npz"
    moved_db.save_npz(db_path)
    out = tmp_path / variant
    assert main(["morph", "--database", str(db_path), "--source", "0", "--target", "11", "--frames", "5",
                 "--out", str(out), "--path-variant", variant, "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["path_variant"] == variant
    assert summary["n_references"] == len(summary["references"]) and summary["n_references"] > 0
    assert len(summary["iterations_per_frame"]) == 5
    with np.load(out / "frames.npz") as data:
        np.testing.assert_allclose(data["vertices"][0], moved_db.vertices[0], atol=1e-7)


def test_cli_morph_bad_arguments(tmp_path, moved_db, capsys):
    db_path = tmp_path / "db.npz"
    moved_db.save_npz(db_path)
    assert main(["morph", "--database", str(db_path), "--source", "0", "--target", "1", "--out",
                 str(tmp_path / "o"), "--exclude", "x-y"]) == 2
    assert "--exclude: cannot read" in capsys.readouterr().err
    assert main(["morph", "--database", str(db_path), "--source", "nope", "--target", "1", "--out",
                 str(tmp_path / "o")]) == 2
    assert "no model named 'nope'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_morph_of_meshes_outside_the_database(tmp_path, capsys):
    """A pose with its own connectivity is remeshed to the database's and morphed (Sec. 3.5)."""
    from morphlib.geometry.meshing import isotropic_remesh
    from scipy.spatial import cKDTree

    vertices, faces = bent_cylinder_database(angles=np.linspace(0, 1.2, 8))
    db = MeshDatabase(vertices, faces, [f"b{i}" for i in range(8)])
    db.save_npz(tmp_path / "db.npz")
    paths = []
    for k in (1, 6):
        W, G = isotropic_remesh(vertices[k] * [1.0, 1.15, 1.15], faces, 0.06)
        paths.append(write_mesh(tmp_path / f"input{k}.ply", W, G))
    W, _ = read_mesh(paths[0])
    idx = np.linspace(0, len(vertices[0]) - 3, 12).astype(int)
    pairs = np.c_[idx, cKDTree(W).query(vertices[1][idx] * [1.0, 1.15, 1.15])[1]]
    (tmp_path / "lm.json").write_text(json.dumps({"pairs": pairs.tolist()}))
    out = tmp_path / "foreign"
    code = main(["morph", "--database", str(tmp_path / "db.npz"), "--source", str(paths[0]), "--target",
                 str(paths[0]), "--landmarks", str(tmp_path / "lm.json"), "--frames", "4", "--out", str(out),
                 "--quiet"])
    assert code == 0, capsys.readouterr().err
    with np.load(out / "frames.npz") as data:
        frames = data["vertices"]
    assert frames.shape == (4, db.n_vertices, 3)
    # source == target: the morph stays on the input surface, close to the input vertices
    d, _ = cKDTree(W).query(frames[2])
    assert d.max() < 0.05
    summary = json.loads((out / "summary.json").read_text())
    assert summary["remeshing"][0]["mean_distance"] < 0.01


def test_cli_never_deletes_files_it_did_not_write(tmp_path, moved_db, capsys, monkeypatch):
    """`--out .` in a folder with a summary.json and other files is refused, and nothing is deleted."""
    db_path = tmp_path / "db.npz"
    moved_db.save_npz(db_path)
    work = tmp_path / "d"
    work.mkdir()
    (work / "summary.json").write_text("{}")
    (work / "precious.txt").write_text("keep")
    monkeypatch.chdir(work)
    assert main(["morph", "--database", str(db_path), "--source", "0", "--target", "5", "--frames", "4",
                 "--out", ".", "--quiet"]) == 2
    assert "did not write (precious.txt)" in capsys.readouterr().err
    assert sorted(p.name for p in work.iterdir()) == ["precious.txt", "summary.json"]
    assert (work / "precious.txt").read_text() == "keep" and (work / "summary.json").read_text() == "{}"


def test_cli_replaces_only_its_own_files_and_checks_the_output_first(tmp_path, moved_db, capsys, monkeypatch):
    db_path = tmp_path / "db.npz"
    moved_db.save_npz(db_path)
    out = tmp_path / "out"
    args = ["morph", "--database", str(db_path), "--source", "0", "--target", "5", "--method", "linear",
            "--quiet", "--out", str(out)]
    assert main(args + ["--frames", "6"]) == 0
    assert main(args + ["--frames", "3"]) == 0  # an earlier output: replaced, stale frames gone
    assert sorted(p.name for p in out.iterdir()) == ["frame_000.obj", "frame_001.obj", "frame_002.obj",
                                                     "frames.npz", "summary.json"]
    # the same into the current folder when it is an earlier output
    monkeypatch.chdir(out)
    assert main(args[:-1] + [".", "--frames", "4"]) == 0
    assert len(list(out.glob("frame_*.obj"))) == 4 and not list(tmp_path.glob(".*"))
    # an output under a regular file fails at once, before any work
    (tmp_path / "file").write_text("x")
    import morphlib.io.database

    monkeypatch.setattr(morphlib.io.database, "load_database", lambda *a, **k: pytest.fail("computed first"))
    assert main(args[:-1] + [str(tmp_path / "file" / "sub"), "--frames", "3"]) == 2
    assert "cannot write here" in capsys.readouterr().err


def test_an_interrupted_write_leaves_nothing_behind(tmp_path, moved_db, monkeypatch):
    from morphlib.cli import Terminated, _terminate
    import morphlib.io.meshfiles

    db_path = tmp_path / "db.npz"
    moved_db.save_npz(db_path)
    calls = []

    def interrupted(path, *args):
        calls.append(path)
        if len(calls) == 2:
            _terminate(15, None)  # what SIGTERM does while frames are written
        return original(path, *args)

    original = morphlib.io.meshfiles._write_obj
    monkeypatch.setattr(morphlib.io.meshfiles, "_write_obj", interrupted)
    out = tmp_path / "out"
    assert main(["morph", "--database", str(db_path), "--source", "0", "--target", "5", "--method", "linear",
                 "--frames", "4", "--out", str(out), "--quiet"]) == 143
    assert sorted(p.name for p in tmp_path.iterdir()) == ["db.npz"]
    assert issubclass(Terminated, BaseException) and not issubclass(Terminated, Exception)


def test_a_folder_created_meanwhile_by_another_morph_is_joined(tmp_path, moved_db, monkeypatch):
    from pathlib import Path

    from morphlib import commands

    db_path = tmp_path / "db.npz"
    moved_db.save_npz(db_path)
    out = tmp_path / "out"
    rename = Path.rename

    def race(self, target):
        if Path(target) == out and not out.exists():  # the other morph wins the race
            out.mkdir()
            (out / "summary.json").write_text("{}")
        return rename(self, target)

    monkeypatch.setattr(Path, "rename", race)
    commands.write_morph_folder(out, moved_db.vertices[:2], moved_db.faces, {"ok": 1})
    assert sorted(p.name for p in out.iterdir()) == ["frame_000.obj", "frame_001.obj", "frames.npz", "summary.json"]
    assert '"ok": 1' in (out / "summary.json").read_text()
    assert not list(tmp_path.glob(".out.*"))

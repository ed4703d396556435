import numpy as np
import pytest

from morphlib.errors import DatabaseError
from morphlib.io.database import MeshDatabase, load_database
from morphlib.io.meshfiles import write_mesh
from morphlib.io.validate import check_database, drop_unreferenced
from morphlib.synthetic import bent_cylinder_database, unit_cube


def make_db(n_models=3):
    vertices, faces = bent_cylinder_database(angles=np.linspace(0, 1, n_models))
    return MeshDatabase(vertices, faces, [f"m{i}" for i in range(n_models)])


def test_npz_round_trip_keeps_arrays_and_extras(tmp_path):
    db = make_db()
    db.extras["joint_angles"] = np.arange(6.0).reshape(3, 2)
    db.save_npz(tmp_path / "db.npz")
    back = load_database(tmp_path / "db.npz")
    np.testing.assert_array_equal(back.vertices, db.vertices)
    np.testing.assert_array_equal(back.faces, db.faces)
    assert back.names.tolist() == ["m0", "m1", "m2"]
    np.testing.assert_array_equal(back.extras["joint_angles"], db.extras["joint_angles"])


@pytest.mark.parametrize("fmt", ["obj", "ply", "off"])
def test_folder_round_trip(tmp_path, fmt):
    db = make_db()
    db.write_meshes(tmp_path / "meshes", fmt=fmt)
    back = load_database(tmp_path / "meshes")
    np.testing.assert_array_equal(back.vertices, db.vertices)
    np.testing.assert_array_equal(back.faces, db.faces)
    assert back.names.tolist() == db.names.tolist()


def test_model_index_by_number_or_name():
    db = make_db()
    assert db.index(1) == 1 and db.index("2") == 2 and db.index("m1") == 1 and db.index(-1) == 2
    with pytest.raises(DatabaseError, match="no model named"):
        db.index("nope")
    with pytest.raises(DatabaseError, match="out of range"):
        db.index(7)


def test_different_vertex_counts_in_folder(tmp_path):
    V, F = unit_cube()
    write_mesh(tmp_path / "a.obj", V, F)
    write_mesh(tmp_path / "b.obj", np.vstack([V, [[2.0, 2, 2]]]), F)
    with pytest.raises(DatabaseError, match="b.obj: has 9 vertices, but a.obj has 8"):
        load_database(tmp_path)


def test_different_faces_in_folder(tmp_path):
    V, F = unit_cube()
    write_mesh(tmp_path / "a.obj", V, F)
    write_mesh(tmp_path / "b.obj", V, F[:, [0, 2, 1]])
    with pytest.raises(DatabaseError, match="b.obj: face array differs"):
        load_database(tmp_path)


def test_empty_folder_and_missing_path(tmp_path):
    with pytest.raises(DatabaseError, match="folder has no mesh files"):
        load_database(tmp_path)
    with pytest.raises(DatabaseError, match="no such file"):
        load_database(tmp_path / "missing")


def test_unreadable_file_in_folder_names_it(tmp_path):
    V, F = unit_cube()
    write_mesh(tmp_path / "a.off", V, F)
    (tmp_path / "b.off").write_text("OFF\n8 12 0\n0 0 0\n")
    with pytest.raises(DatabaseError, match="b.off: truncated"):
        load_database(tmp_path)


def test_npz_missing_array_and_corrupt_npz(tmp_path):
    db = make_db()
    np.savez(tmp_path / "nofaces.npz", vertices=db.vertices, names=db.names)
    with pytest.raises(DatabaseError, match="nofaces.npz: npz is missing array\\(s\\) faces"):
        load_database(tmp_path / "nofaces.npz")
    (tmp_path / "corrupt.npz").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(DatabaseError, match="corrupt.npz: cannot read npz"):
        load_database(tmp_path / "corrupt.npz")


def test_single_model_database_is_rejected(tmp_path):
    db = make_db(1)
    db.save_npz(tmp_path / "one.npz")
    with pytest.raises(DatabaseError, match="one.npz: database has only one model"):
        load_database(tmp_path / "one.npz")


def problems_of(vertices, faces):
    return " | ".join(check_database(vertices, faces).problems)


def test_face_index_out_of_range():
    V, F = unit_cube()
    F = F.copy()
    F[0, 0] = 8
    assert "face indices out of range" in problems_of(np.stack([V, V]), F)


def test_nan_and_inf_coordinates_name_the_model():
    V, F = unit_cube()
    W = V.copy()
    W[3, 1] = np.nan
    W[4, 0] = np.inf
    report = check_database(np.stack([V, W]), F, names=["rest", "broken"])
    assert report.problems == ["broken: 2 vertices with NaN or infinite coordinates"]


def test_zero_area_faces():
    V, F = unit_cube()
    W = V.copy()
    W[F[0, 1]] = W[F[0, 0]]  # collapse an edge of face 0
    assert "zero-area faces" in problems_of(np.stack([V, W]), F)


def test_non_manifold_edge():
    V, F = unit_cube()
    V2 = np.vstack([V, [[0.5, 0.5, 2.0]]])
    F2 = np.vstack([F, [[0, 1, 8]]])  # a fin on the existing edge 0-1
    assert "non-manifold edges" in problems_of(np.stack([V2, V2]), F2)


def test_inconsistent_winding():
    V, F = unit_cube()
    F = F.copy()
    F[0] = F[0, [0, 2, 1]]
    assert "inconsistent winding" in problems_of(np.stack([V, V]), F)


def test_unreferenced_vertices_warn_and_are_dropped_consistently(tmp_path):
    V, F = unit_cube()
    extra = np.vstack([[[5.0, 5, 5]], V])  # unreferenced vertex first: indices shift by one
    F1 = F + 1
    rng = np.random.default_rng(1)
    models = np.stack([extra, extra + rng.normal(scale=0.01, size=extra.shape)])
    report = check_database(models, F1)
    assert report.ok and "1 unreferenced vertices" in report.warnings[0]
    kept_vertices, kept_faces, kept = drop_unreferenced(models, F1)
    np.testing.assert_array_equal(kept, np.arange(1, 9))
    np.testing.assert_array_equal(kept_faces, F)
    np.testing.assert_array_equal(kept_vertices, models[:, 1:])
    np.savez(tmp_path / "u.npz", vertices=models, faces=F1, names=np.array(["a", "b"]))
    with pytest.warns(UserWarning, match="unreferenced"):
        db = load_database(tmp_path / "u.npz")
    assert db.n_vertices == 8


def test_valid_database_has_no_problems():
    db = make_db(4)
    report = check_database(db.vertices, db.faces, db.names)
    assert report.ok and not report.warnings

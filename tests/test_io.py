import warnings

import numpy as np
import pytest

from morphlib.errors import MeshFormatError
from morphlib.io import library as io_library
from morphlib.io.meshfiles import read_mesh, write_mesh
from morphlib.synthetic import icosphere, unit_cube


@pytest.mark.parametrize("suffix", [".obj", ".off", ".ply"])
def test_round_trip_keeps_vertex_order_and_precision(tmp_path, suffix):
    V, F = icosphere(2)
    rng = np.random.default_rng(0)
    V = V + 1e-3 * rng.normal(size=V.shape)
    perm = rng.permutation(len(V))  # an unusual vertex order must survive
    inverse = np.argsort(perm)
    V, F = V[perm], inverse[F]
    path = write_mesh(tmp_path / f"mesh{suffix}", V, F)
    V2, F2 = read_mesh(path)
    assert V2.dtype == np.float64 and F2.dtype == np.int64
    np.testing.assert_array_equal(F2, F)
    np.testing.assert_array_equal(V2, V)


def test_ascii_ply_and_quads_are_triangulated(tmp_path):
    path = tmp_path / "quad.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                    "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                    "0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    with pytest.warns(UserWarning, match="fan-triangulated"):
        V, F = read_mesh(path)
    assert V.shape == (4, 3)
    np.testing.assert_array_equal(F, [[0, 1, 2], [0, 2, 3]])


def test_obj_with_texture_indices_and_negative_indices(tmp_path):
    path = tmp_path / "tri.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1/1 2/1/1 -1/1/1\n")
    V, F = read_mesh(path)
    np.testing.assert_array_equal(F, [[0, 1, 2]])


@pytest.mark.parametrize("suffix", [".off", ".ply"])
def test_truncated_file_is_reported(tmp_path, suffix):
    V, F = unit_cube()
    path = write_mesh(tmp_path / f"cube{suffix}", V, F)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 40])
    with pytest.raises(MeshFormatError, match=f"cube{suffix}.*truncated"):
        read_mesh(path)


def test_unreadable_and_out_of_range(tmp_path):
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(MeshFormatError, match="bad.obj: face index out of range"):
        read_mesh(bad)
    garbage = tmp_path / "garbage.obj"
    garbage.write_text("v 0 zero 0\n")
    with pytest.raises(MeshFormatError, match="garbage.obj: cannot parse"):
        read_mesh(garbage)
    with pytest.raises(MeshFormatError, match="unsupported mesh format"):
        read_mesh(tmp_path / "mesh.3ds")
    with pytest.raises(MeshFormatError, match="unsupported mesh format"):
        write_mesh(tmp_path / "mesh.stl", *unit_cube())  # STL is read, never written


def test_write_is_atomic_on_failure(tmp_path):
    target = tmp_path / "out.obj"
    with pytest.raises(Exception):
        write_mesh(target, np.zeros((3, 3)), np.array([[0, 1]]))  # wrong face shape
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


# --- trimesh fast path (morphlib.io.library) and its guards --------------------------------------


@pytest.mark.parametrize("suffix", [".obj", ".off", ".ply"])
def test_plain_files_take_the_library_path_and_match_the_strict_reader(tmp_path, suffix):
    V, F = icosphere(2)
    V = V[::-1].copy()                      # an unusual vertex order must survive
    F = (len(V) - 1 - F)[:, ::-1]
    path = write_mesh(tmp_path / f"m{suffix}", V, F)
    got = io_library.library_read(path, suffix)
    assert got is not None
    np.testing.assert_array_equal(got[0], V)
    np.testing.assert_array_equal(got[1], F)
    strict = read_mesh(path, strict=True)
    np.testing.assert_array_equal(strict[0], V)
    np.testing.assert_array_equal(strict[1], F)


@pytest.mark.parametrize("name, text", [
    ("quad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"),
    ("relative.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 0 0 1\nf 1 2 4\n"),
    ("comment.off", "OFF # a comment\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n"),
    ("ascii.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                  "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                  "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
])
def test_files_outside_the_fast_path_are_read_strictly(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    assert io_library.library_read(path, path.suffix) is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        V, F = read_mesh(path)
    assert F.min() >= 0 and F.max() < len(V)
    if name == "relative.obj":  # relative indices count back from the face's line, not the file's end
        np.testing.assert_array_equal(F, [[0, 1, 2], [0, 1, 3]])


def test_reading_falls_back_to_the_strict_reader_when_the_library_fails(tmp_path, monkeypatch):
    V, F = icosphere(1)
    path = write_mesh(tmp_path / "m.obj", V, F)

    def broken(path, suffix):
        raise ImportError("no trimesh")

    monkeypatch.setattr(io_library, "library_read", broken)
    V2, F2 = read_mesh(path)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


def binary_stl(V, F):
    tri = np.zeros(len(F), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    tri["v"] = V[F]
    return b"\0" * 80 + np.uint32(len(F)).tobytes() + tri.tobytes()


def test_stl_corners_are_merged_in_order_of_first_appearance(tmp_path):
    V, F = unit_cube()
    order = np.unique(F.ravel(), return_index=True)[1]
    first_seen = F.ravel()[np.sort(order)]          # vertex ids in order of first appearance
    path = tmp_path / "cube.stl"
    path.write_bytes(binary_stl(V, F))
    V2, F2 = read_mesh(path)
    np.testing.assert_array_equal(V2, V[first_seen])
    np.testing.assert_array_equal(V2[F2], V[F])
    ascii_path = tmp_path / "cube_ascii.stl"
    ascii_path.write_text("solid cube\n" + "".join(
        "facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in V[f])
        + "endloop\nendfacet\n" for f in F) + "endsolid cube\n")
    V3, F3 = read_mesh(ascii_path)
    np.testing.assert_array_equal(V3, V2)
    np.testing.assert_array_equal(F3, F2)


def test_malformed_stl_is_a_one_line_error(tmp_path):
    path = tmp_path / "bad.stl"
    path.write_bytes(b"\0" * 80 + np.uint32(5).tobytes() + b"\1" * 30)  # 5 triangles announced, 30 bytes
    with pytest.raises(MeshFormatError) as info:
        read_mesh(path)
    assert "bad.stl" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("suffix", [".obj", ".off", ".ply"])
def test_read_mesh_routes_plain_files_through_the_library(tmp_path, monkeypatch, suffix):
    import morphlib.io.meshfiles as mio

    V, F = icosphere(1)
    path = write_mesh(tmp_path / f"m{suffix}", V, F)
    calls = []
    real = io_library.library_read
    monkeypatch.setattr(io_library, "library_read", lambda p, s: calls.append(s) or real(p, s))
    strict = {".obj": "_read_obj", ".off": "_read_off", ".ply": "_read_ply"}[suffix]
    # the strict parser must not run at all
    monkeypatch.setattr(mio, strict, lambda p: (_ for _ in ()).throw(AssertionError("strict reader ran")))
    V2, F2 = read_mesh(path)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)
    assert calls == [suffix]


@pytest.mark.parametrize("suffix", [".obj", ".off", ".ply"])
def test_write_mesh_sequence_writes_the_bytes_of_write_mesh(tmp_path, suffix):
    from morphlib.io.meshfiles import write_mesh_sequence

    V, F = icosphere(1)
    frames = np.stack([V * (1 + 0.1 * k) + k for k in range(3)])
    paths = write_mesh_sequence([tmp_path / f"s{k}{suffix}" for k in range(3)], frames, F)
    for k, path in enumerate(paths):
        single = write_mesh(tmp_path / f"w{k}{suffix}", frames[k], F)
        assert path.read_bytes() == single.read_bytes()
        V2, F2 = read_mesh(path)
        np.testing.assert_array_equal(V2, frames[k])
        np.testing.assert_array_equal(F2, F)

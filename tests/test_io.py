import numpy as np
import pytest

from morphlib.errors import MeshFormatError
from morphlib.io import read_mesh, write_mesh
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
        read_mesh(tmp_path / "mesh.stl")


def test_write_is_atomic_on_failure(tmp_path):
    target = tmp_path / "out.obj"
    with pytest.raises(Exception):
        write_mesh(target, np.zeros((3, 3)), np.array([[0, 1]]))  # wrong face shape
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []

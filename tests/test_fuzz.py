"""Property-based fuzzing of the mesh readers and the npz loader (hypothesis).

Whatever the bytes or arrays, nothing but a :class:`~morphlib.errors.MorphlibError` may escape, its
message is one line, and anything accepted satisfies the mesh-array contract: ``V (n, 3) float64``
finite, ``F (m, 3) int64`` within ``[0, n)``.
"""

import io
import warnings

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from morphlib.errors import MorphlibError  # noqa: E402
from morphlib.io.database import load_database  # noqa: E402
from morphlib.io.meshfiles import read_mesh, write_mesh  # noqa: E402
from morphlib.synthetic import bent_cylinder_database, icosphere, unit_cube  # noqa: E402

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def check_mesh_contract(V, F):
    assert isinstance(V, np.ndarray) and V.dtype == np.float64 and V.ndim == 2 and V.shape[1] == 3
    assert isinstance(F, np.ndarray) and F.dtype == np.int64 and F.ndim == 2 and F.shape[1] == 3
    assert len(V) > 0 and len(F) > 0
    assert np.isfinite(V).all()
    assert F.min() >= 0 and F.max() < len(V)


def read_or_refuse(path):
    """Read a mesh; a refusal must be a one-line MorphlibError naming the file."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            V, F = read_mesh(path)
    except MorphlibError as exc:
        message = str(exc)
        assert "\n" not in message and str(path) in message, message
        return None
    check_mesh_contract(V, F)
    return V, F


def valid_files(tmp_dir):
    """Valid OBJ, OFF, binary PLY and ascii PLY files as bytes, by suffix."""
    V, F = unit_cube()
    files = {}
    for suffix in (".obj", ".off", ".ply"):
        path = write_mesh(tmp_dir / f"cube{suffix}", V, F)
        files[suffix] = path.read_bytes()
    ascii_ply = ("ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\n"
                 "element face 12\nproperty list uchar int vertex_indices\nend_header\n"
                 + "".join(f"{x:g} {y:g} {z:g}\n" for x, y, z in V) + "".join(f"3 {a} {b} {c}\n" for a, b, c in F))
    files[".ascii.ply"] = ascii_ply.encode()
    return files


def mutate(data, edits):
    """Apply (kind, position, value) edits to ``data``: replace, insert or delete a byte, or cut."""
    data = bytearray(data)
    for kind, position, value in edits:
        if not data:
            break
        k = position % len(data)
        if kind == 0:
            data[k] = value
        elif kind == 1:
            data.insert(k, value)
        elif kind == 2:
            del data[k]
        else:
            del data[k:]
    return bytes(data)


EDITS = st.lists(st.tuples(st.integers(0, 3), st.integers(0, 2**31), st.integers(0, 255)), min_size=1, max_size=8)
TEXT_TOKENS = st.sampled_from(["v", "f", "vt", "vn", "#", "OFF", "ply", "3", "4", "0", "1", "-1", "2", "3.5",
                               "nan", "inf", "-inf", "1e308", "1e160", "99999999999999999999", "a/b", "1//2", "x",
                               "\n", " ", "\t", "end_header", "element", "property", "list", "uchar", "int",
                               "float", "float128", "uint64", "vertex", "face", "vertex_indices", "format",
                               "ascii", "binary_little_endian", "1.0"])


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@pytest.mark.parametrize("suffix", [".obj", ".off", ".ply"])
@FUZZ
@given(data=st.binary(max_size=600))
def test_random_bytes(workdir, suffix, data):
    path = workdir / f"random{suffix}"
    path.write_bytes(data)
    read_or_refuse(path)


@pytest.mark.parametrize("kind", [".obj", ".off", ".ply", ".ascii.ply"])
@FUZZ
@given(edits=EDITS)
def test_mutated_valid_file(workdir, kind, edits):
    original = valid_files(workdir)[kind]
    path = workdir / f"mutated{'.ply' if kind.endswith('.ply') else kind}"
    path.write_bytes(mutate(original, edits))
    read_or_refuse(path)


@pytest.mark.parametrize("suffix", [".obj", ".off", ".ply"])
@FUZZ
@given(tokens=st.lists(TEXT_TOKENS, max_size=80), header=st.booleans())
def test_random_token_soup(workdir, suffix, tokens, header):
    prefix = {".obj": "", ".off": "OFF\n", ".ply": "ply\nformat ascii 1.0\n"}[suffix] if header else ""
    path = workdir / f"soup{suffix}"
    path.write_text(prefix + " ".join(tokens))
    read_or_refuse(path)


PLY_TYPES = ["char", "uchar", "short", "ushort", "int", "uint", "int64", "uint64", "float", "double", "float128",
             "int8", "bogus"]


@FUZZ
@given(vtype=st.sampled_from(PLY_TYPES), count_type=st.sampled_from(PLY_TYPES), index_type=st.sampled_from(PLY_TYPES),
       fmt=st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian"]),
       n_vertices=st.integers(-2, 12), n_faces=st.integers(-2, 12),
       payload=st.binary(max_size=400), drop=st.sampled_from([None, "x", "y", "z"]))
def test_random_ply_header(workdir, vtype, count_type, index_type, fmt, n_vertices, n_faces, payload, drop):
    props = "".join(f"property {vtype} {axis}\n" for axis in "xyz" if axis != drop)
    header = (f"ply\nformat {fmt} 1.0\nelement vertex {n_vertices}\n{props}"
              f"element face {n_faces}\nproperty list {count_type} {index_type} vertex_indices\nend_header\n")
    path = workdir / "header.ply"
    path.write_bytes(header.encode() + payload)
    read_or_refuse(path)


@FUZZ
@given(values=st.lists(st.integers(-5, 300), min_size=0, max_size=40),
       floats=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=0, max_size=30),
       index_type=st.sampled_from(["<i4", "<u8", "<f4", "<f8", "<i1", "<u2"]))
def test_binary_ply_random_values(workdir, values, floats, index_type):
    """Structured binary PLY: random coordinates and face values of every index type."""
    V = np.array(floats[: len(floats) // 3 * 3], dtype="<f8").reshape(-1, 3)
    n_faces = len(values) // 4
    face = np.zeros(n_faces, dtype=[("n", "u1"), ("idx", index_type, 3)])
    rows = np.array(values[: n_faces * 4]).reshape(-1, 4) if n_faces else np.zeros((0, 4), dtype=int)
    face["n"] = np.clip(rows[:, 0], 0, 255) % 5 if n_faces else face["n"]
    face["n"][rows[:, 0] % 2 == 0] = 3 if n_faces else 0
    with np.errstate(all="ignore"):
        face["idx"] = (rows[:, 1:] / (2 if index_type[1] == "f" else 1)).astype(index_type) if n_faces else 0
    names = {"<i4": "int", "<u8": "uint64", "<f4": "float", "<f8": "double", "<i1": "char", "<u2": "ushort"}
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(V)}\nproperty double x\n"
              f"property double y\nproperty double z\nelement face {n_faces}\n"
              f"property list uchar {names[index_type]} vertex_indices\nend_header\n").encode()
    path = workdir / "values.ply"
    path.write_bytes(header + V.tobytes() + face.tobytes())
    result = read_or_refuse(path)
    if result is not None and index_type[1] == "f":
        assert np.all(np.asarray(result[1]) == np.round(result[1]))


# --- npz loader --------------------------------------------------------------------------------
DTYPES = st.sampled_from(["f8", "f4", "i8", "i4", "u8", "u1", "b1", "c16", "U3", "S2", "f2"])
SHAPES = st.lists(st.integers(0, 5), min_size=0, max_size=4).map(tuple)


@st.composite
def arrays(draw, shape=SHAPES):
    dtype = np.dtype(draw(DTYPES))
    shape = draw(shape)
    size = int(np.prod(shape)) if shape else 1
    if dtype.kind in "US":
        values = draw(st.lists(st.text(alphabet="ab1-", max_size=3), min_size=size, max_size=size))
        return np.array(values, dtype=dtype).reshape(shape)
    numbers = draw(st.lists(st.one_of(st.integers(-3, 40), st.floats(allow_nan=True, allow_infinity=True),
                                      st.sampled_from([1e160, -1e200, 0.5, 2**63, 2**64 - 1])),
                            min_size=size, max_size=size))
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return np.array(numbers, dtype=np.float64).astype(dtype).reshape(shape)
        except (OverflowError, ValueError):
            return np.zeros(shape, dtype=dtype)


def load_or_refuse(path, validate):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            db = load_database(path, validate=validate)
            db.experiments()
    except MorphlibError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc), str(exc)
        return None
    assert db.vertices.dtype == np.float64 and db.vertices.ndim == 3 and db.vertices.shape[2] == 3
    assert db.faces.dtype == np.int64 and db.faces.ndim == 2 and db.faces.shape[1] == 3
    assert len(db.names) == db.n_models
    if validate:
        assert np.isfinite(db.vertices).all() and db.n_models >= 2
        assert db.faces.min() >= 0 and db.faces.max() < db.n_vertices
        assert np.abs(db.vertices).max() <= 1e150
    return db


@pytest.mark.parametrize("validate", [True, False])
@FUZZ
@given(vertices=arrays(), faces=arrays(), names=arrays(), extra=st.one_of(st.none(), arrays(),
                                                                          st.text(max_size=20)))
def test_npz_random_arrays(workdir, validate, vertices, faces, names, extra):
    path = workdir / "random.npz"
    arrays_ = {"vertices": vertices, "faces": faces, "names": names}
    if extra is not None:
        arrays_["experiments"] = np.array(extra)
    np.savez(path, **arrays_)
    load_or_refuse(path, validate)


@pytest.mark.parametrize("validate", [True, False])
@FUZZ
@given(model=st.integers(0, 3), vertex=st.integers(0, 40), value=st.sampled_from(
    [np.nan, np.inf, -np.inf, 1e160, -1e300, 0.0, 1e-300, 5.0]), face=st.integers(0, 70), corner=st.integers(0, 2),
       index=st.sampled_from([-1, 0, 1, 41, 10**6, 2.5, 3.0]), drop=st.sampled_from([None, "vertices", "faces",
                                                                                   "names"]))
def test_npz_mutated_database(workdir, validate, model, vertex, value, face, corner, index, drop):
    V, F = bent_cylinder_database(angles=np.linspace(0, 1, 4), n_around=6, n_along=6)
    V = V.copy()
    V[model, vertex % V.shape[1], corner] = value
    F = F.astype(np.float64 if isinstance(index, float) else np.int64)
    F[face % len(F), corner] = index
    arrays_ = {"vertices": V, "faces": F, "names": np.array(["a", "b", "c", "d"])}
    if drop:
        arrays_.pop(drop)
    path = workdir / "mutated.npz"
    np.savez(path, **arrays_)
    load_or_refuse(path, validate)


@FUZZ
@given(edits=EDITS)
def test_npz_mutated_bytes(workdir, edits):
    V, F = icosphere(0)
    buffer = io.BytesIO()
    np.savez(buffer, vertices=np.stack([V, 1.1 * V]), faces=F, names=np.array(["a", "b"]))
    path = workdir / "bytes.npz"
    path.write_bytes(mutate(buffer.getvalue(), edits))
    load_or_refuse(path, True)

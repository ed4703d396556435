"""A table of hostile inputs for ``validate``, ``info`` and ``morph``, each with its exact outcome.

Every case builds its input in ``tmp_path`` and runs :func:`morphlib.cli.main` in-process. A bad
input must give exit status 2 (1 for ``validate`` problems, 0 where the input is valid), exactly one
stderr line ``morphlib: error: <file>: <problem>`` (or the ``validate`` problem lines), no
traceback and no new file.
"""

import json
import warnings

import numpy as np
import pytest

from morphlib.cli import main
from morphlib.io.meshfiles import write_mesh
from morphlib.synthetic import bent_cylinder_database

TETRA_V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
HV = "element vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
HF = "element face 4\nproperty list uchar int vertex_indices\n"
VB = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
FB = "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"


def small_db():
    vertices, faces = bent_cylinder_database(angles=np.linspace(0, 1.2, 4), n_around=6, n_along=5)
    return vertices, faces


def ply_ascii(header=HV + HF, body=VB + FB, fmt="ascii 1.0"):
    return f"ply\nformat {fmt}\n{header}end_header\n{body}".encode()


def ply_binary(V=TETRA_V, F=TETRA_F, vtype="f4", count="u1", index="i4", endian="<", cut=0, extra=b"",
               counts=None, vcount=None, fcount=None):
    name = {"<": "binary_little_endian", ">": "binary_big_endian"}[endian]
    tname = {"f4": "float", "f8": "double", "i4": "int", "u4": "uint", "i8": "int64", "u8": "uint64",
             "u1": "uchar", "i1": "char", "i2": "short"}
    header = (f"ply\nformat {name} 1.0\nelement vertex {len(V) if vcount is None else vcount}\n"
              f"property {tname[vtype]} x\nproperty {tname[vtype]} y\nproperty {tname[vtype]} z\n"
              f"element face {len(F) if fcount is None else fcount}\n"
              f"property list {tname[count]} {tname[index]} vertex_indices\nend_header\n").encode()
    data = np.asarray(V).astype(endian + vtype).tobytes()
    counts = [len(f) for f in F] if counts is None else counts
    for n, f in zip(counts, F):
        data += np.array([n], dtype=endian + count).tobytes() + np.asarray(f).astype(endian + index).tobytes()
    data = header + data + extra
    return data[:len(data) - cut] if cut else data


def obj(vertices="v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n", faces="f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"):
    return (vertices + faces).encode()


def off(text="OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"):
    return text.encode()


TRUNCATED_ZIP = None  # built lazily (needs a real npz)

# --- mesh files: (id, suffix, content, key phrase) -------------------------------------------
MESH_FILES = [
    # PLY header
    ("ply-no-magic", ".ply", b"plx\nformat ascii 1.0\nend_header\n", "missing PLY header"),
    ("ply-empty", ".ply", b"", "missing PLY header"),
    ("ply-no-end-header", ".ply", b"ply\nformat ascii 1.0\n" + HV.encode(), "no end_header"),
    ("ply-no-format", ".ply", f"ply\n{HV}{HF}end_header\n{VB}{FB}".encode(), "unsupported PLY format"),
    ("ply-middle-endian", ".ply", ply_ascii(fmt="binary_middle_endian 1.0"), "unsupported PLY format"),
    ("ply-float128", ".ply", ply_ascii(HV.replace("float x", "float128 x") + HF), "unsupported PLY property type 'float128'"),
    ("ply-float16", ".ply", ply_ascii(HV.replace("float y", "float16 y") + HF), "unsupported PLY property type 'float16'"),
    ("ply-list-float128", ".ply", ply_ascii(HV + HF.replace("uchar int", "uchar float128")), "unsupported PLY property type"),
    ("ply-list-count-float", ".ply", ply_ascii(HV + HF.replace("uchar int", "float int")), "not an integer type"),
    ("ply-no-x", ".ply", ply_ascii(HV.replace("property float x\n", "") + HF, "0 0\n0 0\n1 0\n0 1\n" + FB), "no 'x' property"),
    ("ply-no-z", ".ply", ply_ascii(HV.replace("property float z\n", "property float w\n") + HF), "no 'z' property"),
    ("ply-face-no-list", ".ply", ply_ascii(HV + "element face 4\nproperty int vertex_indices\n", VB + "0\n1\n2\n3\n"), "no list property"),
    ("ply-no-vertex-element", ".ply", ply_ascii(HF, FB), "no vertex element"),
    ("ply-count-word", ".ply", ply_ascii(HV.replace("vertex 4", "vertex four") + HF), "element count"),
    ("ply-count-negative", ".ply", ply_ascii(HV.replace("vertex 4", "vertex -4") + HF), "negative element count"),
    ("ply-count-float", ".ply", ply_ascii(HV.replace("vertex 4", "vertex 3.5") + HF), "not an integer"),
    ("ply-property-first", ".ply", ply_ascii("property float x\n" + HV + HF), "property before any element"),
    ("ply-element-twice", ".ply", ply_ascii(HV + HV + HF), "declared twice"),
    ("ply-property-twice", ".ply", ply_ascii(HV + "property float x\n" + HF), "declared twice"),
    ("ply-property-short", ".ply", ply_ascii(HV + "property float\n" + HF), "malformed property line"),
    ("ply-list-short", ".ply", ply_ascii(HV + "element face 4\nproperty list uchar vertex_indices\n"), "malformed list property"),
    ("ply-unknown-keyword", ".ply", ply_ascii(HV + "elemnt face 4\n" + HF), "unknown header keyword"),
    ("ply-x-is-list", ".ply", ply_ascii(HV.replace("property float x", "property list uchar float x") + HF), "is a list"),
    ("ply-element-no-props", ".ply", ply_ascii(HV + HF + "element edge 2\n"), "has no properties"),
    ("ply-two-lists", ".ply", ply_ascii(HV + "element face 4\nproperty list uchar int a\nproperty list uchar int b\n"), "several list properties"),
    ("ply-element-no-count", ".ply", ply_ascii(HV.replace("vertex 4", "vertex") + HF), "malformed element line"),
    # PLY data, ascii
    ("ply-ascii-truncated-vertex", ".ply", ply_ascii(body="0 0 0\n1 0 0\n"), "truncated vertex data"),
    ("ply-ascii-truncated-face", ".ply", ply_ascii(body=VB + "3 0 2 1\n3 0 1"), "truncated face data"),
    ("ply-ascii-extra-values", ".ply", ply_ascii(body=VB + FB + "3 0 1 2\n"), "values after the last element"),
    ("ply-ascii-word-coordinate", ".ply", ply_ascii(body="0 0 0\n1 zero 0\n0 1 0\n0 0 1\n" + FB), "not a number"),
    ("ply-ascii-nan", ".ply", ply_ascii(body="0 0 0\n1 nan 0\n0 1 0\n0 0 1\n" + FB), "NaN or infinite"),
    ("ply-ascii-inf", ".ply", ply_ascii(body="0 0 0\n1 inf 0\n0 1 0\n0 0 1\n" + FB), "NaN or infinite"),
    ("ply-ascii-huge", ".ply", ply_ascii(HV.replace("float", "double") + HF, "0 0 0\n1e160 0 0\n0 1 0\n0 0 1\n" + FB), "overflow"),
    ("ply-ascii-float-face", ".ply", ply_ascii(body=VB + "3 0 2 1\n3 0 1 3.5\n3 0 3 2\n3 1 2 3\n"), "not an integer"),
    ("ply-ascii-face-range", ".ply", ply_ascii(body=VB + "3 0 2 1\n3 0 1 4\n3 0 3 2\n3 1 2 3\n"), "out of range"),
    ("ply-ascii-face-negative", ".ply", ply_ascii(body=VB + "3 0 2 1\n3 0 1 -1\n3 0 3 2\n3 1 2 3\n"), "out of range"),
    ("ply-ascii-face-huge", ".ply", ply_ascii(body=VB + "3 0 2 1\n3 0 1 99999999999999999999\n3 0 3 2\n3 1 2 3\n"), "out of range"),
    ("ply-ascii-list-negative", ".ply", ply_ascii(body=VB + "-3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"), "negative list length"),
    ("ply-ascii-two-corners", ".ply", ply_ascii(body=VB + "2 0 2\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"), "face with 2 corners"),
    ("ply-ascii-non-ascii", ".ply", ply_ascii(body=VB + FB) + b"\xff\xfe", "not a text PLY file"),
    ("ply-ascii-no-faces", ".ply", ply_ascii(HV + "element face 0\nproperty list uchar int vertex_indices\n", VB), "no faces"),
    ("ply-ascii-no-vertices", ".ply", ply_ascii(HV.replace("vertex 4", "vertex 0") + HF, FB), "no vertices"),
    # PLY data, binary
    ("ply-bin-truncated-vertex", ".ply", ply_binary(vcount=40), "truncated vertex data"),
    ("ply-bin-truncated-face", ".ply", ply_binary(cut=6), "truncated face data"),
    ("ply-bin-trailing", ".ply", ply_binary(extra=b"\0" * 7), "bytes after the last element"),
    ("ply-bin-fewer-faces", ".ply", ply_binary(fcount=3), "bytes after the last element"),
    ("ply-bin-nan", ".ply", ply_binary(V=np.where(TETRA_V == 1, np.nan, TETRA_V)), "NaN or infinite"),
    ("ply-bin-inf", ".ply", ply_binary(V=np.where(TETRA_V == 1, np.inf, TETRA_V)), "NaN or infinite"),
    ("ply-bin-huge", ".ply", ply_binary(V=TETRA_V * 1e200, vtype="f8"), "overflow"),
    ("ply-bin-float-face", ".ply", ply_binary(F=TETRA_F + np.array([0, 0, 0.5]), index="f4"), "not an integer"),
    ("ply-bin-uint64-huge", ".ply", ply_binary(F=np.array(TETRA_F, dtype=np.uint64) + np.uint64(2**63), index="u8"), "out of range"),
    ("ply-bin-face-range", ".ply", ply_binary(F=TETRA_F + 1), "out of range"),
    ("ply-bin-face-negative", ".ply", ply_binary(F=TETRA_F - 1), "out of range"),
    ("ply-bin-two-corners", ".ply", ply_binary(F=[[0, 2], [0, 1, 3], [0, 3, 2], [1, 2, 3]]), "face with 2 corners"),
    ("ply-bin-count-negative", ".ply", ply_binary(count="i1", counts=[-3, 3, 3, 3]), "negative list length"),
    ("ply-bin-big-endian-truncated", ".ply", ply_binary(endian=">", cut=1), "truncated face data"),
    # OBJ
    ("obj-word-coordinate", ".obj", obj("v 0 0 0\nv 1 zero 0\nv 0 1 0\nv 0 0 1\n"), "not a number"),
    ("obj-two-coordinates", ".obj", obj("v 0 0 0\nv 1 0\nv 0 1 0\nv 0 0 1\n"), "vertex line with 2 coordinates"),
    ("obj-face-zero", ".obj", obj(faces="f 0 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"), "face index 0"),
    ("obj-face-float", ".obj", obj(faces="f 1 3 2\nf 1 2 3.5\nf 1 4 3\nf 2 3 4\n"), "not an integer"),
    ("obj-face-range", ".obj", obj(faces="f 1 3 2\nf 1 2 5\nf 1 4 3\nf 2 3 4\n"), "face index out of range"),
    ("obj-face-relative", ".obj", obj(faces="f 1 3 2\nf 1 2 -7\nf 1 4 3\nf 2 3 4\n"), "before the first vertex"),
    ("obj-two-corners", ".obj", obj(faces="f 1 3\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"), "face with 2 corners"),
    ("obj-nan", ".obj", obj("v 0 0 0\nv 1 nan 0\nv 0 1 0\nv 0 0 1\n"), "NaN or infinite"),
    ("obj-inf", ".obj", obj("v 0 0 0\nv 1 -inf 0\nv 0 1 0\nv 0 0 1\n"), "NaN or infinite"),
    ("obj-overflow-literal", ".obj", obj("v 0 0 0\nv 1e999 0 0\nv 0 1 0\nv 0 0 1\n"), "NaN or infinite"),
    ("obj-huge", ".obj", obj("v 0 0 0\nv 1e160 0 0\nv 0 1 0\nv 0 0 1\n"), "overflow"),
    ("obj-no-faces", ".obj", obj(faces=""), "no faces"),
    ("obj-no-vertices", ".obj", obj(vertices=""), "no vertices"),
    ("obj-empty", ".obj", b"", "no vertices"),
    ("obj-binary", ".obj", b"\x89PNG\r\n\x1a\n\xff\xfe\x00", "not a text OBJ file"),
    ("obj-face-word", ".obj", obj(faces="f 1 3 2\nf a/b 2 4\nf 1 4 3\nf 2 3 4\n"), "not a number"),
    ("obj-face-huge", ".obj", obj(faces="f 1 3 2\nf 1 2 99999999999999999999\nf 1 4 3\nf 2 3 4\n"), "out of range"),
    ("obj-face-empty-token", ".obj", obj(faces="f 1 3 2\nf 1 2 /4\nf 1 4 3\nf 2 3 4\n"), "not a number"),
    ("obj-face-nan", ".obj", obj(faces="f 1 3 2\nf 1 2 nan\nf 1 4 3\nf 2 3 4\n"), "not an integer"),
    # OFF
    ("off-no-header", ".off", off("4 4 0\n0 0 0\n"), "missing OFF header"),
    ("off-empty", ".off", b"", "missing OFF header"),
    ("off-no-counts", ".off", off("OFF\n"), "no vertex and face counts"),
    ("off-one-count", ".off", off("OFF\n4\n"), "must give vertex and face counts"),
    ("off-word-count", ".off", off("OFF\nfour 4 0\n"), "cannot parse vertex count"),
    ("off-float-count", ".off", off("OFF\n3.5 4 0\n"), "not an integer"),
    ("off-negative-count", ".off", off("OFF\n-4 4 0\n"), "negative counts"),
    ("off-truncated", ".off", off("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n"), "truncated"),
    ("off-extra-lines", ".off", off("OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n"), "counts do not match"),
    ("off-two-coordinates", ".off", off("OFF\n4 4 0\n0 0 0\n1 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"), "has 2 coordinates"),
    ("off-word-coordinate", ".off", off("OFF\n4 4 0\n0 0 0\n1 x 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"), "not a number"),
    ("off-two-corners", ".off", off("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n2 0 2\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"), "with 2 corners"),
    ("off-face-short", ".off", off("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"), "truncated face line"),
    ("off-face-float", ".off", off("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1.5\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"), "not an integer"),
    ("off-face-range", ".off", off("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 4\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"), "out of range"),
    ("off-nan", ".off", off("OFF\n4 4 0\n0 0 0\nnan 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"), "NaN or infinite"),
    ("off-huge", ".off", off("OFF\n4 4 0\n0 0 0\n-1e160 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"), "overflow"),
    ("off-binary", ".off", b"OFF\n4 4 0\n\xff\xfe\xfd", "not a text OFF file"),
    ("off-binary-keyword", ".off", off("OFF BINARY\n"), "must give vertex and face counts"),
]


def _snapshot(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def run(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)
    before = _snapshot(tmp_path)
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            status = main([str(a) for a in argv])
        except SystemExit as exc:  # option errors found by argparse
            status = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return status, out, err, before == _snapshot(tmp_path)


def assert_error(status, err, file, phrase, expected=2):
    assert status == expected, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("morphlib: error: "), err
    if file is not None:
        assert file in lines[0], err
    assert phrase in lines[0], err


def write_db_npz(path, vertices=None, faces=None, names=None, **extra):
    V, F = small_db()
    vertices = V if vertices is None else vertices
    faces = F if faces is None else faces
    names = np.array([f"m{i}" for i in range(len(np.atleast_1d(vertices)))]) if names is None else names
    np.savez(path, vertices=vertices, faces=faces, names=names, **extra)
    return path


def write_db_folder(folder, fmt="obj"):
    V, F = small_db()
    folder.mkdir()
    for i, W in enumerate(V):
        write_mesh(folder / f"m{i}.{fmt}", W, F)
    return folder


# --- mesh files inside a database folder (validate) and as a foreign --source (morph) ---------
@pytest.mark.parametrize("case", MESH_FILES, ids=[c[0] for c in MESH_FILES])
def test_mesh_file_in_database_folder(case, tmp_path, capsys, monkeypatch):
    name, suffix, content, phrase = case
    folder = write_db_folder(tmp_path / "db")
    (folder / f"bad{suffix}").write_bytes(content)
    status, out, err, unchanged = run(["validate", folder], tmp_path, capsys, monkeypatch)
    assert_error(status, err, f"bad{suffix}", phrase)
    assert out == "" and unchanged


@pytest.mark.parametrize("case", MESH_FILES, ids=[c[0] for c in MESH_FILES])
def test_mesh_file_as_morph_source(case, tmp_path, capsys, monkeypatch):
    name, suffix, content, phrase = case
    db = write_db_npz(tmp_path / "db.npz")
    bad = tmp_path / f"in{suffix}"
    bad.write_bytes(content)
    lm = tmp_path / "lm.json"
    lm.write_text(json.dumps({"pairs": [[0, 0], [1, 1], [2, 2], [3, 3]]}))
    status, out, err, unchanged = run(["morph", "--database", db, "--source", bad, "--target", "1",
                                       "--landmarks", lm, "--method", "linear", "--frames", "3", "--quiet",
                                       "--out", tmp_path / "out"], tmp_path, capsys, monkeypatch)
    assert_error(status, err, f"in{suffix}", phrase)
    assert unchanged and not (tmp_path / "out").exists()


VALID_MESH_FOLDERS = [
    ("obj", lambda V, F: obj("".join(f"v {x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in V),
                             "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))),
    ("off", lambda V, F: off(f"OFF\n{len(V)} {len(F)} 0\n" + "".join(f"{x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in V)
                             + "".join(f"3 {a} {b} {c}\n" for a, b, c in F))),
    ("ply-ascii", lambda V, F: ply_ascii(HV.replace("vertex 4", f"vertex {len(V)}").replace("float", "double")
                                         + HF.replace("face 4", f"face {len(F)}"),
                                         "".join(f"{x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in V)
                                         + "".join(f"3 {a} {b} {c}\n" for a, b, c in F))),
    ("ply-uint64-faces", lambda V, F: ply_binary(V, F, vtype="f8", index="u8")),
    ("ply-int64-faces", lambda V, F: ply_binary(V, F, vtype="f8", index="i8")),
    ("ply-float-faces-exact", lambda V, F: ply_binary(V, F, vtype="f8", index="f4")),
    ("ply-big-endian", lambda V, F: ply_binary(V, F, vtype="f8", endian=">")),
    ("ply-ushort-count", lambda V, F: ply_binary(V, F, vtype="f8", count="i2", index="u4")),
]


@pytest.mark.parametrize("case", VALID_MESH_FOLDERS, ids=[c[0] for c in VALID_MESH_FOLDERS])
def test_valid_mesh_folder_variants(case, tmp_path, capsys, monkeypatch):
    name, writer = case
    V, F = small_db()
    folder = tmp_path / "db"
    folder.mkdir()
    suffix = "." + name.split("-")[0]
    for i, W in enumerate(V):
        (folder / f"m{i}{suffix}").write_bytes(writer(W, F))
    status, out, err, unchanged = run(["validate", folder], tmp_path, capsys, monkeypatch)
    assert status == 0 and err == "" and unchanged
    assert out.strip() == f"{folder}: valid ({len(V)} models, {V.shape[1]} vertices, {len(F)} faces)"


# --- npz databases: (id, builder, validate status, info status, phrase) ------------------------
def _v():
    return small_db()[0]


def _f():
    return small_db()[1]


def _mirrored():
    V = _v()
    V[2] = V[2] * [-1.0, 1.0, 1.0]
    return V


def _sliver_db(path):
    V, F = small_db()
    V = V.copy()
    a, b, c = F[0]
    V[:, c] = 0.5 * (V[:, a] + V[:, b]) + 1e-9 * (V[:, c] - V[:, a])
    return write_db_npz(path, vertices=V)


def _scaled(scale):
    return _v() * scale


def _raw(content):
    def build(path):
        path.write_bytes(content)
        return path
    return build


def _npy_as_npz(path):
    with open(path, "wb") as handle:
        np.save(handle, _v())
    return path


def _truncated_npz(path):
    write_db_npz(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _pickled(path):
    np.savez(path, vertices=np.array([object(), 1], dtype=object), faces=_f(), names=np.array(["a", "b"]))
    return path


def npz(**arrays):
    def build(path):
        return write_db_npz(path, **arrays)
    return build


def npz_without(key):
    def build(path):
        arrays = {"vertices": _v(), "faces": _f(), "names": np.array([f"m{i}" for i in range(len(_v()))])}
        arrays.pop(key)
        np.savez(path, **arrays)
        return path
    return build


NPZ_CASES = [
    # arrays
    ("vertices-strings", npz(vertices=np.full((4, 32, 3), "x")), 2, 2, "must be numbers"),
    ("vertices-complex", npz(vertices=_v() + 1j), 2, 2, "must be numbers"),
    ("vertices-bool", npz(vertices=_v() > 0), 2, 2, "must be numbers"),
    ("vertices-2d", npz(vertices=_v()[0]), 2, 2, "must have shape (models, n, 3)"),
    ("vertices-last-dim-2", npz(vertices=_v()[..., :2]), 2, 2, "must have shape (models, n, 3)"),
    ("vertices-4d", npz(vertices=_v()[None]), 2, 2, "must have shape (models, n, 3)"),
    ("vertices-0d", npz(vertices=np.float64(1.0)), 2, 2, "must have shape (models, n, 3)"),
    ("faces-float-fraction", npz(faces=_f() + np.array([0, 0, 0.5])), 2, 2, "not integers"),
    ("faces-float-nan", npz(faces=np.where(_f() == 0, np.nan, _f())), 2, 2, "not integers"),
    ("faces-strings", npz(faces=_f().astype(str)), 2, 2, "must be integers"),
    ("faces-four-columns", npz(faces=np.column_stack([_f(), _f()[:, 0]])), 2, 2, "must have shape (m, 3)"),
    ("faces-1d", npz(faces=_f().ravel()), 2, 2, "must have shape (m, 3)"),
    ("faces-uint64-huge", npz(faces=_f().astype(np.uint64) + np.uint64(2**63)), 2, 2, "out of range"),
    ("faces-float-huge", npz(faces=_f() * 1e30), 2, 2, "out of range"),
    ("faces-out-of-range", npz(faces=_f() + 1), 1, 2, "out of range"),
    ("faces-negative", npz(faces=_f() - 1), 1, 2, "out of range"),
    ("faces-empty", npz(faces=np.zeros((0, 3), dtype=np.int64)), 1, 2, "no faces"),
    ("faces-duplicate", npz(faces=np.concatenate([_f(), _f()[:1]])), 1, 2, "duplicate faces"),
    ("faces-repeat-vertex", npz(faces=np.where(np.arange(len(_f()))[:, None] == 0, [[0, 0, 1]], _f())), 1, 2,
     "repeat a vertex index"),
    ("vertices-nan", npz(vertices=np.where(np.arange(32)[None, :, None] == 3, np.nan, _v())), 1, 2, "NaN or infinite"),
    ("vertices-inf", npz(vertices=np.where(np.arange(32)[None, :, None] == 3, np.inf, _v())), 1, 2, "NaN or infinite"),
    ("vertices-1e160", npz(vertices=_scaled(1e160)), 1, 2, "overflow"),
    ("vertices-1e-200", npz(vertices=_scaled(1e-200)), 1, 2, "zero-area faces"),
    ("mirrored-model", npz(vertices=_mirrored()), 1, 2, "inside out"),
    ("all-inside-out", npz(faces=_f()[:, ::-1]), 1, 2, "inside out"),
    ("no-models", npz(vertices=np.zeros((0, 32, 3)), names=np.array([], dtype=str)), 1, 2, "no models"),
    ("one-model", npz(vertices=_v()[:1], names=np.array(["a"])), 1, 2, "only one model"),
    # metadata
    ("names-0d", npz(names=np.array("m")), 2, 2, "must be one-dimensional"),
    ("names-2d", npz(names=np.array([["a", "b"], ["c", "d"]])), 2, 2, "must be one-dimensional"),
    ("names-short", npz(names=np.array(["a", "b"])), 2, 2, "2 names for 4 models"),
    ("names-long", npz(names=np.array(list("abcdef"))), 2, 2, "6 names for 4 models"),
    ("names-float", npz(names=np.arange(4) * 0.5), 2, 2, "must be strings"),
    ("missing-vertices", npz_without("vertices"), 2, 2, "missing array(s) vertices"),
    ("missing-faces", npz_without("faces"), 2, 2, "missing array(s) faces"),
    ("missing-names", npz_without("names"), 2, 2, "missing array(s) names"),
    ("experiments-not-json", npz(experiments=np.array("{not json")), 2, 2, "not valid JSON"),
    ("experiments-not-list", npz(experiments=np.array('{"a": 1}')), 2, 2, "JSON list of objects"),
    ("experiments-numbers", npz(experiments=np.arange(3)), 2, 2, "must be one JSON string"),
    ("experiments-deep", npz(experiments=np.array("[" * 100000 + "]" * 100000)), 2, 2, "not valid JSON"),
    ("not-a-zip", _raw(b"this is not a zip archive"), 2, 2, "cannot read npz"),
    ("empty-file", _raw(b""), 2, 2, "cannot read npz"),
    ("truncated-zip", _truncated_npz, 2, 2, "cannot read npz"),
    ("npy-inside", _npy_as_npz, 2, 2, "not an npz archive"),
    ("object-array", _pickled, 2, 2, "cannot read npz"),
]


@pytest.mark.parametrize("command", ["validate", "info"])
@pytest.mark.parametrize("case", NPZ_CASES, ids=[c[0] for c in NPZ_CASES])
def test_npz_database(case, command, tmp_path, capsys, monkeypatch):
    name, build, validate_status, info_status, phrase = case
    path = build(tmp_path / "db.npz")
    status, out, err, unchanged = run([command, path], tmp_path, capsys, monkeypatch)
    assert unchanged
    if command == "validate" and validate_status == 1:
        assert status == 1, err
        lines = err.splitlines()
        assert lines[-1].startswith(f"{path}: INVALID (")
        assert all(line.startswith(f"{path}: ") for line in lines)
        assert any(phrase in line for line in lines[:-1]), err
    else:
        assert_error(status, err, "db.npz", phrase, validate_status if command == "validate" else info_status)
        assert out == ""


def test_sliver_is_a_warning_not_a_problem(tmp_path, capsys, monkeypatch):
    path = _sliver_db(tmp_path / "db.npz")
    status, out, err, unchanged = run(["validate", path], tmp_path, capsys, monkeypatch)
    assert status == 0 and err == "" and unchanged
    assert f"{path}: warning: 4 sliver faces in 4 models" in out
    assert out.splitlines()[-1].startswith(f"{path}: valid (")


def test_valid_npz_variants(tmp_path, capsys, monkeypatch):
    for k, build in enumerate([npz(faces=_f().astype(np.float64)), npz(faces=_f().astype(np.uint16)),
                               npz(names=np.array([b"a", b"b", b"c", b"d"])), npz(vertices=_v().astype(np.float32)),
                               npz(names=np.arange(4)), npz(experiments=np.array("[]"))]):
        path = build(tmp_path / f"db{k}.npz")
        status, out, err, _ = run(["validate", path], tmp_path, capsys, monkeypatch)
        assert status == 0 and err == "", (k, err)
        status, out, err, _ = run(["info", path], tmp_path, capsys, monkeypatch)
        assert status == 0 and err == "", (k, err)


# --- database sources that are not a database, folders ----------------------------------------
def _folder_diff_counts(tmp):
    folder = write_db_folder(tmp / "db")
    write_mesh(folder / "zz.obj", TETRA_V, TETRA_F)
    return folder, "zz.obj", "has 4 vertices"


def _folder_diff_faces(tmp):
    folder = write_db_folder(tmp / "db")
    V, F = small_db()
    write_mesh(folder / "zz.obj", V[0], F[::-1])
    return folder, "zz.obj", "face array differs"


def _folder_same_stem(tmp):
    folder = write_db_folder(tmp / "db")
    V, F = small_db()
    write_mesh(folder / "m1.ply", V[1], F)
    return folder, "db", "two mesh files are named 'm1'"


def _folder_empty(tmp):
    (tmp / "db").mkdir()
    (tmp / "db" / "notes.txt").write_text("x")
    return tmp / "db", "db", "no mesh files"


def _missing(tmp):
    return tmp / "nonesuch.npz", "nonesuch.npz", "no such file"


def _single_mesh(tmp):
    write_mesh(tmp / "one.obj", TETRA_V, TETRA_F)
    return tmp / "one.obj", "one.obj", "a single mesh is not a database"


def _text_file(tmp):
    (tmp / "db.txt").write_text("x")
    return tmp / "db.txt", "db.txt", "not a database"


def _folder_mirrored(tmp):
    folder = write_db_folder(tmp / "db")
    V, F = small_db()
    write_mesh(folder / "m2.obj", V[2] * [1.0, -1.0, 1.0], F)
    return folder, "db", "m2: inside out"


SOURCE_CASES = [("folder-vertex-count", _folder_diff_counts, 2), ("folder-connectivity", _folder_diff_faces, 2),
                ("folder-same-stem", _folder_same_stem, 2), ("folder-empty", _folder_empty, 2),
                ("missing", _missing, 2), ("single-mesh", _single_mesh, 2), ("text-file", _text_file, 2),
                ("folder-mirrored", _folder_mirrored, 1)]


@pytest.mark.parametrize("command", ["validate", "info"])
@pytest.mark.parametrize("case", SOURCE_CASES, ids=[c[0] for c in SOURCE_CASES])
def test_database_source(case, command, tmp_path, capsys, monkeypatch):
    name, build, validate_status = case
    path, file, phrase = build(tmp_path)
    status, out, err, unchanged = run([command, path], tmp_path, capsys, monkeypatch)
    assert unchanged
    if command == "validate" and validate_status == 1:
        assert status == 1 and phrase in err and err.splitlines()[-1].startswith(f"{path}: INVALID")
    else:
        assert_error(status, err, file, phrase)


def test_numeric_names_sort_naturally(tmp_path, capsys, monkeypatch):
    V, F = small_db()
    folder = tmp_path / "db"
    folder.mkdir()
    for k in range(1, 13):
        write_mesh(folder / f"{k}.obj", V[k % len(V)], F)
    from morphlib.io.database import load_database

    db = load_database(folder)
    assert db.names.tolist() == [str(k) for k in range(1, 13)]
    assert db.index("2") == 2 and db.names[db.index("2")] == "3"
    status, out, err, _ = run(["morph", "--database", folder, "--source", "2", "--target", "11", "--method",
                               "linear", "--frames", "3", "--quiet", "--out", tmp_path / "out"],
                              tmp_path, capsys, monkeypatch)
    assert status == 0, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (summary["source"], summary["target"]) == ("3", "12")


# --- landmark files (morph with a foreign source mesh) ----------------------------------------
def _lm_json(obj_):
    return lambda p: p.write_text(json.dumps(obj_))


def _lm_text(text):
    return lambda p: p.write_text(text)


GOOD_PAIRS = [[0, 0], [1, 1], [2, 2], [3, 3]]
LANDMARK_CASES = [
    ("pairs-int", ".json", _lm_json({"pairs": 5}), "'pairs' must be a list"),
    ("pairs-string", ".json", _lm_json({"pairs": "0,0"}), "'pairs' must be a list"),
    ("pairs-float", ".json", _lm_json({"pairs": [[0, 0], [1, 1.5], [2, 2], [3, 3]]}), "must be [template_index"),
    ("pairs-exact-float", ".json", _lm_json({"pairs": [[0, 0], [1, 1.0], [2, 2], [3, 3]]}), "must be [template_index"),
    ("pairs-beyond-int64", ".json", _lm_json({"pairs": [[0, 0], [1, 2**70], [2, 2], [3, 3]]}), "out of range"),
    ("pairs-negative", ".json", _lm_json({"pairs": [[0, 0], [-1, 1], [2, 2], [3, 3]]}), "out of range"),
    ("pairs-template-range", ".json", _lm_json({"pairs": [[0, 0], [999, 1], [2, 2], [3, 3]]}), "out of range"),
    ("pairs-target-range", ".json", _lm_json({"pairs": [[0, 0], [1, 4], [2, 2], [3, 3]]}), "out of range"),
    ("pairs-triples", ".json", _lm_json({"pairs": [[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]]}), "must be [template_index"),
    ("pairs-flat", ".json", _lm_json({"pairs": [0, 1, 2, 3]}), "must be [template_index"),
    ("pairs-too-few", ".json", _lm_json({"pairs": GOOD_PAIRS[:3]}), "too few landmarks"),
    ("pairs-duplicate", ".json", _lm_json({"pairs": [[0, 0], [0, 1], [2, 2], [3, 3]]}), "duplicate template"),
    ("pairs-bool", ".json", _lm_json({"pairs": [[0, 0], [True, 1], [2, 2], [3, 3]]}), "must be [template_index"),
    ("pairs-null", ".json", _lm_json({"pairs": [[0, 0], None, [2, 2], [3, 3]]}), "must be [template_index"),
    ("names-length", ".json", _lm_json({"pairs": GOOD_PAIRS, "names": ["a"]}), "'names' must be a list"),
    ("named-string", ".json", _lm_json({"nose": [0, "0"], "a": [1, 1], "b": [2, 2], "c": [3, 3]}), "landmark 'nose'"),
    ("json-array", ".json", _lm_json(GOOD_PAIRS), "must be an object"),
    ("json-broken", ".json", _lm_text('{"pairs": [[0, 0]'), "not valid JSON"),
    ("json-nan", ".json", _lm_text('{"pairs": [[0, 0], [1, NaN], [2, 2], [3, 3]]}'), "must be [template_index"),
    ("json-deep", ".json", _lm_text("[" * 100000 + "]" * 100000), "not valid JSON"),
    ("json-binary", ".json", lambda p: p.write_bytes(b"\xff\xfe\x00"), "cannot read landmark file"),
    ("csv-no-header", ".csv", _lm_text("0,0\n1,1\n2,2\n3,3\n"), "needs a header"),
    ("csv-word", ".csv", _lm_text("template,target\n0,0\n1,x\n2,2\n3,3\n"), "must be integers"),
    ("csv-float", ".csv", _lm_text("template,target\n0,0\n1,1.5\n2,2\n3,3\n"), "must be integers"),
    ("csv-short-row", ".csv", _lm_text("template,target\n0,0\n1\n2,2\n3,3\n"), "must be integers"),
    ("csv-huge", ".csv", _lm_text(f"template,target\n0,0\n1,{2**70}\n2,2\n3,3\n"), "out of range"),
    ("csv-negative", ".csv", _lm_text("template,target\n0,0\n1,-1\n2,2\n3,3\n"), "out of range"),
    ("txt-suffix", ".txt", _lm_text("0 0\n"), "unknown landmark file type"),
    ("missing-file", ".json", None, "cannot read landmark file"),
]


@pytest.mark.parametrize("case", LANDMARK_CASES, ids=[c[0] for c in LANDMARK_CASES])
def test_landmark_file(case, tmp_path, capsys, monkeypatch):
    name, suffix, build, phrase = case
    db = write_db_npz(tmp_path / "db.npz")
    mesh = tmp_path / "in.obj"
    mesh.write_bytes(obj())
    lm = tmp_path / f"lm{suffix}"
    if build is not None:
        build(lm)
    status, out, err, unchanged = run(["morph", "--database", db, "--source", mesh, "--target", "1",
                                       "--landmarks", lm, "--method", "linear", "--frames", "3", "--quiet",
                                       "--out", tmp_path / "out"], tmp_path, capsys, monkeypatch)
    assert_error(status, err, f"lm{suffix}", phrase)
    assert unchanged and not (tmp_path / "out").exists()


# --- morph options -----------------------------------------------------------------------------
OPTION_CASES = [
    ("frames-1", ["--frames", "1"], None, "--frames"),
    ("frames-0", ["--frames", "0"], None, "--frames"),
    ("frames-negative", ["--frames", "-5"], None, "--frames"),
    ("frames-word", ["--frames", "many"], None, "--frames"),
    ("source-nonesuch", ["--source", "nonesuch"], "db.npz", "no model named 'nonesuch'"),
    ("target-out-of-range", ["--target", "99"], "db.npz", "99"),
    ("source-negative", ["--source", "-1"], None, "-1"),
    ("source-superscript", ["--source", "\u00b2"], "db.npz", "no model named"),
    ("source-unknown-suffix", ["--source", "mesh.3ds"], "db.npz", "no model named 'mesh.3ds'"),
    ("source-missing-mesh", ["--source", "{tmp}/nonesuch.obj", "--landmarks", "{tmp}/lm.json"], "nonesuch.obj",
     "file not found"),
    ("source-folder-mesh", ["--source", "{tmp}/dir.obj", "--landmarks", "{tmp}/lm.json"], "dir.obj", "not a regular file"),
    ("source-mesh-no-landmarks", ["--source", "{tmp}/in.obj"], "in.obj", "needs --landmarks"),
    ("database-missing", ["--database", "{tmp}/nonesuch.npz"], "nonesuch.npz", "no such file"),
    ("out-is-a-file", ["--out", "{tmp}/afile"], "afile", "exists and is not a folder"),
]


@pytest.mark.parametrize("case", OPTION_CASES, ids=[c[0] for c in OPTION_CASES])
def test_morph_option(case, tmp_path, capsys, monkeypatch):
    name, extra, file, phrase = case
    db = write_db_npz(tmp_path / "db.npz")
    (tmp_path / "in.obj").write_bytes(obj())
    (tmp_path / "dir.obj").mkdir()
    (tmp_path / "afile").write_text("keep")
    (tmp_path / "lm.json").write_text(json.dumps({"pairs": GOOD_PAIRS}))
    options = {"--database": str(db), "--source": "0", "--target": "1", "--out": str(tmp_path / "out")}
    extra = [e.replace("{tmp}", str(tmp_path)) for e in extra]
    rest = []
    for key, value in zip(extra[::2], extra[1::2]):
        if key in options:
            options[key] = value
        else:
            rest += [key, value]
    argv = ["morph", *[x for kv in options.items() for x in kv], *rest, "--method", "linear", "--quiet"]
    if "--frames" not in rest:
        argv += ["--frames", "3"]
    status, out, err, unchanged = run(argv, tmp_path, capsys, monkeypatch)
    assert_error(status, err, file, phrase)
    assert unchanged and not (tmp_path / "out").exists()
    assert (tmp_path / "afile").read_text() == "keep"


def test_table_has_at_least_120_hostile_inputs():
    hostile = (2 * len(MESH_FILES) + 2 * len(NPZ_CASES) + 2 * len(SOURCE_CASES) + len(LANDMARK_CASES)
               + len(OPTION_CASES))
    assert len(MESH_FILES) + len(NPZ_CASES) + len(SOURCE_CASES) + len(LANDMARK_CASES) + len(OPTION_CASES) >= 120
    assert hostile >= 240


# --- degenerate faces in the cotangent weights ----------------------------------------------------
def test_zero_area_face_gets_zero_cotangent_weight():
    from morphlib.geometry.mesh import corner_cotangents, cotangent_laplacian

    V, F = small_db()
    V = V[0].copy()
    a, b, c = F[0]
    V[c] = 0.5 * (V[a] + V[b])  # face 0 collapses onto a segment
    C = corner_cotangents(V, F)
    assert np.all(C[0] == 0.0) and np.isfinite(C).all() and np.abs(C).max() < 1e6
    L = cotangent_laplacian(V, F)
    assert np.isfinite(L.data).all() and np.abs(L.data).max() < 1e6
    # faces that are not degenerate keep exactly dot / |cross|
    P = V[F]
    u, v = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        expected = np.einsum("ij,ij->i", u, v) / np.linalg.norm(np.cross(u, v), axis=1)
    assert np.array_equal(C[1:, 0], expected[1:])


# --- configuration ---------------------------------------------------------------------------------
def _config_with(path, value):
    import copy

    import yaml

    config = yaml.safe_load((REPO_ROOT / "config" / "config.yaml").read_text())
    config = copy.deepcopy(config)
    node = config
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return config


_DELETE = object()
REPO_ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]

CONFIG_CASES = [
    ("misspelt-top-level-key", ["interpolaton"], 3, "'interpolaton' was unexpected"),
    ("missing-datasets", ["datasets"], _DELETE, "'datasets' is a required property"),
    ("empty-datasets", ["datasets"], [], "should be non-empty"),
    ("negative-seed", ["seed"], -1, "less than the minimum"),
    ("unknown-path-variant", ["path", "variant"], "shortcut", "'shortcut' is not one of"),
    ("unknown-solver", ["path", "solver"], "magic", "'magic' is not one of"),
    ("frames-one", ["interpolation", "frames"], 1, "less than the minimum"),
    ("eps-zero", ["interpolation", "eps"], 0, "less than or equal to the minimum"),
    ("eps-text", ["interpolation", "eps"], "wide", "'wide' is not of type 'number'"),
    ("unknown-weights", ["interpolation", "weights"], "cubic", "'cubic' is not one of"),
    ("unknown-method", ["evaluation", "methods"], ["datadriven", "magic"], "'magic' is not one of"),
    ("realism-no-baselines", ["realism", "baselines"], [], "should be non-empty"),
    ("realism-unknown-variant", ["realism", "variants"], ["paper", "shortcut"], "'shortcut' is not one of"),
    ("realism-pairs-zero", ["realism", "pairs_per_class"], 0, "less than the minimum"),
    ("upsample-negative", ["upsample", "max_size"], -5, "less than the minimum"),
    ("align-negative", ["align", "reference"], -1, "less than the minimum"),
    ("unknown-protocol", ["catalogue", "default", "protocols"], ["realism", "guesswork"], "'guesswork' is not one of"),
    ("dataset-without-source", ["catalogue", "nowhere"], {"up": "y"}, "is not valid under any of the given schemas"),
    ("bad-up-axis", ["catalogue", "default", "up"], "w", "'w' is not one of"),
    ("transfer-extra-key", ["transfer", "experiments", "stocky_arms_overhead", "colour"], "red",
     "'colour' was unexpected"),
]


@pytest.mark.parametrize("case", CONFIG_CASES, ids=[c[0] for c in CONFIG_CASES])
def test_config_is_refused_with_the_reason(case):
    import yaml
    from jsonschema import Draft202012Validator

    from morphlib.config import coerce_numbers

    _, path, value, phrase = case
    schema = yaml.safe_load((REPO_ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())
    errors = [e.message for e in Draft202012Validator(schema).iter_errors(coerce_numbers(_config_with(path, value)))]
    assert errors and any(phrase in message for message in errors), errors


def test_the_shipped_configs_are_valid():
    import yaml
    from jsonschema import Draft202012Validator

    schema = yaml.safe_load((REPO_ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())
    base = yaml.safe_load((REPO_ROOT / "config" / "config.yaml").read_text())
    assert not list(Draft202012Validator(schema).iter_errors(base))
    from snakemake.utils import update_config

    paper = yaml.safe_load((REPO_ROOT / "config" / "config.yaml").read_text())
    update_config(paper, yaml.safe_load((REPO_ROOT / "config" / "paper.yaml").read_text()))  # Snakemake's merge
    assert not list(Draft202012Validator(schema).iter_errors(paper))
    assert paper["evaluation"]["methods"] == base["evaluation"]["methods"]  # nested keys merge, not replace

"""Reading and writing triangle meshes: OBJ, OFF and PLY (ascii and binary).

Vertex order is kept exactly as stored: no merging, no reordering, no removal. Polygons with more
than three corners are fan-triangulated and reported through ``warnings``. Every error is a
:class:`~morphlib.errors.MeshFormatError` whose message names the file and the problem.
"""

import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from morphlib.errors import MeshFormatError, located

MESH_SUFFIXES = (".obj", ".off", ".ply")

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def read_mesh(path):
    """Read a triangle mesh.

    Parameters
    ----------
    path : str or Path
        ``.obj``, ``.off`` or ``.ply`` file.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    """
    path = Path(path)
    suffix = path.suffix.lower()
    readers = {".obj": _read_obj, ".off": _read_off, ".ply": _read_ply}
    if suffix not in readers:
        raise MeshFormatError(located(path, f"unsupported mesh format {suffix!r} (use .obj, .off or .ply)"))
    if not path.is_file():
        raise MeshFormatError(located(path, "file not found"))
    try:
        V, polygons = readers[suffix](path)
    except MeshFormatError:
        raise
    except (ValueError, IndexError, UnicodeDecodeError, OSError) as exc:
        raise MeshFormatError(located(path, f"cannot parse {suffix[1:].upper()} file ({exc})")) from None
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = _triangulate(path, polygons)
    if len(V) == 0:
        raise MeshFormatError(located(path, "no vertices"))
    if len(F) == 0:
        raise MeshFormatError(located(path, "no faces"))
    if F.min() < 0 or F.max() >= len(V):
        raise MeshFormatError(located(path, f"face index out of range [0, {len(V) - 1}] (found {F.min()}..{F.max()})"))
    return V, F


def write_mesh(path, V, F):
    """Write a triangle mesh atomically (a temporary file renamed into place).

    Parameters
    ----------
    path : str or Path
        ``.obj``, ``.off`` or ``.ply`` (binary little endian, float64 coordinates).
    V : (n, 3) array_like of float
    F : (m, 3) array_like of int
    """
    path = Path(path)
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    writers = {".obj": _write_obj, ".off": _write_off, ".ply": _write_ply}
    suffix = path.suffix.lower()
    if suffix not in writers:
        raise MeshFormatError(located(path, f"unsupported mesh format {suffix!r} (use .obj, .off or .ply)"))
    with atomic_output(path) as tmp:
        writers[suffix](tmp, V, F)
    return path


class atomic_output:
    """Context manager yielding a temporary path that replaces ``path`` only on success."""

    def __init__(self, path):
        self.path = Path(path)

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=self.path.suffix or ".tmp",
                                   dir=self.path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
        return False


def _triangulate(path, polygons):
    if isinstance(polygons, np.ndarray):
        return polygons.astype(np.int64).reshape(-1, 3)
    triangles, n_split = [], 0
    for poly in polygons:
        if len(poly) < 3:
            raise MeshFormatError(located(path, f"face with {len(poly)} corners"))
        if len(poly) > 3:
            n_split += 1
        for k in range(1, len(poly) - 1):
            triangles.append((poly[0], poly[k], poly[k + 1]))
    if n_split:
        warnings.warn(located(path, f"{n_split} non-triangle faces were fan-triangulated"), stacklevel=3)
    return np.array(triangles, dtype=np.int64).reshape(-1, 3)


def _read_obj(path):
    vertices, polygons = [], []
    with open(path, "r", encoding="utf-8", errors="strict") as handle:
        for line in handle:
            if line.startswith("v "):
                parts = line.split()
                if len(parts) < 4:
                    raise MeshFormatError(located(path, f"vertex line with {len(parts) - 1} coordinates"))
                vertices.append((float(parts[1]), float(parts[2]), float(parts[3])))
            elif line.startswith("f "):
                corners = []
                for token in line.split()[1:]:
                    index = int(token.split("/")[0])
                    corners.append(index - 1 if index > 0 else len(vertices) + index)
                polygons.append(corners)
    return vertices, polygons


def _read_off(path):
    with open(path, "r", encoding="utf-8") as handle:
        tokens_lines = [line.split("#")[0].split() for line in handle]
    lines = [t for t in tokens_lines if t]
    if not lines or not lines[0][0].endswith("OFF"):
        raise MeshFormatError(located(path, "missing OFF header"))
    header = lines[0][1:] if len(lines[0]) > 1 else None
    body = lines[1:]
    if header is None:
        header, body = body[0], body[1:]
    n_vertices, n_faces = int(header[0]), int(header[1])
    if len(body) < n_vertices + n_faces:
        raise MeshFormatError(located(path, f"truncated: header announces {n_vertices} vertices and {n_faces} faces, "
                                            f"file has {len(body)} data lines"))
    vertices = [tuple(map(float, row[:3])) for row in body[:n_vertices]]
    polygons = []
    for row in body[n_vertices:n_vertices + n_faces]:
        count = int(row[0])
        if len(row) < count + 1:
            raise MeshFormatError(located(path, "truncated face line"))
        polygons.append([int(x) for x in row[1:count + 1]])
    return vertices, polygons


def _read_ply(path):
    with open(path, "rb") as handle:
        if handle.readline().strip() != b"ply":
            raise MeshFormatError(located(path, "missing PLY header"))
        fmt, elements = None, []
        while True:
            line = handle.readline()
            if not line:
                raise MeshFormatError(located(path, "truncated header (no end_header)"))
            words = line.decode("ascii", errors="replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "end_header":
                break
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append({"name": words[1], "count": int(words[2]), "props": []})
            elif words[0] == "property":
                if words[1] == "list":
                    elements[-1]["props"].append((words[4], ("list", _PLY_TYPES[words[2]], _PLY_TYPES[words[3]])))
                else:
                    elements[-1]["props"].append((words[2], _PLY_TYPES[words[1]]))
        data = handle.read()
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshFormatError(located(path, f"unsupported PLY format {fmt!r}"))
    if fmt == "ascii":
        return _parse_ply_ascii(path, elements, data.decode("ascii").split())
    return _parse_ply_binary(path, elements, data, "<" if fmt == "binary_little_endian" else ">")


def _parse_ply_ascii(path, elements, tokens):
    pos, vertices, polygons = 0, None, []
    for element in elements:
        rows = []
        for _ in range(element["count"]):
            row = {}
            for name, kind in element["props"]:
                if pos >= len(tokens):
                    raise MeshFormatError(located(path, f"truncated {element['name']} data"))
                if isinstance(kind, tuple):
                    count = int(tokens[pos])
                    row[name] = [int(x) for x in tokens[pos + 1:pos + 1 + count]]
                    if len(row[name]) < count:
                        raise MeshFormatError(located(path, f"truncated {element['name']} data"))
                    pos += 1 + count
                else:
                    row[name] = float(tokens[pos])
                    pos += 1
            rows.append(row)
        if element["name"] == "vertex":
            vertices = [(r["x"], r["y"], r["z"]) for r in rows]
        elif element["name"] == "face":
            key = next(n for n, k in element["props"] if isinstance(k, tuple))
            polygons = [r[key] for r in rows]
    if vertices is None:
        raise MeshFormatError(located(path, "no vertex element"))
    return vertices, polygons


def _parse_ply_binary(path, elements, data, endian):
    offset, vertices, polygons = 0, None, []
    for element in elements:
        props = element["props"]
        has_list = any(isinstance(kind, tuple) for _, kind in props)
        if not has_list:
            dtype = np.dtype([(name, endian + kind) for name, kind in props])
            size = dtype.itemsize * element["count"]
            if offset + size > len(data):
                raise MeshFormatError(located(path, f"truncated {element['name']} data"))
            table = np.frombuffer(data, dtype=dtype, count=element["count"], offset=offset)
            offset += size
            if element["name"] == "vertex":
                vertices = np.stack([table["x"], table["y"], table["z"]], axis=1).astype(np.float64)
            continue
        polygons_here = _read_ply_list_element(path, element, data, offset, endian)
        polygons_here, offset = polygons_here
        if element["name"] == "face":
            polygons = polygons_here
    if vertices is None:
        raise MeshFormatError(located(path, "no vertex element"))
    return vertices, polygons


def _read_ply_list_element(path, element, data, offset, endian):
    props = element["props"]
    # Fast path: a single list property whose every entry is a triangle.
    if len(props) == 1:
        _, (_, count_type, index_type) = props[0]
        dtype = np.dtype([("n", endian + count_type), ("idx", endian + index_type, 3)])
        size = dtype.itemsize * element["count"]
        if offset + size <= len(data):
            table = np.frombuffer(data, dtype=dtype, count=element["count"], offset=offset)
            if np.all(table["n"] == 3):
                return table["idx"].astype(np.int64), offset + size
    polygons = []
    for _ in range(element["count"]):
        entry = None
        for name, kind in props:
            if isinstance(kind, tuple):
                count_dtype, index_dtype = np.dtype(endian + kind[1]), np.dtype(endian + kind[2])
                if offset + count_dtype.itemsize > len(data):
                    raise MeshFormatError(located(path, f"truncated {element['name']} data"))
                count = int(np.frombuffer(data, count_dtype, 1, offset)[0])
                offset += count_dtype.itemsize
                if offset + count * index_dtype.itemsize > len(data):
                    raise MeshFormatError(located(path, f"truncated {element['name']} data"))
                entry = np.frombuffer(data, index_dtype, count, offset).astype(np.int64).tolist()
                offset += count * index_dtype.itemsize
            else:
                offset += np.dtype(kind).itemsize
        polygons.append(entry)
    return polygons, offset


def _write_obj(path, V, F):
    with open(path, "w", encoding="utf-8") as handle:
        handle.write("# written by morphlib\n")
        np.savetxt(handle, V, fmt="v %.17g %.17g %.17g")
        np.savetxt(handle, F + 1, fmt="f %d %d %d")


def _write_off(path, V, F):
    with open(path, "w", encoding="utf-8") as handle:
        handle.write(f"OFF\n{len(V)} {len(F)} 0\n")
        np.savetxt(handle, V, fmt="%.17g %.17g %.17g")
        np.savetxt(handle, np.column_stack([np.full(len(F), 3), F]), fmt="%d %d %d %d")


def _write_ply(path, V, F):
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by morphlib\n"
        f"element vertex {len(V)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    faces = np.zeros(len(F), dtype=[("n", "u1"), ("idx", "<i4", 3)])
    faces["n"] = 3
    faces["idx"] = F
    with open(path, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(np.ascontiguousarray(V, dtype="<f8").tobytes())
        handle.write(faces.tobytes())


def json_default(value):
    """``default=`` for :func:`json.dumps`: numpy arrays become lists, numpy scalars numbers."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")

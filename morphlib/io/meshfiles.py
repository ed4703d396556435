"""Reading and writing triangle meshes: OBJ, OFF, PLY (ascii and binary) and STL (read only).

Reading goes through trimesh (:mod:`morphlib.io.library`, ``process=False``) for plain triangle
OBJ, OFF and binary PLY files and for STL; anything else (quads, relative OBJ indices, comments,
ascii PLY, every malformed file) goes through the strict readers below, which name the problem. Vertex order is kept exactly as
stored: no merging, no reordering, no removal (STL, which stores three corners per triangle, has
its identical corners merged in order of first appearance). Polygons with more than three corners
are fan-triangulated and reported through ``warnings``. Every error is a
:class:`~morphlib.errors.MeshFormatError` whose message names the file and the problem.
"""

import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from morphlib.errors import MeshFormatError, located

#: suffixes :func:`read_mesh` reads
MESH_SUFFIXES = (".obj", ".off", ".ply", ".stl")
#: suffixes :func:`write_mesh` writes
WRITE_SUFFIXES = (".obj", ".off", ".ply")
#: suffixes read through trimesh first (binary PLY through its exchange-level loader, which skips
#: building a Trimesh: workflow/benchmarks/read_speed.py --format ply)
LIBRARY_SUFFIXES = (".obj", ".off", ".ply")

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "int64": "i8", "uint64": "u8", "long": "i8", "ulong": "u8",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}

#: Largest accepted coordinate magnitude: beyond it squared distances overflow float64.
MAX_ABS_COORDINATE = 1e150


def _one_line(text):
    return " ".join(str(text).split())


def read_mesh(path, strict=False):
    """Read a triangle mesh.

    Every malformed file (unknown PLY property types such as ``float128``, missing ``x/y/z`` or face
    list properties, truncated data, counts that do not match the data, non-numeric tokens, face
    indices that are not exact integers or out of range, NaN/inf coordinates or coordinates above
    :data:`MAX_ABS_COORDINATE`) raises a one-line :class:`MeshFormatError` naming the file.
    Face values are checked before they are cast to integers: ``3.5`` is an error, never ``3``.

    Parameters
    ----------
    path : str or Path
        ``.obj``, ``.off``, ``.ply`` or ``.stl`` file.
    strict : bool
        Skip the trimesh fast path and read with the project's own parser (the reader before
        trimesh; kept for files outside the fast path and for comparisons).

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    """
    path = Path(path)
    suffix = path.suffix.lower()
    readers = {".obj": _read_obj, ".off": _read_off, ".ply": _read_ply, ".stl": _read_stl}
    if suffix not in readers:
        raise MeshFormatError(located(path, f"unsupported mesh format {suffix!r} (use .obj, .off, .ply or .stl)"))
    if not path.exists():
        raise MeshFormatError(located(path, "file not found"))
    if not path.is_file():
        raise MeshFormatError(located(path, "not a regular file"))
    try:
        got = None if strict else _library_read(path, suffix)
        V, polygons = got if got is not None else readers[suffix](path)
    except MeshFormatError:
        raise
    except UnicodeDecodeError as exc:
        raise MeshFormatError(located(path, f"not a text {suffix[1:].upper()} file (undecodable byte at "
                                            f"position {exc.start})")) from None
    except OSError as exc:
        raise MeshFormatError(located(path, f"cannot read file ({_one_line(exc.strerror or exc)})")) from None
    except MemoryError:
        raise MeshFormatError(located(path, "counts in the file are too large to hold in memory")) from None
    except (ValueError, IndexError, KeyError, TypeError, OverflowError) as exc:
        raise MeshFormatError(located(path, f"cannot parse {suffix[1:].upper()} file ({_one_line(exc)})")) from None
    V = np.asarray(V, dtype=np.float64)
    if V.size == 0:
        raise MeshFormatError(located(path, "no vertices"))
    V = V.reshape(-1, 3)
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise MeshFormatError(located(path, f"{int(bad.sum())} vertices with NaN or infinite coordinates "
                                            f"(first: vertex {int(np.argmax(bad))})"))
    big = float(np.abs(V).max())
    if big > MAX_ABS_COORDINATE:
        raise MeshFormatError(located(path, f"coordinates up to {big:.3g} would overflow squared distances "
                                            f"(limit {MAX_ABS_COORDINATE:g}); rescale the mesh"))
    F = _triangulate(path, polygons, len(V))
    if len(F) == 0:
        raise MeshFormatError(located(path, "no faces"))
    return V, F


def _face_index_array(path, values, n_vertices=None):
    """Validate face values *before* the cast to int64: exact integers within int64 (and within
    ``[0, n_vertices)`` when given)."""
    arr = np.asarray(values)
    if arr.dtype.kind == "f":
        if not np.isfinite(arr).all() or np.any(arr != np.round(arr)):
            bad = float(arr[~np.isfinite(arr) | (arr != np.round(arr))].ravel()[0])
            raise MeshFormatError(located(path, f"face index {bad!r} is not an integer"))
        if arr.size and np.abs(arr).max() >= 2.0**62:
            raise MeshFormatError(located(path, "face index out of range (too large)"))
    elif arr.dtype.kind == "u":
        if arr.size and arr.max() > np.iinfo(np.int64).max:
            raise MeshFormatError(located(path, f"face index {arr.max()} out of range (too large)"))
    elif arr.dtype.kind not in "i" and arr.size:
        raise MeshFormatError(located(path, f"face indices must be integers, got {arr.dtype}"))
    arr = arr.astype(np.int64)
    if n_vertices is not None and arr.size and (arr.min() < 0 or arr.max() >= n_vertices):
        raise MeshFormatError(located(path, f"face index out of range [0, {n_vertices - 1}] "
                                            f"(found {arr.min()}..{arr.max()})"))
    return arr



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


def write_mesh_sequence(paths, frames, F):
    """Write every frame of a morph with the same faces: one atomic :func:`write_mesh` each, with
    the face lines of text formats formatted once for all of them.

    Parameters
    ----------
    paths : sequence of str or Path
        One ``.obj``, ``.off`` or ``.ply`` path per frame (one suffix for all).
    frames : (T, n, 3) array_like of float
    F : (m, 3) array_like of int
    """
    paths = [Path(p) for p in paths]
    suffixes = {p.suffix.lower() for p in paths}
    F = np.asarray(F, dtype=np.int64)
    if len(suffixes) != 1 or not suffixes <= {".obj", ".off"}:
        return [write_mesh(p, V, F) for p, V in zip(paths, frames)]
    suffix = suffixes.pop()
    faces = _rows("f %d %d %d\n", F + 1) if suffix == ".obj" else _rows("3 %d %d %d\n", F)
    writer = _write_obj if suffix == ".obj" else _write_off
    for p, V in zip(paths, frames):
        with atomic_output(p) as tmp:
            writer(tmp, np.asarray(V, dtype=np.float64), F, faces)
    return paths


class atomic_output:
    """Context manager yielding a temporary path that replaces ``path`` only on success.

    Whatever fails (the body, the temporary file, the final rename) removes the temporary file;
    an OSError becomes a :class:`~morphlib.errors.StorageError` naming ``path`` and what to do
    (:func:`morphlib.io.faults.os_error_message`), and an interruption (SIGTERM, Ctrl-C) carries
    ``path`` as its ``morphlib_path`` for the command's message."""

    def __init__(self, path):
        self.path = Path(path)
        self.tmp = None

    def __enter__(self):
        from morphlib.io.faults import writing

        self.created = [p for p in self.path.parents if not p.exists()]  # removed again on failure
        try:
            with writing(self.path):
                self.path.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=self.path.suffix or ".tmp",
                                           dir=self.path.parent)
                os.close(fd)
        except BaseException:
            self._remove_created()
            raise
        self.tmp = Path(tmp)
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        from morphlib.io.faults import writing

        if exc_type is None:
            try:
                umask = os.umask(0)
                os.umask(umask)
                os.chmod(self.tmp, 0o666 & ~umask)  # as open() would have created it, not mkstemp's 0600
                os.replace(self.tmp, self.path)
                return False
            except OSError as error:
                exc_type, exc = type(error), error
        try:
            self.tmp.unlink(missing_ok=True)
        except OSError:
            pass
        self._remove_created()
        if issubclass(exc_type, OSError) or not issubclass(exc_type, Exception):
            with writing(self.path):
                raise exc
        return False

    def _remove_created(self):
        """Remove the folders :meth:`__enter__` created (innermost first, only while empty)."""
        for folder in self.created:
            try:
                folder.rmdir()
            except OSError:
                return


def _library_read(path, suffix):
    """trimesh's (V, F) of a plain file, or None: outside the guarded fast path, trimesh missing or
    failing (the strict reader then reads the file or names its problem). STL has no strict reader."""
    if suffix not in LIBRARY_SUFFIXES:
        return None
    from morphlib.io.library import library_read

    try:
        return library_read(path, suffix)
    except MemoryError:
        raise
    except Exception:  # the library's own exceptions: the strict reader gives the one-line message
        return None


def _read_stl(path):
    """STL (ascii or binary) through trimesh: its exceptions become one-line errors."""
    from morphlib.io.library import library_read

    try:
        return library_read(path, ".stl")
    except MeshFormatError:
        raise
    except ImportError:
        raise MeshFormatError(located(path, "reading STL needs trimesh: pip install trimesh")) from None
    except MemoryError:
        raise
    except Exception as exc:
        raise MeshFormatError(located(path, f"cannot parse STL file ({type(exc).__name__}: "
                                            f"{_one_line(exc)[:200]})")) from None


def _triangulate(path, polygons, n_vertices):
    if isinstance(polygons, np.ndarray):
        return _face_index_array(path, polygons.reshape(-1, 3), n_vertices)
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
    return _face_index_array(path, np.array(triangles, dtype=np.int64).reshape(-1, 3), n_vertices)


def _int_token(path, token, what):
    """An integer from a text token; ``3.0`` is accepted, ``3.5``, ``nan`` or ``x`` are errors."""
    try:
        value = int(token)
    except ValueError:
        try:
            number = float(token)
        except ValueError:
            raise MeshFormatError(located(path, f"cannot parse {what} {token[:40]!r} (not a number)")) from None
        if not np.isfinite(number) or number != round(number):
            raise MeshFormatError(located(path, f"cannot parse {what} {token[:40]!r} (not an integer)")) from None
        value = int(number)
    if abs(value) >= 2**62:
        raise MeshFormatError(located(path, f"{what} {token[:40]!r} is out of range"))
    return value


def _float_token(path, token, what):
    try:
        return float(token)
    except ValueError:
        raise MeshFormatError(located(path, f"cannot parse {what} {token[:40]!r} (not a number)")) from None


def _read_obj(path):
    vertices, polygons = [], []
    with open(path, "r", encoding="utf-8", errors="strict") as handle:
        for lineno, line in enumerate(handle, start=1):
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v":
                if len(parts) < 4:
                    raise MeshFormatError(located(path, f"line {lineno}: vertex line with {len(parts) - 1} "
                                                        f"coordinates"))
                vertices.append(tuple(_float_token(path, t, f"line {lineno}: vertex coordinate")
                                      for t in parts[1:4]))
            elif parts[0] == "f":
                corners = []
                for token in parts[1:]:
                    index = _int_token(path, token.split("/")[0], f"line {lineno}: face index")
                    if index == 0:
                        raise MeshFormatError(located(path, f"line {lineno}: face index 0 (OBJ indices start at 1)"))
                    if index < 0:
                        if -index > len(vertices):
                            raise MeshFormatError(located(path, f"line {lineno}: relative face index {index} "
                                                                f"points before the first vertex"))
                        index = len(vertices) + index + 1
                    corners.append(index - 1)
                if len(corners) < 3:
                    raise MeshFormatError(located(path, f"line {lineno}: face with {len(corners)} corners"))
                polygons.append(corners)
    return vertices, polygons


def _read_off(path):
    with open(path, "r", encoding="utf-8") as handle:
        lines = [tokens for tokens in (line.split("#")[0].split() for line in handle) if tokens]
    if not lines or not lines[0][0].endswith("OFF"):
        raise MeshFormatError(located(path, "missing OFF header"))
    if len(lines[0]) > 1:
        header, body = lines[0][1:], lines[1:]
    elif len(lines) > 1:
        header, body = lines[1], lines[2:]
    else:
        raise MeshFormatError(located(path, "no vertex and face counts after the OFF header"))
    if len(header) < 2:
        raise MeshFormatError(located(path, "the OFF header must give vertex and face counts"))
    n_vertices = _int_token(path, header[0], "vertex count")
    n_faces = _int_token(path, header[1], "face count")
    if n_vertices < 0 or n_faces < 0:
        raise MeshFormatError(located(path, f"negative counts in the OFF header ({n_vertices}, {n_faces})"))
    if len(body) < n_vertices + n_faces:
        raise MeshFormatError(located(path, f"truncated: header announces {n_vertices} vertices and {n_faces} faces, "
                                            f"file has {len(body)} data lines"))
    if len(body) > n_vertices + n_faces:
        raise MeshFormatError(located(path, f"counts do not match: header announces {n_vertices} vertices and "
                                            f"{n_faces} faces, file has {len(body)} data lines"))
    vertices = []
    for k, row in enumerate(body[:n_vertices]):
        if len(row) < 3:
            raise MeshFormatError(located(path, f"vertex {k} has {len(row)} coordinates"))
        vertices.append(tuple(_float_token(path, t, f"vertex {k}: coordinate") for t in row[:3]))
    polygons = []
    for k, row in enumerate(body[n_vertices:n_vertices + n_faces]):
        count = _int_token(path, row[0], f"face {k}: corner count")
        if count < 3:
            raise MeshFormatError(located(path, f"face {k} with {count} corners"))
        if len(row) < count + 1:
            raise MeshFormatError(located(path, f"truncated face line (face {k})"))
        polygons.append([_int_token(path, x, f"face {k}: index") for x in row[1:count + 1]])
    return vertices, polygons


def _ply_type(path, word, lineno):
    if word not in _PLY_TYPES:
        raise MeshFormatError(located(path, f"header line {lineno}: unsupported PLY property type {word!r} "
                                            f"(supported: int8..int64, uint8..uint64, float32, float64)"))
    return _PLY_TYPES[word]


def _read_ply(path):
    with open(path, "rb") as handle:
        if handle.readline().strip() != b"ply":
            raise MeshFormatError(located(path, "missing PLY header"))
        fmt, elements, lineno = None, [], 1
        while True:
            line = handle.readline()
            lineno += 1
            if not line:
                raise MeshFormatError(located(path, "truncated header (no end_header)"))
            words = line.decode("ascii", errors="replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "end_header":
                break
            where = f"header line {lineno}"
            if words[0] == "format":
                if len(words) < 2:
                    raise MeshFormatError(located(path, f"{where}: format line without a format"))
                fmt = words[1]
            elif words[0] == "element":
                if len(words) != 3:
                    raise MeshFormatError(located(path, f"{where}: malformed element line"))
                count = _int_token(path, words[2], f"{where}: element count")
                if count < 0:
                    raise MeshFormatError(located(path, f"{where}: negative element count {count}"))
                if any(e["name"] == words[1] for e in elements):
                    raise MeshFormatError(located(path, f"{where}: element {words[1]!r} declared twice"))
                elements.append({"name": words[1], "count": count, "props": []})
            elif words[0] == "property":
                if not elements:
                    raise MeshFormatError(located(path, f"{where}: property before any element"))
                if len(words) >= 2 and words[1] == "list":
                    if len(words) != 5:
                        raise MeshFormatError(located(path, f"{where}: malformed list property line"))
                    count_type, index_type = _ply_type(path, words[2], lineno), _ply_type(path, words[3], lineno)
                    if count_type[0] == "f":
                        raise MeshFormatError(located(path, f"{where}: list count type {words[2]!r} is not an integer type"))
                    prop = (words[4], ("list", count_type, index_type))
                else:
                    if len(words) != 3:
                        raise MeshFormatError(located(path, f"{where}: malformed property line"))
                    prop = (words[2], _ply_type(path, words[1], lineno))
                if any(name == prop[0] for name, _ in elements[-1]["props"]):
                    raise MeshFormatError(located(path, f"{where}: property {prop[0]!r} declared twice"))
                elements[-1]["props"].append(prop)
            else:
                raise MeshFormatError(located(path, f"{where}: unknown header keyword {words[0][:40]!r}"))
        data = handle.read()
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshFormatError(located(path, f"unsupported PLY format {fmt!r}"))
    face_key = _check_ply_elements(path, elements)
    if fmt == "ascii":
        return _parse_ply_ascii(path, elements, data.decode("ascii").split(), face_key)
    return _parse_ply_binary(path, elements, data, "<" if fmt == "binary_little_endian" else ">", face_key)


def _check_ply_elements(path, elements):
    """Check the vertex and face elements; return the name of the face list property (or None)."""
    vertex = [e for e in elements if e["name"] == "vertex"]
    if not vertex:
        raise MeshFormatError(located(path, "no vertex element"))
    kinds = dict(vertex[0]["props"])
    for axis in "xyz":
        if axis not in kinds:
            raise MeshFormatError(located(path, f"vertex element has no {axis!r} property"))
        if isinstance(kinds[axis], tuple):
            raise MeshFormatError(located(path, f"vertex property {axis!r} is a list, not a number"))
    for element in elements:
        if element["count"] and not element["props"]:
            raise MeshFormatError(located(path, f"element {element['name']!r} has no properties"))
    face = [e for e in elements if e["name"] == "face"]
    if not face:
        return None
    lists = [name for name, kind in face[0]["props"] if isinstance(kind, tuple)]
    if not lists:
        raise MeshFormatError(located(path, "face element has no list property (e.g. 'property list uchar int "
                                            "vertex_indices')"))
    for preferred in ("vertex_indices", "vertex_index"):
        if preferred in lists:
            return preferred
    if len(lists) > 1:
        raise MeshFormatError(located(path, f"face element has several list properties ({', '.join(lists)}) "
                                            f"and none is named vertex_indices"))
    return lists[0]


def _polygons_from_flat(path, flat, lengths):
    """Validate the concatenated face values before the cast, then split them into polygons."""
    flat = _face_index_array(path, flat)
    if len(lengths) and np.all(lengths == 3):
        return flat.reshape(-1, 3)
    return [p.tolist() for p in np.split(flat, np.cumsum(lengths)[:-1])] if len(lengths) else []


def _parse_ply_ascii(path, elements, tokens, face_key):
    pos, vertices, polygons = 0, None, []
    for element in elements:
        props, count, name = element["props"], element["count"], element["name"]
        if not any(isinstance(kind, tuple) for _, kind in props):
            need = count * len(props)
            if pos + need > len(tokens):
                raise MeshFormatError(located(path, f"truncated {name} data (header announces {count} rows)"))
            block = tokens[pos:pos + need]
            pos += need
            if name == "vertex":
                try:
                    table = np.array(block, dtype=np.float64).reshape(count, len(props))
                except ValueError:
                    bad = next(t for t in block if not _is_number(t))
                    raise MeshFormatError(located(path, f"vertex value {bad[:40]!r} is not a number")) from None
                columns = [n for n, _ in props]
                vertices = table[:, [columns.index(a) for a in "xyz"]]
            continue
        rows, flat, lengths = [], [], []
        for r in range(count):
            row = {}
            for prop, kind in props:
                if pos >= len(tokens):
                    raise MeshFormatError(located(path, f"truncated {name} data (row {r} of {count})"))
                if isinstance(kind, tuple):
                    n = _int_token(path, tokens[pos], f"{name} {r}: list length")
                    if n < 0:
                        raise MeshFormatError(located(path, f"{name} {r}: negative list length {n}"))
                    if pos + 1 + n > len(tokens):
                        raise MeshFormatError(located(path, f"truncated {name} data (row {r} of {count})"))
                    values = tokens[pos + 1:pos + 1 + n]
                    pos += 1 + n
                    if name == "face" and prop == face_key:
                        flat.extend(_int_token(path, t, f"face {r}: index") for t in values)
                        lengths.append(n)
                    else:
                        for t in values:
                            _float_token(path, t, f"{name} {r}: value")
                else:
                    row[prop] = _float_token(path, tokens[pos], f"{name} {r}: {prop}")
                    pos += 1
            rows.append(row)
        if name == "vertex":
            vertices = [(row["x"], row["y"], row["z"]) for row in rows]
        elif name == "face":
            polygons = _polygons_from_flat(path, np.array(flat, dtype=np.int64), np.array(lengths, dtype=np.int64))
    if pos < len(tokens):
        raise MeshFormatError(located(path, f"{len(tokens) - pos} values after the last element (the counts in "
                                            f"the header do not match the data)"))
    return vertices, polygons


def _is_number(token):
    try:
        float(token)
        return True
    except ValueError:
        return False


def _parse_ply_binary(path, elements, data, endian, face_key):
    offset, vertices, polygons = 0, None, []
    for element in elements:
        props, count, name = element["props"], element["count"], element["name"]
        if not any(isinstance(kind, tuple) for _, kind in props):
            dtype = np.dtype([(prop, endian + kind) for prop, kind in props])
            size = dtype.itemsize * count
            if offset + size > len(data):
                raise MeshFormatError(located(path, f"truncated {name} data (header announces {count} rows)"))
            table = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
            offset += size
            if name == "vertex":
                vertices = np.stack([table[a].astype(np.float64) for a in "xyz"], axis=1)
            continue
        values, offset = _read_ply_list_element(path, element, data, offset, endian, face_key)
        if name == "vertex":
            vertices = np.stack([values[a] for a in "xyz"], axis=1)
        elif name == "face":
            polygons = values[face_key]
    if offset < len(data):
        raise MeshFormatError(located(path, f"{len(data) - offset} bytes after the last element (the counts in "
                                            f"the header do not match the data)"))
    return vertices, polygons


def _read_ply_list_element(path, element, data, offset, endian, face_key):
    """Read an element with list properties: scalars as float64 arrays, ``face_key`` as polygons."""
    props, count, name = element["props"], element["count"], element["name"]
    # Fast path: a single list property whose every entry is a triangle.
    if len(props) == 1:
        _, (_, count_type, index_type) = props[0]
        dtype = np.dtype([("n", endian + count_type), ("idx", endian + index_type, 3)])
        size = dtype.itemsize * count
        if offset + size <= len(data):
            table = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
            if np.all(table["n"] == 3):
                return {props[0][0]: _face_index_array(path, table["idx"]).reshape(-1, 3)}, offset + size
    scalars = {prop: [] for prop, kind in props if not isinstance(kind, tuple)}
    chunks, lengths = [], []
    for r in range(count):
        for prop, kind in props:
            if isinstance(kind, tuple):
                count_dtype, index_dtype = np.dtype(endian + kind[1]), np.dtype(endian + kind[2])
                if offset + count_dtype.itemsize > len(data):
                    raise MeshFormatError(located(path, f"truncated {name} data (row {r} of {count})"))
                n = int(np.frombuffer(data, count_dtype, 1, offset)[0])
                offset += count_dtype.itemsize
                if n < 0:
                    raise MeshFormatError(located(path, f"{name} {r}: negative list length {n}"))
                if offset + n * index_dtype.itemsize > len(data):
                    raise MeshFormatError(located(path, f"truncated {name} data (row {r} of {count})"))
                if prop == face_key:
                    chunks.append(np.frombuffer(data, index_dtype, n, offset))
                    lengths.append(n)
                offset += n * index_dtype.itemsize
            else:
                dt = np.dtype(endian + kind)
                if offset + dt.itemsize > len(data):
                    raise MeshFormatError(located(path, f"truncated {name} data (row {r} of {count})"))
                scalars[prop].append(float(np.frombuffer(data, dt, 1, offset)[0]))
                offset += dt.itemsize
    values = {prop: np.asarray(v, dtype=np.float64) for prop, v in scalars.items()}
    if face_key is not None and name == "face":
        flat = np.concatenate(chunks) if chunks else np.zeros(0, dtype=np.int64)
        values[face_key] = _polygons_from_flat(path, flat, np.asarray(lengths, dtype=np.int64))
    return values, offset


def _rows(fmt, A, chunk=65536):
    """The rows of ``A (k, c)`` formatted by ``fmt`` (one ``%`` field per column), as one string:
    the same text as ``numpy.savetxt``, formatted in C a chunk of rows at a time."""
    A = np.asarray(A)
    parts = []
    for lo in range(0, len(A), chunk):
        block = A[lo:lo + chunk]
        parts.append((fmt * len(block)) % tuple(block.ravel().tolist()))
    return "".join(parts)


def _write_obj(path, V, F, face_text=None):
    with open(path, "w", encoding="utf-8") as handle:
        handle.write("# written by morphlib\n")
        handle.write(_rows("v %.17g %.17g %.17g\n", V))
        handle.write(face_text if face_text is not None else _rows("f %d %d %d\n", np.asarray(F, dtype=np.int64) + 1))


def _write_off(path, V, F, face_text=None):
    with open(path, "w", encoding="utf-8") as handle:
        handle.write(f"OFF\n{len(V)} {len(F)} 0\n")
        handle.write(_rows("%.17g %.17g %.17g\n", V))
        handle.write(face_text if face_text is not None else _rows("3 %d %d %d\n", np.asarray(F, dtype=np.int64)))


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

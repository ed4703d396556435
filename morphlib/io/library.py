"""Mesh reading through trimesh (``process=False``, vertex order kept), with guards.

trimesh parses the common case of every format fast; it is lenient where the project is strict
(it reads truncated files, wraps OBJ index ``0`` to the last vertex, casts ``3.5`` to ``3``, and
reads relative OBJ indices against the whole file). :func:`library_read` therefore takes a file
only when cheap structural checks of the raw bytes and of the library's result agree, and returns
``None`` otherwise: :func:`morphlib.io.meshfiles.read_mesh` then runs its strict reader, which names the
problem (or reads the uncommon but valid file: quads, relative indices, ascii PLY, comments).
"""

import re

import numpy as np

_OBJ_VERTEX = re.compile(rb"^v[ \t]", re.M)
_OBJ_FACE = re.compile(rb"^f[ \t]", re.M)
# a face corner that is 0, relative (negative) or has no vertex index ("/4")
_OBJ_ODD_CORNER = re.compile(rb"^f[ \t](?:[^\n]*?[ \t])?(?:-|/|0+(?=[/ \t\r\n]|$))", re.M)

#: PLY property types trimesh reads exactly as the strict reader does
_PLY_FLOATS = {"float", "float32", "double", "float64"}
_PLY_INTS = {"char", "int8", "uchar", "uint8", "short", "int16", "ushort", "uint16", "int", "int32",
             "uint", "uint32"}


def _trimesh_load(path, file_type, data=None):
    import trimesh

    if file_type == "ply":
        # the exchange-level loader: the arrays without building a Trimesh (6x less time per file)
        import io

        from trimesh.exchange.ply import load_ply

        got = load_ply(io.BytesIO(data if data is not None else path.read_bytes()), fix_texture=False,
                       skip_materials=True)
        return np.asarray(got["vertices"], dtype=np.float64), np.asarray(got["faces"])
    with open(path, "rb") as handle:
        mesh = trimesh.load(handle, file_type=file_type, process=False, maintain_order=True, force="mesh",
                            skip_materials=True)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces)


def library_read(path, suffix):
    """Read ``path`` with trimesh when it is a plain triangle mesh, else return ``None``.

    Parameters
    ----------
    path : Path
    suffix : str
        ``".obj"``, ``".off"``, ``".ply"`` or ``".stl"``.

    Returns
    -------
    (V (n, 3) float64, F (m, 3) int) or None
        ``None`` when the file is outside the guarded fast path (the caller reads it strictly).
        STL corners with identical coordinates are merged in the order of first appearance.

    Raises
    ------
    Exception
        Whatever trimesh raises on a file it cannot read (the caller wraps it).
    """
    if suffix == ".stl":
        return _read_stl(path)
    data = path.read_bytes()
    checks = {".obj": _obj_plain, ".off": _off_plain, ".ply": _ply_plain}[suffix]
    expected = checks(data)
    if expected is None:
        return None
    V, F = _trimesh_load(path, suffix[1:], data)
    n_vertices, n_faces = expected
    if V.ndim != 2 or V.shape[1] != 3 or len(V) != n_vertices or len(V) == 0:
        return None
    if F.ndim != 2 or F.shape[1] != 3 or len(F) != n_faces or len(F) == 0:
        return None
    return V, F


def _obj_plain(data):
    """(vertex statements, face statements) of a plain OBJ, or None."""
    if b"usemtl" in data:
        return None
    start = data.find(b"\nf ")
    faces = data[start:] if start >= 0 else b""
    if b"\t" not in data and b"\nv" not in faces and not data.startswith(b"f"):
        # the usual layout (vertices, then faces, single spaces): plain byte searches
        if any(odd in faces for odd in (b" 0 ", b" 0\n", b" 0\r", b" 0/", b" -", b" /")) or faces.endswith(b" 0"):
            return None
        return (data.count(b"\nv ") + data.startswith(b"v "),
                faces.count(b"\nf "))
    if _OBJ_ODD_CORNER.search(data):
        return None
    return len(_OBJ_VERTEX.findall(data)), len(_OBJ_FACE.findall(data))


def _off_plain(data):
    """(n_vertices, n_faces) of a plain OFF (header on its own lines, no comments, exactly the
    announced number of data lines), or None."""
    if b"#" in data:
        return None
    lines = [line for line in data.split(b"\n") if line.strip()]
    if len(lines) < 2 or lines[0].strip() != b"OFF":
        return None
    counts = lines[1].split()
    if len(counts) < 2 or not all(c.isdigit() for c in counts[:2]):
        return None
    n_vertices, n_faces = int(counts[0]), int(counts[1])
    if len(lines) != 2 + n_vertices + n_faces:
        return None
    return n_vertices, n_faces


def _ply_plain(data):
    """(n_vertices, n_faces) of a binary PLY with exactly a vertex element of float x/y/z (and
    other float scalars) and a face element of one integer list, or None."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        return None
    try:
        header = data[:end].decode("ascii").split("\n")
    except UnicodeDecodeError:
        return None
    fmt, elements = None, []
    for line in header[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) == 3:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements and len(words) in (3, 5):
            elements[-1][2].append(words[1:])
        else:
            return None
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        return None
    if [e[0] for e in elements] != ["vertex", "face"]:
        return None
    (_, n_vertices, vprops), (_, n_faces, fprops) = elements
    names = [p[-1] for p in vprops]
    if (any(len(p) != 2 or p[0] not in _PLY_FLOATS for p in vprops) or len(set(names)) != len(names)
            or not {"x", "y", "z"} <= set(names)):
        return None
    if (len(fprops) != 1 or len(fprops[0]) != 4 or fprops[0][0] != "list" or fprops[0][1] not in _PLY_INTS
            or fprops[0][2] not in _PLY_INTS or fprops[0][3] not in ("vertex_indices", "vertex_index")):
        return None
    return n_vertices, n_faces


def _read_stl(path):
    """STL stores three corners per triangle: merge exactly equal corners, first appearance first."""
    corners, _ = _trimesh_load(path, "stl")
    if len(corners) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    if not np.isfinite(corners).all():
        return corners, np.arange(len(corners)).reshape(-1, 3)
    _, first, inverse = np.unique(corners, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)              # unique rows in order of first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return corners[first[order]], rank[inverse.ravel()].reshape(-1, 3)

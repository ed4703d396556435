"""The mesh database: many poses of one category sharing one connectivity.

A database is read from

- a folder of OBJ/OFF/PLY files sharing one connectivity, in the natural order of the file names
  (numbers by value: ``1.obj, 2.obj, ..., 12.obj``),
- an ``.npz`` with arrays ``vertices (N, n, 3)``, ``faces (m, 3)`` and ``names (N,)`` (the format of
  ``../shared/datasets/*/*.npz``; further arrays are kept in :attr:`MeshDatabase.extras`),
- ``procedural:<character>`` (e.g. ``procedural:default``): the embedded generated database.
"""

import json
import re
import warnings
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from morphlib.errors import DatabaseError, MeshFormatError, located
from morphlib.io.meshfiles import MESH_SUFFIXES, atomic_output, read_mesh, write_mesh
from morphlib.io.validate import check_database, drop_unreferenced

REQUIRED_ARRAYS = ("vertices", "faces", "names")


@dataclass
class MeshDatabase:
    """Models of one category with identical connectivity.

    Attributes
    ----------
    vertices : (N, n, 3) float64
    faces : (m, 3) int64
    names : (N,) str array
    extras : dict of str -> ndarray
        Further arrays (joint angles, held-out poses, experiments as a JSON string, ...).
    path : str or None
        Where the database was read from (used in messages).
    """

    vertices: np.ndarray
    faces: np.ndarray
    names: np.ndarray
    extras: dict = field(default_factory=dict)
    path: object = None

    def __post_init__(self):
        self.vertices = np.asarray(self.vertices, dtype=np.float64)
        self.faces = np.asarray(self.faces, dtype=np.int64)
        self.names = np.asarray([str(x) for x in self.names], dtype=str)

    @property
    def n_models(self):
        return self.vertices.shape[0]

    @property
    def n_vertices(self):
        return self.vertices.shape[1]

    def index(self, key):
        """Index of a model given as an index or as a name.

        The rule is fixed and does not depend on the names: an ``int``, or a string of ASCII
        digits (``"2"``), is an **index** into the model order (0 is the first model; for a folder
        the order is the natural sort of the file names, see :func:`load_database`, so in a folder
        ``1.obj ... 12.obj`` the index ``"2"`` is the model named ``"3"``). Any other string is a
        **name**. A negative ``int`` counts from the end (Python style); a negative numeric string
        (``"-1"``, e.g. from ``--source -1``) is refused, as is an index out of range.
        """
        if isinstance(key, (bool, np.bool_)):
            raise DatabaseError(located(self.path, f"model index must be an integer or a name, got {key!r}"))
        if isinstance(key, (int, np.integer)):
            index = int(key)
        elif isinstance(key, str) and re.fullmatch(r"[0-9]+", key.strip()):
            index = int(key.strip())
        elif isinstance(key, str) and re.fullmatch(r"-[0-9]+", key.strip()):
            raise DatabaseError(located(self.path, f"model index {key.strip()} is negative (indices count from 0 "
                                                   f"to {self.n_models - 1})"))
        else:
            matches = np.nonzero(self.names == str(key))[0]
            if len(matches) == 0:
                shown = str(key) if len(str(key)) <= 60 else str(key)[:60] + "..."
                raise DatabaseError(located(self.path, f"no model named {shown!r} (and it is not an index)"))
            return int(matches[0])
        if not -self.n_models <= index < self.n_models:
            raise DatabaseError(located(self.path, f"model index {index} out of range (database has {self.n_models})"))
        return index % self.n_models

    def experiments(self):
        """Experiments stored with the database (list of dicts), or an empty list.

        Raises :class:`DatabaseError` when the stored ``experiments`` is not a JSON list."""
        raw = self.extras.get("experiments")
        return _parse_experiments(raw, self.path) if raw is not None else []

    def subset(self, indices):
        """A database of the given models only (extras that are per-model are not carried)."""
        indices = np.asarray(indices, dtype=np.int64)
        return MeshDatabase(self.vertices[indices], self.faces, self.names[indices], {}, self.path)

    def save_npz(self, path, compressed=True):
        """Write ``vertices``, ``faces``, ``names`` and every extra array to an ``.npz`` atomically."""
        arrays = {"vertices": self.vertices, "faces": self.faces, "names": self.names, **self.extras}
        with atomic_output(path) as tmp:
            with open(tmp, "wb") as handle:
                (np.savez_compressed if compressed else np.savez)(handle, **arrays)
        return Path(path)

    def write_meshes(self, folder, fmt="obj"):
        """Write one mesh file per model, ``<folder>/<name>.<fmt>``; returns the paths."""
        folder = Path(folder)
        return [write_mesh(folder / f"{name}.{fmt}", V, self.faces) for name, V in zip(self.names, self.vertices)]


def load_database(source, validate=True, **procedural_options):
    """Read a database from a folder, an ``.npz`` file or ``procedural:<character>``.

    Parameters
    ----------
    source : str or Path
        A folder of OBJ/OFF/PLY files (one model each, named by the file stem), an ``.npz`` or
        ``procedural:<character>``.
    validate : bool
        Run :func:`morphlib.io.validate.check_database` and raise the first problem as a
        :class:`DatabaseError`. Unreferenced vertices are dropped from every model with a warning.
    **procedural_options
        Passed to :func:`morphlib.procedural.generate_database` for ``procedural:`` sources.

    Returns
    -------
    MeshDatabase

    Notes
    -----
    Model order. The models of a folder are in the *natural* order of their file names: runs of
    digits compare by value, the rest as case-folded text (``1.obj, 2.obj, ..., 10.obj, 12.obj``;
    ``a2 < a10 < b1``). An ``.npz`` keeps its stored order. Wherever a model is chosen (``--source``,
    ``--target``, ``--exclude``, :meth:`MeshDatabase.index`), an integer is an index into that order
    and anything else is a name, whatever the names are: in a folder ``1.obj ... 12.obj``,
    ``--source 2`` is the third model, named ``"3"``.

    Every malformed input raises a one-line :class:`DatabaseError` naming the file.
    """
    text = str(source)
    if text.startswith("procedural:"):
        from morphlib.procedural import generate_database

        data = generate_database(character=text.split(":", 1)[1] or "default", **procedural_options)
        extras = {k: v for k, v in data.items() if k not in REQUIRED_ARRAYS}
        database = MeshDatabase(data["vertices"], data["faces"], data["names"], extras, text)
    else:
        path = Path(source)
        if path.is_dir():
            database = _load_folder(path)
        elif not path.exists():
            raise DatabaseError(located(path, "no such file or folder"))
        elif path.suffix.lower() == ".npz":
            database = _load_npz(path)
        elif path.suffix.lower() in MESH_SUFFIXES:
            raise DatabaseError(located(path, "a single mesh is not a database (give a folder of meshes or an .npz)"))
        else:
            raise DatabaseError(located(path, "not a database (expected a folder of meshes, an .npz or procedural:NAME)"))
    if validate:
        database = validated(database)
    return database


def validated(database):
    """Check ``database``; raise its first problem, drop unreferenced vertices with a warning."""
    report = check_database(database.vertices, database.faces, database.names, database.path)
    if report.problems:
        more = f" (and {len(report.problems) - 1} more problems)" if len(report.problems) > 1 else ""
        raise DatabaseError(located(database.path, report.problems[0] + more))
    for message in report.warnings:
        warnings.warn(located(database.path, message), stacklevel=3)
    if len(np.unique(database.faces)) < database.n_vertices:
        vertices, faces, _ = drop_unreferenced(database.vertices, database.faces)
        database = MeshDatabase(vertices, faces, database.names, database.extras, database.path)
    return database


def _parse_experiments(raw, path):
    """The ``experiments`` extra (a JSON string) as a list; one-line DatabaseError otherwise."""
    arr = np.asarray(raw)
    if arr.ndim != 0 or arr.dtype.kind not in "US":
        raise DatabaseError(located(path, f"array 'experiments' must be one JSON string, got {arr.dtype} "
                                          f"of shape {arr.shape}"))
    text = arr.item()
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    try:
        value = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise DatabaseError(located(path, f"array 'experiments' is not valid JSON ({' '.join(str(exc).split())})")) \
            from None
    if not isinstance(value, list) or not all(isinstance(e, dict) for e in value):
        raise DatabaseError(located(path, "array 'experiments' must be a JSON list of objects"))
    return value


def _check_vertices(path, vertices):
    if vertices.dtype.kind not in "iuf":
        raise DatabaseError(located(path, f"array 'vertices' must be numbers, got dtype {vertices.dtype}"))
    if vertices.ndim != 3 or vertices.shape[-1] != 3:
        raise DatabaseError(located(path, f"array 'vertices' must have shape (models, n, 3), got {vertices.shape}"))
    return vertices.astype(np.float64, copy=False)


def _check_faces(path, faces):
    """Face values are checked *before* the cast to int64: a float face must be an exact integer."""
    if faces.dtype.kind not in "iuf":
        raise DatabaseError(located(path, f"array 'faces' must be integers, got dtype {faces.dtype}"))
    if faces.ndim != 2 or faces.shape[-1] != 3:
        raise DatabaseError(located(path, f"array 'faces' must have shape (m, 3), got {faces.shape}"))
    if faces.dtype.kind == "f":
        bad = ~np.isfinite(faces) | (faces != np.round(faces))
        if bad.any():
            raise DatabaseError(located(path, f"array 'faces' holds {int(bad.sum())} values that are not integers "
                                              f"(e.g. {float(faces[bad][0])!r})"))
        if faces.size and np.abs(faces).max() >= 2.0**62:
            raise DatabaseError(located(path, "array 'faces' holds indices out of range"))
    elif faces.dtype.kind == "u" and faces.size and faces.max() > np.iinfo(np.int64).max:
        raise DatabaseError(located(path, "array 'faces' holds indices out of range"))
    return faces.astype(np.int64)


def _check_names(path, names, n_models):
    if names.ndim != 1:
        raise DatabaseError(located(path, f"array 'names' must be one-dimensional (one name per model), "
                                          f"got shape {names.shape}"))
    if names.dtype.kind not in "USiu":
        raise DatabaseError(located(path, f"array 'names' must be strings, got dtype {names.dtype}"))
    if len(names) != n_models:
        raise DatabaseError(located(path, f"{len(names)} names for {n_models} models"))
    if names.dtype.kind == "S":
        names = np.array([x.decode("utf-8", errors="replace") for x in names.tolist()], dtype=str)
    return names


def _load_npz(path):
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise DatabaseError(located(path, "not an npz archive (a single .npy array?)"))
        with data:
            arrays = {key: data[key] for key in data.files}
    except DatabaseError:
        raise
    except MemoryError:
        raise DatabaseError(located(path, "cannot read npz (arrays too large for memory)")) from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, zlib.error, KeyError, TypeError,
            NotImplementedError, RuntimeError) as exc:
        raise DatabaseError(located(path, f"cannot read npz ({' '.join(str(exc).split()) or type(exc).__name__})")) \
            from None
    missing = [key for key in REQUIRED_ARRAYS if key not in arrays]
    if missing:
        raise DatabaseError(located(path, f"npz is missing array(s) {', '.join(missing)} "
                                          f"(has {', '.join(sorted(arrays)) or 'none'})"))
    vertices = _check_vertices(path, arrays.pop("vertices"))
    faces = _check_faces(path, arrays.pop("faces"))
    names = _check_names(path, arrays.pop("names"), len(vertices))
    if "experiments" in arrays:
        _parse_experiments(arrays["experiments"], path)
    return MeshDatabase(vertices, faces, names, arrays, str(path))


def natural_key(name):
    """Sort key: digit runs compare by value, the rest as case-folded text (``a2 < a10``)."""
    parts = re.split(r"([0-9]+)", str(name))
    return [(0, int(p), p) if p.isdigit() else (1, p.casefold(), p) for p in parts if p != ""], str(name)


def _load_folder(path):
    try:
        entries = [p for p in path.iterdir() if p.suffix.lower() in MESH_SUFFIXES and p.is_file()]
    except OSError as exc:
        raise DatabaseError(located(path, f"cannot read folder ({exc.strerror or exc})")) from None
    files = sorted(entries, key=lambda p: natural_key(p.name))
    if not files:
        raise DatabaseError(located(path, f"folder has no mesh files ({', '.join(MESH_SUFFIXES)})"))
    stems = [f.stem for f in files]
    if len(set(stems)) < len(stems):
        twice = next(s for s in stems if stems.count(s) > 1)
        raise DatabaseError(located(path, f"two mesh files are named {twice!r} (model names must be unique)"))
    models, faces = [], None
    for file in files:
        try:
            V, F = read_mesh(file)
        except MeshFormatError as exc:
            raise DatabaseError(str(exc)) from None
        if faces is None:
            faces, n = F, len(V)
        elif len(V) != n:
            raise DatabaseError(located(file, f"has {len(V)} vertices, but {files[0].name} has {n}"))
        elif F.shape != faces.shape or not np.array_equal(F, faces):
            raise DatabaseError(located(file, f"face array differs from {files[0].name} (connectivity must be identical)"))
        models.append(V)
    return MeshDatabase(np.stack(models), faces, stems, {}, str(path))

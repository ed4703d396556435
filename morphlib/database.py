"""The mesh database: many poses of one category sharing one connectivity.

A database is read from

- a folder of OBJ/OFF/PLY files sharing one connectivity (sorted by file name),
- an ``.npz`` with arrays ``vertices (N, n, 3)``, ``faces (m, 3)`` and ``names (N,)`` (the format of
  ``../shared/datasets/*/*.npz``; further arrays are kept in :attr:`MeshDatabase.extras`),
- ``procedural:<character>`` (e.g. ``procedural:default``): the embedded generated database.
"""

import json
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from morphlib.errors import DatabaseError, MeshFormatError, located
from morphlib.io import MESH_SUFFIXES, atomic_output, read_mesh, write_mesh
from morphlib.validate import check_database, drop_unreferenced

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
        """Index of a model given as an int (or numeric string) or as a name."""
        if isinstance(key, (int, np.integer)):
            index = int(key)
        elif isinstance(key, str) and key.lstrip("-").isdigit():
            index = int(key)
        else:
            matches = np.nonzero(self.names == str(key))[0]
            if len(matches) == 0:
                raise DatabaseError(located(self.path, f"no model named {key!r}"))
            return int(matches[0])
        if not -self.n_models <= index < self.n_models:
            raise DatabaseError(located(self.path, f"model index {index} out of range (database has {self.n_models})"))
        return index % self.n_models

    def experiments(self):
        """Experiments stored with the database (list of dicts), or an empty list."""
        raw = self.extras.get("experiments")
        return json.loads(str(raw)) if raw is not None else []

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
    validate : bool
        Run :func:`morphlib.validate.check_database` and raise the first problem as a
        :class:`DatabaseError`. Unreferenced vertices are dropped from every model with a warning.
    **procedural_options
        Passed to :func:`morphlib.procedural.generate_database` for ``procedural:`` sources.

    Returns
    -------
    MeshDatabase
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
        elif path.suffix.lower() == ".npz":
            database = _load_npz(path)
        elif path.suffix.lower() in MESH_SUFFIXES:
            raise DatabaseError(located(path, "a single mesh is not a database (give a folder of meshes or an .npz)"))
        elif not path.exists():
            raise DatabaseError(located(path, "no such file or folder"))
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


def _load_npz(path):
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DatabaseError(located(path, f"cannot read npz ({exc})")) from None
    missing = [key for key in REQUIRED_ARRAYS if key not in arrays]
    if missing:
        raise DatabaseError(located(path, f"npz is missing array(s) {', '.join(missing)} "
                                          f"(has {', '.join(sorted(arrays)) or 'none'})"))
    vertices, faces = arrays.pop("vertices"), arrays.pop("faces")
    names = arrays.pop("names")
    if vertices.ndim != 3 or vertices.shape[-1] != 3:
        raise DatabaseError(located(path, f"array 'vertices' must have shape (models, n, 3), got {vertices.shape}"))
    if faces.ndim != 2 or faces.shape[-1] != 3:
        raise DatabaseError(located(path, f"array 'faces' must have shape (m, 3), got {faces.shape}"))
    if len(names) != len(vertices):
        raise DatabaseError(located(path, f"{len(names)} names for {len(vertices)} models"))
    return MeshDatabase(vertices, faces, names, arrays, str(path))


def _load_folder(path):
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
    if not files:
        raise DatabaseError(located(path, f"folder has no mesh files ({', '.join(MESH_SUFFIXES)})"))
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
    return MeshDatabase(np.stack(models), faces, [f.stem for f in files], {}, str(path))

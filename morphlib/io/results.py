"""The files under ``results/``: one named saver and loader for every artifact.

Every file is written atomically (:class:`morphlib.io.meshfiles.atomic_output`): a reader never sees half a
file, and a failed step leaves nothing behind. The npz keys of each artifact are named here once.

========================  =====================================================  =================================
artifact                  path (workflow)                                         keys
========================  =====================================================  =================================
database, aligned         ``database/{dataset}.npz``, ``aligned/{dataset}.npz``   :meth:`MeshDatabase.save_npz`
distances                 ``distances/{dataset}.npz``                             ``dbar``, ``d``, ``names``
experiments               ``experiments/{dataset}.json``                          ``experiments``, ``names``
upsampled                 ``upsampled/{dataset}/{variant}.npz``                   :data:`UPSAMPLED_KEYS`
shape spaces (prepared)   ``shape_spaces/{dataset}/{variant}.npz``                :func:`save_spaces`
path                      ``path/{dataset}/{experiment}.npz``                     :data:`PATH_KEYS`
morph                     ``morph/{dataset}/{experiment}/{method}.npz``           :data:`MORPH_KEYS`
remeshed inputs           ``transfer/{name}/remeshed.npz``                        :data:`REMESHED_KEYS`
Eq. 8 fits                ``transfer/{name}/fitted.npz``                          ``fitted``, ``closest``
transferred references    ``transfer/{name}/references.npz``                      :data:`TRANSFERRED_KEYS`
========================  =====================================================  =================================

Each ``.npz`` has a ``.json`` summary beside it (:func:`save_json`), which names its dataset and
experiment, so that the report never has to recover them from folder names or list positions.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from morphlib.errors import DamagedFileError, MorphlibError, StorageError
from morphlib.io.faults import os_error_message
from morphlib.io.meshfiles import atomic_output, json_default

UPSAMPLED_KEYS = ("vertices", "faces", "provenance", "kept", "upsample_labels")
PATH_KEYS = ("references", "discrete_references", "lengths", "source", "target")
MORPH_KEYS = ("frames", "faces", "times", "references", "reference_times")
REMESHED_KEYS = ("remeshed", "faces", "input_source", "input_target", "input_faces", "landmarks")
TRANSFERRED_KEYS = ("database_references", "transferred", "faces")


# ----------------------------------------------------------------------------------- generic
def save_npz(path, **arrays):
    """``numpy.savez`` written atomically, uncompressed: float64 coordinates barely compress (an
    upsampled samba database: 5 % smaller, 19x slower to write and as slow to read back)."""
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)
    return Path(path)


def load_npz(path, keys, optional=()):
    """The arrays ``keys`` of an npz artifact as a dict (a missing key is a one-line error, and so
    is a damaged or truncated file: the zip members' CRC-32 is checked as they are read); each of
    ``optional`` too, None where the file has none."""
    with reading(path):
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise MorphlibError(f"{path}: not a complete artifact (missing {', '.join(missing)})")
            return {k: data[k] if k in data.files else None for k in (*keys, *optional)}


class reading:
    """Context manager: a failure to read a file the tool wrote becomes one line naming ``path``:
    an OSError as :func:`morphlib.io.faults.os_error_message` words it, anything else (a bad zip
    member, a CRC-32 mismatch, a truncated array or JSON text) a :class:`DamagedFileError`."""

    def __init__(self, path, what="file"):
        self.path, self.what = path, what

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        import zipfile
        import zlib

        if exc_type is None or issubclass(exc_type, MorphlibError):
            return False
        if issubclass(exc_type, OSError) and getattr(exc, "errno", None) is not None:
            raise StorageError(os_error_message(self.path, exc, writing=False)) from None
        if issubclass(exc_type, (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error,
                                 UnicodeDecodeError)):
            reason = str(exc).splitlines()[0][:160] if str(exc) else exc_type.__name__
            raise DamagedFileError(f"{self.path}: damaged or truncated {self.what} ({reason}); delete it and run "
                                   "again to write it anew") from None
        return False


def save_json(path, data):
    """JSON written atomically (numpy scalars and arrays converted)."""
    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(data, indent=2, default=json_default) + "\n")
    return Path(path)


def load_json(path):
    with reading(path), open(path) as handle:
        return json.load(handle)


def save_text(path, text):
    with atomic_output(path) as tmp:
        Path(tmp).write_text(text)
    return Path(path)


def save_table(path, frame, sep="\t", float_format="%.6g"):
    """A pandas DataFrame as TSV (or CSV with ``sep=","``), written atomically."""
    with atomic_output(path) as tmp:
        frame.to_csv(tmp, sep=sep, index=False, float_format=float_format)
    return Path(path)


def load_table_column(path, column, sep="\t", dtype=np.float64):
    """One column of a table written by :func:`save_table`: (rows,) array of ``dtype``. Read with
    the csv module, for the jobs that need no pandas (its import costs most of a small job)."""
    import csv

    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.reader(handle, delimiter=sep)
        header = next(reader, None)
        if header is None or column not in header:
            raise MorphlibError(f"{path}: no column {column!r} (columns: {', '.join(header or [])})")
        k = header.index(column)
        return np.asarray([float(row[k]) for row in reader if row], dtype=dtype)


# --------------------------------------------------------------------------------- database
def save_distances(path, dbar, names):
    """Eq. 1 distances d̄ (N, N) and d = d̄²."""
    return save_npz(path, dbar=dbar, d=dbar**2, names=names)


def load_distances(path):
    """d̄ (N, N) float64."""
    return load_npz(path, ("dbar",))["dbar"]


def save_experiments(path, experiments, names, realism=None):
    """Resolved experiments (dict name -> Experiment), the database's model names and, when the
    dataset runs it, the visible plausibility protocol (:func:`morphlib.evaluation.realism.protocol`)."""
    data = {"experiments": {name: e.to_dict() for name, e in experiments.items()}, "names": list(names)}
    if realism is not None:
        data["realism"] = realism
    return save_json(path, data)


def load_realism(path):
    """The realism protocol stored with a dataset's experiments (``pairs``, ``exclude``, ``heldout``)."""
    data = load_json(path)
    if "realism" not in data:
        raise MorphlibError(f"{path}: the dataset has no realism protocol (add realism to its protocols)")
    return data["realism"]


def variant_exclusion(path, variant):
    """Indices of the full database left out of database ``variant`` (see the experiments file)."""
    from morphlib.evaluation.experiments import variant_exclusion as exclusion

    if variant == "realism":
        return list(load_realism(path)["exclude"])
    return exclusion(load_experiments(path), variant)


def load_experiments(path):
    """dict name -> :class:`~morphlib.evaluation.experiments.Experiment`."""
    from morphlib.evaluation.experiments import Experiment

    return {name: Experiment(**entry) for name, entry in load_json(path)["experiments"].items()}


def load_experiment(path, name):
    """The experiment called ``name``."""
    experiments = load_experiments(path)
    if name not in experiments:
        raise MorphlibError(f"{path}: no experiment {name!r} (has: {', '.join(experiments)})")
    return experiments[name]


# ------------------------------------------------------------------------------ shape spaces
@dataclass
class Upsampled:
    """An upsampled database variant: ``vertices (M, n, 3)``, ``faces (m, 3)``, ``provenance (M, 2)``,
    ``kept (N,)`` (indices into the full database of the variant's models) and
    ``upsample_labels (N,)`` (-1 everywhere when the variant was not upsampled)."""

    vertices: np.ndarray
    faces: np.ndarray
    provenance: np.ndarray
    kept: np.ndarray
    upsample_labels: np.ndarray

    @property
    def labels(self):
        """Upsampling clusters, None when not upsampled (as :class:`~morphlib.offline.upsample.UpsampleResult`)."""
        return self.upsample_labels if (self.upsample_labels >= 0).any() else None


def save_upsampled(path, upsampled, faces, kept, settings=None):
    """``upsampled``: a :class:`~morphlib.offline.upsample.UpsampleResult`; ``settings`` (JSON-ready): what
    its pair models depend on besides the models, so that a later upsampling can reuse them
    (:func:`load_prior_upsampling`)."""
    labels = upsampled.labels if upsampled.labels is not None else np.full(len(kept), -1)
    exemplars = upsampled.clusters.exemplars if upsampled.clusters is not None else np.zeros(0, dtype=np.int64)
    return save_npz(path, vertices=upsampled.vertices, faces=faces, provenance=upsampled.provenance, kept=kept,
                    upsample_labels=labels, upsample_exemplars=np.asarray(exemplars, dtype=np.int64),
                    upsample_settings=np.array(json.dumps(settings, sort_keys=True, default=json_default)))


def load_prior_upsampling(path, kept, settings):
    """The upsampling ``path`` (:func:`save_upsampled`) as a
    :class:`~morphlib.offline.upsample.PriorUpsampling` for a database of the full database's models
    ``kept``, or None when it was made with other ``settings``, was not upsampled, or lacks some
    of the models."""
    from morphlib.offline.upsample import PriorUpsampling

    with np.load(path, allow_pickle=False) as data:
        if "upsample_exemplars" not in data.files or "upsample_settings" not in data.files:
            return None
        same = json.loads(str(data["upsample_settings"][()])) == json.loads(
            json.dumps(settings, sort_keys=True, default=json_default))
        exemplars = data["upsample_exemplars"]
        if not same or len(exemplars) == 0:
            return None
        prior_kept = data["kept"]
        index = np.searchsorted(prior_kept, kept)
        index = np.where((index < len(prior_kept)) & (prior_kept[np.minimum(index, len(prior_kept) - 1)] == kept),
                         index, -1)
        return PriorUpsampling(data["vertices"], data["provenance"], data["upsample_labels"], exemplars, index)


def load_upsampled(path):
    return Upsampled(**load_npz(path, UPSAMPLED_KEYS))


def load_kept(path):
    """``kept`` of an upsampled artifact alone (npz members are read lazily: the models, hundreds
    of MB for a 10k-vertex sequence, are not read)."""
    return load_npz(path, ("kept",))["kept"]


#: identifies a prepared-spaces file and its layout (:func:`save_spaces`). Version 3 stores a
#: content checksum; version 2 (the same layout, no checksum) is still read, as a legacy version.
SPACES_FORMAT, SPACES_VERSION = "morphlib-spaces", 3
SPACES_LEGACY_VERSIONS = (2,)


def spaces_checksum(arrays):
    """``"blake2b:<hex>"`` of a prepared-spaces file's arrays (every key but ``checksum``, in key
    order: name, dtype, shape and the bytes), read through memory maps without copies."""
    import hashlib

    digest = hashlib.blake2b(digest_size=32)
    for key in sorted(k for k in arrays if k != "checksum"):
        array = np.asarray(arrays[key])
        digest.update(f"{key}\0{array.dtype.str}\0{array.shape}\0".encode())
        array = np.ascontiguousarray(array)
        if array.size:
            flat = array.reshape(-1).view(np.uint8)
            for lo in range(0, len(flat), 1 << 26):
                digest.update(memoryview(flat[lo:lo + (1 << 26)]))
    return "blake2b:" + digest.hexdigest()
#: the Gram matrix of the path search is stored for spaces of at most this many models
SPACES_GRAM_MAX = 8000


def save_spaces(path, prepared):
    """A :class:`~morphlib.offline.prepare.PreparedSpaces` as one uncompressed ``.npz`` (its arrays can be
    memory-mapped, :func:`load_spaces`).

    Keys: the aligned database (``vertices``, ``faces``, ``names``, ``align_rotations``,
    ``align_translations``), ``kept``, the spaces (``space_vertices``, the kept originals then the
    interpolated models, stored whole so that loading maps them instead of concatenating; absent
    when the spaces are the aligned database itself; ``provenance``, ``labels``, ``exemplars``,
    ``upsample_labels``), what the path
    search needs (``gram`` and ``gram_centre`` of :class:`~morphlib.online.path.ReferencePathFinder`, or
    the sparse ``graph_*`` of the scalable spaces) and ``meta`` (JSON: format, version, variant,
    config, content hash of the input database, timings).
    """
    space_db, db = prepared.space_db, prepared.aligned
    K = len(prepared.kept)
    arrays = {"vertices": db.vertices, "faces": db.faces, "names": db.names,
              "align_rotations": db.extras["align_rotations"], "align_translations": db.extras["align_translations"],
              "kept": np.asarray(prepared.kept, dtype=np.int64), "provenance": space_db.provenance,
              "labels": space_db.labels, "exemplars": space_db.exemplars,
              "upsample_labels": space_db.upsample_labels if space_db.upsample_labels is not None
              else np.full(K, -1, dtype=np.int64)}
    if space_db.n_models != K or K != len(db.vertices):
        arrays["space_vertices"] = np.asarray(space_db.vertices)
    if space_db.graph is not None:
        graph = space_db.graph.tocsr()
        arrays.update(graph_data=graph.data, graph_indices=graph.indices, graph_indptr=graph.indptr,
                      graph_shape=np.asarray(graph.shape, dtype=np.int64))
        reduction = getattr(space_db.finder, "reduction", None)
        if reduction is not None:
            arrays.update(reduction_mean=reduction.mean, reduction_components=reduction.components,
                          reduction_coords=reduction.coords, reduction_singular_values=reduction.singular_values)
    elif space_db.n_models <= SPACES_GRAM_MAX:
        finder = space_db.finder
        arrays.update(gram=finder.K, gram_centre=finder.centre)
    meta = {"format": SPACES_FORMAT, "version": SPACES_VERSION, **prepared.meta}
    arrays["meta"] = np.array(json.dumps(meta, default=json_default))
    arrays["checksum"] = np.array(spaces_checksum(arrays))
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)
    return Path(path)


def load_spaces(path, mmap=False):
    """The :class:`~morphlib.offline.prepare.PreparedSpaces` of :func:`save_spaces`.

    With ``mmap`` the large arrays are memory-mapped read-only instead of read (the file was
    written uncompressed). A file that is not a prepared-spaces file, or of another version, is a
    one-line error naming it.
    """
    import zipfile

    from morphlib.io.database import MeshDatabase
    from morphlib.offline.prepare import PreparedSpaces, ShapeSpaceDatabase

    path = Path(path)
    damaged = f"{path}: damaged prepared spaces"
    again = "run morphlib prepare again"
    try:
        arrays = _npz_arrays(path, mmap)
    except OSError as exc:
        if getattr(exc, "errno", None) is not None:
            raise StorageError(os_error_message(path, exc, writing=False)) from None
        raise DamagedFileError(f"{damaged} ({exc}); {again}") from None
    except MemoryError:
        if not mmap:
            raise
        raise DamagedFileError(f"{damaged} (an array header claims more than memory holds); {again}") from None
    except (ValueError, zipfile.BadZipFile, EOFError, KeyError, UnicodeDecodeError) as exc:
        raise DamagedFileError(f"{damaged} or not an npz file ({str(exc)[:160]}); {again}") from None
    if "meta" not in arrays:
        if "checksum" in arrays or {"kept", "provenance"} <= set(arrays):
            raise DamagedFileError(f"{damaged} (its meta entry is missing); {again}")
        raise MorphlibError(f"{path}: not a prepared-spaces file (write one with morphlib prepare)")
    try:
        meta = json.loads(str(arrays["meta"][()]))
        version = meta.get("version")
    except (ValueError, AttributeError):
        what = "its content checksum differs" if "checksum" in arrays and \
            str(arrays["checksum"][()]) != spaces_checksum(arrays) else "its meta entry is not JSON"
        raise DamagedFileError(f"{damaged} ({what}); {again}") from None
    readable = f"this morphlib reads versions {SPACES_LEGACY_VERSIONS[0]}-{SPACES_VERSION}"
    if meta.get("format") != SPACES_FORMAT:
        raise MorphlibError(f"{path}: not a prepared-spaces file (format {meta.get('format')!r}); {again}")
    if not isinstance(version, int) or not (version == SPACES_VERSION or version in SPACES_LEGACY_VERSIONS):
        newer = isinstance(version, int) and version > SPACES_VERSION
        raise MorphlibError(f"{path}: prepared spaces of format version {version!r}, "
                            f"{'newer than' if newer else 'no longer read by'} this morphlib ({readable}); "
                            + ("upgrade morphlib or " if newer else "") + again)
    if version == SPACES_VERSION and "checksum" not in arrays:
        raise DamagedFileError(f"{damaged} (version {version} without its checksum); {again}")
    # the version first (another version may checksum otherwise); version 2 (legacy) carries no
    # checksum: read as it is, damage cannot be told from content
    if "checksum" in arrays and str(arrays["checksum"][()]) != spaces_checksum(arrays):
        raise DamagedFileError(f"{damaged} (its content checksum differs from the one stored when it was "
                               f"written); {again}")
    missing = [k for k in ("vertices", "faces", "names", "kept", "provenance", "labels", "exemplars")
               if k not in arrays]
    if missing:
        raise MorphlibError(f"{path}: incomplete prepared spaces (missing {', '.join(missing)})")
    aligned = MeshDatabase.__new__(MeshDatabase)  # keep memory-mapped arrays as they are
    aligned.vertices, aligned.faces, aligned.names = arrays["vertices"], np.asarray(arrays["faces"], np.int64), \
        np.asarray(arrays["names"]).astype(str)
    aligned.extras = {k: np.asarray(arrays[k]) for k in ("align_rotations", "align_translations")}
    aligned.path = meta.get("database")
    kept = np.asarray(arrays["kept"], dtype=np.int64)
    vertices = arrays.get("space_vertices", aligned.vertices)
    if len(vertices) != len(arrays["provenance"]):
        raise MorphlibError(f"{path}: incomplete prepared spaces ({len(vertices)} models for "
                            f"{len(arrays['provenance'])} provenance rows)")
    labels = np.asarray(arrays["upsample_labels"])
    space_db = ShapeSpaceDatabase(vertices, np.asarray(arrays["provenance"]), np.asarray(arrays["labels"]),
                                  np.asarray(arrays["exemplars"]), labels if (labels >= 0).any() else None,
                                  meta.get("timings", {}).get("upsample_s", 0.0),
                                  meta.get("timings", {}).get("cluster_s", 0.0))
    if "graph_data" in arrays:
        import scipy.sparse as sp

        from morphlib.offline.scalable import Reduction
        from morphlib.online.path import SparseReferencePathFinder

        space_db.graph = sp.csr_matrix((np.asarray(arrays["graph_data"]), np.asarray(arrays["graph_indices"]),
                                        np.asarray(arrays["graph_indptr"])), shape=tuple(arrays["graph_shape"]))
        reduction = None
        if "reduction_mean" in arrays:
            reduction = Reduction(*(np.asarray(arrays[f"reduction_{k}"])
                                    for k in ("mean", "components", "coords", "singular_values")))
        config = meta.get("config", {})
        space_db._finder = SparseReferencePathFinder(vertices, space_db.graph, space_db.labels, reduction,
                                                     k=config.get("k", 10), n_candidates=config.get("n_candidates", 30))
    elif "gram" in arrays:
        from morphlib.online.path import ReferencePathFinder

        space_db._finder = ReferencePathFinder(vertices, space_db.labels, gram=np.asarray(arrays["gram"]),
                                               centre=np.asarray(arrays["gram_centre"]), symmetric=True)
    return PreparedSpaces(aligned, kept, space_db, meta, str(path))


def _npz_arrays(path, mmap):
    """Every array of an ``.npz``: read, or (``mmap``, for members stored uncompressed) memory-mapped."""
    import zipfile

    if not mmap:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    out = {}
    with zipfile.ZipFile(path) as archive, open(path, "rb") as handle:
        for info in archive.infolist():
            name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            if info.compress_type != zipfile.ZIP_STORED:
                with archive.open(info) as member:
                    out[name] = np.lib.format.read_array(member, allow_pickle=False)
                continue
            handle.seek(info.header_offset)
            local = handle.read(30)
            if local[:4] != b"PK\x03\x04":
                raise ValueError(f"bad zip member header for {info.filename}")
            start = info.header_offset + 30 + int.from_bytes(local[26:28], "little") + \
                int.from_bytes(local[28:30], "little")
            handle.seek(start)
            version = np.lib.format.read_magic(handle)
            read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) \
                else np.lib.format.read_array_header_2_0
            shape, fortran, dtype = read_header(handle)
            if dtype.hasobject:
                raise ValueError(f"{info.filename} holds Python objects")
            if int(np.prod(shape)) * dtype.itemsize < 1 << 20:
                count = int(np.prod(shape))
                out[name] = np.frombuffer(handle.read(count * dtype.itemsize), dtype=dtype, count=count).reshape(
                    shape, order="F" if fortran else "C").copy()
            else:
                out[name] = np.memmap(path, dtype=dtype, mode="r", offset=handle.tell(), shape=shape,
                                      order="F" if fortran else "C")
    return out


# ------------------------------------------------------------------------------ path, morph
def save_path(path, references, lengths, discrete_references, source, target, reference_times=None,
              geometric_start=False):
    """The references (R, n, 3) the interpolation uses, the path length per iteration, and the
    references without local spaces (Figure 3); optionally the references' own times (R,) and
    whether the frames start from the geometric morph (:class:`morphlib.online.plan.PlannedPath`)."""
    extra = {} if reference_times is None else {"reference_times": np.asarray(reference_times, dtype=np.float64)}
    if geometric_start:
        extra["geometric_start"] = np.bool_(True)
    return save_npz(path, references=references, discrete_references=discrete_references,
                    lengths=lengths, source=np.int64(source), target=np.int64(target), **extra)


def load_path(path):
    """dict of :data:`PATH_KEYS`, with ``reference_times`` (None when the path sets none) and
    ``geometric_start`` (bool)."""
    data = load_npz(path, PATH_KEYS, optional=("reference_times", "geometric_start"))
    data["geometric_start"] = data["geometric_start"] is not None and bool(data["geometric_start"])
    return data


def save_morph(path, frames, faces, times, references=None, reference_times=None):
    arrays = {"frames": frames, "faces": faces, "times": times}
    if references is not None:
        arrays.update(references=references, reference_times=reference_times)
    return save_npz(path, **arrays)


def load_morph(path):
    """``(frames (K, n, 3), faces (m, 3))`` of a morph artifact."""
    data = load_npz(path, ("frames", "faces"))
    return data["frames"], data["faces"]


def n_references(path):
    """Intermediate references a morph artifact was guided by (0 for a baseline)."""
    with np.load(path, allow_pickle=False) as data:
        return int(len(data["references"])) - 2 if "references" in data.files else 0


def load_faces(path):
    """The ``faces`` of any artifact that stores them."""
    return load_npz(path, ("faces",))["faces"]


# --------------------------------------------------------------------------------- transfer
def save_remeshed(path, remeshed, faces, input_source, input_target, input_faces, landmarks):
    return save_npz(path, remeshed=remeshed, faces=faces, input_source=input_source, input_target=input_target,
                    input_faces=input_faces, landmarks=landmarks)


def load_remeshed(path):
    """N̂_S, N̂_T: (2, n, 3) float64."""
    return load_npz(path, ("remeshed",))["remeshed"]


def save_fitted(path, fits):
    """``fits``: a :class:`~morphlib.foreign.inputs.FittedInputs`."""
    return save_npz(path, fitted=fits.fitted, closest=fits.closest)


def load_fitted(path):
    """Ŝ_S, Ŝ_T: (2, n, 3) float64."""
    return load_npz(path, ("fitted",))["fitted"]


def save_transferred(path, refs, faces):
    """``refs``: a :class:`~morphlib.foreign.morph.TransferredReferences`."""
    extra = {} if refs.times is None else {"reference_times": np.asarray(refs.times, dtype=np.float64)}
    if refs.interpolation.get("start") == "geometric":
        extra["geometric_start"] = np.bool_(True)
    return save_npz(path, database_references=refs.path.references, transferred=refs.transferred, faces=faces,
                    **extra)


def load_transferred(path):
    """dict of :data:`TRANSFERRED_KEYS`, with ``reference_times`` (or None) and ``interpolation``
    (the plan's options, :class:`morphlib.online.plan.PlannedPath`)."""
    data = load_npz(path, TRANSFERRED_KEYS, optional=("reference_times", "geometric_start"))
    data["interpolation"] = {"start": "geometric"} if data.pop("geometric_start") is not None else {}
    return data

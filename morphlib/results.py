"""The files under ``results/``: one named saver and loader for every artifact.

Every file is written atomically (:class:`morphlib.io.atomic_output`): a reader never sees half a
file, and a failed step leaves nothing behind. The npz keys of each artifact are named here once.

========================  =====================================================  =================================
artifact                  path (workflow)                                         keys
========================  =====================================================  =================================
database, aligned         ``database/{dataset}.npz``, ``aligned/{dataset}.npz``   :meth:`MeshDatabase.save_npz`
distances                 ``distances/{dataset}.npz``                             ``dbar``, ``d``, ``names``
experiments               ``experiments/{dataset}.json``                          ``experiments``, ``names``
upsampled                 ``upsampled/{dataset}/{variant}.npz``                   :data:`UPSAMPLED_KEYS`
shape spaces              ``shape_spaces/{dataset}/{variant}.npz``                ``labels``, ``exemplars``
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

from morphlib.errors import MorphlibError
from morphlib.io import atomic_output, json_default

UPSAMPLED_KEYS = ("vertices", "faces", "provenance", "kept", "upsample_labels")
PATH_KEYS = ("references", "discrete_references", "lengths", "source", "target")
MORPH_KEYS = ("frames", "faces", "times", "references", "reference_times")
REMESHED_KEYS = ("remeshed", "faces", "input_source", "input_target", "input_faces", "landmarks")
TRANSFERRED_KEYS = ("database_references", "transferred", "faces")


# ----------------------------------------------------------------------------------- generic
def save_npz(path, **arrays):
    """``numpy.savez_compressed`` written atomically."""
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **arrays)
    return Path(path)


def load_npz(path, keys):
    """The arrays ``keys`` of an npz artifact as a dict (a missing key is a one-line error)."""
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in keys if k not in data.files]
        if missing:
            raise MorphlibError(f"{path}: not a complete artifact (missing {', '.join(missing)})")
        return {k: data[k] for k in keys}


def save_json(path, data):
    """JSON written atomically (numpy scalars and arrays converted)."""
    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(data, indent=2, default=json_default) + "\n")
    return Path(path)


def load_json(path):
    with open(path) as handle:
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


# --------------------------------------------------------------------------------- database
def save_distances(path, dbar, names):
    """Eq. 1 distances d̄ (N, N) and d = d̄²."""
    return save_npz(path, dbar=dbar, d=dbar**2, names=names)


def load_distances(path):
    """d̄ (N, N) float64."""
    return load_npz(path, ("dbar",))["dbar"]


def save_experiments(path, experiments, names, realism=None):
    """Resolved experiments (dict name -> Experiment), the database's model names and, when the
    dataset runs it, the visible plausibility protocol (:func:`morphlib.realism.protocol`)."""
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
    from morphlib.experiments import variant_exclusion as exclusion

    if variant == "realism":
        return list(load_realism(path)["exclude"])
    return exclusion(load_experiments(path), variant)


def load_experiments(path):
    """dict name -> :class:`~morphlib.experiments.Experiment`."""
    from morphlib.experiments import Experiment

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
        """Upsampling clusters, None when not upsampled (as :class:`~morphlib.upsample.UpsampleResult`)."""
        return self.upsample_labels if (self.upsample_labels >= 0).any() else None


def save_upsampled(path, upsampled, faces, kept):
    """``upsampled``: a :class:`~morphlib.upsample.UpsampleResult`."""
    labels = upsampled.labels if upsampled.labels is not None else np.full(len(kept), -1)
    return save_npz(path, vertices=upsampled.vertices, faces=faces, provenance=upsampled.provenance, kept=kept,
                    upsample_labels=labels)


def load_upsampled(path):
    return Upsampled(**load_npz(path, UPSAMPLED_KEYS))


def save_shape_spaces(path, spaces):
    """``spaces``: a :class:`~morphlib.shape_space.ShapeSpaces` (labels and exemplars)."""
    return save_npz(path, labels=spaces.labels, exemplars=spaces.exemplars)


def load_shape_spaces(upsampled, spaces_path):
    """The :class:`~morphlib.pipeline.ShapeSpaceDatabase` of an upsampled variant (its path, or
    the :class:`Upsampled` already loaded) and its spaces."""
    from morphlib.pipeline import ShapeSpaceDatabase

    up = upsampled if isinstance(upsampled, Upsampled) else load_upsampled(upsampled)
    spaces = load_npz(spaces_path, ("labels", "exemplars"))
    return ShapeSpaceDatabase(up.vertices, up.provenance, spaces["labels"], spaces["exemplars"], up.labels)


# ------------------------------------------------------------------------------ path, morph
def save_path(path, references, lengths, discrete_references, source, target):
    """The references (R, n, 3) the interpolation uses, the path length per iteration, and the
    references without local spaces (Figure 3)."""
    return save_npz(path, references=references, discrete_references=discrete_references,
                    lengths=lengths, source=np.int64(source), target=np.int64(target))


def load_path(path):
    """dict of :data:`PATH_KEYS`."""
    return load_npz(path, PATH_KEYS)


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
    """``fits``: a :class:`~morphlib.pipeline.FittedInputs`."""
    return save_npz(path, fitted=fits.fitted, closest=fits.closest)


def load_fitted(path):
    """Ŝ_S, Ŝ_T: (2, n, 3) float64."""
    return load_npz(path, ("fitted",))["fitted"]


def save_transferred(path, refs, faces):
    """``refs``: a :class:`~morphlib.pipeline.TransferredReferences`."""
    return save_npz(path, database_references=refs.path.references, transferred=refs.transferred, faces=faces)


def load_transferred(path):
    """dict of :data:`TRANSFERRED_KEYS`."""
    return load_npz(path, TRANSFERRED_KEYS)

"""Landmark correspondences between a template mesh and a target mesh (Sec. 3.5).

A landmark set is an ``(L, 2) int64`` array of ``[template_index, target_index]`` rows. Files:

JSON, either ``{"name": [template_idx, target_idx], ...}`` (keys starting with ``_`` are
ignored, e.g. ``"_comment"``) or ``{"pairs": [[i, j], ...], "names": [...] (optional), ...}``
(other keys ignored).

CSV, a header row with the columns ``template`` and ``target`` and optionally ``name``.

Naming convention: ``left`` and ``right`` are the anatomical sides of the character itself (its
own left hand, left ear), not the viewer's left, whatever the coordinate axes.
"""

import csv
import json
from pathlib import Path

import numpy as np

from morphlib.errors import LandmarkError, located

#: Fewest landmarks accepted: a similarity/affine alignment needs at least 4 points.
MIN_LANDMARKS = 4


def validate_landmarks(landmarks, n_template, n_target, path=None, names=None):
    """Check a landmark array against the vertex counts of the two meshes.

    Parameters
    ----------
    landmarks : (L, 2) array_like of int
        Rows ``[template_index, target_index]``.
    n_template, n_target : int
        Vertex counts of the template and target meshes.
    path : str or Path, optional
        File the landmarks came from (named in error messages).
    names : sequence of str, optional
        Landmark names (named in error messages).

    Returns
    -------
    (L, 2) int64

    Raises
    ------
    LandmarkError
        Wrong shape, non-integer values, fewer than :data:`MIN_LANDMARKS` rows, an index out of
        range, or a repeated template or target index.
    """
    try:
        arr = np.asarray(landmarks)
    except (ValueError, TypeError, OverflowError):
        raise LandmarkError(located(path, "landmarks must be (L, 2) [template, target] integer pairs")) from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise LandmarkError(located(path, f"landmarks must be (L, 2) [template, target] pairs, "
                                          f"got shape {arr.shape}"))
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise LandmarkError(located(path, "landmark indices must be integers"))
    elif arr.dtype.kind not in "iu":
        raise LandmarkError(located(path, f"landmark indices must be integers, got {arr.dtype}"))
    if arr.size and (arr.max() >= 2**62 or arr.min() <= -2**62):
        raise LandmarkError(located(path, f"landmark index {arr.max() if arr.max() >= 2**62 else arr.min()} "
                                          f"is out of range"))
    arr = arr.astype(np.int64)
    if len(arr) < MIN_LANDMARKS:
        raise LandmarkError(located(path, f"too few landmarks: {len(arr)} (need at least "
                                          f"{MIN_LANDMARKS})"))

    def label(k):
        return f"landmark {names[k]!r}" if names is not None else f"landmark {k}"

    for col, n, side in ((0, n_template, "template"), (1, n_target, "target")):
        bad = np.nonzero((arr[:, col] < 0) | (arr[:, col] >= n))[0]
        if len(bad):
            k = bad[0]
            raise LandmarkError(located(path, f"{label(k)}: {side} vertex index {arr[k, col]} out "
                                              f"of range for a {side} mesh with {n} vertices"))
        values, first, counts = np.unique(arr[:, col], return_index=True, return_counts=True)
        if np.any(counts > 1):
            v = values[counts > 1][0]
            rows = np.nonzero(arr[:, col] == v)[0]
            raise LandmarkError(located(path, f"duplicate {side} vertex index {v} in "
                                              f"{label(rows[0])} and {label(rows[1])}"))
    return arr


def _read_json(path):
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise LandmarkError(located(path, f"cannot read landmark file: {exc}")) from None
    except json.JSONDecodeError as exc:
        raise LandmarkError(located(path, f"not valid JSON: {exc}")) from None
    except (RecursionError, ValueError) as exc:
        raise LandmarkError(located(path, f"not valid JSON: {' '.join(str(exc).split())}")) from None
    if not isinstance(data, dict):
        raise LandmarkError(located(path, "landmark JSON must be an object"))
    if "pairs" in data:
        pairs = data["pairs"]
        names = data.get("names")
        if not isinstance(pairs, list):
            raise LandmarkError(located(path, f"'pairs' must be a list of [template_index, target_index] "
                                              f"pairs, got {type(pairs).__name__}"))
        if names is not None and (not isinstance(names, list) or len(names) != len(pairs)):
            raise LandmarkError(located(path, "'names' must be a list as long as 'pairs'"))
    else:
        names = [k for k in data if not str(k).startswith("_")]
        pairs = [data[k] for k in names]
    for k, p in enumerate(pairs):
        if (not isinstance(p, (list, tuple)) or len(p) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in p)):
            what = f"landmark {names[k]!r}" if names is not None else f"pair {k}"
            shown = repr(p) if len(repr(p)) <= 60 else repr(p)[:60] + "..."
            raise LandmarkError(located(path, f"{what} must be [template_index, target_index] "
                                              f"integers, got {shown}"))
        big = next((x for x in p if abs(x) >= 2**62), None)
        if big is not None:
            what = f"landmark {names[k]!r}" if names is not None else f"pair {k}"
            raise LandmarkError(located(path, f"{what}: index {big} is out of range"))
    return np.array(pairs, dtype=np.int64).reshape(-1, 2), names


def _read_csv(path):
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
            header = rows[0].keys() if rows else []
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise LandmarkError(located(path, f"cannot read landmark file: {exc}")) from None
    fields = {str(h).strip().lower(): h for h in header if h is not None}
    if "template" not in fields or "target" not in fields:
        raise LandmarkError(located(path, "landmark CSV needs a header with 'template' and "
                                          "'target' columns"))
    pairs, names = [], [] if "name" in fields else None
    for line, row in enumerate(rows, start=2):
        try:
            pair = [int(row[fields["template"]]), int(row[fields["target"]])]
            if any(abs(x) >= 2**62 for x in pair):
                raise LandmarkError(located(path, f"line {line}: landmark index out of range"))
            pairs.append(pair)
        except (TypeError, ValueError):
            raise LandmarkError(located(path, f"line {line}: template/target must be integers, "
                                              f"got {row[fields['template']]!r}, "
                                              f"{row[fields['target']]!r}")) from None
        if names is not None:
            names.append(str(row[fields["name"]]).strip())
    return np.array(pairs, dtype=np.int64).reshape(-1, 2), names


def read_landmarks(path, n_template, n_target, return_names=False):
    """Read and validate a landmark file (JSON or CSV, chosen by the suffix).

    Parameters
    ----------
    path : str or Path
        ``.json`` or ``.csv`` file (see the module docstring for the layouts).
    n_template, n_target : int
        Vertex counts of the template and target meshes.
    return_names : bool
        Also return the landmark names (``None`` when the file has none).

    Returns
    -------
    landmarks : (L, 2) int64
        Rows ``[template_index, target_index]``.
    names : list of str or None
        Only when ``return_names``.

    Raises
    ------
    LandmarkError
        Unreadable file, unknown suffix, or landmarks that do not fit the meshes.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".json":
        pairs, names = _read_json(path)
    elif suffix == ".csv":
        pairs, names = _read_csv(path)
    else:
        raise LandmarkError(located(path, f"unknown landmark file type {suffix!r} "
                                          f"(use .json or .csv)"))
    pairs = validate_landmarks(pairs, n_template, n_target, path=path, names=names)
    return (pairs, names) if return_names else pairs

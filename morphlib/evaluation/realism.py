"""The visible plausibility protocol: how close in-between frames come to real poses.

A motion sequence is split into a database (its even frames) and a held-out set (its odd frames).
Source/target pairs are even frames at short, medium and long distances along the sequence, so
both ends are in the database and every pair of a dataset shares one database (and one offline
stage). Each in-between frame is measured by its RMS distance (Eq. 1) to the nearest held-out pose
after rigid alignment, in units of the source's bounding-box diagonal; per pair the mean and the
worst frame are kept, and each method is compared with the best geometric baseline of the pair.

The other protocols (sparse, gap, cross) and their runner are in :mod:`morphlib.evaluation.protocols`,
the measures of one morph in :mod:`morphlib.evaluation.realism_measures`, the summaries of every
protocol in :mod:`morphlib.evaluation.protocol_summary`.
"""

import time
from dataclasses import dataclass
from functools import partial

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.evaluation.realism_measures import frame_realism, shape_quality

#: distance classes of the pairs, as fractions of the sequence length
DISTANCE_CLASSES = {"short": 0.1, "medium": 0.25, "long": 0.5}

#: geometric baselines a method is compared with
GEOMETRIC = ("linear", "poisson", "arap", "spacetime")

#: the captured motion itself between the ends of a pair (sequence datasets): a reference for the
#: roughness and volume a real motion has at the protocol's frame spacing, never a competitor
CAPTURED = "captured"


@dataclass
class SequenceSplit:
    """Indices (into the full database) of a sequence's database and held-out frames."""

    database: np.ndarray
    heldout: np.ndarray


def split_sequence(first, last):
    """Even frames of ``first..last`` form the database, odd frames are held out."""
    frames = np.arange(int(first), int(last) + 1)
    return SequenceSplit(frames[frames % 2 == 0], frames[frames % 2 == 1])


def sequence_pairs(first, last, per_class=7):
    """Deterministic (source, target) pairs of even frames, ``per_class`` at each distance of
    :data:`DISTANCE_CLASSES`, their starts spread evenly over the sequence.

    Returns
    -------
    list of (int, int, str)
        ``(source, target, distance_class)``, all distinct; the gap is at least 4 frames, so that
        every pair has held-out frames between its ends.
    """
    length = int(last) - int(first)
    pairs, used = [], set()
    for name, fraction in DISTANCE_CLASSES.items():
        gap = max(4, 2 * int(round(fraction * length / 2)))
        if gap > length:
            raise MorphlibError(f"sequence {first}..{last} is too short for {name} pairs (gap {gap})")
        # gaps tried in turn: the class's own, then the nearest even gaps (>= 4), so that a short
        # sequence still gives per_class distinct pairs
        gaps = sorted({g for g in range(4, length + 1, 2)}, key=lambda g: (abs(g - gap), -g))
        chosen = []
        for g in gaps:
            evens = np.arange(first + (first % 2), last - g + 1, 2)
            for target in np.linspace(first, last - g, per_class) if len(evens) else []:
                # the even frame at or below the spread start (the next one if that is before
                # `first`), else the nearest unused one
                snap = int(np.floor(target / 2) * 2)
                snap = snap + 2 if snap < first else snap
                order = np.argsort(np.abs(evens - snap), kind="stable")
                for k in order:
                    pair = (int(evens[k]), int(evens[k]) + g)
                    if pair not in used:
                        used.add(pair)
                        chosen.append(pair)
                        break
                if len(chosen) == per_class:
                    break
            if len(chosen) == per_class:
                break
        if len(chosen) < per_class:
            raise MorphlibError(f"sequence {first}..{last} has too few distinct pairs for {per_class} per class")
        pairs += [(a, b, name) for a, b in chosen]
    return pairs


def distance_pairs(dbar, per_class=7):
    """Pairs of a database that is not a sequence (the procedural one, with its own held-out set):
    ``per_class`` pairs nearest to the 0.1, 0.5 and 0.9 quantiles of all Eq. 1 distances (short,
    medium, long), no model in two pairs. Returns list of (int, int, str)."""
    iu = np.triu_indices(len(dbar), 1)
    values = dbar[iu]
    pairs, used = [], set()
    for name, q in (("short", 0.1), ("medium", 0.5), ("long", 0.9)):
        order = np.argsort(np.abs(values - np.quantile(values, q)), kind="stable")
        taken = 0
        for k in order:
            a, b = int(iu[0][k]), int(iu[1][k])
            if a in used or b in used:
                continue
            used.update((a, b))
            pairs.append((a, b, name))
            taken += 1
            if taken == per_class:
                break
    return pairs


def protocol(database, spec, dbar, per_class=7):
    """The protocol of one dataset: JSON-ready dict with ``pairs``, ``exclude`` (models left out of
    the database), ``heldout`` (indices of held-out frames, or None for the database's own held-out
    set) and ``variant`` (``"full"`` or ``"realism"``, the database variant the path searches).

    ``spec["realism"]`` may give ``{"sequence": [first, last]}`` (default ``spec["sequence"]``),
    e.g. one cycle of a cyclic sequence.
    """
    extras = database.extras
    if "heldout_vertices" in extras and len(extras["heldout_vertices"]):
        return {"variant": "full", "exclude": [], "heldout": None,
                "pairs": [list(p) for p in distance_pairs(dbar, per_class)]}
    first, last = (spec.get("realism") or {}).get("sequence", spec.get("sequence", [None, None]))
    if first is None:
        raise MorphlibError(f"{database.path}: the realism protocol needs a `sequence` or a held-out set")
    split = split_sequence(first, last)
    exclude = np.setdiff1d(np.arange(database.n_models), split.database)
    return {"variant": "realism", "exclude": exclude.tolist(), "heldout": split.heldout.tolist(),
            "sequence": [int(first), int(last)], "pairs": [list(p) for p in sequence_pairs(first, last, per_class)]}


def captured_frames(vertices, sequence, a, b, n_frames):
    """The captured motion from frame ``a`` to frame ``b`` at the times of an ``n_frames`` morph.

    Frame ``k`` is the sequence at time ``a + k (b - a) / (n_frames - 1)``: the Catmull-Rom
    (cubic Hermite) curve through the captured frames, held-out ones included, with central-
    difference tangents (one-sided at the ends of ``sequence``). It passes through every captured
    frame, is C¹ in time (no kinks of its own at the captured frames) and reproduces a motion of
    constant velocity exactly.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        The aligned full database; frames ``sequence[0]..sequence[1]`` are one motion in order.
    sequence : (int, int)
    a, b : int
        ``sequence[0] <= a < b <= sequence[1]``.
    n_frames : int

    Returns
    -------
    (n_frames, n, 3) float64
        ``[0]`` is ``vertices[a]`` and ``[-1]`` is ``vertices[b]``, exactly.
    """
    first, last = int(sequence[0]), int(sequence[1])
    if not first <= a < b <= last:
        raise MorphlibError(f"frames {a}..{b} are not inside the sequence {first}..{last}")
    times = np.linspace(a, b, int(n_frames))
    lower = np.minimum(np.floor(times).astype(np.int64), b - 1)
    u = (times - lower)[:, None, None]
    p0, p1 = vertices[np.maximum(lower - 1, first)], vertices[lower]
    p2, p3 = vertices[lower + 1], vertices[np.minimum(lower + 2, last)]
    # tangents (p2 - p0) / (t2 - t0), one-sided where the sequence ends
    m1 = (p2 - p0) / (lower + 1 - np.maximum(lower - 1, first))[:, None, None]
    m2 = (p3 - p1) / (np.minimum(lower + 2, last) - lower)[:, None, None]
    frames = ((2 * u**3 - 3 * u**2 + 1) * p1 + (u**3 - 2 * u**2 + u) * m1
              + (3 * u**2 - 2 * u**3) * p2 + (u**3 - u**2) * m2)
    frames[0], frames[-1] = vertices[a], vertices[b]
    return frames


def protocol_methods(vertices, F, spaces, variants=("paper", "discrete", "neighbourhood", "chain"),
                     baselines=GEOMETRIC, n_frames=9, interpolation=None, path_options=None, sequence=None):
    """The methods of :func:`run_pairs`: geometric baselines, the data-driven path variants and,
    when ``baselines`` names :data:`CAPTURED` and ``sequence`` is given, the captured motion.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        The aligned full database.
    spaces : dict of str -> ShapeSpaceDatabase
        The offline stage of every variant (:func:`morphlib.offline.prepare.variant_spaces`).
    interpolation, path_options : dict, optional
        Shared by all variants (a variant's own ``time_spacing`` and ``local_spaces`` apply unless
        given here).
    sequence : (int, int), optional
        First and last frame of the motion (the protocol's ``sequence``): :func:`captured_frames`.
    """
    from morphlib.online.morph import guided_morph

    methods = {}
    geometric = [name for name in baselines if name != CAPTURED]
    shared = _PairBaselines(vertices, F, geometric, n_frames)
    for name in geometric:
        methods[name] = partial(shared, name)
    if CAPTURED in baselines and sequence is not None:
        # the captured frames strictly between the ends count as its references
        methods[CAPTURED] = lambda a, b: (captured_frames(vertices, sequence, a, b, n_frames), b - a - 1)
    for variant in variants:
        def run(a, b, variant=variant):
            result = guided_morph(spaces[variant], vertices[a], vertices[b], F, n_frames, variant,
                                  path_options, interpolation)
            return result.frames, result.path.n_references

        methods[variant] = run
    return methods


class _PairBaselines:
    """The geometric baselines of one pair at a time (:func:`morphlib.evaluation.baselines.run.baselines`, which
    solves Poisson's frames once for Poisson, ARAP and space-time), computed on the first method
    asked for: ``(frames, 0, seconds)``, ``seconds`` each method's own time."""

    def __init__(self, vertices, F, names, n_frames):
        self.vertices, self.F, self.names, self.n_frames = vertices, F, list(names), n_frames
        self._pair, self._results = None, None

    def __call__(self, name, a, b):
        from morphlib.evaluation.baselines.run import baselines

        if self._pair != (a, b):
            self._results = baselines(self.names, self.vertices[a], self.vertices[b], self.F,
                                      self.n_frames)
            self._pair = (a, b)
        result = self._results[name]
        return result.frames, 0, result.timings["total_s"]


def run_pairs(vertices, F, pairs, heldout, methods, n_frames=9, say=print, ratios=True):
    """Every method on every pair.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        The aligned full sequence (pairs index into it).
    F : (m, 3) int64
    pairs : list of (int, int, str)
    heldout : (H, n, 3) float64
    methods : dict of str -> callable
        ``method(source_index, target_index) -> (frames (K, n, 3), n_references)``, or
        ``(frames, n_references, seconds)`` when the call's wall time is not the method's own
        (several methods solved together).

    Returns
    -------
    pandas.DataFrame
        One row per pair and method: ``source, target, distance_class, method, mean, worst,
        n_references, seconds``, the :func:`shape_quality` columns, and the ratios ``mean_ratio``,
        ``worst_ratio`` to the best geometric baseline of the pair (with ``ratios``).
    """
    import pandas as pd

    from morphlib.evaluation.plausibility import ShapePool
    from morphlib.geometry.mesh import bounding_box_diagonal

    heldout = heldout if isinstance(heldout, ShapePool) else ShapePool(heldout)  # shared by every pair
    rows = []
    for a, b, kind in pairs:
        scale = bounding_box_diagonal(vertices[a])
        for name, method in methods.items():
            start = time.perf_counter()
            frames, n_refs, *own = method(a, b)
            seconds = own[0] if own else time.perf_counter() - start
            mean, worst = frame_realism(frames, heldout, scale)
            rows.append({"source": a, "target": b, "distance_class": kind, "method": name, "mean": mean,
                         "worst": worst, "n_references": int(n_refs), "seconds": seconds,
                         **shape_quality(frames, F)})
        say(f"pair {a}->{b} ({kind}): " + ", ".join(f"{r['method']} {r['mean']:.4f}/{r['worst']:.4f}"
                                                    for r in rows[-len(methods):]))
    table = pd.DataFrame(rows)
    return add_ratios(table) if ratios else table


def read_tables(paths):
    """The protocol tables (CSV files of :func:`run_pairs` rows) as one DataFrame; tables without
    rows (the captured motion of a dataset that is not a sequence) add nothing."""
    import pandas as pd

    tables = [pd.read_csv(p) for p in paths]
    return pd.concat([t for t in tables if len(t)] or tables[:1], ignore_index=True)


def add_ratios(table):
    """``mean_ratio`` and ``worst_ratio``: each row divided by the best geometric baseline of its pair."""
    geometric = table[table["method"].isin(GEOMETRIC)]
    best = geometric.groupby(["source", "target"])[["mean", "worst"]].min().add_suffix("_best").reset_index()
    keyed = table.merge(best, on=["source", "target"], how="left")
    table = table.copy()
    table["mean_ratio"] = (keyed["mean"] / keyed["mean_best"]).to_numpy()
    table["worst_ratio"] = (keyed["worst"] / keyed["worst_best"]).to_numpy()
    return table


def summarise(table):
    """Median over pairs per method (and dataset, when the table has a ``dataset`` column)."""
    keys = [k for k in ("dataset", "method") if k in table]
    columns = ["mean", "worst", "mean_ratio", "worst_ratio", "roughness", "volume_change", "conformal",
               "n_references", "seconds"]
    return table.groupby(keys, sort=False)[[c for c in columns if c in table]].median().reset_index()

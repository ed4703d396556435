"""The visible plausibility protocol: how close in-between frames come to real poses.

A motion sequence is split into a database (its even frames) and a held-out set (its odd frames).
Source/target pairs are even frames at short, medium and long distances along the sequence, so
both ends are in the database and every pair of a dataset shares one database (and one offline
stage). Each in-between frame is measured by its RMS distance (Eq. 1) to the nearest held-out pose
after rigid alignment, in units of the source's bounding-box diagonal; per pair the mean and the
worst frame are kept, and each method is compared with the best geometric baseline of the pair.
"""

import time
from dataclasses import dataclass
from functools import partial

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.evaluation.experiments import DUPLICATE_TOL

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


def shape_quality(frames, F):
    """Roughness (:func:`morphlib.evaluation.metrics.normalised_roughness`) and, beyond the end shapes, the
    worst symmetric volume change and mean conformal distortion of a morph's frames (K, n, 3)."""
    from morphlib.evaluation.metrics import DistortionMetrics, excess_beyond_ends, normalised_roughness

    D = DistortionMetrics(frames[0], F)
    volume = [D.volume_change_symmetric(X) for X in frames]
    conformal = [D.conformal_distortion_mean(X) for X in frames]
    return {"roughness": normalised_roughness(frames), "volume_change": excess_beyond_ends(volume),
            "conformal": excess_beyond_ends(conformal)}


def frame_realism(frames, heldout, scale):
    """Distances of the in-between frames of ``frames (K, n, 3)`` to the nearest of
    ``heldout (H, n, 3)`` (or its :class:`morphlib.evaluation.metrics.ShapePool`): ``(mean, worst)`` in
    units of ``scale``."""
    from morphlib.evaluation.metrics import nearest_distance

    d = nearest_distance(frames[1:-1], heldout, scale=scale)
    return float(d.mean()), float(d.max())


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

    from morphlib.evaluation.metrics import ShapePool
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


# ------------------------------------------------------------------------------ motion protocols
#: the protocols: ``dense`` (every 2nd frame in the database, in-between frames against the
#: held-out poses), ``sparse`` (every 4th), ``gap`` (the real motion between the ends and its
#: surroundings removed: the morph against the real frames and their timing) and ``cross`` (the
#: database is another recording of the character)
PROTOCOLS = ("dense", "sparse", "gap", "cross")

#: protocols whose pairs are measured against the real motion between their ends
MOTION_PROTOCOLS = ("gap", "cross")

#: gaps of the motion protocols' pairs, in sequence frames (captured sequences)
SEQUENCE_GAPS = tuple(range(8, 25, 2))

#: fewest database models a motion protocol's pair leaves (pairs that leave fewer are skipped)
MIN_MOTION_DATABASE = 6

#: gaps of the motion protocols' pairs on a database of short actions (the procedural one), in
#: database frames of one action
ACTION_GAPS = (4, 5, 6, 7, 8)


def protocol_sequences(database, spec, whole=False):
    """The ordered motions of a dataset's protocols: list of (L,) int64 index arrays.

    A captured sequence: ``spec["realism"]["sequence"]`` (default, and with ``whole``,
    ``spec["sequence"]``: the motion protocols use the whole recording, e.g. both cycles of the
    horse gallop); a database with ``action`` and ``frame`` arrays (the procedural one): one
    sequence per action."""
    from morphlib.evaluation.experiments import sequences

    own = {} if whole else (spec.get("realism") or {})
    first, last = own.get("sequence", spec.get("sequence", [None, None]))
    if first is not None:
        return [np.arange(int(first), int(last) + 1)]
    return sequences(database, spec)


def motion_pairs(seqs, gaps, count):
    """``count`` deterministic pairs ``(seq[i], seq[i + g])`` spread over the sequences, gaps and
    start positions, all distinct.

    Returns
    -------
    list of (int, int, int, int)
        ``(source, target, sequence, i)``: the pair's sequence (index into ``seqs``) and the
        source's position in it.
    """
    seqs = [np.asarray(s, dtype=np.int64) for s in seqs]
    options = []  # (sequence, gap) combinations that fit
    for s, seq in enumerate(seqs):
        options += [(s, g) for g in gaps if g < len(seq)]
    if not options:
        raise MorphlibError(f"no sequence is longer than the smallest gap ({min(gaps)} frames)")
    pairs, used = [], set()
    rounds = -(-count // len(options))
    for r in range(rounds + 2):
        for k, (s, g) in enumerate(options):
            starts = len(seqs[s]) - g
            # a golden-ratio walk over the starts: spread, different for every gap and round
            i = int(((k + r * len(options)) * 0.6180339887498949 % 1.0) * starts)
            for shift in range(starts):
                j = (i + shift) % starts
                key = (s, j, g)
                if key not in used:
                    used.add(key)
                    pairs.append((int(seqs[s][j]), int(seqs[s][j + g]), s, j))
                    break
            if len(pairs) == count:
                return pairs
    return pairs


def motion_protocol(database, spec, kind, count=21, gaps=None, other=None, dbar=None):
    """The ``gap`` or ``cross`` protocol of one dataset: JSON-ready dict.

    ``gap``: pairs ``(a, a + g)`` of one motion; the database holds every 2nd frame of the
    sequence outside ``[a - 2, a + g + 2]`` (a database of actions: every model but the action's
    ``a - 1 .. a + g + 1``), so the real motion between the ends is not in it. ``cross``: the
    database is another recording of the character: ``other`` (the vertices of another database
    of the same connectivity, already in this one's frame and scale) or, on a database of actions,
    every action but the pair's own. With ``dbar`` (Eq. 1 distances), a pair whose ends repeat
    one pose (a whole cycle of a cyclic motion) is skipped.

    Returns
    -------
    dict
        ``kind``, ``pairs`` (``[source, target, "g<gap>"]``), ``truth`` (per pair, the real frames
        from source to target in order), ``keep`` (per pair, the database models the path may use:
        indices into this database, or into ``other`` with ``external``), ``external`` (bool),
        ``sequences`` (the motions, for the captured frames).
    """
    if kind not in MOTION_PROTOCOLS:
        raise MorphlibError(f"unknown motion protocol {kind!r} (expected one of {', '.join(MOTION_PROTOCOLS)})")
    seqs = protocol_sequences(database, spec, whole=True)
    if not seqs:
        raise MorphlibError(f"{database.path}: the {kind} protocol needs a `sequence` or actions")
    actions = len(seqs) > 1 or "action" in database.extras
    gaps = tuple(gaps or (ACTION_GAPS if actions else SEQUENCE_GAPS))
    if kind == "cross" and not actions and other is None:
        raise MorphlibError(f"{database.path}: the cross protocol needs another recording of the character")
    N = database.n_models
    out = {"kind": kind, "pairs": [], "truth": [], "keep": [], "external": kind == "cross" and other is not None,
           "sequences": [s.tolist() for s in seqs]}
    for a, b, s, i in motion_pairs(seqs, gaps, 3 * count):
        if len(out["pairs"]) == count:
            break
        seq = seqs[s]
        if dbar is not None and dbar[a, b] <= DUPLICATE_TOL * dbar.max():
            continue
        g = int(np.flatnonzero(seq == b)[0]) - i
        if kind == "cross":
            keep = (np.arange(len(other)) if other is not None
                    else np.setdiff1d(np.arange(N), seq))
        elif actions:
            window = seq[max(i - 1, 0):i + g + 2]
            keep = np.setdiff1d(np.arange(N), window)
        else:
            keep = seq[(seq % 2 == 0) & ((seq < a - 2) | (seq > b + 2))]
        if len(keep) < MIN_MOTION_DATABASE:
            continue
        out["pairs"].append([int(a), int(b), f"g{g}"])
        out["truth"].append(seq[i:i + g + 1].tolist())
        out["keep"].append(np.asarray(keep, dtype=np.int64).tolist())
    return out


def sparse_protocol(database, spec, dbar, per_class=7, step=4):
    """The ``sparse`` protocol: :func:`protocol` with every ``step``-th sequence frame in the
    database (a database with its own held-out set: the models of frame ``0 mod step / 2`` of each
    action kept, the others added to the held-out poses)."""
    extras = database.extras
    if "heldout_vertices" in extras and len(extras["heldout_vertices"]):
        frame = np.asarray(extras["frame"])
        kept = np.flatnonzero(frame % (step // 2) == 0)
        sub = dbar[np.ix_(kept, kept)]
        pairs = [[int(kept[a]), int(kept[b]), c] for a, b, c in distance_pairs(sub, per_class)]
        removed = np.setdiff1d(np.arange(database.n_models), kept).tolist()
        return {"kind": "sparse", "variant": "sparse", "exclude": removed, "heldout": None,
                "heldout_extra": removed, "pairs": pairs}
    first, last = (spec.get("realism") or {}).get("sequence", spec.get("sequence", [None, None]))
    if first is None:
        raise MorphlibError(f"{database.path}: the sparse protocol needs a `sequence` or a held-out set")
    frames = np.arange(int(first), int(last) + 1)
    kept = frames[frames % step == 0]
    # the dense protocol's pairs on the kept frames: position p of the kept frames stands for
    # frame 2 p of a sequence with every 2nd frame kept
    pairs = [[int(kept[a // 2]), int(kept[b // 2]), c] for a, b, c in sequence_pairs(0, 2 * (len(kept) - 1), per_class)]
    return {"kind": "sparse", "variant": "sparse",
            "exclude": np.setdiff1d(np.arange(database.n_models), kept).tolist(),
            "heldout": np.setdiff1d(frames, kept).tolist(), "sequence": [int(first), int(last)], "pairs": pairs}


def captured_along(vertices, seq, a, b, n_frames):
    """:func:`captured_frames` of the motion ``seq`` (an ordered index array, e.g. one action of
    the procedural database) from model ``a`` to model ``b`` (both in ``seq``): (n_frames, n, 3)."""
    seq = np.asarray(seq, dtype=np.int64)
    i, j = int(np.flatnonzero(seq == a)[0]), int(np.flatnonzero(seq == b)[0])
    return captured_frames(np.asarray(vertices)[seq], (0, len(seq) - 1), i, j, n_frames)


def timed_distance(frames, captured, scale):
    """Mean Eq.-1 distance of the in-between frames to the captured motion at the same times,
    each aligned rigidly onto it (Kabsch), in units of ``scale``."""
    from morphlib.geometry.align import procrustes_batch

    X, Y = np.asarray(frames[1:-1], dtype=np.float64), np.asarray(captured[1:-1], dtype=np.float64)
    R, t = procrustes_batch(X, Y)
    moved = np.einsum("kni,kji->knj", X, R) + t[:, None, :]
    return float(np.sqrt(((moved - Y) ** 2).sum(-1).mean(-1)).mean() / scale)


def motion_measures(frames, truth, captured, scale):
    """The measures of the motion protocols for one morph.

    Parameters
    ----------
    frames : (K, n, 3) float64
        The morph, source first and target last.
    truth : (T, n, 3) float64
        The real frames from the source to the target.
    captured : (K, n, 3) float64
        The real motion at the morph's frame times (:func:`captured_frames`).
    scale : float

    Returns
    -------
    dict
        ``set``: the symmetric pose-set distance between the in-between frames and the real ones
        (``truth[1:-1]``; :func:`morphlib.evaluation.metrics.sequence_distance`, after rigid alignment); ``timed``:
        :func:`timed_distance`; ``roughness`` and ``captured_roughness``
        (:func:`morphlib.evaluation.metrics.normalised_roughness`).
    """
    from morphlib.evaluation.metrics import normalised_roughness, sequence_distance

    return {"set": sequence_distance(np.asarray(frames[1:-1]), np.asarray(truth[1:-1]), scale=scale),
            "timed": timed_distance(frames, captured, scale),
            "roughness": normalised_roughness(np.asarray(frames)),
            "captured_roughness": normalised_roughness(np.asarray(captured))}


def reversed_references(order):
    """Whether the sequence positions of a path's references run backwards: at least two
    references and a negative rank correlation with their order on the path."""
    order = np.asarray(order, dtype=np.float64)
    if len(order) < 2:
        return False
    ranks = np.argsort(np.argsort(order, kind="stable"), kind="stable").astype(np.float64)
    steps = np.arange(len(order), dtype=np.float64)
    return bool(np.corrcoef(ranks, steps)[0, 1] < 0) if np.ptp(ranks) > 0 else False


def other_recording(vertices, reference, other, other_reference=0):
    """Another recording ``other (M, n, 3)`` of the character brought into this database's frame
    and scale: the similarity (:func:`morphlib.geometry.align.similarity_transform`) taking its model
    ``other_reference`` onto ``reference (n, 3)``, then every model rigidly aligned onto
    ``reference``. Returns (M, n, 3) float64."""
    from morphlib.geometry.align import align_to, similarity_transform

    other = np.asarray(other, dtype=np.float64)
    M = similarity_transform(other[other_reference], np.asarray(reference, dtype=np.float64))
    moved = other @ M[:3, :3].T + M[:3, 3]
    return align_to(moved, reference)


class ProtocolRunner:
    """Every realism protocol of one dataset: the set-up of each, its methods on every pair, the
    measures.

    Parameters
    ----------
    name : str
    database : MeshDatabase
        Aligned (every model rigidly on one reference; the procedural held-out poses too).
    spec : dict
        The dataset's catalogue entry (``sequence``, ``realism``).
    other : (M, n, 3) float64, optional
        Another recording of the character in this database's frame (:func:`other_recording`):
        the ``cross`` protocol's database on a captured sequence.
    n_frames, per_class, count
        Frames of a morph; pairs per distance class (``dense``, ``sparse``); pairs of ``gap`` and
        ``cross``.
    cache : Path, optional
        Folder where the geometric baselines' frames of each pair are kept between runs.
    """

    def __init__(self, name, database, spec, other=None, n_frames=9, per_class=7, count=21, cache=None,
                 say=print, interpolation=None, path_options=None):
        from morphlib.offline.distance import distance_matrix

        self.name, self.database, self.spec, self.other = name, database, spec, other
        self.n_frames, self.per_class, self.count, self.cache, self.say = n_frames, per_class, count, cache, say
        self.interpolation, self.path_options = interpolation, path_options
        self.vertices, self.F = np.asarray(database.vertices, dtype=np.float64), database.faces
        self.dbar = distance_matrix(self.vertices)
        self._setups = {}

    @classmethod
    def from_catalogue(cls, dataset, config_path="config/config.yaml", **options):
        """The runner of a catalogue dataset (or ``procedural:NAME``), read and aligned here."""
        import yaml

        from morphlib.geometry.align import align_database, align_to
        from morphlib.io.database import MeshDatabase, load_database

        config = yaml.safe_load(open(config_path))
        root = __import__("pathlib").Path(config["dataset_root"])
        if dataset.startswith("procedural:"):
            spec, source = config["catalogue"].get("default", {}), dataset
        else:
            spec = config["catalogue"][dataset]
            source = f"procedural:{spec['procedural']}" if "procedural" in spec else root / spec["path"]
        database = load_database(source)
        aligned = align_database(database.vertices)[0]
        extras = dict(database.extras)
        if "heldout_vertices" in extras:
            extras["heldout_vertices"] = align_to(extras["heldout_vertices"], aligned[0])
        other = None
        cross = (spec.get("realism") or {}).get("cross")
        if cross:
            other_db = load_database(root / config["catalogue"][cross]["path"])
            other = other_recording(aligned, aligned[0], other_db.vertices)
        database = MeshDatabase(aligned, database.faces, database.names, extras, database.path)
        return cls(dataset, database, spec, other=other, **options)

    @classmethod
    def from_files(cls, name, aligned, spec, other=None, **options):
        """The runner of a workflow dataset: its aligned database file (``results/aligned``) and,
        for the cross protocol, the file of another recording (any placement)."""
        from morphlib.io.database import load_database

        database = load_database(aligned, validate=False)
        if other is not None:
            other = other_recording(database.vertices, database.vertices[0],
                                    load_database(other, validate=False).vertices)
        return cls(name, database, spec, other=other, **options)

    # ------------------------------------------------------------------ set-ups
    def applies(self, kind):
        try:
            self.setup(kind)
        except MorphlibError:
            return False
        return True

    def setup(self, kind):
        """The JSON-ready set-up of protocol ``kind`` (:data:`PROTOCOLS`)."""
        if kind not in self._setups:
            if kind == "dense":
                setup = protocol(self.database, self.spec, self.dbar, self.per_class)
            elif kind == "sparse":
                setup = sparse_protocol(self.database, self.spec, self.dbar, self.per_class)
            elif kind in MOTION_PROTOCOLS:
                setup = motion_protocol(self.database, self.spec, kind, self.count, other=self.other, dbar=self.dbar)
            else:
                raise MorphlibError(f"unknown protocol {kind!r} (expected one of {', '.join(PROTOCOLS)})")
            self._setups[kind] = setup
        return self._setups[kind]

    def heldout(self, setup):
        """The held-out poses of a ``dense`` or ``sparse`` set-up: (H, n, 3) float64."""
        extra = self.vertices[setup.get("heldout_extra", [])]
        if setup["heldout"] is None:
            own = np.asarray(self.database.extras["heldout_vertices"], dtype=np.float64)
            return np.concatenate([own, extra]) if len(extra) else own
        return self.vertices[setup["heldout"]]

    # ------------------------------------------------------------------ methods
    def baseline_frames(self, names, a, b):
        """The geometric baselines' frames of pair ``(a, b)``: dict name -> ((K, n, 3), seconds),
        from the cache when it holds them."""
        from morphlib.evaluation.baselines.run import baselines

        path = None if self.cache is None else self.cache / f"{self.name}_{a}_{b}_{self.n_frames}.npz"
        stored = {}
        if path is not None and path.is_file():
            with np.load(path) as data:
                stored = {k[:-7]: (data[k], float(data[k[:-7] + ".seconds"])) for k in data.files
                          if k.endswith(".frames")}
        missing = [m for m in names if m not in stored]
        if missing:
            computed = baselines(missing, self.vertices[a], self.vertices[b], self.F, self.n_frames)
            stored.update({m: (r.frames, r.timings["total_s"]) for m, r in computed.items()})
            if path is not None:
                from morphlib.io.results import save_npz

                path.parent.mkdir(parents=True, exist_ok=True)
                arrays = {}
                for m, (frames, seconds) in stored.items():
                    arrays[m + ".frames"], arrays[m + ".seconds"] = frames, np.float64(seconds)
                save_npz(path, **arrays)
        return {m: stored[m] for m in names}

    def variant_frames(self, variant, space_db, positions, a, b, source_position=np.nan):
        """Frames of path ``variant`` between models ``a`` and ``b`` through ``space_db``, and the
        sequence positions (``positions``: database model -> position, NaN where none) of its
        intermediate references; on a cyclic motion (``spec["realism"]["cycle"]``) their phases
        counted forward from ``source_position``."""
        from morphlib.online.morph import guided_morph

        result = guided_morph(space_db, self.vertices[a], self.vertices[b], self.F, self.n_frames,
                              variant, self.path_options, self.interpolation)
        members = [int(np.asarray(m)[np.argmax(w)]) for m, w in zip(result.path.members, result.path.weights)]
        order = [positions[m] for m in members if m < len(positions) and np.isfinite(positions[m])]
        cycle = (self.spec.get("realism") or {}).get("cycle")
        if cycle and order and np.isfinite(source_position):
            order = [float((p - source_position) % cycle) for p in order]
        return result.frames, len(members), order

    def run(self, kind, variants, baselines=GEOMETRIC):
        """Every method on every pair of protocol ``kind``: one row per pair and method
        (``dataset, protocol, source, target, distance_class, method``, the measures,
        ``n_references``, ``reversed``, ``seconds``), without the ratios (:func:`add_protocol_ratios`)."""
        import pandas as pd

        from morphlib.evaluation.metrics import ShapePool, normalised_roughness
        from morphlib.geometry.mesh import bounding_box_diagonal
        from morphlib.offline.prepare import variant_spaces

        setup = self.setup(kind)
        motion = kind in MOTION_PROTOCOLS
        seq_position = np.full(self.database.n_models, np.nan)
        for seq in protocol_sequences(self.database, self.spec, whole=motion):
            seq_position[seq] = np.arange(len(seq))
        pool = None if motion else ShapePool(self.heldout(setup))
        shared = None
        if not motion:
            keep = np.setdiff1d(np.arange(self.database.n_models), setup["exclude"])
            shared = {v: (variant_spaces(self.vertices[keep], self.F, v, show_progress=False), keep)
                      for v in variants}
        rows = []
        for p, (a, b, cls) in enumerate(setup["pairs"]):
            scale = bounding_box_diagonal(self.vertices[a])
            if motion:
                truth = self.vertices[setup["truth"][p]]
                seq = next(s for s in setup["sequences"] if a in s and b in s)
                captured = captured_along(self.vertices, seq, a, b, self.n_frames)
                source = self.other if setup["external"] else self.vertices
                keep = np.asarray(setup["keep"][p], dtype=np.int64)
            out = {m: (f, 0, [], s) for m, (f, s) in self.baseline_frames(list(baselines), a, b).items()}
            for v in variants:
                start = time.perf_counter()
                if motion:
                    space_db = variant_spaces(source[keep], self.F, v, show_progress=False)
                    positions = (np.full(len(keep), np.nan) if setup["external"] else seq_position[keep])
                else:
                    space_db, kept = shared[v]
                    positions = seq_position[kept]
                frames, n_refs, order = self.variant_frames(v, space_db, positions, a, b, seq_position[a])
                out[v] = (frames, n_refs, order, time.perf_counter() - start)
            for m, (frames, n_refs, order, seconds) in out.items():
                row = {"dataset": self.name, "protocol": kind, "source": int(a), "target": int(b),
                       "distance_class": cls, "method": m, "n_references": int(n_refs),
                       "reversed": reversed_references(order), "seconds": float(seconds)}
                if motion:
                    row.update(motion_measures(frames, truth, captured, scale))
                else:
                    mean, worst = frame_realism(frames, pool, scale)
                    row.update(mean=mean, worst=worst, roughness=normalised_roughness(frames))
                rows.append(row)
            key = "set" if motion else "mean"
            self.say(f"{self.name} {kind} {a}->{b}: " + ", ".join(f"{r['method']} {r[key]:.4f}"
                                                                for r in rows[-len(out):]))
        return pd.DataFrame(rows)


#: the measures of each protocol that are divided by the best geometric method's
PROTOCOL_MEASURES = {"dense": ("mean", "worst"), "sparse": ("mean", "worst"), "gap": ("set", "timed"),
                     "cross": ("set", "timed")}


def add_protocol_ratios(table):
    """``<measure>_ratio`` of every protocol measure (:data:`PROTOCOL_MEASURES`): each row over the
    best geometric method of its pair and protocol; ``rough_ratio``: roughness over the captured
    motion's at the same times (motion protocols)."""
    import pandas as pd

    parts = []
    for kind, part in table.groupby("protocol", sort=False):
        part = part.copy()
        measures = PROTOCOL_MEASURES[kind]
        geometric = part[part["method"].isin(GEOMETRIC)]
        keys = [k for k in ("dataset", "source", "target") if k in part]
        best = geometric.groupby(keys)[list(measures)].min().add_suffix("_best").reset_index()
        keyed = part.merge(best, on=keys, how="left")
        for measure in measures:
            part[f"{measure}_ratio"] = (keyed[measure] / keyed[f"{measure}_best"]).to_numpy()
        if "captured_roughness" in part:
            part["rough_ratio"] = part["roughness"] / part["captured_roughness"]
        parts.append(part)
    return pd.concat(parts, ignore_index=True)


def summarise_protocols(table):
    """Per dataset, protocol and method: medians of the ratios, the worst pair, the reversals."""
    table = table if any(c.endswith("_ratio") for c in table) else add_protocol_ratios(table)
    rows = []
    for (dataset, kind, method), part in table.groupby(["dataset", "protocol", "method"], sort=False):
        a, b = PROTOCOL_MEASURES[kind]
        row = {"dataset": dataset, "protocol": kind, "method": method, "pairs": len(part),
               f"median_{a}": part[f"{a}_ratio"].median(), f"median_{b}": part[f"{b}_ratio"].median(),
               f"max_{a}": part[f"{a}_ratio"].max(), "reversed": int(part["reversed"].sum()),
               "refs": part["n_references"].median()}
        if "rough_ratio" in part and part["rough_ratio"].notna().any():
            row["rough"] = part["rough_ratio"].median()
        rows.append(row)
    import pandas as pd

    return pd.DataFrame(rows)


#: targets of the default path variant on each protocol: (measure, median at most, worst pair at
#: most) of the ratios to the best geometric method
PROTOCOL_TARGETS = {"dense": (("mean", 0.45, None), ("worst", 0.60, None)),
                    "sparse": (("mean", 0.65, None), ("worst", 0.75, None)),
                    "gap": (("set", 1.0, 1.25),), "cross": (("set", 1.0, 1.15),)}

#: roughness of the default variant at most this many times the captured motion's (motion protocols)
ROUGHNESS_TARGET = 1.2


def protocols_markdown(summary, default_variant):
    """The report page of :func:`summarise_protocols`'s table: one grid of every method x every
    protocol per dataset, then the default variant's targets."""
    import pandas as pd

    from morphlib.output.markdown import to_markdown

    def cell(row):
        a, b = PROTOCOL_MEASURES[row["protocol"]]
        text = f"{row[f'median_{a}']:.3f} / {row[f'median_{b}']:.3f} (max {row[f'max_{a}']:.2f})"
        return text + (f", {int(row['reversed'])} reversed" if row.get("reversed", 0) else "")

    cells = summary.assign(cell=[cell(r) for _, r in summary.iterrows()])
    lines = ["# Realism: every path variant on every protocol", "",
             "Median over pairs of the ratio to the best geometric method of the pair "
             f"({', '.join(GEOMETRIC)}); below 1 is better. `dense`, `sparse`: distance of the in-between "
             "frames to the nearest held-out real pose, mean frame / worst frame. `gap`, `cross`: the "
             "symmetric pose-set distance to the real frames between the ends / the time-matched distance "
             "to the captured motion. `max`: the worst pair's ratio (first measure). `reversed`: pairs whose "
             "references run backwards along the sequence.", ""]
    for dataset, part in cells.groupby("dataset", sort=False):
        grid = part.pivot(index="method", columns="protocol", values="cell")
        grid = grid.reindex(index=list(dict.fromkeys(part["method"])),
                            columns=[p for p in PROTOCOLS if p in set(part["protocol"])]).reset_index()
        lines += [f"## {dataset}", "", to_markdown(grid)]
    checks = []
    for _, row in summary[summary["method"] == default_variant].iterrows():
        for measure, median, worst in PROTOCOL_TARGETS[row["protocol"]]:
            value = row.get(f"median_{measure}")
            checks.append({"dataset": row["dataset"], "protocol": row["protocol"], "measure": f"median {measure}",
                           "target": f"<= {median}", "measured": value,
                           "verdict": "met" if value <= median else "**missed**"})
            if worst is not None:
                value = row.get(f"max_{measure}")
                checks.append({"dataset": row["dataset"], "protocol": row["protocol"], "measure": f"max {measure}",
                               "target": f"<= {worst}", "measured": value,
                               "verdict": "met" if value <= worst else "**missed**"})
        if row["protocol"] in MOTION_PROTOCOLS and np.isfinite(row.get("rough", np.nan)):
            checks.append({"dataset": row["dataset"], "protocol": row["protocol"], "measure": "roughness / captured",
                           "target": f"<= {ROUGHNESS_TARGET}", "measured": row["rough"],
                           "verdict": "met" if row["rough"] <= ROUGHNESS_TARGET else "**missed**"})
        if row["protocol"] in MOTION_PROTOCOLS:
            checks.append({"dataset": row["dataset"], "protocol": row["protocol"], "measure": "reversed pairs",
                           "target": "0", "measured": row["reversed"],
                           "verdict": "met" if row["reversed"] == 0 else "**missed**"})
    if checks:
        lines += [f"## Targets of the default variant (`{default_variant}`)", "", to_markdown(pd.DataFrame(checks))]
    return "\n".join(lines) + "\n"

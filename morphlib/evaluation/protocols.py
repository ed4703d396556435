"""The motion-aware realism protocols (sparse, gap, cross) and the runner of every protocol of a dataset."""

import time

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.evaluation.experiments import DUPLICATE_TOL
from morphlib.evaluation.realism import GEOMETRIC, captured_frames, distance_pairs, protocol, sequence_pairs
from morphlib.evaluation.realism_measures import frame_realism, motion_measures, reversed_references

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
    """The ``sparse`` protocol: :func:`morphlib.evaluation.realism.protocol` with every ``step``-th
    sequence frame in the database (a database with its own held-out set: the models of frame
    ``0 mod step / 2`` of each action kept, the others added to the held-out poses)."""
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
        ``n_references``, ``reversed``, ``seconds``), without the ratios
        (:func:`morphlib.evaluation.protocol_summary.add_protocol_ratios`)."""
        import pandas as pd

        from morphlib.evaluation.plausibility import ShapePool
        from morphlib.evaluation.trajectories import normalised_roughness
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

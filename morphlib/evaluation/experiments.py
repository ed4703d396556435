"""Experiments: which source and target to morph, on which database variant, judged how.

Three protocols:

- ``showcase``: a named source/target pair on the whole database (``variant="full"``).
- ``plausibility``: every in-between frame is compared with real plausible poses that are *not* in
  the database. With a held-out set (the procedural database has one) the whole database is used;
  for a motion sequence every other frame is kept (``variant="plausibility"``) and the others are
  held out. Source/target pairs are far apart: greedy farthest pairs (Eq. 1), no model used twice.
- ``fidelity``: source frame ``a`` and target ``b = a + gap`` of one sequence, every frame strictly
  between them removed from the database (``variant="fidelity-k"``); the morph is compared with
  the real in-between frames.

Near-duplicates (models within ``DUPLICATE_TOL`` times the largest Eq. 1 distance) are handled
so that no real pose is both in the database and used as ground truth: a cyclic sequence such as
the horse gallop, whose frames 25-48 repeat frames 1-24, would otherwise keep an exact copy of
every "removed" fidelity frame in the database. Fidelity removes the copies of its in-between
frames too; plausibility does not count a removed frame that repeats a kept one as held out.

Experiment names are static (``plausibility-1``, ``fidelity-2``, ...) so that a workflow can name
its outputs before the data exists; the indices are resolved here from the database itself.
"""

from dataclasses import asdict, dataclass, field

import numpy as np

from morphlib.errors import DatabaseError, MorphlibError, located


@dataclass
class Experiment:
    """One morph to run.

    Attributes
    ----------
    name : str
    protocol : {"showcase", "plausibility", "fidelity"}
    source, target : int
        Indices into the full database.
    variant : str
        Database variant the morph is guided by (``full`` or the protocol's own).
    exclude : list of int
        Indices of the full database left out of the variant.
    heldout : list of int
        Indices of the full database used as held-out plausible poses (sequence plausibility).
    truth : list of int
        Real in-between frames, in order (fidelity).
    description : str
    """

    name: str
    protocol: str
    source: int
    target: int
    variant: str = "full"
    exclude: list = field(default_factory=list)
    heldout: list = field(default_factory=list)
    truth: list = field(default_factory=list)
    description: str = ""

    def to_dict(self):
        return asdict(self)


def sequences(database, spec):
    """Ordered motion sequences of a database: list of (L,) int64 index arrays.

    ``spec["sequence"] = [first, last]`` marks models ``first..last`` as one ordered sequence; a
    database with ``action`` and ``frame`` arrays (the procedural one) has one sequence per action.
    """
    if "sequence" in spec:
        first, last = spec["sequence"]
        if not 0 <= first < last < database.n_models:
            raise DatabaseError(located(database.path, f"sequence [{first}, {last}] outside 0..{database.n_models - 1}"))
        return [np.arange(first, last + 1)]
    if "action" in database.extras and "frame" in database.extras:
        action, frame = np.asarray(database.extras["action"]).astype(str), np.asarray(database.extras["frame"])
        out = []
        for name in dict.fromkeys(action.tolist()):
            members = np.flatnonzero(action == name)
            out.append(members[np.argsort(frame[members], kind="stable")])
        return out
    return []


#: models closer than this fraction of the largest Eq. 1 distance count as the same pose
DUPLICATE_TOL = 1e-3


def near_duplicates(dbar, frames, candidates, keep=(), tol=DUPLICATE_TOL):
    """Models of ``candidates`` (not in ``frames`` or ``keep``) that repeat a pose of ``frames``.

    Returns a sorted list of indices ``c`` with ``dbar[c, f] <= tol * dbar.max()`` for some ``f``.
    """
    frames = np.asarray(sorted(frames), dtype=np.int64)
    drop = np.concatenate([frames, np.asarray(list(keep), dtype=np.int64)])
    candidates = np.setdiff1d(np.asarray(candidates, dtype=np.int64), drop)
    if not len(frames) or not len(candidates):
        return []
    close = dbar[np.ix_(candidates, frames)].min(1) <= tol * dbar.max()
    return sorted(int(c) for c in candidates[close])


def farthest_pairs(dbar, candidates, count):
    """Greedy farthest pairs among ``candidates`` (each model used at most once)."""
    candidates = np.asarray(candidates)
    sub = dbar[np.ix_(candidates, candidates)]
    iu = np.triu_indices(len(candidates), k=1)
    order = np.argsort(-sub[iu], kind="stable")
    used, pairs = set(), []
    for o in order:
        i, j = int(candidates[iu[0][o]]), int(candidates[iu[1][o]])
        if i in used or j in used:
            continue
        pairs.append((i, j))
        used.update((i, j))
        if len(pairs) == count:
            break
    return pairs


def plausibility_experiments(database, spec, dbar, count, keep_every=2):
    """``count`` plausibility experiments (see module docstring)."""
    has_heldout = "heldout_vertices" in database.extras and len(database.extras["heldout_vertices"])
    if has_heldout:
        pairs = farthest_pairs(dbar, np.arange(database.n_models), count)
        return [Experiment(f"plausibility-{k + 1}", "plausibility", i, j,
                           description="far-apart pair; held-out set of the database as plausible poses")
                for k, (i, j) in enumerate(pairs)]
    seqs = sequences(database, spec)
    if not seqs:
        raise MorphlibError(located(database.path, "plausibility needs a held-out set or a `sequence` in the config"))
    kept, heldout = [], []
    for seq in seqs:
        kept += seq[::keep_every].tolist()
        heldout += [i for i in seq.tolist() if i not in set(seq[::keep_every].tolist())]
    removed = sorted(heldout)
    # a removed frame that repeats a kept pose is in the database after all: not held out
    heldout = [i for i in removed if i not in set(near_duplicates(dbar, kept, removed))]
    if not heldout:
        raise MorphlibError(located(database.path, "plausibility: every held-out frame repeats a pose kept in the "
                                                   "database"))
    pairs = farthest_pairs(dbar, kept, count)
    return [Experiment(f"plausibility-{k + 1}", "plausibility", i, j, variant="plausibility",
                       exclude=removed, heldout=heldout,
                       description=f"far-apart pair; every {keep_every}nd sequence frame kept, the others held out")
            for k, (i, j) in enumerate(pairs)]


def fidelity_experiments(database, spec, count, gap, dbar=None):
    """``count`` fidelity experiments: pairs ``(a, a + gap)`` spread over the sequences.

    With ``dbar``, near-duplicates of the in-between frames are removed from the database too.
    """
    windows = []
    for seq in sequences(database, spec):
        starts = np.arange(0, len(seq) - gap)
        if len(starts):
            windows.append((seq, starts))
    if not windows:
        raise MorphlibError(located(database.path, f"fidelity needs a sequence longer than gap={gap}"))
    experiments = []
    for k in range(count):
        seq, starts = windows[k % len(windows)]
        round_ = k // len(windows)
        per_seq = -(-count // len(windows))
        a = int(starts[min(len(starts) - 1, (2 * round_ + 1) * len(starts) // (2 * per_seq))])
        source, target = int(seq[a]), int(seq[a + gap])
        between = seq[a + 1:a + gap].tolist()
        copies = [] if dbar is None else near_duplicates(dbar, between, np.arange(database.n_models),
                                                         keep=(source, target))
        experiments.append(Experiment(f"fidelity-{k + 1}", "fidelity", source, target, variant=f"fidelity-{k + 1}",
                                      exclude=sorted(between + copies), truth=between,
                                      description=f"frames {source}..{target} of one sequence, the {gap - 1} "
                                                  "between them removed from the database"
                                                  + (f" (and {len(copies)} copies of them)" if copies else "")))
    return experiments


def showcase_experiments(database, spec):
    """Experiments named in the config; an entry without source/target is looked up by name in
    the experiments stored with the database (procedural)."""
    stored = {e["name"]: e for e in database.experiments()}
    out = []
    for entry in spec.get("experiments", []):
        name = entry["name"]
        if "source" not in entry:
            if name not in stored:
                raise DatabaseError(located(database.path, f"experiment {name!r} is not stored with the database "
                                                           f"(has: {', '.join(stored) or 'none'})"))
            entry = {**stored[name], **entry}
        out.append(Experiment(name, "showcase", database.index(entry["source"]), database.index(entry["target"]),
                              description=entry.get("description", "")))
    return out


def resolve_experiments(database, spec, evaluation, dbar=None):
    """Every experiment of one dataset.

    Parameters
    ----------
    database : MeshDatabase
        The aligned full database.
    spec : dict
        The dataset's catalogue entry (``experiments``, ``sequence``, ``protocols``).
    evaluation : dict
        ``{"plausibility": {"pairs": P, "keep_every": 2}, "fidelity": {"pairs": Q, "gap": G}}``.
    dbar : (N, N) float64, optional
        Eq. 1 distances of the database (computed when omitted).

    Returns
    -------
    dict of str -> Experiment
    """
    if dbar is None:
        from morphlib.offline.distance import distance_matrix

        dbar = distance_matrix(database.vertices)
    experiments = showcase_experiments(database, spec)
    protocols = spec.get("protocols", [])
    if "plausibility" in protocols:
        p = evaluation["plausibility"]
        experiments += plausibility_experiments(database, spec, dbar, p["pairs"], p.get("keep_every", 2))
    if "fidelity" in protocols:
        f = evaluation["fidelity"]
        experiments += fidelity_experiments(database, spec, f["pairs"], f["gap"], dbar=dbar)
    return {e.name: e for e in experiments}


def experiment_names(spec, evaluation):
    """Names of a dataset's experiments without reading the data (for the workflow)."""
    names = [e["name"] for e in spec.get("experiments", [])]
    protocols = spec.get("protocols", [])
    if "plausibility" in protocols:
        names += [f"plausibility-{k + 1}" for k in range(evaluation["plausibility"]["pairs"])]
    if "fidelity" in protocols:
        names += [f"fidelity-{k + 1}" for k in range(evaluation["fidelity"]["pairs"])]
    return names


def variant_names(spec, evaluation):
    """Database variants a dataset's experiments need (``full`` always first)."""
    variants = ["full"]
    protocols = spec.get("protocols", [])
    if "plausibility" in protocols and spec.get("sequence") is not None:
        variants.append("plausibility")
    if "fidelity" in protocols:
        variants += [f"fidelity-{k + 1}" for k in range(evaluation["fidelity"]["pairs"])]
    return variants


def variant_exclusion(experiments, variant):
    """Indices excluded from the database for ``variant`` (all its experiments agree)."""
    if variant == "full":
        return []
    for experiment in experiments.values():
        if experiment.variant == variant:
            return list(experiment.exclude)
    raise MorphlibError(f"no experiment uses database variant {variant!r}")

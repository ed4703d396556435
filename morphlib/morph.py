"""End-to-end morphing: offline shape spaces (Sec. 3.2), path (Sec. 3.3), interpolation (Sec. 3.4).

>>> spaces = build_shape_spaces(aligned_vertices, F)            # offline, once per database
>>> morpher = DataDrivenMorpher(spaces, F)                        # precomputes the Gram matrix
>>> result = morpher.morph(source, target, n_frames=22)           # online, per source/target

:func:`morph` does all of it in one call on a :class:`~morphlib.database.MeshDatabase`, and also
runs the baselines (``method="arap" | "poisson" | "linear"``) behind the same interface.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from morphlib.errors import MorphlibError

METHODS = ("datadriven", "arap", "poisson", "linear")


@dataclass
class ShapeSpaceDatabase:
    """The offline stage: upsampled database and its local shape spaces.

    Attributes
    ----------
    vertices : (M, n, 3) float64
        Original models first, then the interpolated ones.
    provenance : (M, 2) int64
        ``(i, -1)`` for original model ``i`` of the (variant) database, ``(i, j)`` for a model
        interpolated half-way between originals ``i`` and ``j``.
    labels : (M,) int64
        Local shape space of every model.
    exemplars : (m,) int64
        Affinity Propagation exemplar of each local space.
    upsample_labels : (N,) int64 or None
        Clusters used for upsampling (None when the database was large enough).
    upsample_s, cluster_s : float
        Wall-clock seconds of the two offline steps.
    """

    vertices: np.ndarray = field(repr=False)
    provenance: np.ndarray = field(repr=False)
    labels: np.ndarray
    exemplars: np.ndarray
    upsample_labels: object = None
    upsample_s: float = 0.0
    cluster_s: float = 0.0

    @property
    def n_original(self):
        return int(np.count_nonzero(self.provenance[:, 1] < 0))

    @property
    def n_models(self):
        return len(self.vertices)


def upsample(vertices, F, max_size=200, preference=None, seed=0, interpolation=None, show_progress=True):
    """Sec. 3.2 step 1: :func:`morphlib.upsample.upsample_database` with ARAP pair interpolation.

    Returns
    -------
    morphlib.upsample.UpsampleResult
    """
    from morphlib.interpolate import arap_interpolate_pair
    from morphlib.upsample import upsample_database

    return upsample_database(vertices, F, max_size=max_size, interpolate=arap_interpolate_pair,
                             preference=preference, random_state=seed, show_progress=show_progress,
                             **(interpolation or {}))


def build_shape_spaces(vertices, F, max_size=200, preference=None, seed=0, interpolation=None,
                       upsampled=None, show_progress=True):
    """The whole offline stage (Sec. 3.2): upsampling, then local shape spaces.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        Rigidly aligned database.
    F : (m, 3) int64
    max_size : int
        Databases with fewer models are upsampled (paper: 200).
    preference : float, optional
        Affinity Propagation preference (default: median similarity, as scikit-learn).
    seed : int
    interpolation : dict, optional
        Options of the ARAP pair interpolation used for upsampling.
    upsampled : morphlib.upsample.UpsampleResult, optional
        Reuse an upsampling computed before.

    Returns
    -------
    ShapeSpaceDatabase
    """
    from morphlib.shape_space import cluster_shapes

    start = time.perf_counter()
    if upsampled is None:
        upsampled = upsample(vertices, F, max_size, preference, seed, interpolation, show_progress)
    upsample_s = time.perf_counter() - start
    start = time.perf_counter()
    spaces = cluster_shapes(upsampled.vertices, preference=preference, random_state=seed)
    return ShapeSpaceDatabase(upsampled.vertices, upsampled.provenance, spaces.labels, spaces.exemplars,
                              upsampled.labels, upsample_s, time.perf_counter() - start)


@dataclass
class MorphResult:
    """Frames of a morph and what produced them.

    Attributes
    ----------
    frames : (K, n, 3) float64
        ``frames[0]`` is the source, ``frames[-1]`` the target.
    times : (K,) float64
    method : str
    references : (R, n, 3) float64 or None
        Reference models (source first, target last) of the data-driven method.
    reference_times : (R,) float64 or None
    path : morphlib.path.PathResult or None
    displacement : list of list of float
        Per frame, the average vertex displacement (Eq. 1 form) after each iteration (Figure 5).
    timings : dict
        ``path_s``, ``factor_s``, ``iteration_s`` (mean seconds per iteration), ``total_s``.
    """

    frames: np.ndarray = field(repr=False)
    times: np.ndarray
    method: str
    references: object = field(default=None, repr=False)
    reference_times: object = None
    path: object = field(default=None, repr=False)
    displacement: list = field(default_factory=list, repr=False)
    timings: dict = field(default_factory=dict)

    def summary(self, space_db=None, names=None):
        """JSON-ready description: references chosen, path length per iteration, timings."""
        out = {"method": self.method, "frames": int(len(self.frames)), "timings": self.timings}
        if self.path is not None:
            refs = []
            for k, (cluster, members, weights) in enumerate(zip(self.path.clusters, self.path.members,
                                                                self.path.weights)):
                order = np.argsort(-np.asarray(weights))
                entry = {
                    "index": k + 1,
                    "cluster": int(cluster),
                    "time": float(self.reference_times[k + 1]),
                    "members": [int(members[i]) for i in order if weights[i] > 1e-9],
                    "weights": [float(weights[i]) for i in order if weights[i] > 1e-9],
                }
                if space_db is not None:
                    entry["provenance"] = [space_db.provenance[m].tolist() for m in entry["members"]]
                refs.append(entry)
            out.update({
                "references": refs,
                "n_references": len(refs),
                "reference_times": [float(t) for t in self.reference_times],
                "path_length_per_iteration": [float(x) for x in self.path.lengths],
                "path_iterations": int(self.path.iterations),
                "path_solver": self.path.solver,
                "local_spaces": bool(self.path.local_spaces),
            })
        if self.displacement:
            out["displacement_per_iteration"] = {
                "mean": np.mean(self.displacement, axis=0).tolist(),
                "max": np.max(self.displacement, axis=0).tolist(),
            }
        return out


class DataDrivenMorpher:
    """Online stage for one shape-space database: path optimisation then guided interpolation.

    Parameters
    ----------
    space_db : ShapeSpaceDatabase
    F : (m, 3) int64
    path_options : dict, optional
        ``solver`` ("fast" or "cvxpy"), ``local_spaces``, ``max_iterations``, ``tol``.
    interpolation : dict, optional
        Options of :class:`morphlib.interpolate.ReferenceGuidedInterpolator` (``eps``, ``gamma``,
        ``iterations``, ``time_spacing``, ...).
    """

    def __init__(self, space_db, F, path_options=None, interpolation=None):
        from morphlib.path import ReferencePathFinder

        self.space_db = space_db
        self.F = np.asarray(F, dtype=np.int64)
        self.path_options = dict(path_options or {})
        self.interpolation = dict(interpolation or {})
        start = time.perf_counter()
        self.finder = ReferencePathFinder(space_db.vertices, space_db.labels)
        self.precompute_s = time.perf_counter() - start

    def find_path(self, source, target):
        """Reference models between ``source`` and ``target`` (Sec. 3.3): a PathResult."""
        return self.finder.find(source, target, **self.path_options)

    def morph(self, source, target, n_frames=22, path=None, show_progress=False):
        """Morph ``source`` into ``target``; both (n, 3) in the database's aligned coordinates."""
        from morphlib.interpolate import ReferenceGuidedInterpolator
        from morphlib.progress import progress

        start = time.perf_counter()
        if path is None:
            path = self.find_path(source, target)
        path_s = time.perf_counter() - start
        tic = time.perf_counter()
        interpolator = ReferenceGuidedInterpolator(path.references, self.F, **self.interpolation)
        times = np.linspace(0.0, 1.0, int(n_frames))
        steps = progress(times, desc="interpolating frames") if show_progress else times
        frames = np.stack([interpolator.frame(t) for t in steps])
        interpolation_s = time.perf_counter() - tic
        return MorphResult(
            frames=frames,
            times=times,
            method="datadriven",
            references=path.references,
            reference_times=np.asarray(interpolator.times, dtype=np.float64),
            path=path,
            displacement=[list(record.displacement) for record in interpolator.history],
            timings={
                "path_s": float(path_s),
                "factor_s": float(interpolator.factor_s),
                "iteration_s": interpolator.mean_iteration_s,
                "interpolation_s": interpolation_s,
                "total_s": float(time.perf_counter() - start),
            },
        )


def baseline_morph(method, source, target, F, n_frames=22, **options):
    """Morph with a geometric baseline ("arap", "poisson", "linear"): a MorphResult."""
    from morphlib.baselines import make_interpolator

    start = time.perf_counter()
    interpolator = make_interpolator(method, source, target, F, **options)
    setup_s = time.perf_counter() - start
    times = np.linspace(0.0, 1.0, int(n_frames))
    frames = interpolator.frames(times)
    total = time.perf_counter() - start
    return MorphResult(frames=frames, times=times, method=method,
                       timings={"setup_s": setup_s, "total_s": total})


def morph(database, source, target, n_frames=22, method="datadriven", exclude=None, max_size=200,
          preference=None, seed=0, path_options=None, interpolation=None, reference=0, show_progress=True):
    """One call: morph model ``source`` of ``database`` into model ``target``.

    Parameters
    ----------
    database : MeshDatabase
    source, target : int or str
        Model indices or names.
    n_frames : int
        Frames in all; the first equals the source, the last the target.
    method : {"datadriven", "arap", "poisson", "linear"}
    exclude : sequence of int, optional
        Models removed from the database before the offline stage (never the source or target).
    max_size, preference, seed, path_options, interpolation
        See :func:`build_shape_spaces` and :class:`DataDrivenMorpher`.
    reference : int
        Model the database is rigidly aligned to.

    Returns
    -------
    result : MorphResult
        Frames in the source's original position and orientation.
    space_db : ShapeSpaceDatabase or None
    """
    from morphlib.align import align_database, procrustes

    if method not in METHODS:
        raise MorphlibError(f"unknown method {method!r} (expected one of {', '.join(METHODS)})")
    if n_frames < 2:
        raise MorphlibError(f"need at least 2 frames, got {n_frames}")
    i, j = database.index(source), database.index(target)
    aligned, _, _ = align_database(database.vertices, reference=reference)
    # Frames come back in the source's own coordinates: undo the source's alignment at the end.
    R, t = procrustes(aligned[i], database.vertices[i])
    space_db = None
    if method == "datadriven":
        keep = np.ones(database.n_models, dtype=bool)
        if exclude is not None and len(exclude):
            exclude = np.asarray([database.index(int(e)) for e in exclude], dtype=np.int64)
            if i in exclude or j in exclude:
                raise MorphlibError("--exclude removes the source or the target from the database")
            keep[exclude] = False
        space_db = build_shape_spaces(aligned[keep], database.faces, max_size=max_size, preference=preference,
                                      seed=seed, interpolation=interpolation, show_progress=show_progress)
        morpher = DataDrivenMorpher(space_db, database.faces, path_options, interpolation)
        result = morpher.morph(aligned[i], aligned[j], n_frames, show_progress=show_progress)
        result.references = result.references @ R.T + t
    else:
        result = baseline_morph(method, aligned[i], aligned[j], database.faces, n_frames)
    result.frames = result.frames @ R.T + t
    return result, space_db

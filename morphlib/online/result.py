"""What a morph returns (:class:`MorphResult`) and which methods make one (:data:`METHODS`).
"""

from dataclasses import dataclass, field

import numpy as np

from morphlib.errors import MorphlibError


METHODS = ("datadriven", "arap", "poisson", "linear", "spacetime", "morphomatics-dcm", "morphomatics-fcm")


#: peer-library methods of METHODS, available with the optional extra ``[peers]``
PEER_METHODS = ("morphomatics-dcm", "morphomatics-fcm")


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
    path : morphlib.online.path.PathResult or None
    displacement : list of list of float
        Per frame, the average vertex displacement (Eq. 1 form) after each iteration (Figure 5).
    timings : dict
        ``path_s``, ``factor_s``, ``iteration_s`` (mean seconds per iteration), ``total_s``.
    iterations : list of int
        Local/global iterations used by each frame (data-driven method).
    placement : (K, 4, 4) float64 or None
        The similarity that moved each frame out of the aligned database frame
        (:func:`~morphlib.online.placement.place_keyframes`); None for frames still in it.
    """

    frames: np.ndarray = field(repr=False)
    times: np.ndarray
    method: str
    references: object = field(default=None, repr=False)
    reference_times: object = None
    path: object = field(default=None, repr=False)
    displacement: list = field(default_factory=list, repr=False)
    timings: dict = field(default_factory=dict)
    iterations: list = field(default_factory=list, repr=False)
    placement: object = field(default=None, repr=False)

    def summary(self, space_db=None):
        """JSON-ready description: references chosen, path length per iteration, timings."""
        out = {"method": self.method, "frames": int(len(self.frames)), "n_references": 0, "timings": self.timings}
        if self.path is not None:
            refs = describe_references(self.path, space_db.provenance if space_db is not None else None)
            for k, entry in enumerate(refs):
                entry.update(index=k + 1, time=float(self.reference_times[k + 1]))
            out.update({
                "references": refs,
                "n_references": len(refs),
                "reference_times": [float(t) for t in self.reference_times],
                "path_length_per_iteration": [float(x) for x in self.path.lengths],
                "path_iterations": int(self.path.iterations),
                "path_solver": self.path.solver,
                "local_spaces": bool(self.path.local_spaces),
            })
        if self.iterations:
            out["iterations_per_frame"] = [int(i) for i in self.iterations]
        if self.displacement:
            # frames may stop at different iterations (tolerance): statistics over the frames
            # that ran each iteration
            steps = [[d[i] for d in self.displacement if len(d) > i]
                     for i in range(max(map(len, self.displacement)))]
            out["displacement_per_iteration"] = {"mean": [float(np.mean(v)) for v in steps],
                                                 "max": [float(np.max(v)) for v in steps]}
        return out


def describe_references(path, provenance=None):
    """JSON-ready list of a path's intermediate references: cluster, members and weights (largest
    first, weights above 1e-9), and with ``provenance (M, 2)`` each member's provenance."""
    refs = []
    for cluster, members, weights in zip(path.clusters, path.members, path.weights):
        members, weights = np.asarray(members), np.asarray(weights)
        order = np.argsort(-weights)
        order = order[weights[order] > 1e-9]
        entry = {"cluster": int(cluster), "members": [int(m) for m in members[order]],
                 "weights": [float(w) for w in weights[order]]}
        if provenance is not None:
            entry["provenance"] = [provenance[m].tolist() for m in members[order]]
        refs.append(entry)
    return refs


def check_method(method):
    if method not in METHODS:
        raise MorphlibError(f"unknown method {method!r} (expected one of {', '.join(METHODS)})")


def check_frames(n_frames):
    if int(n_frames) < 2:
        raise MorphlibError(f"need at least 2 frames, got {n_frames}")

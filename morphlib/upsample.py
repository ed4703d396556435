"""Database upsampling (Sec. 3.2, step 1).

Small databases (fewer than ``max_size`` models, 200 in the paper) are clustered with Affinity
Propagation on d = d̄², and one model is interpolated (ARAP, [HAWG08]) half-way between every pair
of models of the same cluster.
"""

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from . import defaults
from .errors import MorphlibError
from .progress import progress
from .shape_space import ShapeSpaces, cluster_shapes, squared_distances


@dataclass
class UpsampleResult:
    """Result of :func:`upsample_database`.

    Attributes
    ----------
    vertices : (M, n, 3) float64
        The ``N`` original models first (same order), then the interpolated ones;
        ``M = N + sum_k C(N_k, 2)``.
    provenance : (M, 2) int64
        Row ``(i, -1)`` for original model ``i``; row ``(i, j)`` (``i < j``) for a model
        interpolated between originals ``i`` and ``j`` at time ``t``.
    labels : (N,) int64 or None
        Cluster of each original model (None when the database was not upsampled).
    clusters : ShapeSpaces or None
        The clustering itself.
    t : float
        Interpolation time of the new models.
    """

    vertices: np.ndarray
    provenance: np.ndarray
    labels: object
    clusters: object
    t: float

    @property
    def is_original(self):
        """(M,) bool: True for models of the input database."""
        return self.provenance[:, 1] < 0

    @property
    def upsampled(self):
        return self.clusters is not None


def original_provenance(N):
    """Provenance rows ``(i, -1)`` of ``N`` original models: (N, 2) int64."""
    return np.stack([np.arange(N), np.full(N, -1)], axis=1).astype(np.int64)


def _default_interpolator():
    try:
        from .interpolate import arap_interpolate_pair
    except ImportError as exc:
        raise MorphlibError("upsampling needs morphlib.interpolate.arap_interpolate_pair "
                            f"(not available: {exc}); pass interpolate=...") from None
    return arap_interpolate_pair


def upsample_database(vertices, F, max_size=defaults.UPSAMPLE_MAX_SIZE, interpolate=None, t=0.5, d=None,
                      preference=None, random_state=0, show_progress=True, **interp_kwargs):
    """Cluster a small database and add one interpolated model per intra-cluster pair.

    Parameters
    ----------
    vertices : (N, n, 3) float64
        Rigidly aligned database.
    F : (m, 3) int64
        Shared faces.
    max_size : int
        Only databases with ``N < max_size`` are upsampled; larger ones are returned unchanged
        (``labels`` and ``clusters`` None).
    interpolate : callable, optional
        ``interpolate(V0, V1, F, t, **interp_kwargs) -> (n, 3)``; defaults to
        :func:`morphlib.interpolate.arap_interpolate_pair`.
    t : float
        Interpolation time of the new models (0.5 in the paper).
    d : (N, N) float64, optional
        Precomputed d = d̄²; computed when omitted.
    preference, random_state
        Affinity Propagation settings (see :func:`morphlib.shape_space.affinity_propagation`).
    show_progress : bool
        Print progress of the interpolation loop to stderr.

    Returns
    -------
    UpsampleResult
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 3 or vertices.shape[2] != 3 or len(vertices) == 0:
        raise MorphlibError(f"vertices must be a non-empty (N, n, 3) stack, got {vertices.shape}")
    N = len(vertices)
    originals = original_provenance(N)
    if N >= max_size:
        return UpsampleResult(vertices.copy(), originals, None, None, float(t))
    if interpolate is None:
        interpolate = _default_interpolator()
    if d is None:
        d = squared_distances(vertices)
    clusters = cluster_shapes(vertices, d=d, preference=preference, random_state=random_state)
    pairs = [pair for members in clusters.members for pair in combinations(members.tolist(), 2)]
    new = np.empty((len(pairs),) + vertices.shape[1:], dtype=np.float64)
    iterator = progress(pairs, desc="upsample: interpolating pairs") if show_progress else pairs
    for k, (i, j) in enumerate(iterator):
        V = np.asarray(interpolate(vertices[i], vertices[j], F, t, **interp_kwargs), np.float64)
        if V.shape != vertices.shape[1:]:
            raise MorphlibError(f"interpolator returned shape {V.shape} for pair ({i}, {j}), "
                                f"expected {vertices.shape[1:]}")
        new[k] = V
    provenance = np.concatenate([originals, np.array(pairs, dtype=np.int64).reshape(-1, 2)])
    return UpsampleResult(np.concatenate([vertices, new]), provenance, clusters.labels.copy(),
                          clusters, float(t))


__all__ = ["UpsampleResult", "upsample_database", "ShapeSpaces"]

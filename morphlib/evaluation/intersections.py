"""Self-intersections of a mesh: the exact face-pair search (libigl) behind a compiled filter."""

import numpy as np

from morphlib.geometry.mesh import as_mesh_arrays


def self_intersecting_faces(V, F, adjacent=False):
    """Intersecting face pairs of a mesh, with exact predicates (libigl, AABB tree).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    adjacent : bool
        Also count pairs that share a vertex or an edge. libigl reports such a pair only when the
        two triangles meet beyond their shared simplex (e.g. an edge-sharing pair folded flat onto
        each other); by default every pair sharing a vertex is ignored, so two triangles sharing
        an edge count none.

    Returns
    -------
    count : int
        Number of intersecting face pairs.
    mask : (m,) bool
        Faces taking part in at least one counted intersection.
    """
    import igl.predicates

    V, F = as_mesh_arrays(V, F)
    mask = np.zeros(len(F), dtype=bool)
    if len(F) < 2:
        return 0, mask
    faces = None if adjacent else _intersection_candidates(V, F)
    if faces is None:
        _, pairs, _ = igl.predicates.find_self_intersections(V, F, False)
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    elif len(faces) < 2:
        return 0, mask
    else:  # the exact search among the faces a floating-point filter could not clear
        _, pairs, _ = igl.predicates.find_self_intersections(V, np.ascontiguousarray(F[faces]), False)
        pairs = faces[np.asarray(pairs, dtype=np.int64).reshape(-1, 2)]
    if not adjacent and len(pairs):
        A, B = F[pairs[:, 0]], F[pairs[:, 1]]
        shares = (A[:, :, None] == B[:, None, :]).any(axis=(1, 2))
        pairs = pairs[~shares]
    mask[pairs.ravel()] = True
    return int(len(pairs)), mask


#: relative margin of the floating-point plane tests of :func:`_intersection_candidates` (their
#: round-off is below 1e-15 of the same bound)
INTERSECTION_FILTER_RTOL = 1e-10


def _intersection_candidates(V, F):
    """Faces (ascending int64) of every pair sharing no vertex that the compiled filter
    :func:`morphlib.solvers.kernels.intersections.intersection_candidates` cannot prove apart; every
    intersecting pair sharing no vertex has both faces among them. None where the filter does not apply
    (no numba, non-finite coordinates, or very uneven face sizes)."""
    from morphlib.solvers import kernels
    from morphlib.solvers.kernels import intersections as intersections_kernels

    if not kernels.AVAILABLE or not np.isfinite(V).all():
        return None
    marked = np.zeros(len(F), dtype=bool)
    # about the centroid, so that the tests' round-off scales with the mesh, not its position
    centred = np.ascontiguousarray(V - V.mean(axis=0))
    if intersections_kernels.intersection_candidates(centred, F, INTERSECTION_FILTER_RTOL, marked) < 0:
        return None
    return np.flatnonzero(marked)


def self_intersections(V, F, adjacent=False):
    """Number of intersecting face pairs (see :func:`self_intersecting_faces`). Returns int."""
    return self_intersecting_faces(V, F, adjacent=adjacent)[0]

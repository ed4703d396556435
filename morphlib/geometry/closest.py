"""Closest points on a triangle surface (libigl's AABB tree): one query, or a tree kept for many."""

import igl
import numpy as np


def closest_points(P, V, F):
    """Closest points of the surface (V, F) to the points P (a fresh AABB tree per call).

    Parameters
    ----------
    P : (k, 3) array_like
    V : (n, 3) array_like
    F : (m, 3) array_like of int

    Returns
    -------
    dist : (k,) float64
        Distances.
    face : (k,) int64
        Index of the face holding each closest point.
    C : (k, 3) float64
        Closest points.
    """
    d2, face, C = igl.point_mesh_squared_distance(np.ascontiguousarray(P, dtype=np.float64),
                                                  np.ascontiguousarray(V, dtype=np.float64),
                                                  np.ascontiguousarray(F, dtype=np.int64))
    return np.sqrt(np.maximum(d2, 0.0)), face.astype(np.int64), C


class SurfaceTree:
    """The AABB tree of one surface ``(V (n, 3), F (m, 3))``, built once for many closest-point
    queries (:func:`closest_points` builds one per call)."""

    def __init__(self, V, F):
        self.V = np.ascontiguousarray(V, dtype=np.float64)
        self.F = np.ascontiguousarray(F, dtype=np.int64)
        self._tree = igl.AABB()
        self._tree.init(self.V, self.F)

    def closest(self, P):
        """``dist (k,), face (k,), C (k, 3)`` of the points ``P (k, 3)``, as :func:`closest_points`."""
        d2, face, C = self._tree.squared_distance(self.V, self.F, np.ascontiguousarray(P, dtype=np.float64))
        return np.sqrt(np.maximum(d2, 0.0)), face.astype(np.int64), C

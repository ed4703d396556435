"""Shared input checks and the length unit (bounding-box diagonal) of the morph metrics."""

import numpy as np

from morphlib.errors import MorphlibError


def _check_stack(X, name):
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 3 or X.shape[2] != 3:
        raise MorphlibError(f"{name} must have shape (K, n, 3), got {X.shape}")
    return X


def _diag(V):
    from morphlib.geometry.mesh import bounding_box_diagonal

    d = bounding_box_diagonal(V)
    if not d > 0:
        raise MorphlibError("bounding box diagonal is zero (all vertices coincide)")
    return d

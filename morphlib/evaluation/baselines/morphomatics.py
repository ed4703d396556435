"""Peer baseline: geodesics in the shape spaces of morphomatics 4.x (optional extra ``[peers]``).

``morphomatics-dcm``: differential coordinates [von Tycowicz et al. 2018], per-face rotation and
stretch of the deformation gradient, rotations taken after a rigid alignment onto the reference.
``morphomatics-fcm``: fundamental coordinates [Ambellan et al. 2019], transition rotations between
neighbouring faces and in-plane stretches: invariant under rigid motions of the whole shape.

The reference surface is the source (vertices, connectivity ``F``); frame ``t`` is
``exp_p(t log_p(q))`` with ``p``, ``q`` the coordinates of source and target, decoded by the
library's Poisson (DCM) or local/global (FCM) integration. The decoded frames sit where the
library puts them (DCM: the reference's centre of gravity; FCM: the reference's first face frame
and first vertex); each is then moved by the rigid motion interpolated from identity (``t = 0``)
to the Procrustes motion of the decoded ``t = 1`` frame onto the target, so the morph ends where
the target is, like the other baselines with ``align=False``.
"""

import time

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.evaluation.baselines._common import PairInterpolator

#: shape-space class of each method
SPACES = {"morphomatics-dcm": "DifferentialCoords", "morphomatics-fcm": "FundamentalCoords"}


def jax_cache_dir():
    """Folder of jax's persistent compilation cache: ``$MORPHLIB_JAX_CACHE``, by default
    ``~/.cache/morphlib/jax``; None (no cache) when that variable is set empty. Every process that
    morphs a mesh of a size seen before then loads its compiled kernels instead of compiling them."""
    import os
    from pathlib import Path

    folder = os.environ.get("MORPHLIB_JAX_CACHE", str(Path.home() / ".cache" / "morphlib" / "jax"))
    return folder or None


def import_morphomatics(method):
    """The ``morphomatics.manifold`` and ``morphomatics.geom`` modules, with jax in float64 and its
    compilation cache in :func:`jax_cache_dir`.

    Raises
    ------
    MorphlibError
        One line naming the extra when morphomatics (or jax) is not installed.
    """
    try:
        import jax

        jax.config.update("jax_enable_x64", True)
        cache = jax_cache_dir()
        if cache is not None:
            jax.config.update("jax_compilation_cache_dir", cache)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        from morphomatics import geom, manifold
    except ImportError:
        raise MorphlibError(f"--method {method} needs the [peers] extra: pip install 'morphlib[peers]'") from None
    return manifold, geom


def available():
    """True when morphomatics can be imported (the ``[peers]`` extra is installed)."""
    import importlib.util

    return importlib.util.find_spec("morphomatics") is not None and importlib.util.find_spec("jax") is not None


def _rotation_power(R, t):
    """``R ** t`` for a rotation matrix ``R (3, 3)`` (axis-angle scaled by ``t``)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(t * Rotation.from_matrix(R).as_rotvec()).as_matrix()


class MorphomaticsInterpolator(PairInterpolator):
    """Geodesic between source and target in a morphomatics shape space.

    Parameters
    ----------
    source, target : (n, 3) float64
    F : (m, 3) int64
    method : {"morphomatics-dcm", "morphomatics-fcm"}
    align : bool
        Move the target rigidly onto the source first (as the other baselines).

    Attributes
    ----------
    setup_s : float
        Seconds to build the shape space and encode both ends (log map included).
    """

    def __init__(self, source, target, F, method="morphomatics-fcm", align=True):
        super().__init__(source, target, F, align=align)
        if method not in SPACES:
            raise MorphlibError(f"unknown morphomatics method {method!r} (expected one of {', '.join(SPACES)})")
        manifold, geom = import_morphomatics(method)
        import jax.numpy as jnp

        start = time.perf_counter()
        self.method = method
        self.space = getattr(manifold, SPACES[method])(geom.Surface(self.source.copy(), self.F.copy()))
        self._p = jnp.asarray(self.space.to_coords(self.source))
        q = jnp.asarray(self.space.to_coords(self.target))
        self._X = self.space.connec.log(self._p, q)
        end = self._decode(1.0)
        from morphlib.geometry.align import procrustes

        self._R1, _ = procrustes(end, self.target)   # target ≈ end @ R1.T + t1
        self._shift = self.target.mean(axis=0) - end.mean(axis=0)
        self.setup_s = time.perf_counter() - start

    def _decode(self, t):
        c = self.space.connec.exp(self._p, t * self._X)
        return np.asarray(self.space.from_coords(c), dtype=np.float64)

    def frame(self, t):
        """Frame at time ``t``: (n, 3) float64, the decoded geodesic point placed rigidly."""
        t = float(t)
        V = self._decode(t)
        centre = V.mean(axis=0)
        return (V - centre) @ _rotation_power(self._R1, t).T + centre + t * self._shift


def morphomatics_interpolate(source, target, F, ts, method="morphomatics-fcm", align=True):
    """One call: (T, n, 3) frames of :class:`MorphomaticsInterpolator` at the times ``ts``."""
    return MorphomaticsInterpolator(source, target, F, method=method, align=align).frames(ts)

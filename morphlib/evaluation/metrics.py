"""Morph quality metrics as tables: every metric of a morph per frame, and summarised per morph.

The metrics themselves live by concern: :mod:`~morphlib.evaluation.intersections` (self-intersections),
:mod:`~morphlib.evaluation.distortion` (distortion, volume), :mod:`~morphlib.evaluation.trajectories`
(smoothness) and :mod:`~morphlib.evaluation.plausibility` (nearest shapes).

Every distance is in units of the source's bounding-box diagonal (``scale``), so meshes of
different size compare. Per-frame quantities come from :func:`frame_metrics` (a pandas table),
per-morph summaries from :func:`morph_metrics` (a dict); :class:`MorphMetrics` prepares both once
for many morphs of one source.
"""

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.evaluation._common import _check_stack
from morphlib.evaluation.distortion import DistortionMetrics
from morphlib.evaluation.intersections import self_intersections
from morphlib.evaluation.plausibility import ShapePool, nearest_distance, sequence_distance
from morphlib.evaluation.trajectories import excess_beyond_ends, normalised_roughness, trajectory_smoothness


class MorphMetrics:
    """Metrics of morphs from one source shape, against the same pools, prepared once.

    The distortion references of the source, the pools of :class:`ShapePool` and the
    self-intersection counts of shapes already seen (every morph of one experiment starts at the
    source and usually ends at the target) are shared by every morph measured.

    Parameters
    ----------
    F : (m, 3) int64
    source, database, heldout, adjacent, align
        As in :func:`frame_metrics`.
    """

    def __init__(self, F, source, database=None, heldout=None, adjacent=False, align=True):
        self.distortion = DistortionMetrics(source, F)
        self.F, self.source, self.scale = self.distortion.F, self.distortion.V_ref, self.distortion.scale
        self.database = None if database is None else ShapePool(database)
        self.heldout = None if heldout is None else ShapePool(heldout)
        self.adjacent, self.align = adjacent, align
        self._intersections = {}

    def self_intersections(self, V):
        """:func:`self_intersections` of ``V (n, 3)``, counted once per distinct shape. Returns int."""
        import hashlib

        V = np.ascontiguousarray(V, dtype=np.float64)
        key = hashlib.blake2b(V.tobytes(), digest_size=16).digest()
        if key not in self._intersections:
            self._intersections[key] = self_intersections(V, self.F, adjacent=self.adjacent)
        return self._intersections[key]

    def frame_table(self, frames, times=None):
        """Per-frame metrics of one morph: see :func:`frame_metrics`. Returns pandas.DataFrame."""
        import pandas as pd

        frames = _check_stack(frames, "frames")
        D = self.distortion
        if frames.shape[1:] != D.V_ref.shape:
            raise MorphlibError(
                f"frames of shape {frames.shape[1:]} do not match source {D.V_ref.shape}")
        K = len(frames)
        times = np.linspace(0.0, 1.0, K) if times is None else np.asarray(times, dtype=np.float64)
        if times.shape != (K,):
            raise MorphlibError(f"{len(times)} times given for {K} frames")
        table = {
            "frame": np.arange(K),
            "t": times,
            "self_intersections": [self.self_intersections(X) for X in frames],
            "arap_energy": [D.arap_energy(X) for X in frames],
            "edge_distortion": [D.edge_length_distortion(X) for X in frames],
            "area_distortion": [D.area_distortion(X) for X in frames],
            "volume_change": [D.volume_change(X) for X in frames],
            "volume_change_sym": [D.volume_change_symmetric(X) for X in frames],
            "conformal_distortion": [D.conformal_distortion_mean(X) for X in frames],
        }
        if self.database is not None:
            table["db_distance"] = nearest_distance(frames, self.database, align=self.align, scale=D.scale)
        if self.heldout is not None:
            table["heldout_distance"] = nearest_distance(frames, self.heldout, align=self.align, scale=D.scale)
        return pd.DataFrame(table)

    def summary(self, frames, table=None, times=None):
        """Per-morph summary of one morph: see :func:`morph_metrics`. ``table``: its
        :meth:`frame_table`, when already computed. Returns dict."""
        frames = _check_stack(frames, "frames")
        if len(frames) == 0:
            raise MorphlibError("a morph needs at least one frame")
        if table is None:
            table = self.frame_table(frames, times=times)
        si = table["self_intersections"].to_numpy()
        source_si = int(self.self_intersections(self.source))
        ends = max(source_si, int(si[-1]))
        out = {
            "n_frames": int(len(frames)),
            "source_self_intersections": source_si,
            "target_self_intersections": int(si[-1]),
            "frames_with_self_intersections": int((si > 0).sum()),
            "self_intersections_total": int(si.sum()),
            "self_intersections_max": int(si.max()),
            "self_intersections_excess_max": int(max(si.max() - ends, 0)),
        }
        for col in ("arap_energy", "edge_distortion", "area_distortion"):
            vals = table[col].to_numpy()
            out[f"{col}_max"] = float(vals.max())
            out[f"{col}_mean"] = float(vals.mean())
            out[f"{col}_excess_max"] = float(max(vals.max() - max(vals[0], vals[-1]), 0.0))
        vol = np.abs(table["volume_change"].to_numpy())
        out["volume_change_max_abs"] = float(vol.max())
        out["volume_change_mean_abs"] = float(vol.mean())
        out["volume_change_excess_max_abs"] = float(max(vol.max() - max(vol[0], vol[-1]), 0.0))
        out["smoothness"] = trajectory_smoothness(frames, scale=self.scale)
        out["roughness"] = normalised_roughness(frames)
        for col in ("volume_change_sym", "conformal_distortion"):
            if col in table:
                vals = table[col].to_numpy(dtype=np.float64)
                out[f"{col}_max"] = float(vals.max())
                out[f"{col}_excess_max"] = excess_beyond_ends(vals)
        for col in ("db_distance", "heldout_distance"):
            if col in table:
                vals = table[col].to_numpy()
                out[f"{col}_max"] = float(vals.max())
                out[f"{col}_mean"] = float(vals.mean())
        if self.heldout is not None:
            # the table's heldout_distance is the first half (same alignment and unit)
            out["heldout_sequence_distance"] = sequence_distance(
                frames, self.heldout.shapes, align=self.align, scale=self.scale,
                ab=table["heldout_distance"].to_numpy() if "heldout_distance" in table else None)
        return out


def frame_metrics(frames, F, source, database=None, heldout=None, times=None,
                  adjacent=False, align=True):
    """Per-frame metrics of a morph (one call of :meth:`MorphMetrics.frame_table`).

    Parameters
    ----------
    frames : (K, n, 3) float64
    F : (m, 3) int64
    source : (n, 3) float64
        Reference shape of the distortion metrics and of the length unit (its bbox diagonal).
    database : (N, n, 3) float64, optional
        Plausibility pool: adds ``db_distance`` (nearest database shape, Eq. 1, aligned).
    heldout : (H, n, 3) float64, optional
        Ground-truth pool: adds ``heldout_distance`` (nearest held-out shape).
    times : (K,) float64, optional
        Frame times (default ``linspace(0, 1, K)``).
    adjacent, align : bool
        As in :func:`morphlib.evaluation.intersections.self_intersecting_faces` and
        :func:`nearest_distance`.

    Returns
    -------
    pandas.DataFrame
        One row per frame: ``frame``, ``t``, ``self_intersections``, ``arap_energy``,
        ``edge_distortion``, ``area_distortion``, ``volume_change``, ``volume_change_sym``
        (:func:`morphlib.evaluation.distortion.volume_change_symmetric`), ``conformal_distortion``
        (source-area-weighted mean of :func:`morphlib.evaluation.distortion.conformal_distortion`,
        clamp 10) [, ``db_distance``] [, ``heldout_distance``].
    """
    return MorphMetrics(F, source, database=database, heldout=heldout, adjacent=adjacent,
                        align=align).frame_table(frames, times=times)


def morph_metrics(frames, F, source, database=None, heldout=None, times=None,
                  adjacent=False, align=True, table=None):
    """Per-morph summary of :func:`frame_metrics` (one call of :meth:`MorphMetrics.summary`).

    Parameters
    ----------
    As :func:`frame_metrics`; ``table`` may pass an already computed per-frame table.

    Returns
    -------
    dict of str -> float or int
        ``n_frames``; ``source_self_intersections``, ``target_self_intersections`` (last
        frame); ``frames_with_self_intersections``, ``self_intersections_total`` / ``_max`` (over
        all frames) and ``self_intersections_excess_max`` (the max beyond what the end shapes
        already have); ``arap_energy_max`` / ``_mean``,
        ``edge_distortion_max`` / ``_mean``, ``area_distortion_max`` / ``_mean``,
        ``volume_change_max_abs`` / ``_mean_abs``, and for each of these four the ``_excess``
        max (how far the worst frame exceeds the worse of the two end frames, >= 0);
        ``smoothness`` (:func:`trajectory_smoothness`); ``roughness``
        (:func:`normalised_roughness`); ``volume_change_sym_max`` / ``_excess_max`` and
        ``conformal_distortion_max`` / ``_excess_max`` (the excess beyond the larger of the first
        and last frames' values, i.e. of 0 and the target's when the first frame is the source;
        nan propagates);
        with a database ``db_distance_max`` / ``_mean``; with held-out shapes
        ``heldout_distance_max`` / ``_mean`` and ``heldout_sequence_distance``
        (:func:`sequence_distance`).
    """
    return MorphMetrics(F, source, database=database, heldout=heldout, adjacent=adjacent,
                        align=align).summary(frames, table=table, times=times)

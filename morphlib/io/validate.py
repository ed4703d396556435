"""Checks of a same-connectivity mesh database.

:func:`check_database` returns every problem found as a one-line message; :func:`require_valid`
raises the first of them as a :class:`~morphlib.errors.DatabaseError`. Unreferenced vertices are a
warning, and :func:`drop_unreferenced` removes them from every model consistently.
"""

from dataclasses import dataclass, field

import numpy as np

from morphlib.errors import DatabaseError, located
from morphlib.geometry.mesh import edge_face_counts, face_areas
from morphlib.io.meshfiles import MAX_ABS_COORDINATE

#: A face counts as degenerate when its area is below this fraction of the mean face area.
DEGENERATE_AREA_FRACTION = 1e-12

#: A face is a sliver (a warning) when its area is below this fraction of the squared bounding-box
#: diagonal of its model, or when one of its angles exceeds :data:`SLIVER_ANGLE_DEGREES`.
SLIVER_AREA_FRACTION = 1e-12
SLIVER_ANGLE_DEGREES = 179.0

#: Signed volumes smaller than this fraction of the cubed bounding-box diagonal count as zero (no
#: orientation can be read from them).
VOLUME_FRACTION = 1e-9


@dataclass
class ValidationReport:
    """Problems (errors) and warnings found in a database, each a one-line message."""

    path: object = None
    problems: list = field(default_factory=list)
    warnings: list = field(default_factory=list)

    @property
    def ok(self):
        return not self.problems

    def summary(self):
        lines = [located(self.path, p) for p in self.problems]
        lines += [located(self.path, "warning: " + w) for w in self.warnings]
        return "\n".join(lines)


def check_database(vertices, faces, names=None, path=None):
    """Check a database and collect every problem.

    Parameters
    ----------
    vertices : (N, n, 3) array_like of float
    faces : (m, 3) array_like of int
    names : (N,) sequence of str, optional
        Used in messages to say which model is affected.
    path : str or Path, optional
        The file or folder the database came from (named in every message).

    Returns
    -------
    ValidationReport
    """
    report = ValidationReport(path=path)
    vertices = np.asarray(vertices)
    faces = np.asarray(faces)
    if vertices.ndim != 3 or vertices.shape[-1] != 3:
        report.problems.append(f"vertices must have shape (models, n, 3), got {vertices.shape}")
        return report
    if faces.ndim != 2 or faces.shape[1] != 3:
        report.problems.append(f"faces must have shape (m, 3) (triangles), got {faces.shape}")
        return report
    N, n, _ = vertices.shape
    names = [str(x) for x in names] if names is not None else [f"model {i}" for i in range(N)]
    if N == 0:
        report.problems.append("database has no models")
        return report
    if N == 1:
        report.problems.append("database has only one model (need at least two)")
    if len(faces) == 0:
        report.problems.append("database has no faces")
        return report
    if not np.issubdtype(faces.dtype, np.integer):
        report.problems.append(f"faces must be integers, got {faces.dtype}")
        return report
    if faces.min() < 0 or faces.max() >= n:
        bad = int(np.count_nonzero((faces < 0) | (faces >= n)))
        report.problems.append(f"{bad} face indices out of range [0, {n - 1}] (found {faces.min()}..{faces.max()})")
        return report

    finite = np.isfinite(vertices).all(axis=(1, 2))
    for i in np.nonzero(~finite)[0][:5]:
        count = int(np.count_nonzero(~np.isfinite(vertices[i]).all(axis=1)))
        report.problems.append(f"{names[i]}: {count} vertices with NaN or infinite coordinates")
    if not finite.all():
        return report
    scale = np.abs(vertices).max(axis=(1, 2))
    for i in np.nonzero(scale > MAX_ABS_COORDINATE)[0][:5]:
        report.problems.append(f"{names[i]}: coordinates up to {scale[i]:.3g} would overflow squared distances "
                               f"(limit {MAX_ABS_COORDINATE:g}); rescale the database")
    if (scale > MAX_ABS_COORDINATE).any():
        return report

    if len(np.unique(np.sort(faces, axis=1), axis=0)) < len(faces):
        report.problems.append("duplicate faces (the same three vertices twice)")
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    if repeated.any():
        report.problems.append(f"{int(repeated.sum())} faces repeat a vertex index")

    areas = np.stack([face_areas(V, faces) for V in vertices])
    threshold = DEGENERATE_AREA_FRACTION * areas.mean(axis=1, keepdims=True)
    degenerate = areas <= threshold
    for i in np.nonzero(degenerate.any(axis=1))[0][:5]:
        report.problems.append(f"{names[i]}: {int(degenerate[i].sum())} zero-area faces")
    slivers = np.array([_sliver_mask(V, faces) for V in vertices]) & ~degenerate
    if slivers.any():
        worst = int(np.argmax(slivers.sum(axis=1)))
        report.warnings.append(f"{int(slivers.sum())} sliver faces in {int(slivers.any(axis=1).sum())} models "
                               f"(area below {SLIVER_AREA_FRACTION:g} x bbox diagonal^2 or an angle above "
                               f"{SLIVER_ANGLE_DEGREES:g} degrees; most in {names[worst]}: "
                               f"{int(slivers[worst].sum())})")

    edges, counts, forward = edge_face_counts(faces, n)
    non_manifold = counts > 2
    if non_manifold.any():
        i, j = edges[non_manifold][0]
        report.problems.append(f"{int(non_manifold.sum())} non-manifold edges (e.g. {i}-{j} is shared by "
                               f"{int(counts[non_manifold][0])} faces)")
    inconsistent = (counts == 2) & (forward != 1)
    if inconsistent.any():
        i, j = edges[inconsistent][0]
        report.problems.append(f"inconsistent winding: {int(inconsistent.sum())} edges are traversed in the same "
                               f"direction by both faces (e.g. edge {i}-{j})")

    if not inconsistent.any() and not non_manifold.any():
        closed = bool(np.all(counts == 2))
        _check_orientation(report, vertices, faces, names, closed)

    unreferenced = n - len(np.unique(faces))
    if unreferenced:
        report.warnings.append(f"{unreferenced} unreferenced vertices (dropped from every model)")
    return report


def _sliver_mask(V, faces):
    """(m,) bool: faces of ``V`` with a tiny area relative to the model or an angle near 180 deg."""
    P = V[faces]
    diag2 = float(np.sum((V.max(axis=0) - V.min(axis=0)) ** 2))
    small = face_areas(V, faces) < SLIVER_AREA_FRACTION * diag2
    cos_limit = np.cos(np.radians(SLIVER_ANGLE_DEGREES))
    obtuse = np.zeros(len(faces), dtype=bool)
    for k in range(3):
        u = P[:, (k + 1) % 3] - P[:, k]
        v = P[:, (k + 2) % 3] - P[:, k]
        norms = np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.einsum("ij,ij->i", u, v) / norms
        obtuse |= (norms > 0) & (cos < cos_limit)
    return small | obtuse


def signed_volumes(vertices, faces):
    """Signed volume of each model about its own centroid: (N,) float64 (positive for a closed,
    outward-oriented mesh; for an open mesh its sign still flips when the model is mirrored)."""
    out = np.empty(len(vertices))
    for i, V in enumerate(vertices):
        P = (V - V.mean(axis=0))[faces]
        out[i] = np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2])).sum() / 6.0
    return out


def _check_orientation(report, vertices, faces, names, closed):
    """Report inside-out (closed mesh, negative volume) or mirrored (sign opposite to model 0) models."""
    volumes = signed_volumes(vertices, faces)
    diag = np.linalg.norm(vertices.max(axis=1) - vertices.min(axis=1), axis=1)
    significant = np.abs(volumes) > VOLUME_FRACTION * diag ** 3
    if closed:
        bad = np.nonzero(significant & (volumes < 0))[0]
        for i in bad[:5]:
            report.problems.append(f"{names[i]}: inside out (negative signed volume {volumes[i]:.3g} of a closed "
                                   f"mesh: mirrored or with reversed faces; a morph would turn it inside out)")
    elif significant[0]:
        bad = np.nonzero(significant & (np.sign(volumes) != np.sign(volumes[0])))[0]
        for i in bad[:5]:
            report.problems.append(f"{names[i]}: mirrored (signed volume {volumes[i]:.3g} has the opposite sign to "
                                   f"the reference model {names[0]}; a morph would turn it inside out)")
    else:
        bad = []
    if len(bad) > 5:
        report.problems.append(f"{len(bad) - 5} more {'inside-out' if closed else 'mirrored'} models")


def require_valid(vertices, faces, names=None, path=None):
    """Raise :class:`DatabaseError` with the first problem found; return the report otherwise."""
    report = check_database(vertices, faces, names, path)
    if report.problems:
        more = f" (and {len(report.problems) - 1} more problems)" if len(report.problems) > 1 else ""
        raise DatabaseError(located(path, report.problems[0] + more))
    return report


def drop_unreferenced(vertices, faces):
    """Remove vertices that no face uses, consistently across all models.

    Parameters
    ----------
    vertices : (N, n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    vertices : (N, n', 3) float64
    faces : (m, 3) int64
        Re-indexed; the relative order of the kept vertices is unchanged.
    kept : (n',) int64
        Original indices of the kept vertices.
    """
    kept = np.unique(faces)
    remap = np.full(vertices.shape[1], -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    return vertices[:, kept], remap[faces], kept

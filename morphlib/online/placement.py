"""Where the frames of a morph go: the aligned database frame, the keyframes, or the source.

Placement convention. Every step works in the *aligned database frame*: each model rigidly aligned onto model
``reference`` (Sec. 3.1); an input outside the database is remeshed and rigidly aligned onto that template,
and the target end (input and Eq. 8 fit alike) is rigidly aligned onto the source end. The workflow stores
frames in that frame, so that every method of an experiment shares one set of coordinates.
:func:`~morphlib.online.morph.morph` and :func:`~morphlib.foreign.morph.morph_foreign` (CLI and API) then
place the frames (``placement=``, :data:`PLACEMENTS`):

* ``"keyframes"`` (default): the first frame is the source as given and the last the target as given.
  Each end has its own motion out of the aligned frame (a database model: the inverse of its alignment; a
  mesh file: the inverse of the similarity of its landmarks that brought it to the database, ``to_input``
  of :func:`~morphlib.foreign.inputs.remesh_inputs`), and the frame of time ``t`` is moved by their
  interpolation at ``t`` about the ends' centroid (:func:`place_keyframes`,
  :func:`morphlib.geometry.align.interpolate_similarity`).
* ``"source"``: every frame moved by the source's motion (the target's own motion removed).
"""

import numpy as np

from morphlib.errors import MorphlibError


#: where :func:`~morphlib.online.morph.morph` and :func:`~morphlib.foreign.morph.morph_foreign` put the
#: frames (module docstring)
PLACEMENTS = ("keyframes", "source")


def check_placement(placement):
    if placement not in PLACEMENTS:
        raise MorphlibError(f"unknown placement {placement!r} (expected one of {', '.join(PLACEMENTS)})")


def place_in_source_frame(frames, rotation, translation):
    """Undo a rigid alignment ``aligned = V @ rotation.T + translation``: (K, n, 3) float64."""
    return (np.asarray(frames, dtype=np.float64) - translation) @ rotation


def place_keyframes(frames, times, start, end, centre=None):
    """Frames of the aligned database frame moved so that the first is the source as given and the
    last the target as given, the motion between them interpolated along the morph.

    The frame of time ``t`` is moved by :func:`morphlib.geometry.align.interpolate_similarity` of ``start``
    and ``end`` at ``t``: log-linear scale, geodesic rotation, and the centre moving on a straight
    line, the rotation turning about ``centre``. In the aligned frame both ends have one centroid
    (Procrustes moves centroids onto each other), so by default the motion turns about the shape's
    own centroid and no frame swings about a far origin.

    Parameters
    ----------
    frames : (K, n, 3) float64
        In the aligned frame; ``frames[0]`` the source end, ``frames[-1]`` the target end.
    times : (K,) float64
        Their times in [0, 1] (:attr:`MorphResult.times`).
    start, end : (4, 4) float64
        Similarities taking the source end (time 0) and the target end (time 1) from the aligned
        frame onto the source and the target as given.
    centre : (3,) float64, optional
        Default: the midpoint of the centroids of ``frames[0]`` and ``frames[-1]``.

    Returns
    -------
    placed : (K, n, 3) float64
    placement : (K, 4, 4) float64
        ``placed[k] = frames[k] @ placement[k, :3, :3].T + placement[k, :3, 3]``.
    """
    from morphlib.geometry.align import interpolate_similarity, transform_points

    frames = np.asarray(frames, dtype=np.float64)
    if centre is None:
        centre = 0.5 * (frames[0].mean(axis=0) + frames[-1].mean(axis=0))
    placement = interpolate_similarity(start, end, times, centre)
    return transform_points(frames, placement), placement


def place_result(result, start, end, placement="keyframes", source=None):
    """Move a MorphResult out of the aligned frame, in place: frames at ``result.times`` and
    references at ``result.reference_times`` (:func:`place_keyframes`, about the frames' centre),
    or, for ``placement="source"``, everything by the source's motion ``start`` (``source``: a
    function doing exactly that to a (K, n, 3) stack, default :func:`~morphlib.geometry.align.
    transform_points` by ``start``). Sets ``result.placement``; returns ``result``.
    """
    from morphlib.geometry.align import transform_points

    check_placement(placement)
    K = len(result.frames)
    if placement == "source":
        move = source or (lambda X: transform_points(X, start))
        result.frames = move(result.frames)
        if result.references is not None:
            result.references = move(result.references)
        result.placement = np.tile(np.asarray(start, dtype=np.float64), (K, 1, 1))
        return result
    centre = 0.5 * (result.frames[0].mean(axis=0) + result.frames[-1].mean(axis=0))
    result.frames, result.placement = place_keyframes(result.frames, result.times, start, end, centre)
    if result.references is not None:
        result.references = place_keyframes(result.references, result.reference_times, start, end, centre)[0]
    return result

"""Picture of a procedural database: a grid of posed models."""

import numpy as np

from morphlib.errors import MorphlibError


def plot_database_grid(data, path, n=24, columns=8, size=(220, 150), azimuth=25.0, elevation=12.0):
    """Write a PNG grid of ``n`` database poses (evenly spread over the database).

    Parameters
    ----------
    data : dict from :func:`~morphlib.procedural.generate_database` (``vertices``, ``faces``,
        ``names``)
    path : str or Path
    n : int
        Number of models shown (all when ``n >= N``).
    columns : int
    size : (H, W) of each tile in pixels
    azimuth, elevation : float
        View direction in degrees (y up).

    Returns
    -------
    image : (H, W, 3) uint8
    """
    from morphlib.output.render import Camera, render_grid, save_png

    V = np.asarray(data["vertices"])
    if V.ndim != 3 or len(V) == 0:
        raise MorphlibError("procedural: plot_database_grid needs a non-empty (N, n, 3) vertex stack")
    pick = np.unique(np.linspace(0, len(V) - 1, min(int(n), len(V))).round().astype(int))
    columns = max(1, min(int(columns), len(pick)))
    camera = Camera.fit([V[k] for k in pick], azimuth=azimuth, elevation=elevation, up="y")
    rows = []
    for r in range(0, len(pick), columns):
        chunk = pick[r:r + columns]
        rows.append([V[k] for k in chunk])
    # pad the last row so the grid is rectangular (a mesh collapsed to one point draws nothing)
    while len(rows[-1]) < columns:
        rows[-1].append(np.broadcast_to(V[pick[0]].min(axis=0), V[0].shape).copy())
    image = render_grid(rows, np.asarray(data["faces"]), camera=camera, size=size)
    save_png(path, image)
    return image

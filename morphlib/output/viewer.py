"""Interactive viewer: one self-contained HTML page comparing the morphs of one experiment.

Built on plotly (``Mesh3d`` traces, animation frames, a slider and buttons; plotly.js is embedded, so
the page opens offline). The page shows

- every method side by side, playing in sync (one animation frame updates every method);
- one orbit camera shared by all views (a few lines of JavaScript on plotly's ``plotly_relayout``
  events copy the dragged scene's camera to the others);
- the reference models the path chose, in a row below, with their times ``t_k``;
- a toggle that highlights the self-intersecting faces of every frame
  (:func:`morphlib.evaluation.intersections.self_intersecting_faces`) in red and makes the surfaces translucent.

Only the display copy is reduced: coordinates are quantised to 16-bit integers over the common
bounding box (an error of at most 1/64000 of its longest side, invisible at any zoom the page
allows), sent as plotly.js typed arrays (base64). The data on disk is never touched.
"""

import base64
import json
import re
from html import escape
from pathlib import Path

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.io.meshfiles import atomic_output

#: quantisation levels of the longest side of the bounding box (fits int16)
LEVELS = 32000
#: colour of each method (others: grey)
METHOD_COLOURS = {"datadriven": "#4c72b0", "arap": "#55a868", "poisson": "#c44e52", "linear": "#8172b2",
                  "spacetime": "#ccb974"}
HIGHLIGHT = "#ff1a1a"
REFERENCE_COLOUR = "#b0b0b0"
#: at most this many reference models are shown (evenly chosen, ends included)
MAX_REFERENCES = 8


def typed_array(array):
    """A numpy array as a plotly.js typed-array spec ``{"dtype", "bdata"}`` (little endian)."""
    array = np.ascontiguousarray(array)
    codes = {np.dtype("<i2"): "i2", np.dtype("<u2"): "u2", np.dtype("<u4"): "u4", np.dtype("<i4"): "i4",
             np.dtype("<f4"): "f4", np.dtype("<f8"): "f8", np.dtype("u1"): "u1"}
    code = codes.get(array.dtype.newbyteorder("<") if array.dtype.itemsize > 1 else array.dtype)
    if code is None:
        raise MorphlibError(f"viewer: no typed array for dtype {array.dtype}")
    return {"dtype": code, "bdata": base64.b64encode(array.astype(array.dtype.newbyteorder("<")).tobytes()).decode()}


class Quantiser:
    """Maps coordinates of a bounding box to int16 display coordinates.

    Parameters
    ----------
    points : (..., 3) float64
        Everything the page shows (sets the common box).
    """

    def __init__(self, points):
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        self.lo = points.min(axis=0)
        self.extent = points.max(axis=0) - self.lo
        self.scale = LEVELS / max(float(self.extent.max()), 1e-300)

    def __call__(self, V):
        """``V (n, 3) float64`` -> ``(3, n) int16``: x, y, z display coordinates."""
        return np.rint((np.asarray(V, dtype=np.float64) - self.lo) * self.scale).astype(np.int16).T

    def error(self):
        """Largest display error in the units of the data (half a quantisation step)."""
        return 0.5 / self.scale

    def ranges(self, pad=0.03):
        """Axis ranges of the display coordinates, padded by ``pad`` of the longest side."""
        top = self.extent * self.scale
        return [[-pad * LEVELS, t + pad * LEVELS] for t in top]


def intersection_masks(frames, faces, counts=None):
    """Self-intersecting faces of every frame.

    Parameters
    ----------
    frames : (K, n, 3) float64
    faces : (m, 3) int64
    counts : (K,) int, optional
        Intersecting face pairs per frame, when already known (the ``self_intersections`` column of
        the metrics' ``.frames.tsv``): the faces are then searched only in frames with a pair, the
        exact test being the slow part (about 0.4 s for 20k faces).

    Returns
    -------
    (K, m) bool
    """
    frames = np.asarray(frames, dtype=np.float64)
    masks = np.zeros((len(frames), len(faces)), dtype=bool)
    if counts is not None and len(counts) != len(frames):
        raise MorphlibError(f"viewer: {len(counts)} self-intersection counts for {len(frames)} frames")
    for k, V in enumerate(frames):
        if counts is None or counts[k] > 0:
            from morphlib.evaluation.intersections import self_intersecting_faces  # scipy and igl: only when needed

            masks[k] = self_intersecting_faces(V, faces)[1]
    return masks


def _face_index_arrays(F, n):
    dtype = np.uint16 if n <= np.iinfo(np.uint16).max else np.uint32
    return {key: typed_array(F[:, c].astype(dtype)) for c, key in enumerate("ijk")}


def _highlight(q, F, mask):
    """x, y, z, i, j, k of the masked faces only (their vertices renumbered)."""
    sub = F[mask]
    used, inverse = np.unique(sub, return_inverse=True)
    data = {axis: typed_array(q[c, used]) for c, axis in enumerate("xyz")}
    data.update(_face_index_arrays(inverse.reshape(-1, 3), max(len(used), 1)))
    return data


def _eye(up, azimuth, elevation, distance=1.4):
    """Plotly camera ``eye`` and ``up`` for a view from ``azimuth`` around the ``up`` axis."""
    a, e = np.radians(azimuth), np.radians(elevation)
    horizontal, vertical = distance * np.cos(e), distance * np.sin(e)
    axes = {"y": ("x", "y", "z"), "z": ("x", "z", "y"), "x": ("y", "x", "z")}[up]
    eye = {axes[0]: horizontal * np.sin(a), axes[1]: vertical, axes[2]: horizontal * np.cos(a)}
    return {"eye": {k: float(eye[k]) for k in "xyz"}, "up": {k: float(k == up) for k in "xyz"},
            "center": {"x": 0.0, "y": 0.0, "z": 0.0}}


def _scene(quantiser, domain, camera):
    ranges = quantiser.ranges()
    span = np.array([r[1] - r[0] for r in ranges])
    hidden = {"visible": False, "showspikes": False}
    return {"domain": domain, "camera": camera, "aspectmode": "manual",
            "aspectratio": {k: float(v) for k, v in zip("xyz", span / span.max())},
            **{f"{k}axis": {**hidden, "range": r, "autorange": False} for k, r in zip("xyz", ranges)},
            "dragmode": "orbit"}


_SYNC_JS = """
(function () {
  var gd = document.getElementById('{plot_id}');
  var scenes = __SCENES__;
  var busy = false;
  function share(event) {
    if (busy) return;
    for (var key in event) {
      var match = key.match(/^(scene[0-9]*)\\.camera$/);
      if (!match) continue;
      var update = {};
      scenes.forEach(function (s) { if (s !== match[1]) update[s + '.camera'] = event[key]; });
      busy = true;
      Plotly.relayout(gd, update).then(function () { busy = false; }, function () { busy = false; });
      return;
    }
  }
  gd.on('plotly_relayout', share);
  gd.on('plotly_relayouting', share);
  window.morphlibViewer = {scenes: scenes, frames: __FRAMES__};
})();
"""


def viewer_figure(morphs, faces, references=None, reference_times=None, title="", times=None, fps=8.0, up="y",
                  azimuth=30.0, elevation=15.0, intersections=None):
    """The plotly figure (a plain dict) of the viewer.

    Parameters
    ----------
    morphs : dict of str -> (K, n, 3) float64
        The frames of every method, in display order; all of the same length ``K``.
    faces : (m, 3) int64
    references : (R, n, 3) float64, optional
        The reference models of the path (shown in a row, at most :data:`MAX_REFERENCES`).
    reference_times : (R,) float, optional
    title : str
    times : (K,) float, optional
        Morph time of each frame (default ``linspace(0, 1, K)``).
    fps : float
        Frames per second of the play button.
    up : {"x", "y", "z"}
    azimuth, elevation : float
        Initial view, degrees.
    intersections : dict of str -> (K, m) bool, optional
        Self-intersecting faces per method and frame (default: computed with
        :func:`intersection_masks`).

    Returns
    -------
    figure : dict
        ``data``, ``layout``, ``frames`` of plotly.
    scenes : list of str
        The scene names (methods first, then references).
    """
    if not morphs:
        raise MorphlibError("viewer: no morph to show")
    F = np.asarray(faces, dtype=np.int64)
    stacks = {name: np.asarray(frames, dtype=np.float64) for name, frames in morphs.items()}
    K = {len(s) for s in stacks.values()}
    n = {s.shape[1] for s in stacks.values()}
    if len(K) != 1 or len(n) != 1:
        raise MorphlibError("viewer: every method must have the same number of frames and vertices "
                            f"(got {', '.join(f'{k}: {s.shape}' for k, s in stacks.items())})")
    (K,), (n,) = K, n
    times = np.linspace(0.0, 1.0, K) if times is None else np.asarray(times, dtype=np.float64)
    refs = np.zeros((0, n, 3)) if references is None else np.asarray(references, dtype=np.float64)
    ref_times = (np.linspace(0.0, 1.0, len(refs)) if reference_times is None else np.asarray(reference_times))
    n_refs = len(refs)
    if len(refs) > MAX_REFERENCES:
        keep = np.unique(np.rint(np.linspace(0, len(refs) - 1, MAX_REFERENCES)).astype(int))
        refs, ref_times = refs[keep], ref_times[keep]
    if intersections is None:
        intersections = {name: intersection_masks(s, F) for name, s in stacks.items()}
    quantiser = Quantiser(np.concatenate([s.reshape(-1, 3) for s in stacks.values()] + [refs.reshape(-1, 3)]))
    q = {name: [quantiser(V) for V in s] for name, s in stacks.items()}
    faces_spec = _face_index_arrays(F, n)
    camera = _eye(up, azimuth, elevation)
    lighting = {"ambient": 0.45, "diffuse": 0.7, "specular": 0.15, "roughness": 0.6, "fresnel": 0.1}

    M, R = len(stacks), len(refs)
    top = (0.34, 0.95) if R else (0.0, 0.95)
    scenes, layout_scenes, data, annotations = [], {}, [], []
    for col, name in enumerate(stacks):
        scene = "scene" if col == 0 else f"scene{col + 1}"
        scenes.append(scene)
        layout_scenes[scene] = _scene(quantiser, {"x": [col / M, (col + 1) / M], "y": list(top)}, camera)
        data.append({"type": "mesh3d", "name": name, "scene": scene, "color": METHOD_COLOURS.get(name, "#999999"),
                     "flatshading": False, "lighting": lighting, "hoverinfo": "skip", "showscale": False,
                     **{axis: typed_array(q[name][0][c]) for c, axis in enumerate("xyz")}, **faces_spec})
    for col, name in enumerate(stacks):
        data.append({"type": "mesh3d", "name": f"{name} self-intersections", "scene": scenes[col], "visible": False,
                     "color": HIGHLIGHT, "flatshading": True, "hoverinfo": "skip", "showscale": False,
                     **_highlight(q[name][0], F, intersections[name][0])})
    for col in range(R):
        scene = f"scene{M + col + 1}"
        scenes.append(scene)
        layout_scenes[scene] = _scene(quantiser, {"x": [col / R, (col + 1) / R], "y": [0.0, 0.27]}, camera)
        data.append({"type": "mesh3d", "name": f"reference t={ref_times[col]:.2f}", "scene": scene,
                     "color": REFERENCE_COLOUR, "flatshading": False, "lighting": lighting, "hoverinfo": "skip",
                     "showscale": False, **{axis: typed_array(c) for axis, c in zip("xyz", quantiser(refs[col]))},
                     **faces_spec})
        annotations.append({"text": f"reference t<sub>k</sub> = {ref_times[col]:.2f}", "x": (col + 0.5) / R,
                            "y": 0.29, "xref": "paper", "yref": "paper", "showarrow": False, "font": {"size": 12}})
    if R:
        shown = f" ({R} of {n_refs}, evenly chosen)" if n_refs > R else ""
        annotations.append({"text": f"<b>references of the path</b>{shown}", "x": 0.0, "y": 0.32, "xref": "paper",
                            "yref": "paper", "xanchor": "left", "showarrow": False, "font": {"size": 13}})

    def method_labels(k):
        return [{"text": f"<b>{name}</b> · {int(intersections[name][k].sum())} self-intersecting faces",
                 "x": (col + 0.5) / M, "y": top[1] + 0.01, "xref": "paper", "yref": "paper", "showarrow": False,
                 "yanchor": "bottom", "font": {"size": 13}} for col, name in enumerate(stacks)]

    frames = []
    for k in range(K):
        update = [{axis: typed_array(q[name][k][c]) for c, axis in enumerate("xyz")} for name in stacks]
        update += [_highlight(q[name][k], F, intersections[name][k]) for name in stacks]
        frames.append({"name": str(k), "data": update, "traces": list(range(2 * M)),
                       "layout": {"annotations": method_labels(k) + annotations}})
    step_args = {"mode": "immediate", "frame": {"duration": 0, "redraw": True}, "transition": {"duration": 0}}
    slider = {"active": 0, "x": 0.15, "len": 0.85, "y": 1.0, "yanchor": "bottom", "pad": {"t": 0, "b": 10},
              "currentvalue": {"prefix": "t = ", "font": {"size": 13}},
              "steps": [{"method": "animate", "label": f"{t:.2f}", "args": [[str(k)], step_args]}
                        for k, t in enumerate(times)]}
    play = {"frame": {"duration": 1000.0 / fps, "redraw": True}, "fromcurrent": True, "transition": {"duration": 0},
            "mode": "immediate"}
    base, highlight = list(range(M)), list(range(M, 2 * M))
    menus = [
        {"type": "buttons", "direction": "left", "x": 0.0, "y": 1.02, "xanchor": "left", "yanchor": "bottom",
         "pad": {"r": 8, "t": 0}, "showactive": False,
         "buttons": [{"label": "▶ play", "method": "animate", "args": [None, play]},
                     {"label": "❚❚ pause", "method": "animate", "args": [[None], step_args]}]},
        {"type": "buttons", "x": 1.0, "y": 1.14, "xanchor": "right", "yanchor": "bottom",
         "showactive": True, "active": -1,
         "buttons": [{"label": "highlight self-intersections", "method": "restyle",
                      # on: red faces shown, surfaces translucent (intersections are half buried); off: back
                      "args": [{"visible": [True] * (2 * M), "opacity": [1.0] * M + [0.35] * M}, highlight + base],
                      "args2": [{"visible": [False] * M + [True] * M, "opacity": [1.0] * (2 * M)},
                                highlight + base]}]},
    ]
    layout = {"title": {"text": title, "x": 0.01, "xanchor": "left", "y": 0.985, "yanchor": "top",
                        "font": {"size": 15}},
              "margin": {"l": 10, "r": 10, "t": 150, "b": 10}, "height": 860 if R else 640,
              "paper_bgcolor": "white", "showlegend": False, "sliders": [slider], "updatemenus": menus,
              "annotations": method_labels(0) + annotations, **layout_scenes}
    return {"data": data, "layout": layout, "frames": frames}, scenes


def write_viewer(path, morphs, faces, **options):
    """Write the viewer page (see :func:`viewer_figure` for ``options``) atomically.

    Parameters
    ----------
    path : str or Path
        ``.html``; plotly.js is embedded (about 4.8 MB), the page needs no network.
    morphs : dict of str -> (K, n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    Path
    """
    import plotly.io as pio

    path = Path(path)
    try:
        figure, scenes = viewer_figure(morphs, faces, **options)
    except MorphlibError as error:
        raise MorphlibError(f"{path}: {error}") from None
    script = _SYNC_JS.replace("__SCENES__", json.dumps(scenes)).replace("__FRAMES__", str(len(figure["frames"])))
    html = pio.to_html(figure, include_plotlyjs=True, full_html=True, validate=False, auto_play=False,
                       div_id="viewer", post_script=script, default_width="100%", default_height=figure["layout"]["height"],
                       config={"displaylogo": False, "responsive": True, "scrollZoom": True})
    heading = re.sub(r"<[^>]+>", "", options.get("title") or "") or "morphlib viewer"
    html = html.replace("<head>", f"<head><title>{escape(heading)}</title>", 1)
    with atomic_output(path) as tmp:
        Path(tmp).write_text(html, encoding="utf-8")
    return path

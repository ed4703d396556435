"""Landmark picking page: one self-contained HTML page for choosing the landmark pairs of a mesh
outside the database (``morphlib landmarks``), read back by ``morphlib morph --landmarks``.

The page shows the database template (left) and the input mesh (right) with plotly (``Mesh3d``
traces; plotly.js is embedded, so the page opens offline), and a table of the pairs. How it is used:

- a click on a mesh snaps to the vertex of the clicked triangle nearest to the click (plotly's
  pick) and sets that side of the *active* pair (highlighted row). With no active pair, a click
  starts a new pair named by the "next name" box and makes it active; once both sides are set it
  is done (no longer active). Clicking a pair's number (or its dot) makes it active: the next
  clicks then move its template and/or input vertex; clicking the number again, or ``Esc``, ends
  the move. A vertex already used by another pair on the same side is refused (the file would be
  rejected by :func:`morphlib.foreign.landmarks.read_landmarks`);
- pairs are numbered coloured dots on both meshes (number = row, same colour on both sides);
- ``✕`` deletes a pair; names are edited in the table;
- left/right: :func:`mirror_name` swaps the words ``left`` and ``right`` in a name, whatever their
  case (``left_ear`` ↔ ``right_ear``, ``EarLeft`` ↔ ``EarRight``). After a pair whose name has a
  side is done, the next name suggested is its counterpart when no pair has that name yet; a row's
  ``⇄`` button starts the counterpart pair at once; "swap left/right in all names" renames every
  pair (for names given from the viewer's side: the convention is the character's own side, see
  :mod:`morphlib.foreign.landmarks`);
- each done pair shows its residual after the least-squares similarity transform (Umeyama / Horn,
  no reflection) of the template points onto the input points of all done pairs (at least 3), in
  the input mesh's units and in % of its bounding-box diagonal; a residual above 3 times the median
  and above 1 % of the diagonal is marked red (a wrong pair stands out);
- "download JSON" saves ``{"pairs": [[template, input], ...], "names": [...]}`` (the done pairs),
  the layout :func:`morphlib.foreign.landmarks.read_landmarks` reads.

Meshes are sent whole (float32 coordinates, 16- or 32-bit face indices, base64): a 30k-vertex mesh
adds about 1 MB to the 4.8 MB of plotly.js, and plotly draws and picks it at interactive rates, so
nothing is decimated and every vertex can be picked.

The JavaScript exposes ``window.morphlibPicker`` (state, a pick at a vertex, the JSON, the fit and
the screen position of a vertex) for the browser test.
"""

import json
import re
from html import escape
from pathlib import Path

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.io.meshfiles import atomic_output
from morphlib.output.viewer import _eye, typed_array

#: colours of the pairs' dots, cycled (pair k has colour k mod 10)
PAIR_COLOURS = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6", "#9a6324",
                "#000075", "#808000"]
TEMPLATE_COLOUR = "#c9c2b8"
INPUT_COLOUR = "#b8c4d0"
#: fewest done pairs for the similarity fit (3 points fix a similarity; fewer give no residual)
MIN_FIT_PAIRS = 3


def mirror_name(name):
    """``name`` with the words ``left`` and ``right`` swapped, case kept (``Left_ear`` -> ``Right_ear``).

    The page's JavaScript ``mirrorName`` does the same (checked by the browser test).

    Parameters
    ----------
    name : str

    Returns
    -------
    str
    """
    def swap(match):
        word = match.group(0)
        other = "right" if word.lower() == "left" else "left"
        if word.isupper():
            return other.upper()
        return other.capitalize() if word[0].isupper() else other

    return re.sub(r"left|right", swap, name, flags=re.IGNORECASE)


def similarity_fit(P, Q):
    """Least-squares similarity ``Q ≈ s · P @ R.T + t`` by Horn's quaternion method, no reflection.

    The same fit as :func:`morphlib.geometry.align.similarity_transform` (Umeyama), computed the way the
    page's JavaScript does it: ``R`` from the eigenvector of the largest eigenvalue of Horn's
    symmetric 4×4 matrix, ``s = Σ (R p̃)·q̃ / Σ |p̃|²`` over the centred points.

    Parameters
    ----------
    P, Q : (k, 3) float64
        Corresponding points, ``k >= 3``.

    Returns
    -------
    M : (4, 4) float64
        Homogeneous matrix with ``[Q, 1]^T ≈ M @ [P, 1]^T``.
    """
    P, Q = np.asarray(P, dtype=np.float64), np.asarray(Q, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3 or len(P) < MIN_FIT_PAIRS:
        raise MorphlibError(f"similarity fit: need two (k, 3) point sets with k >= {MIN_FIT_PAIRS}, "
                            f"got {P.shape} and {Q.shape}")
    mp, mq = P.mean(0), Q.mean(0)
    X, Y = P - mp, Q - mq
    S = X.T @ Y  # S[a, b] = sum_i x_a y_b
    (xx, xy, xz), (yx, yy, yz), (zx, zy, zz) = S
    N = np.array([[xx + yy + zz, yz - zy, zx - xz, xy - yx],
                  [yz - zy, xx - yy - zz, xy + yx, zx + xz],
                  [zx - xz, xy + yx, -xx + yy - zz, yz + zy],
                  [xy - yx, zx + xz, yz + zy, -xx - yy + zz]])
    w, v = np.linalg.eigh(N)
    R = _quaternion_matrix(v[:, np.argmax(w)])
    s = float(np.sum((X @ R.T) * Y) / max(np.sum(X * X), 1e-300))
    M = np.eye(4)
    M[:3, :3] = s * R
    M[:3, 3] = mq - s * R @ mp
    return M


def _quaternion_matrix(q):
    """Rotation matrix ``(3, 3)`` of a quaternion ``(w, x, y, z)`` (normalised here)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])


def pair_residuals(P, Q):
    """Residual of each pair after the similarity fit of ``P`` onto ``Q`` (what the page shows).

    Parameters
    ----------
    P : (k, 3) float64
        Template points of the pairs.
    Q : (k, 3) float64
        Input points of the pairs.

    Returns
    -------
    (k,) float64
        ``|s R p_i + t - q_i|`` in the units of ``Q``; NaN everywhere when ``k < 3``.
    """
    P, Q = np.asarray(P, dtype=np.float64).reshape(-1, 3), np.asarray(Q, dtype=np.float64).reshape(-1, 3)
    if len(P) < MIN_FIT_PAIRS:
        return np.full(len(P), np.nan)
    M = similarity_fit(P, Q)
    return np.linalg.norm(P @ M[:3, :3].T + M[:3, 3] - Q, axis=1)


def _mesh_payload(V, F, name):
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    dtype = np.uint16 if len(V) <= np.iinfo(np.uint16).max else np.uint32
    return {"name": name, "n": int(len(V)), "diagonal": float(np.linalg.norm(V.max(0) - V.min(0))),
            "xyz": typed_array(V.astype(np.float32)), "faces": typed_array(F.astype(dtype))}


def picker_payload(template_V, template_F, input_V, input_F, pairs=None, names=None, template_name="template",
                   input_name="input", database="", up="y"):
    """The data the page embeds (a JSON-able dict).

    Parameters
    ----------
    template_V : (n, 3) float64
    template_F : (m, 3) int64
    input_V : (p, 3) float64
    input_F : (q, 3) int64
    pairs : (L, 2) int64, optional
        Preloaded ``[template, input]`` vertex pairs (already validated).
    names : list of str, optional
        Their names (default ``landmark_1``, ...).
    template_name, input_name, database : str
        Shown on the page and written into the downloaded file's name.
    up : {"x", "y", "z"}
        Up axis of the initial views.

    Returns
    -------
    dict
    """
    pairs = np.zeros((0, 2), dtype=np.int64) if pairs is None else np.asarray(pairs, dtype=np.int64)
    if names is None:
        names = [f"landmark_{k + 1}" for k in range(len(pairs))]
    if len(names) != len(pairs):
        raise MorphlibError(f"picker: {len(names)} names for {len(pairs)} pairs")
    stem = Path(input_name).stem or "input"
    return {"template": _mesh_payload(template_V, template_F, template_name),
            "input": _mesh_payload(input_V, input_F, input_name),
            "pairs": pairs.tolist(), "names": [str(n) for n in names], "colours": PAIR_COLOURS,
            "meshColours": [TEMPLATE_COLOUR, INPUT_COLOUR], "database": str(database),
            "download": f"{stem}_landmarks.json", "camera": _eye(up, 30.0, 15.0, distance=3.2), "minFit": MIN_FIT_PAIRS}


def math_js():
    """The page's pure JavaScript (``morphlibMath``: ``mirrorName``, ``similarityFit``, ``pairResiduals``),
    the counterparts of :func:`mirror_name`, :func:`similarity_fit` and :func:`pair_residuals`."""
    return _MATH.replace("__MINFIT__", str(MIN_FIT_PAIRS))


def picker_html(payload, title="morphlib landmarks"):
    """The page (str): plotly.js, the data and the picker's script inlined."""
    from plotly.offline import get_plotlyjs

    data = json.dumps(payload, separators=(",", ":")).replace("</", "<\\/")
    return (_PAGE.replace("__TITLE__", escape(title))
            .replace("__PLOTLYJS__", get_plotlyjs().replace("</script", "<\\/script"))
            .replace("__DATA__", data)
            .replace("__SCRIPT__", math_js() + _SCRIPT))


def write_picker(path, template_V, template_F, input_V, input_F, title=None, **options):
    """Write the picking page atomically (see :func:`picker_payload` for ``options``).

    Parameters
    ----------
    path : str or Path
        ``.html``.
    template_V : (n, 3) float64
    template_F : (m, 3) int64
    input_V : (p, 3) float64
    input_F : (q, 3) int64
    title : str, optional

    Returns
    -------
    Path
    """
    path = Path(path)
    payload = picker_payload(template_V, template_F, input_V, input_F, **options)
    title = title or f"landmarks: {payload['template']['name']} ↔ {payload['input']['name']}"
    with atomic_output(path) as tmp:
        Path(tmp).write_text(picker_html(payload, title), encoding="utf-8")
    return path


_PAGE = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
body { margin: 0; font: 13px sans-serif; display: flex; height: 100vh; }
#picker { flex: 1; min-width: 0; }
#panel { width: 470px; padding: 8px 10px; overflow-y: auto; border-left: 1px solid #ccc; box-sizing: border-box; }
#panel h1 { font-size: 15px; margin: 2px 0 6px; }
#panel p { margin: 4px 0; color: #444; }
#status { min-height: 2.6em; padding: 4px; background: #f4f4f4; margin: 6px 0; }
#pairs { border-collapse: collapse; width: 100%; }
#pairs td, #pairs th { padding: 2px 3px; border-bottom: 1px solid #e4e4e4; text-align: left; }
#pairs tr.active { background: #fff3b0; }
#pairs tr.bad td.residual { color: #d00000; font-weight: bold; }
#pairs input { width: 150px; }
.num { display: inline-block; min-width: 20px; text-align: center; color: white; border-radius: 9px;
       cursor: pointer; font-weight: bold; }
button { font-size: 12px; }
</style>
<script>__PLOTLYJS__</script>
</head><body>
<div id="picker"></div>
<div id="panel">
<h1>__TITLE__</h1>
<p>Click the template (left) and the input (right) to add a pair; click a pair's number or dot to move
it (then click the meshes again; Esc ends the move). Names: left/right are the character's own sides.</p>
<p>next name <input id="next-name" size="18"> <button id="swap-all">swap left/right in all names</button></p>
<p><button id="download">download JSON</button> <span id="fit"></span></p>
<div id="status"></div>
<table id="pairs"><thead><tr><th>#</th><th>name</th><th>template</th><th>input</th>
<th>residual</th><th></th></tr></thead><tbody></tbody></table>
</div>
<script type="application/json" id="picker-data">__DATA__</script>
<script>__SCRIPT__</script>
</body></html>
"""

_MATH = r"""
var morphlibMath = (function () {
  'use strict';
  var MIN_FIT = __MINFIT__;
  function mirrorName(name) {
    return name.replace(/left|right/gi, function (w) {
      var other = w.toLowerCase() === 'left' ? 'right' : 'left';
      if (w === w.toUpperCase()) return other.toUpperCase();
      return w[0] === w[0].toUpperCase() ? other[0].toUpperCase() + other.slice(1) : other;
    });
  }
  // ---- similarity fit (Horn's quaternion method; morphlib.output.picker.similarity_fit) -----------------
  function jacobiEigen(A) {
    var n = 4, V = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], a = A.map(function (r) { return r.slice(); });
    for (var sweep = 0; sweep < 60; sweep++) {
      var off = 0, p, q, r;
      for (p = 0; p < n; p++) for (q = p + 1; q < n; q++) off += a[p][q] * a[p][q];
      if (off < 1e-30 * (1 + a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2] + a[3][3] * a[3][3])) break;
      for (p = 0; p < n; p++) for (q = p + 1; q < n; q++) {
        if (a[p][q] === 0) continue;
        var theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
        var t = (theta >= 0 ? 1 : -1) / (Math.abs(theta) + Math.sqrt(theta * theta + 1));
        var c = 1 / Math.sqrt(t * t + 1), s = t * c;
        for (r = 0; r < n; r++) {
          var arp = a[r][p], arq = a[r][q];
          a[r][p] = c * arp - s * arq; a[r][q] = s * arp + c * arq;
        }
        for (r = 0; r < n; r++) {
          var apr = a[p][r], aqr = a[q][r];
          a[p][r] = c * apr - s * aqr; a[q][r] = s * apr + c * aqr;
        }
        for (r = 0; r < n; r++) {
          var vrp = V[r][p], vrq = V[r][q];
          V[r][p] = c * vrp - s * vrq; V[r][q] = s * vrp + c * vrq;
        }
      }
    }
    return {values: [a[0][0], a[1][1], a[2][2], a[3][3]], vectors: V};
  }
  function similarityFit(P, Q) {
    // P, Q: arrays of [x, y, z]; returns {M: 4x4 rows, with Q ~ s R P + t}
    var k = P.length, mp = [0, 0, 0], mq = [0, 0, 0], i, a, b;
    for (i = 0; i < k; i++) for (a = 0; a < 3; a++) { mp[a] += P[i][a] / k; mq[a] += Q[i][a] / k; }
    var S = [[0, 0, 0], [0, 0, 0], [0, 0, 0]], xx2 = 0;
    var X = P.map(function (p) { return [p[0] - mp[0], p[1] - mp[1], p[2] - mp[2]]; });
    var Y = Q.map(function (q) { return [q[0] - mq[0], q[1] - mq[1], q[2] - mq[2]]; });
    for (i = 0; i < k; i++) {
      for (a = 0; a < 3; a++) { xx2 += X[i][a] * X[i][a]; for (b = 0; b < 3; b++) S[a][b] += X[i][a] * Y[i][b]; }
    }
    var xx = S[0][0], xy = S[0][1], xz = S[0][2], yx = S[1][0], yy = S[1][1], yz = S[1][2],
        zx = S[2][0], zy = S[2][1], zz = S[2][2];
    var N = [[xx + yy + zz, yz - zy, zx - xz, xy - yx],
             [yz - zy, xx - yy - zz, xy + yx, zx + xz],
             [zx - xz, xy + yx, -xx + yy - zz, yz + zy],
             [xy - yx, zx + xz, yz + zy, -xx - yy + zz]];
    var e = jacobiEigen(N), best = 0;
    for (i = 1; i < 4; i++) if (e.values[i] > e.values[best]) best = i;
    var qw = e.vectors[0][best], qx = e.vectors[1][best], qy = e.vectors[2][best], qz = e.vectors[3][best];
    var ql = Math.hypot(qw, qx, qy, qz); qw /= ql; qx /= ql; qy /= ql; qz /= ql;
    var R = [[qw * qw + qx * qx - qy * qy - qz * qz, 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
             [2 * (qx * qy + qw * qz), qw * qw - qx * qx + qy * qy - qz * qz, 2 * (qy * qz - qw * qx)],
             [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), qw * qw - qx * qx - qy * qy + qz * qz]];
    var num = 0;
    for (i = 0; i < k; i++) for (a = 0; a < 3; a++) num += (R[a][0] * X[i][0] + R[a][1] * X[i][1] + R[a][2] * X[i][2]) * Y[i][a];
    var s = num / Math.max(xx2, 1e-300);
    var M = [[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]];
    for (a = 0; a < 3; a++) {
      for (b = 0; b < 3; b++) M[a][b] = s * R[a][b];
      M[a][3] = mq[a] - s * (R[a][0] * mp[0] + R[a][1] * mp[1] + R[a][2] * mp[2]);
    }
    return M;
  }
  function pairResiduals(P, Q) {
    if (P.length < MIN_FIT) return P.map(function () { return NaN; });
    var M = similarityFit(P, Q);
    return P.map(function (p, i) {
      var d = [0, 1, 2].map(function (a) { return M[a][0] * p[0] + M[a][1] * p[1] + M[a][2] * p[2] + M[a][3] - Q[i][a]; });
      return Math.hypot(d[0], d[1], d[2]);
    });
  }
  return {mirrorName: mirrorName, similarityFit: similarityFit, pairResiduals: pairResiduals};
})();
"""

_SCRIPT = r"""
(function () {
  'use strict';
  var D = JSON.parse(document.getElementById('picker-data').textContent);
  var mirrorName = morphlibMath.mirrorName, similarityFit = morphlibMath.similarityFit,
      pairResiduals = morphlibMath.pairResiduals;
  var SIDES = ['template', 'input'];
  function decode(spec) {
    var bytes = Uint8Array.from(atob(spec.bdata), function (c) { return c.charCodeAt(0); });
    var T = {f4: Float32Array, u2: Uint16Array, u4: Uint32Array}[spec.dtype];
    return new T(bytes.buffer);
  }
  var mesh = SIDES.map(function (side) {
    var m = D[side], xyz = decode(m.xyz), f = decode(m.faces), n = m.n, k;
    var x = new Float32Array(n), y = new Float32Array(n), z = new Float32Array(n);
    for (k = 0; k < n; k++) { x[k] = xyz[3 * k]; y[k] = xyz[3 * k + 1]; z[k] = xyz[3 * k + 2]; }
    var nf = f.length / 3, I = new Uint32Array(nf), J = new Uint32Array(nf), K = new Uint32Array(nf);
    var N = new Float64Array(3 * n);
    for (k = 0; k < nf; k++) {
      var a = f[3 * k], b = f[3 * k + 1], c = f[3 * k + 2];
      I[k] = a; J[k] = b; K[k] = c;
      var ux = x[b] - x[a], uy = y[b] - y[a], uz = z[b] - z[a], vx = x[c] - x[a], vy = y[c] - y[a], vz = z[c] - z[a];
      var nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
      [a, b, c].forEach(function (v) { N[3 * v] += nx; N[3 * v + 1] += ny; N[3 * v + 2] += nz; });
    }
    for (k = 0; k < n; k++) {
      var l = Math.hypot(N[3 * k], N[3 * k + 1], N[3 * k + 2]) || 1;
      N[3 * k] /= l; N[3 * k + 1] /= l; N[3 * k + 2] /= l;
    }
    return {x: x, y: y, z: z, i: I, j: J, k: K, normals: N, n: n, diagonal: m.diagonal, name: m.name};
  });

  // ---- state -------------------------------------------------------------------------------
  var pairs = D.pairs.map(function (p, k) { return {name: D.names[k], v: [p[0], p[1]], fresh: false}; });
  var active = -1;
  var residuals = [];
  var gd = document.getElementById('picker');
  var nextName = document.getElementById('next-name');

  function done(p) { return p.v[0] !== null && p.v[1] !== null; }
  function hasName(name) { return pairs.some(function (p) { return p.name === name; }); }
  function defaultName() {
    var k = pairs.length + 1;
    while (hasName('landmark_' + k)) k++;
    return 'landmark_' + k;
  }
  function suggest(after) {
    var m = after !== undefined ? mirrorName(after) : null;
    nextName.value = (m !== null && m !== after && !hasName(m)) ? m : defaultName();
  }
  function status(text) { document.getElementById('status').textContent = text; }

  function point(side, v) { var m = mesh[side]; return [m.x[v], m.y[v], m.z[v]]; }

  // ---- plot --------------------------------------------------------------------------------
  var lighting = {ambient: 0.5, diffuse: 0.7, specular: 0.1, roughness: 0.6, fresnel: 0.1};
  var traces = mesh.map(function (m, s) {
    return {type: 'mesh3d', name: SIDES[s], scene: s ? 'scene2' : 'scene', x: m.x, y: m.y, z: m.z, i: m.i, j: m.j,
            k: m.k, color: D.meshColours[s], flatshading: false, lighting: lighting, hoverinfo: 'none',
            showscale: false};
  });
  mesh.forEach(function (m, s) {
    traces.push({type: 'scatter3d', name: SIDES[s] + ' dots', scene: s ? 'scene2' : 'scene', mode: 'markers+text',
                 x: [], y: [], z: [], text: [], textposition: 'top center', hoverinfo: 'none',
                 textfont: {size: 14, color: '#111'}, marker: {size: 7, color: [], line: {width: 1, color: '#fff'}}});
  });
  function scene(domain) {
    var hidden = {visible: false, showspikes: false};
    return {domain: {x: domain, y: [0, 0.94]}, camera: D.camera, aspectmode: 'data', dragmode: 'orbit',
            hovermode: 'closest', xaxis: hidden, yaxis: hidden, zaxis: hidden};
  }
  var layout = {margin: {l: 0, r: 0, t: 44, b: 0}, showlegend: false, paper_bgcolor: 'white',
                scene: scene([0, 0.5]), scene2: scene([0.5, 1]),
                annotations: [0, 1].map(function (s) {
                  return {text: '<b>' + SIDES[s] + '</b> (' + mesh[s].n + ' vertices)<br>' +
                          mesh[s].name.replace(/</g, '&lt;'), x: s ? 0.75 : 0.25, y: 1, xref: 'paper', yref: 'paper', showarrow: false,
                          yanchor: 'top', font: {size: 13}};
                })};

  function dotTraces() {
    var update = {x: [], y: [], z: [], text: [], 'marker.color': []};
    [0, 1].forEach(function (s) {
      var m = mesh[s], lift = 0.004 * m.diagonal, X = [], Y = [], Z = [], T = [], C = [];
      pairs.forEach(function (p, k) {
        var v = p.v[s];
        if (v === null) { X.push(null); Y.push(null); Z.push(null); }
        else {
          X.push(m.x[v] + lift * m.normals[3 * v]); Y.push(m.y[v] + lift * m.normals[3 * v + 1]);
          Z.push(m.z[v] + lift * m.normals[3 * v + 2]);
        }
        T.push(String(k + 1)); C.push(D.colours[k % D.colours.length]);
      });
      update.x.push(X); update.y.push(Y); update.z.push(Z); update.text.push(T); update['marker.color'].push(C);
    });
    return update;
  }

  // ---- table ---------------------------------------------------------------------------------
  function render() {
    var P = [], Q = [], idx = [];
    pairs.forEach(function (p, k) { if (done(p)) { P.push(point(0, p.v[0])); Q.push(point(1, p.v[1])); idx.push(k); } });
    var r = pairResiduals(P, Q);
    residuals = pairs.map(function () { return null; });
    idx.forEach(function (k, i) { residuals[k] = isNaN(r[i]) ? null : r[i]; });
    var sorted = r.filter(function (x) { return !isNaN(x); }).sort(function (a, b) { return a - b; });
    var median = sorted.length ? sorted[Math.floor((sorted.length - 1) / 2)] : 0;
    var diag = mesh[1].diagonal;
    var rms = sorted.length ? Math.sqrt(sorted.reduce(function (a, x) { return a + x * x; }, 0) / sorted.length) : null;
    document.getElementById('fit').textContent = rms === null
      ? idx.length + ' pairs done (residuals from ' + D.minFit + ')'
      : idx.length + ' pairs done, RMS residual ' + (100 * rms / diag).toFixed(2) + ' % of the diagonal';
    var body = document.querySelector('#pairs tbody');
    body.innerHTML = '';
    pairs.forEach(function (p, k) {
      var tr = document.createElement('tr'), res = residuals[k];
      var bad = res !== null && res > 3 * median && res > 0.01 * diag;
      tr.className = (k === active ? 'active' : '') + (bad ? ' bad' : '');
      tr.dataset.pair = k;
      tr.innerHTML = '<td><span class="num" style="background:' + D.colours[k % D.colours.length] + '">' + (k + 1) +
        '</span></td><td><input class="name"></td><td>' + (p.v[0] === null ? '–' : p.v[0]) + '</td><td>' +
        (p.v[1] === null ? '–' : p.v[1]) + '</td><td class="residual">' +
        (res === null ? '' : res.toPrecision(3) + ' (' + (100 * res / diag).toFixed(1) + ' %)') +
        '</td><td><button class="mirror" title="start the left/right counterpart pair">⇄</button> ' +
        '<button class="delete" title="delete this pair">✕</button></td>';
      var input = tr.querySelector('input.name');
      input.value = p.name;
      input.addEventListener('change', function () { p.name = input.value.trim() || p.name; render(); });
      tr.querySelector('.num').addEventListener('click', function () { select(k); });
      tr.querySelector('.mirror').addEventListener('click', function () { mirror(k); });
      tr.querySelector('.delete').addEventListener('click', function () { remove(k); });
      body.appendChild(tr);
    });
    return Plotly.restyle(gd, dotTraces(), [2, 3]);
  }

  // ---- actions ---------------------------------------------------------------------------------
  function select(k) {
    active = (k === active) ? -1 : k;
    if (active >= 0) { pairs[active].fresh = false; status('moving pair ' + (k + 1) + ' (' + pairs[k].name + '): click the template and/or the input'); }
    else status('');
    return render();
  }
  function pick(side, vertex) {
    vertex = Number(vertex);
    var other = pairs.findIndex(function (p, k) { return k !== active && p.v[side] === vertex; });
    if (other >= 0) {
      status(SIDES[side] + ' vertex ' + vertex + ' is already in pair ' + (other + 1) + ' (' + pairs[other].name +
             '); click its number to move it');
      return Promise.resolve(false);
    }
    if (active < 0) {
      pairs.push({name: nextName.value.trim() || defaultName(), v: [null, null], fresh: true});
      active = pairs.length - 1;
    }
    var p = pairs[active], k = active;
    p.v[side] = vertex;
    if (p.fresh && done(p)) {
      p.fresh = false;
      active = -1;
      status('pair ' + (k + 1) + ' (' + p.name + ') done');
      suggest(p.name);
    } else if (p.fresh) {
      status('pair ' + (k + 1) + ' (' + p.name + '): now click the ' + SIDES[1 - side]);
    } else {
      status('pair ' + (k + 1) + ' (' + p.name + ') moved: ' + SIDES[side] + ' vertex ' + vertex);
    }
    return render().then(function () { return true; });
  }
  function remove(k) {
    var name = pairs[k].name;
    pairs.splice(k, 1);
    if (active === k) active = -1; else if (active > k) active--;
    if (/^landmark_[0-9]+$/.test(nextName.value)) suggest();
    status('deleted pair ' + (k + 1) + ' (' + name + ')');
    return render();
  }
  function mirror(k) {
    var name = mirrorName(pairs[k].name);
    if (name === pairs[k].name) { status(pairs[k].name + ' has no left or right in its name'); return Promise.resolve(); }
    var existing = pairs.findIndex(function (p) { return p.name === name; });
    if (existing >= 0) return existing === active ? render() : select(existing);
    pairs.push({name: name, v: [null, null], fresh: true});
    active = pairs.length - 1;
    status('pair ' + pairs.length + ' (' + name + '): click the template and the input');
    return render();
  }
  function swapAll() {
    pairs.forEach(function (p) { p.name = mirrorName(p.name); });
    nextName.value = mirrorName(nextName.value);
    status('left and right swapped in every name');
    return render();
  }
  function exported() {
    var kept = pairs.filter(done);
    return {pairs: kept.map(function (p) { return [p.v[0], p.v[1]]; }), names: kept.map(function (p) { return p.name; }),
            _comment: 'morphlib landmarks: [database template vertex, input mesh vertex] pairs; template ' +
                      mesh[0].name + ', input ' + mesh[1].name + (D.database ? ', database ' + D.database : '')};
  }
  function download() {
    var data = exported(), left = pairs.length - data.pairs.length;
    var blob = new Blob([JSON.stringify(data, null, 1) + '\n'], {type: 'application/json'});
    var a = document.createElement('a');
    a.href = URL.createObjectURL(blob);
    a.download = D.download;
    document.body.appendChild(a); a.click(); a.remove();
    setTimeout(function () { URL.revokeObjectURL(a.href); }, 1000);
    status('saved ' + data.pairs.length + ' pairs as ' + D.download + (left ? ' (' + left + ' unfinished left out)' : '') +
           (data.pairs.length < 4 ? '; morphlib morph needs at least 4' : ''));
  }
  function project(side, vertex) {
    // page coordinates (CSS pixels) of a vertex, from the scene's camera (as plotly places its hover labels)
    var sc = gd._fullLayout[side ? 'scene2' : 'scene']._scene, cam = sc.glplot.cameraParams, ds = sc.dataScale;
    var v = [mesh[side].x[vertex] * ds[0], mesh[side].y[vertex] * ds[1], mesh[side].z[vertex] * ds[2], 1];
    function mul(m, u) {
      return [0, 1, 2, 3].map(function (r) { return m[r] * u[0] + m[4 + r] * u[1] + m[8 + r] * u[2] + m[12 + r] * u[3]; });
    }
    var p = mul(cam.projection, mul(cam.view, mul(cam.model, v)));
    var box = sc.container.getBoundingClientRect();
    return [box.left + (0.5 + 0.5 * p[0] / p[3]) * box.width, box.top + (0.5 - 0.5 * p[1] / p[3]) * box.height, p[2] / p[3]];
  }

  // a click is a press and release that did not move (a drag turns the view)
  var pressed = null, candidate = null;
  gd.addEventListener('mousedown', function (e) { pressed = [e.clientX, e.clientY]; candidate = null; }, true);
  gd.addEventListener('mouseup', function (e) {
    var c = candidate, still = pressed && Math.hypot(e.clientX - pressed[0], e.clientY - pressed[1]) < 5;
    pressed = null; candidate = null;
    if (c && still) {
      if (c.dot) select(c.pair); else pick(c.side, c.vertex);
    }
  }, true);
  document.addEventListener('keydown', function (e) {
    if (e.key === 'Escape' && active >= 0) select(active);
  });
  document.getElementById('download').addEventListener('click', download);
  document.getElementById('swap-all').addEventListener('click', swapAll);

  var ready = Plotly.newPlot(gd, traces, layout, {displaylogo: false, responsive: true, scrollZoom: true})
    .then(function () {
      gd.on('plotly_click', function (event) {
        if (!pressed || !event.points || !event.points.length) return;
        var pt = event.points[0], c = pt.curveNumber;
        candidate = c < 2 ? {side: c, vertex: pt.pointNumber} : {dot: true, pair: pt.pointNumber};
      });
      gd.on('plotly_hover', function (event) {
        var pt = event.points && event.points[0];
        if (pt && pt.curveNumber < 2 && !pressed) gd.title = SIDES[pt.curveNumber] + ' vertex ' + pt.pointNumber;
      });
      suggest();
      return render();
    });
  window.morphlibPicker = {
    ready: false, pick: pick, select: select, remove: remove, mirror: mirror, swapAll: swapAll,
    exported: exported, download: download, mirrorName: mirrorName, similarityFit: similarityFit,
    pairResiduals: pairResiduals, project: project,
    state: function () {
      return {pairs: pairs.map(function (p) { return {name: p.name, v: p.v.slice()}; }), active: active,
              residuals: residuals.slice(), nextName: nextName.value};
    }
  };
  ready.then(function () { window.morphlibPicker.ready = true; });
})();
"""

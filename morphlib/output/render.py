"""Headless mesh rendering: an orthographic numpy z-buffer rasteriser with smooth shading.

No OpenGL and no per-pixel Python loops: faces are bucketed by the size of their screen bounding
box, each bucket is rasterised in numpy batches (barycentric tests on the bounding-box pixels)
and depth is resolved with one sort over all fragments. A 10k-vertex mesh renders at 320x320 in
a fraction of a second.

Conventions: images are ``(H, W, 3) uint8``; colours are RGB floats in ``[0, 1]``; a
:class:`Camera` is orthographic and frames a world-space box, so one camera shared by several
renders keeps their scale and position comparable (morph strips, method comparisons).
"""

import importlib.util
import os

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.geometry.mesh import as_mesh_arrays, face_and_vertex_normals
from morphlib.io.meshfiles import atomic_output

DEFAULT_COLOR = (0.72, 0.76, 0.86)
BACK_COLOR = (0.86, 0.70, 0.58)
DEFAULT_LIGHT = (-0.45, 0.65, 0.85)

_UP_AXES = {"x": 0, "y": 1, "z": 2}
# right-hand screen axis at azimuth 0 for each up axis (camera looks at the model "from the front")
_RIGHT_AXIS = {0: 1, 1: 0, 2: 0}
_MAX_FRAGMENTS = 1 << 21


def _parse_up(up):
    if isinstance(up, str):
        name = up.strip().lower()
        sign = -1.0 if name.startswith("-") else 1.0
        axis = _UP_AXES.get(name.lstrip("+-"))
        if axis is None:
            raise MorphlibError(f"render: unknown up axis {up!r} (use x, y, z, -x, -y or -z)")
        u = np.zeros(3)
        u[axis] = sign
        r = np.zeros(3)
        r[_RIGHT_AXIS[axis]] = 1.0
        return u, r
    u = np.asarray(up, dtype=float)
    if u.shape != (3,) or not np.linalg.norm(u) > 0:
        raise MorphlibError(f"render: up must be an axis name or a non-zero 3-vector, got {up!r}")
    u = u / np.linalg.norm(u)
    r = np.eye(3)[int(np.argmin(np.abs(u)))]
    r = r - (r @ u) * u
    return u, r / np.linalg.norm(r)


def view_rotation(azimuth=30.0, elevation=15.0, up="y"):
    """Rotation from world to camera coordinates.

    Parameters
    ----------
    azimuth, elevation : float
        Degrees. The camera turns by ``azimuth`` about the up axis (counter-clockwise seen from
        above) and rises by ``elevation`` above the horizontal plane.
    up : {"x", "y", "z", "-x", "-y", "-z"} or (3,) array_like
        World direction that appears upwards on screen.

    Returns
    -------
    R : (3, 3) float64
        Rows are the camera's right, up and towards-viewer axes in world coordinates; camera
        coordinates are ``V @ R.T`` (x right, y up, z towards the viewer, so larger z is nearer).
    """
    u, r0 = _parse_up(up)
    t0 = np.cross(r0, u)  # towards the viewer at azimuth 0 (right x up = towards viewer)
    az, el = np.radians(azimuth), np.radians(elevation)
    d = np.cos(el) * (np.cos(az) * t0 + np.sin(az) * r0) + np.sin(el) * u
    right = np.cross(u, d)
    if np.linalg.norm(right) < 1e-9:  # looking straight along the up axis
        right = np.cos(az) * r0 - np.sin(az) * t0
    right /= np.linalg.norm(right)
    cam_up = np.cross(d, right)
    return np.stack([right, cam_up / np.linalg.norm(cam_up), d])


class Camera:
    """Orthographic camera that frames a fixed world-space region.

    Parameters
    ----------
    rotation : (3, 3) array_like
        World-to-camera rotation (see :func:`view_rotation`).
    center : (2,) array_like
        Camera-plane point (camera x, y) that maps to the image centre.
    half_extent : (2,) array_like
        Half width and half height (world units) of the region that must be visible; the image
        scale is chosen at render time so that the region fits the requested image size.
    margin : float
        Fraction of the image width / height left empty on each side.
    """

    def __init__(self, rotation, center, half_extent, margin=0.05):
        self.rotation = np.asarray(rotation, dtype=float)
        self.center = np.asarray(center, dtype=float)
        self.half_extent = np.maximum(np.asarray(half_extent, dtype=float), 1e-12)
        self.margin = float(margin)
        if not 0.0 <= self.margin < 0.5:
            raise MorphlibError(f"render: camera margin must be in [0, 0.5), got {margin}")

    @classmethod
    def fit(cls, vertex_sets, azimuth=30.0, elevation=15.0, up="y", margin=0.05):
        """One camera that frames all given meshes.

        Parameters
        ----------
        vertex_sets : (n, 3) array, (K, n, 3) array, or list of (n_i, 3) arrays
        azimuth, elevation, up : see :func:`view_rotation`
        margin : float
            Fraction of the image left empty on each side.
        """
        points = _stack_points(vertex_sets)
        R = view_rotation(azimuth, elevation, up)
        P = points @ R[:2].T
        lo, hi = P.min(axis=0), P.max(axis=0)
        return cls(R, (lo + hi) / 2, (hi - lo) / 2, margin=margin)

    def project(self, V, size):
        """Project world points to pixel coordinates.

        Parameters
        ----------
        V : (n, 3) array_like
        size : (H, W)

        Returns
        -------
        xy : (n, 2) float64
            Pixel coordinates (column, row); pixel ``(i, j)`` has its centre at ``(j+.5, i+.5)``.
        depth : (n,) float64
            Distance towards the viewer (larger is nearer).
        """
        H, W = size
        C = np.asarray(V, dtype=float) @ self.rotation.T
        s = self.scale(size)
        x = (C[:, 0] - self.center[0]) * s + W / 2.0
        y = H / 2.0 - (C[:, 1] - self.center[1]) * s
        return np.stack([x, y], axis=1), C[:, 2]

    def scale(self, size):
        """Pixels per world unit for an image of ``size = (H, W)``."""
        H, W = size
        usable = (1.0 - 2.0 * self.margin) * np.array([W, H], dtype=float)
        return float(np.min(usable / (2.0 * self.half_extent)))

    def light_direction(self, light):
        """A camera-space light direction ``(3,)`` (x right, y up, z towards viewer) in world."""
        L = np.asarray(light, dtype=float)
        return L / np.linalg.norm(L) @ self.rotation


def _stack_points(vertex_sets):
    if isinstance(vertex_sets, np.ndarray):
        points = vertex_sets.reshape(-1, vertex_sets.shape[-1])
    else:
        points = np.concatenate([np.asarray(v, dtype=float).reshape(-1, 3) for v in vertex_sets])
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise MorphlibError("render: camera needs a non-empty set of (n, 3) vertices")
    if not np.all(np.isfinite(points)):
        raise MorphlibError("render: vertices contain NaN or infinite values")
    return np.asarray(points, dtype=float)


def _frames_list(frames):
    if isinstance(frames, np.ndarray):
        if frames.ndim == 2:
            frames = frames[None]
        if frames.ndim != 3 or frames.shape[-1] != 3:
            raise MorphlibError(f"render: frames must be (K, n, 3), got shape {frames.shape}")
        return list(frames)
    return [np.asarray(f, dtype=float) for f in frames]


def _size_classes(limit):
    sizes = list(range(1, 17))
    while sizes[-1] < limit:
        sizes.append(int(np.ceil(sizes[-1] * 1.2)))
    return np.array(sizes, dtype=np.int64)


def _rasterize(xy, depth, F, size, compiled=None):
    """Z-buffer rasterisation.

    Parameters
    ----------
    xy : (n, 2) float64
        Screen positions of the vertices (pixels; pixel centres at half-integers).
    depth : (n,) float64
        Their depths (larger is nearer).
    F : (m, 3) int64
    size : (H, W)
    compiled : bool, optional
        Use the numba kernel :func:`_rasterize_faces` (default: when numba is installed) or the
        bucketed numpy batches; both apply the same coverage rule and arithmetic to every face
        and pixel, so they agree except where two fragments of a pixel have equal depth.

    Returns
    -------
    pix : (q,) int64  flat indices of covered pixels, ascending
    face : (q,) int64  visible face at each covered pixel
    bary : (q, 3) float64  barycentric coordinates of the pixel centre in that face
    """
    H, W = size
    if _COMPILED and compiled is not False:
        zbuf = np.full(H * W, -np.inf)
        fbuf = np.full(H * W, -1, dtype=np.int64)
        bbuf = np.zeros((H * W, 3))
        kernel = _compiled_rasterizer()
        kernel(np.ascontiguousarray(xy, dtype=np.float64), np.ascontiguousarray(depth, dtype=np.float64),
               np.ascontiguousarray(F, dtype=np.int64), H, W, zbuf, fbuf, bbuf)
        pix = np.flatnonzero(fbuf >= 0)
        return pix, fbuf[pix], bbuf[pix]
    finite = np.isfinite(xy[F]).all(axis=(1, 2))
    if not finite.all():  # faces touching non-finite vertices are not drawn
        faces0 = np.nonzero(finite)[0]
        pix, face, bary = _rasterize(xy, depth, F[faces0], size, compiled=False)
        return pix, faces0[face], bary
    T = xy[F]  # (m, 3, 2)
    x0, y0 = T[:, 0, 0], T[:, 0, 1]
    e1 = T[:, 1] - T[:, 0]
    e2 = T[:, 2] - T[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    cmin = np.ceil(T[..., 0].min(axis=1) - 0.5)
    cmax = np.floor(T[..., 0].max(axis=1) - 0.5)
    rmin = np.ceil(T[..., 1].min(axis=1) - 0.5)
    rmax = np.floor(T[..., 1].max(axis=1) - 0.5)
    cmin, rmin = np.maximum(cmin, 0), np.maximum(rmin, 0)
    cmax, rmax = np.minimum(cmax, W - 1), np.minimum(rmax, H - 1)
    bw = (cmax - cmin + 1).astype(np.int64)
    bh = (rmax - rmin + 1).astype(np.int64)
    keep = (bw > 0) & (bh > 0) & (np.abs(area) > 1e-12)
    faces = np.nonzero(keep)[0]
    if len(faces) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
    # bucket faces by the size class of their bounding box (exact up to 16 pixels, then
    # geometric steps of 1.2), so the padded candidate grid wastes few pixels
    classes = _size_classes(max(H, W))
    kw = np.searchsorted(classes, bw[faces])
    kh = np.searchsorted(classes, bh[faces])
    keys = kw * len(classes) + kh
    order = np.argsort(keys, kind="stable")
    faces, keys = faces[order], keys[order]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    ends = np.r_[starts[1:], len(faces)]
    out_pix, out_face, out_b, out_z = [], [], [], []
    for s, e in zip(starts, ends):
        BW, BH = int(classes[keys[s] // len(classes)]), int(classes[keys[s] % len(classes)])
        oy, ox = np.divmod(np.arange(BW * BH), BW)
        chunk = max(1, _MAX_FRAGMENTS // (BW * BH))
        for c in range(s, e, chunk):
            f = faces[c:min(c + chunk, e)]
            valid = (ox[None, :] < bw[f, None]) & (oy[None, :] < bh[f, None])
            px = cmin[f, None] + ox[None, :]
            py = rmin[f, None] + oy[None, :]
            dx = px + 0.5 - x0[f, None]
            dy = py + 0.5 - y0[f, None]
            inv = 1.0 / area[f, None]
            # barycentric coordinates from 2-d cross products (edge functions)
            b1 = (dx * e2[f, 1, None] - dy * e2[f, 0, None]) * inv
            b2 = (e1[f, 0, None] * dy - e1[f, 1, None] * dx) * inv
            b0 = 1.0 - b1 - b2
            eps = -1e-9
            inside = valid & (b0 >= eps) & (b1 >= eps) & (b2 >= eps)
            fi, ci = np.nonzero(inside)
            if len(fi) == 0:
                continue
            ff = f[fi]
            bb = np.stack([b0[fi, ci], b1[fi, ci], b2[fi, ci]], axis=1)
            out_pix.append(py[fi, ci].astype(np.int64) * W + px[fi, ci].astype(np.int64))
            out_face.append(ff)
            out_b.append(bb)
            out_z.append(np.einsum("ij,ij->i", bb, depth[F[ff]]))
    if not out_pix:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
    pix = np.concatenate(out_pix)
    face = np.concatenate(out_face)
    bary = np.concatenate(out_b)
    z = np.concatenate(out_z)
    # z-buffer: per pixel keep the nearest fragment (largest depth)
    order = np.lexsort((-z, pix))
    pix = pix[order]
    first = np.r_[True, pix[1:] != pix[:-1]]
    sel = order[first]
    return pix[first], face[sel], bary[sel]


#: True when the compiled rasteriser is used by default (numba installed; it is imported, and the
#: kernel loaded from its on-disk cache, on the first compiled rasterisation)
_COMPILED = importlib.util.find_spec("numba") is not None
_compiled_kernel = None


def _compiled_rasterizer():
    """:func:`_rasterize_faces` compiled by numba (once per process)."""
    global _compiled_kernel
    if _compiled_kernel is None:
        import numba

        _compiled_kernel = numba.njit(cache=True, nogil=True)(_rasterize_faces)
    return _compiled_kernel


def _rasterize_faces(xy, depth, F, H, W, zbuf, fbuf, bbuf):  # pragma: no cover - compiled
    """Every face in turn into the z-buffer ``zbuf (H W,)`` (nearest: largest depth; the
    earlier face keeps a tie), ``fbuf (H W,)`` (visible face, -1 where none) and ``bbuf
    (H W, 3)`` (barycentric coordinates): the coverage rule and arithmetic of the numpy
    batches of :func:`_rasterize`."""
    eps = -1e-9
    for f in range(F.shape[0]):
        i0, i1, i2 = F[f, 0], F[f, 1], F[f, 2]
        x0, y0 = xy[i0, 0], xy[i0, 1]
        x1, y1, x2, y2 = xy[i1, 0], xy[i1, 1], xy[i2, 0], xy[i2, 1]
        if not (np.isfinite(x0) and np.isfinite(y0) and np.isfinite(x1) and np.isfinite(y1)
                and np.isfinite(x2) and np.isfinite(y2)):
            continue
        e1x, e1y, e2x, e2y = x1 - x0, y1 - y0, x2 - x0, y2 - y0
        area = e1x * e2y - e1y * e2x
        if not abs(area) > 1e-12:
            continue
        cmin = max(np.ceil(min(x0, x1, x2) - 0.5), 0.0)
        cmax = min(np.floor(max(x0, x1, x2) - 0.5), W - 1.0)
        rmin = max(np.ceil(min(y0, y1, y2) - 0.5), 0.0)
        rmax = min(np.floor(max(y0, y1, y2) - 0.5), H - 1.0)
        if cmax < cmin or rmax < rmin:
            continue
        inv = 1.0 / area
        d0, d1, d2 = depth[i0], depth[i1], depth[i2]
        for r in range(int(rmin), int(rmax) + 1):
            dy = r + 0.5 - y0
            for c in range(int(cmin), int(cmax) + 1):
                dx = c + 0.5 - x0
                b1 = (dx * e2y - dy * e2x) * inv
                b2 = (e1x * dy - e1y * dx) * inv
                b0 = 1.0 - b1 - b2
                if b0 >= eps and b1 >= eps and b2 >= eps:
                    z = b0 * d0 + b1 * d1 + b2 * d2
                    p = r * W + c
                    if z > zbuf[p]:
                        zbuf[p] = z
                        fbuf[p] = f
                        bbuf[p, 0], bbuf[p, 1], bbuf[p, 2] = b0, b1, b2


def _as_color(c, name):
    c = np.asarray(c, dtype=float)
    if c.shape != (3,):
        raise MorphlibError(f"render: {name} must be an RGB triple, got {c.tolist()}")
    return np.clip(c / 255.0 if c.max() > 1.0 else c, 0.0, 1.0)


def render_mesh(V, F, camera=None, size=(320, 320), color=DEFAULT_COLOR, background=(1, 1, 1),
                light=DEFAULT_LIGHT, back_color=BACK_COLOR, vertex_colors=None, face_colors=None,
                highlight=None, highlight_color=(0.9, 0.12, 0.08), smooth=True, ambient=0.28,
                specular=0.18, shininess=24.0, orientation="auto",
                supersample=1, return_mask=False):
    """Render one triangle mesh.

    Parameters
    ----------
    V : (n, 3) array_like
    F : (m, 3) array_like of int
    camera : Camera, optional
        Defaults to ``Camera.fit([V])`` (azimuth 30, elevation 15, y up).
    size : (H, W)
    color : RGB
        Base colour of front faces (floats in [0, 1] or 0..255).
    background : RGB
    light : (3,) array_like
        Key light direction in camera coordinates (x right, y up, z towards the viewer); a weak
        fill light comes from the mirrored direction.
    back_color : RGB
        Base colour of back faces (visible where a mesh is open or turned inside out).
    vertex_colors : (n, 3) array_like, optional
        Per-vertex base colours, interpolated over faces (override ``color``).
    face_colors : (m, 3) array_like, optional
        Per-face base colours (override ``color`` and ``vertex_colors``; back faces keep them).
    highlight : (m,) array_like of bool, optional
        Faces drawn in ``highlight_color`` on both sides (e.g. self-intersecting faces).
    highlight_color : RGB
    smooth : bool
        Interpolate per-vertex normals (True) or shade each face flat.
    ambient, specular, shininess : float
        Lambert + ambient + Blinn-Phong specular terms.
    orientation : {"auto", "outward", "inward"}
        Winding convention; "auto" decides from the sign of the enclosed volume.
    supersample : int
        Render at ``supersample`` times the size and average down (anti-aliasing).
    return_mask : bool
        Also return the ``(H, W) bool`` coverage mask.

    Returns
    -------
    image : (H, W, 3) uint8
    mask : (H, W) bool, only when ``return_mask``
    """
    V, F = as_mesh_arrays(V, F, what="render:")
    H, W = int(size[0]), int(size[1])
    if H <= 0 or W <= 0:
        raise MorphlibError(f"render: image size must be positive, got {size}")
    ss = int(supersample)
    if ss < 1:
        raise MorphlibError(f"render: supersample must be >= 1, got {supersample}")
    camera = Camera.fit([V]) if camera is None else camera
    bg = _as_color(background, "background")
    Hs, Ws = H * ss, W * ss
    image = np.empty((Hs * Ws, 3))
    image[:] = bg
    covered = np.zeros(Hs * Ws, dtype=bool)
    if len(F):
        xy, depth = camera.project(V, (Hs, Ws))
        pix, face, bary = _rasterize(xy, depth, F, (Hs, Ws))
        if len(pix):
            image[pix] = _shade(V, F, camera, pix, face, bary, color, back_color, light,
                                vertex_colors, face_colors, highlight, highlight_color, smooth,
                                ambient, specular, shininess,
                                orientation)
            covered[pix] = True
    image = image.reshape(Hs, Ws, 3)
    covered = covered.reshape(Hs, Ws)
    if ss > 1:
        # the mean of each ss x ss block, as a sum of ss^2 strided views (a strided mean over two
        # axes costs ten times as much)
        blocks = image.reshape(H, ss, W, ss, 3)
        total = np.zeros((H, W, 3))
        for a in range(ss):
            for b in range(ss):
                total += blocks[:, a, :, b]
        image = total / (ss * ss)
        blocks = covered.reshape(H, ss, W, ss)
        any_covered = np.zeros((H, W), dtype=bool)
        for a in range(ss):
            for b in range(ss):
                any_covered |= blocks[:, a, :, b]
        covered = any_covered
    out = np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)
    return (out, covered) if return_mask else out


def _shade(V, F, camera, pix, face, bary, color, back_color, light, vertex_colors, face_colors,
           highlight, highlight_color, smooth, ambient, specular, shininess, orientation):
    drawable = np.isfinite(V).all(axis=1)[F].all(axis=1)  # faces with a non-finite vertex are not drawn
    F_drawn = F if drawable.all() else F[drawable]
    fn_drawn, vn, volume = face_and_vertex_normals(V, F_drawn)
    if orientation == "auto":
        sign = 1.0 if volume >= 0 else -1.0
    elif orientation in ("outward", "inward"):
        sign = 1.0 if orientation == "outward" else -1.0
    else:
        raise MorphlibError(
            f"render: orientation must be auto, outward or inward, not {orientation!r}")
    fn = np.zeros((len(F), 3))
    fn[drawable] = sign * fn_drawn
    vn = sign * vn
    view = camera.rotation[2]
    facing = fn[face] @ view >= 0.0  # front face: outward normal points to the viewer
    if smooth:
        n = np.einsum("qk,qkj->qj", bary, vn[F[face]])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    else:
        n = fn[face].copy()
    n[~facing] *= -1.0  # back faces are lit from the viewer's side
    base = np.empty((len(pix), 3))
    if face_colors is not None:
        fc = np.asarray(face_colors, dtype=float)
        if fc.shape != (len(F), 3):
            raise MorphlibError(f"render: face_colors must be ({len(F)}, 3), got {fc.shape}")
        base[:] = fc[face]
    elif vertex_colors is not None:
        vc = np.asarray(vertex_colors, dtype=float)
        if vc.shape != (len(V), 3):
            raise MorphlibError(f"render: vertex_colors must be ({len(V)}, 3), got {vc.shape}")
        base[:] = np.einsum("qk,qkj->qj", bary, vc[F[face]])
    else:
        base[:] = _as_color(color, "color")
        base[~facing] = _as_color(back_color, "back_color")
    if highlight is not None:
        hl = np.asarray(highlight, dtype=bool)
        if hl.shape != (len(F),):
            raise MorphlibError(f"render: highlight must be ({len(F)},) bool, got {hl.shape}")
        base[hl[face]] = _as_color(highlight_color, "highlight_color")
    L = camera.light_direction(light)
    L2 = camera.light_direction(np.asarray(light, float) * [-1.0, -0.3, 1.0])
    diffuse = np.maximum(n @ L, 0.0) + 0.35 * np.maximum(n @ L2, 0.0)
    half = L + view
    half /= np.linalg.norm(half)
    spec = specular * np.maximum(n @ half, 0.0) ** shininess
    shade = base * (ambient + (1.0 - ambient) * np.minimum(diffuse, 1.0))[:, None]
    return np.clip(shade + spec[:, None], 0.0, 1.0)


def _font(size_px):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size_px)
    except TypeError:  # Pillow < 10.1: fixed bitmap font
        return ImageFont.load_default()


def _draw_text(image, text, box, font_px=13, color=(20, 20, 20), rotate=False):
    """Draw ``text`` centred in ``box = (left, top, right, bottom)`` of a PIL image."""
    from PIL import Image, ImageDraw

    probe = ImageDraw.Draw(image)
    avail = (box[3] - box[1], box[2] - box[0]) if rotate else (box[2] - box[0], box[3] - box[1])
    while True:  # shrink the font until the text fits its box
        font = _font(font_px)
        x0, y0, x1, y1 = probe.textbbox((0, 0), text, font=font)
        tw, th = x1 - x0, y1 - y0
        if font_px <= 7 or (tw <= avail[0] - 2 and th <= avail[1]):
            break
        font_px -= 1
    if rotate:
        tile = Image.new("RGB", (tw + 2, th + 2), image.getpixel((box[0], box[1])))
        ImageDraw.Draw(tile).text((1 - x0, 1 - y0), text, fill=color, font=font)
        tile = tile.rotate(90, expand=True)
        cx = (box[0] + box[2] - tile.width) // 2
        cy = (box[1] + box[3] - tile.height) // 2
        image.paste(tile, (max(cx, box[0]), max(cy, box[1])))
        return
    cx = (box[0] + box[2] - tw) / 2 - x0
    cy = (box[1] + box[3] - th) / 2 - y0
    probe.text((cx, cy), text, fill=color, font=font)


def _label_height(size):
    return max(14, round(0.09 * size[0]))


def render_strip(frames, F, camera=None, size=(200, 300), labels=None, **render_kw):
    """Render frames side by side with one shared camera.

    Parameters
    ----------
    frames : (K, n, 3) array or list of (n_k, 3) arrays
    F : (m, 3) array, or a list of K face arrays
    camera : Camera, optional
        Defaults to one camera fitted to all frames.
    size : (H, W)
        Size of each frame's tile.
    labels : list of K str, optional
        Drawn under each tile.
    **render_kw
        Passed to :func:`render_mesh`; ``face_colors``, ``vertex_colors`` and ``highlight`` may
        be lists with one entry (array or None) per frame.

    Returns
    -------
    image : (H [+ label band], K * W, 3) uint8
    """
    for key in ("face_colors", "vertex_colors", "highlight"):
        if isinstance(render_kw.get(key), (list, tuple)):
            render_kw[key] = [render_kw[key]]
    return render_grid([frames], [F], camera=camera, size=size, col_labels=labels,
                       col_labels_below=True, **render_kw)


def render_grid(rows, F, camera=None, size=(200, 200), row_labels=None, col_labels=None,
                col_labels_below=False, background=(1, 1, 1), **render_kw):
    """Render a grid of meshes (one row per sequence) with one shared camera.

    Parameters
    ----------
    rows : list of (K_r, n_r, 3) arrays (or lists of (n, 3) arrays)
    F : (m, 3) array for every row, or a list with one face array per row; an entry may itself
        be a list with one face array per frame.
    camera : Camera, optional
        Defaults to one camera fitted to every mesh of every row.
    size : (H, W) of each tile
    row_labels : list of str, optional
        Drawn (rotated) in a band left of each row.
    col_labels : list of str, optional
        Drawn above the columns (below when ``col_labels_below``).
    background : RGB
    **render_kw
        Passed to :func:`render_mesh`. ``face_colors`` / ``vertex_colors`` / ``highlight`` may
        be given as a list (per row) of lists (per frame) of arrays or None.

    Returns
    -------
    image : (H_total, W_total, 3) uint8
    """
    from PIL import Image

    rows = [_frames_list(r) for r in rows]
    if not rows or not any(rows):
        raise MorphlibError("render: nothing to render (no frames)")
    faces = F if isinstance(F, (list, tuple)) else [F] * len(rows)
    if len(faces) != len(rows):
        raise MorphlibError(f"render: got {len(faces)} face arrays for {len(rows)} rows")
    camera = Camera.fit([v for r in rows for v in r]) if camera is None else camera
    H, W = int(size[0]), int(size[1])
    ncol = max(len(r) for r in rows)
    per_frame = {}
    for key in ("face_colors", "vertex_colors", "highlight"):
        value = render_kw.pop(key, None)
        if isinstance(value, (list, tuple)):
            per_frame[key] = value
        elif value is not None:
            per_frame[key] = [[value] * len(r) for r in rows]
    bg = _as_color(background, "background")
    bg8 = tuple(round(c * 255) for c in bg)
    left = _label_height(size) + 4 if row_labels else 0
    band = _label_height(size) if col_labels else 0
    top = band if (col_labels and not col_labels_below) else 0
    total_h = top + len(rows) * H + (band if col_labels_below else 0)
    canvas = Image.new("RGB", (left + ncol * W, total_h), bg8)
    for i, frames in enumerate(rows):
        Fr = faces[i]
        for j, V in enumerate(frames):
            Fk = Fr[j] if isinstance(Fr, (list, tuple)) else Fr
            kw = dict(render_kw)
            for key, value in per_frame.items():
                kw[key] = value[i][j] if value[i] is not None else None
            tile = render_mesh(V, Fk, camera=camera, size=(H, W), background=bg, **kw)
            canvas.paste(Image.fromarray(tile), (left + j * W, top + i * H))
        if row_labels:
            _draw_text(canvas, str(row_labels[i]), (0, top + i * H, left, top + (i + 1) * H),
                       font_px=max(11, band or _label_height(size)) - 3, rotate=True)
    if col_labels:
        y0 = top + len(rows) * H if col_labels_below else 0
        for j, text in enumerate(col_labels[:ncol]):
            _draw_text(canvas, str(text), (left + j * W, y0, left + (j + 1) * W, y0 + band),
                       font_px=band - 3)
    return np.asarray(canvas)


def _check_image(img):
    img = np.asarray(img)
    if img.ndim != 3 or img.shape[2] != 3:
        raise MorphlibError(f"render: images must be (H, W, 3), got shape {img.shape}")
    return np.ascontiguousarray(img.astype(np.uint8) if img.dtype != np.uint8 else img)


def save_png(path, img):
    """Write an ``(H, W, 3) uint8`` image as PNG (atomically). Returns ``path``."""
    from PIL import Image

    pil = Image.fromarray(_check_image(img))
    with atomic_output(path) as tmp:
        pil.save(tmp, format="PNG")
    return os.fspath(path)


def save_gif(path, images, fps=10, loop=0):
    """Write a looping animated GIF from a list of ``(H, W, 3) uint8`` images (atomically).

    All images must have the same size. Returns ``path``.
    """
    from PIL import Image

    images = [_check_image(im) for im in images]
    if not images:
        raise MorphlibError(f"{path}: no images to write")
    if len({im.shape for im in images}) != 1:
        raise MorphlibError(f"{path}: GIF frames differ in size")
    # the fast octree palette: an eighth of the default median cut's time, no visible difference
    # on shaded meshes
    frames = [Image.fromarray(im).quantize(256, method=Image.Quantize.FASTOCTREE) for im in images]
    with atomic_output(path) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:],
                       duration=max(20, round(1000.0 / float(fps))), loop=loop, optimize=False,
                       disposal=1)
    return os.fspath(path)

import os

import numpy as np
import pytest
from PIL import Image

from morphlib import synthetic
from morphlib.errors import MorphlibError
from morphlib.output import render
from tests.conftest import real_dataset

WHITE = (255, 255, 255)


def covered(img, bg=WHITE):
    return np.any(img != np.array(bg, dtype=np.uint8), axis=2)


def test_image_shape_dtype_and_background():
    V, F = synthetic.icosphere(1)
    img = render.render_mesh(V, F, size=(40, 60), background=(0, 0, 0))
    assert img.shape == (40, 60, 3) and img.dtype == np.uint8
    assert np.all(img[0, 0] == 0) and covered(img, (0, 0, 0)).any()
    empty = render.render_mesh(V + 100.0, F, camera=render.Camera.fit([V]), size=(20, 20))
    assert np.all(empty == 255)


@pytest.mark.parametrize("azimuth,elevation,up", [(30.0, 15.0, "y"), (-70.0, 40.0, "z"),
                                                  (200.0, -20.0, "-x")])
def test_icosphere_covers_exactly_a_disc(azimuth, elevation, up):
    V, F = synthetic.icosphere(4)
    S, margin = 120, 0.1
    R = render.view_rotation(azimuth, elevation, up)
    cam = render.Camera(R, center=(0.0, 0.0), half_extent=(1.0, 1.0), margin=margin)
    img, mask = render.render_mesh(V, F, camera=cam, size=(S, S), return_mask=True)
    assert np.array_equal(mask, covered(img))
    radius = (1 - 2 * margin) * S / 2
    yy, xx = np.mgrid[0:S, 0:S]
    r = np.hypot(xx + 0.5 - S / 2, yy + 0.5 - S / 2)
    assert mask[r < radius - 0.75].all()
    assert not mask[r > radius + 0.25].any()


def test_fitted_camera_matches_the_sphere():
    V, _F = synthetic.icosphere(3)
    cam = render.Camera.fit([V], azimuth=10, elevation=5, margin=0.0)
    assert np.allclose(cam.center, 0.0, atol=0.02)
    assert np.allclose(cam.half_extent, 1.0, atol=0.02)
    assert np.allclose(cam.rotation @ cam.rotation.T, np.eye(3))
    assert np.isclose(np.linalg.det(cam.rotation), 1.0)


def two_triangles(z_red, z_blue):
    # red triangle is small, blue one large; both face +z (towards an azimuth-0 y-up camera)
    V = np.array([[-0.5, -0.5, z_red], [0.5, -0.5, z_red], [0.0, 0.5, z_red],
                  [-1.0, -1.0, z_blue], [1.0, -1.0, z_blue], [0.0, 1.0, z_blue]])
    F = np.array([[0, 1, 2], [3, 4, 5]])
    colors = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return V, F, colors


@pytest.mark.parametrize("swap", [False, True])
def test_zbuffer_nearer_triangle_occludes_farther(swap):
    cam = render.Camera(render.view_rotation(0.0, 0.0, "y"), (0.0, 0.0), (1.0, 1.0), margin=0.05)
    for z_red, z_blue, red_visible in [(0.5, 0.0, True), (-0.5, 0.0, False)]:
        V, F, colors = two_triangles(z_red, z_blue)
        if swap:
            F, colors = F[::-1], colors[::-1]
        img = render.render_mesh(V, F, camera=cam, size=(64, 64), face_colors=colors,
                                 ambient=1.0, specular=0.0)
        centre = img[32, 32].astype(int)
        if red_visible:
            assert centre[0] > 200 and centre[2] < 40
        else:
            assert centre[2] > 200 and centre[0] < 40
        assert (img[..., 2] > 200).sum() > (img[..., 0] > 200).sum() > 0 or not red_visible


def test_screen_orientation_is_not_mirrored():
    # a big sphere offset along +x (right at azimuth 0) and along +z (left at azimuth 90)
    V, F = synthetic.icosphere(2)
    small = 0.2 * V
    for offset, azimuth, right in [((2, 0, 0), 0.0, True), ((0, 0, 2), 90.0, False)]:
        W = np.concatenate([small, V + offset])
        G = np.concatenate([F, F + len(V)])
        cam = render.Camera.fit([W], azimuth=azimuth, elevation=0.0, up="y")
        mask = covered(render.render_mesh(W, G, camera=cam, size=(60, 60)))
        col = np.nonzero(mask)[1].mean()
        assert (col > 30) == right


@pytest.mark.parametrize("up", ["x", "y", "z", "-x", "-y", "-z"])
@pytest.mark.parametrize("azimuth", [0.0, 135.0])
def test_up_axis_points_up_on_screen(up, azimuth):
    V, F = synthetic.icosphere(2)
    axis = np.zeros(3)
    axis["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
    W = np.concatenate([0.2 * V, V + 2 * axis])
    G = np.concatenate([F, F + len(V)])
    cam = render.Camera.fit([W], azimuth=azimuth, elevation=10.0, up=up)
    mask = covered(render.render_mesh(W, G, camera=cam, size=(60, 60)))
    rows, cols = np.nonzero(mask)
    assert rows.mean() < 27 and abs(cols.mean() - 30) < 3


def test_camera_fitted_to_several_meshes_frames_them_all():
    V, F = synthetic.icosphere(2)
    meshes = [V + [-3.0, 0.0, 0.0], 0.5 * V + [2.0, 1.5, 0.5], 1.5 * V + [0.0, -2.0, -1.0]]
    cam = render.Camera.fit(meshes, azimuth=25.0, elevation=20.0, margin=0.05)
    union = np.zeros((80, 100), dtype=bool)
    for M in meshes:
        mask = covered(render.render_mesh(M, F, camera=cam, size=(80, 100)))
        assert mask.any()
        assert not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
        union |= mask
    rows, cols = np.nonzero(union)
    # tight: the union reaches the margin on the limiting side (5 % of 80 or of 100 pixels)
    assert min(rows.min(), 79 - rows.max()) <= 5 or min(cols.min(), 99 - cols.max()) <= 6


def test_reversed_winding_renders_the_same_and_open_mesh_shows_back_tint():
    V, F = synthetic.icosphere(3)
    cam = render.Camera.fit([V], azimuth=20.0, elevation=20.0)
    a = render.render_mesh(V, F, camera=cam, size=(48, 48))
    b = render.render_mesh(V, F[:, ::-1], camera=cam, size=(48, 48))
    assert np.array_equal(a, b)
    open_faces = F[V[F].mean(axis=1) @ cam.rotation[2] < 0.3]  # cut the cap facing the viewer
    kw = {"camera": cam, "size": (48, 48), "color": (0.0, 0.0, 1.0),
          "back_color": (1.0, 0.0, 0.0), "specular": 0.0, "orientation": "outward"}
    closed = render.render_mesh(V, F, **kw).astype(int)
    opened = render.render_mesh(V, open_faces, **kw).astype(int)
    assert (closed[..., 0] > closed[..., 2]).sum() == 0
    back = opened[..., 0] > opened[..., 2] + 50
    assert back.sum() > 100
    assert np.median(opened[..., 0][back]) > 180  # back faces are lit from the viewer's side


def test_flat_highlight_and_vertex_colors():
    V, F = synthetic.icosphere(2)
    cam = render.Camera.fit([V])
    hl = np.zeros(len(F), dtype=bool)
    hl[::2] = True
    img = render.render_mesh(V, F, camera=cam, size=(50, 50), smooth=False, highlight=hl,
                             specular=0.0).astype(int)
    red = (img[..., 0] > img[..., 2] + 60)
    assert 0.2 < red.sum() / covered(img.astype(np.uint8)).sum() < 0.8
    vc = np.where(V[:, :1] > 0, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 1.0]])
    img = render.render_mesh(V, F, camera=cam, size=(50, 50), vertex_colors=vc,
                             specular=0.0).astype(int)
    assert img[25, 40, 1] > img[25, 40, 0] and img[25, 10, 0] > img[25, 10, 1]


def test_supersampling_keeps_shape_and_coverage():
    V, F = synthetic.icosphere(3)
    cam = render.Camera.fit([V])
    a, ma = render.render_mesh(V, F, camera=cam, size=(40, 30), return_mask=True)
    b, mb = render.render_mesh(V, F, camera=cam, size=(40, 30), supersample=3, return_mask=True)
    assert b.shape == a.shape and mb.sum() >= ma.sum()
    assert np.abs(a.astype(int) - b.astype(int)).mean() < 12


def test_strip_and_grid_layout():
    frames, F = synthetic.bent_cylinder_database(np.linspace(0, 1.5, 3))
    strip = render.render_strip(frames, F, size=(30, 40), labels=["a", "b", "c"])
    assert strip.shape[1] == 120 and strip.shape[0] > 30 and strip.dtype == np.uint8
    plain = render.render_strip(frames, F, size=(30, 40))
    assert plain.shape == (30, 120, 3)
    # one camera for all: the first tile equals a render of the first frame with that camera
    cam = render.Camera.fit(frames)
    assert np.array_equal(plain[:, :40], render.render_mesh(frames[0], F, cam, size=(30, 40)))
    grid = render.render_grid([frames, frames[:2]], F, size=(30, 40), row_labels=["r1", "r2"],
                              col_labels=["x", "y", "z"])
    assert grid.shape[0] > 60 and grid.shape[1] > 120
    assert np.all(grid[-30:, -40:] == 255)  # the short second row leaves its last tile empty
    with pytest.raises(MorphlibError):
        render.render_grid([frames, frames], [F], size=(30, 40))


def test_png_and_gif_round_trip(tmp_path):
    V, F = synthetic.icosphere(2)
    img = render.render_mesh(V, F, size=(32, 48))
    path = render.save_png(tmp_path / "sub" / "a.png", img)
    assert os.fspath(path).endswith("a.png")
    assert np.array_equal(np.asarray(Image.open(path).convert("RGB")), img)
    colours = [(255, 0, 0), (0, 255, 0), (0, 0, 255)]
    frames = [np.tile(np.array(c, np.uint8), (16, 24, 1)) for c in colours]
    gif = render.save_gif(tmp_path / "a.gif", frames, fps=5)
    with Image.open(gif) as im:
        assert im.n_frames == 3 and im.size == (24, 16)
        for k, c in enumerate(colours):
            im.seek(k)
            assert np.abs(np.asarray(im.convert("RGB"))[8, 12].astype(int) - c).max() < 8
        assert im.info.get("duration") == 200
    assert sorted(os.listdir(tmp_path)) == ["a.gif", "sub"]  # no temporary files left


def test_bad_input_raises():
    V, F = synthetic.icosphere(1)
    with pytest.raises(MorphlibError):
        render.view_rotation(up="w")
    with pytest.raises(MorphlibError):
        render.render_mesh(V, F[:, :2])
    with pytest.raises(MorphlibError):
        render.render_mesh(V, F + len(V))
    with pytest.raises(MorphlibError):
        render.Camera.fit([np.full((3, 3), np.nan)])
    with pytest.raises(MorphlibError):
        render.save_gif("unused.gif", [])


@pytest.mark.realdata
def test_horse_is_y_up_and_faces_plus_z():
    data = np.load(real_dataset("sumner_horse_gallop"))
    V, F = data["vertices"][0].astype(float), data["faces"].astype(np.int64)
    cam = render.Camera.fit([V], azimuth=90.0, elevation=0.0, up="y")
    mask = covered(render.render_mesh(V, F, camera=cam, size=(80, 80)))
    rows, _cols = np.nonzero(mask)
    head = V[:, 2] > np.quantile(V[:, 2], 0.97)  # the head is the front (+z) end
    xy, _ = cam.project(V[head], (80, 80))
    assert xy[:, 0].mean() < 40  # side view: head on the left at azimuth 90
    hoof = V[:, 1] < np.quantile(V[:, 1], 0.02)
    assert cam.project(V[hoof], (80, 80))[0][:, 1].mean() > 60  # hooves at the bottom
    assert rows.max() > 60 and rows.min() < 30


def test_non_finite_vertices_skip_their_faces_only():
    V, F = synthetic.icosphere(2)
    cam = render.Camera.fit([V])
    full = covered(render.render_mesh(V, F, camera=cam, size=(40, 40)))
    W = V.copy()
    W[0] = np.nan
    part = covered(render.render_mesh(W, F, camera=cam, size=(40, 40), highlight=np.ones(len(F))))
    assert 0 < full.sum() - part.sum() < 0.05 * full.sum() or np.array_equal(full, part)
    assert not (part & ~full).any()
    blank = render.render_mesh(np.full_like(V, np.nan), F, camera=cam, size=(10, 10))
    assert np.all(blank == 255)


@pytest.mark.skipif(not render._COMPILED, reason="numba is not installed")
@pytest.mark.parametrize("size", [(48, 48), (61, 97), (200, 150)])
def test_compiled_rasteriser_matches_the_numpy_batches(size):
    """Same covered pixels, visible faces and barycentric coordinates on a twisted, self-
    overlapping mesh (many depth conflicts), including faces with a non-finite vertex."""
    rng = np.random.default_rng(3)
    V, F = synthetic.icosphere(3)
    V = V + 0.3 * np.sin(4.0 * V[:, [1, 2, 0]])  # folds: several layers per pixel
    V[5] = np.nan
    cam = render.Camera.fit([V[np.isfinite(V).all(1)]], azimuth=35.0, elevation=20.0)
    xy, depth = cam.project(V, size)
    depth = depth + 1e-3 * rng.standard_normal(len(depth))  # no exact depth ties
    pix_n, face_n, bary_n = render._rasterize(xy, depth, F, size, compiled=False)
    pix_c, face_c, bary_c = render._rasterize(xy, depth, F, size)
    assert len(pix_n) > size[0] * size[1] // 10
    assert np.array_equal(pix_n, pix_c) and np.array_equal(face_n, face_c)
    assert np.allclose(bary_n, bary_c, rtol=0, atol=1e-12)
    assert not np.isin(face_c, np.flatnonzero((F == 5).any(1))).any()

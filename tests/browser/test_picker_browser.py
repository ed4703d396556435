"""The landmark picking page (``morphlib landmarks``) in headless Chromium over the DevTools protocol.

Runs with ``make test-browser`` (``MORPHLIB_BROWSER=1``); skipped otherwise, and where chromium is
absent. Real clicks (mouse events through the input pipeline) at the screen positions of known
vertices, computed from each scene's camera by the page's ``morphlibPicker.project``; the JSON is
really downloaded and read back with :func:`morphlib.foreign.landmarks.read_landmarks`. The screenshot after
the picks is saved as ``results/report/figures/landmarks.png``.
"""

import io
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from tests.browser.cdp import Browser, chromium_binary

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(os.environ.get("MORPHLIB_BROWSER") != "1",
                       reason="browser test: run `make test-browser` (MORPHLIB_BROWSER=1)"),
    pytest.mark.skipif(chromium_binary() is None, reason="chromium not found (Debian: apt-get install chromium)"),
]


def meshes():
    """Template: a sphere of 162 vertices; input: an ellipsoid of another size, turned and moved."""
    from morphlib.synthetic import icosphere

    V, F = icosphere(2)
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    W = (3.0 * V * [1.2, 1.0, 0.85]) @ R.T + [10.0, -4.0, 2.0]
    return V, F, W, F.copy()


def front_vertices(V, F, eye, count=4):
    """``count`` well separated vertices facing the eye direction most (visible on a convex mesh)."""
    from morphlib.geometry.mesh import vertex_normals

    N = vertex_normals(V, F)
    eye = np.asarray(eye) / np.linalg.norm(eye)
    candidates = np.argsort(-(N @ eye))[:40]
    chosen = [int(candidates[0])]
    while len(chosen) < count:
        d = np.min(np.linalg.norm(V[candidates][:, None] - V[chosen][None], axis=2), axis=1)
        chosen.append(int(candidates[np.argmax(d)]))
    return chosen


def drawn(browser):
    browser.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))")


def click_vertex(browser, side, vertex):
    """A real click on vertex ``vertex`` of mesh ``side`` (0 template, 1 input), held for two frames
    (plotly picks on its next frame)."""
    x, y, _ = browser.evaluate(f"window.morphlibPicker.project({side}, {vertex})")
    browser.call("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
    drawn(browser)
    browser.call("Input.dispatchMouseEvent", type="mousePressed", x=x, y=y, button="left", buttons=1, clickCount=1)
    drawn(browser)
    browser.call("Input.dispatchMouseEvent", type="mouseReleased", x=x, y=y, button="left", buttons=0, clickCount=1)
    drawn(browser)


def click_element(browser, selector, index=0):
    left, top, width, height = browser.evaluate(
        f"(function(){{var r=document.querySelectorAll({selector!r})[{index}].getBoundingClientRect();"
        "return [r.left, r.top, r.width, r.height];})()")
    browser.click(left + width / 2, top + height / 2)
    drawn(browser)


def state(browser):
    return browser.evaluate("window.morphlibPicker.state()")


def image(png):
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def open_page(browser, path):
    browser.events.clear()
    browser.navigate(path.as_uri(), timeout=300)
    browser.wait_for("!!(window.morphlibPicker && window.morphlibPicker.ready)", timeout=300)
    drawn(browser)


@pytest.fixture(scope="module")
def browser():
    b = Browser(chromium_binary(), width=1400, height=900)
    yield b
    b.close()


def test_pick_move_delete_name_download(browser, tmp_path):
    from morphlib.foreign.landmarks import read_landmarks
    from morphlib.output.picker import pair_residuals, write_picker

    V, F, W, G = meshes()
    page = write_picker(tmp_path / "picker.html", V, F, W, G, template_name="sphere", input_name="ellipsoid.obj")
    open_page(browser, page)
    assert browser.errors == []
    eye = browser.evaluate("(function(){var e=document.getElementById('picker')._fullLayout.scene.camera.eye;"
                           "return [e.x, e.y, e.z];})()")
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    template = front_vertices(V, F, eye, count=6)
    target = front_vertices(W, G, eye, count=6)
    assert len(set(template)) == 6 and len(set(target)) == 6

    browser.evaluate("document.getElementById('next-name').value = 'left_eye'")
    for k in range(3):
        click_vertex(browser, 0, template[k])
        click_vertex(browser, 1, target[k])
        if k == 0:  # the counterpart of a named side is suggested next
            assert state(browser)["nextName"] == "right_eye"
    st = state(browser)
    assert [p["v"] for p in st["pairs"]] == [[template[k], target[k]] for k in range(3)]
    assert [p["name"] for p in st["pairs"]] == ["left_eye", "right_eye", "landmark_3"]
    assert st["active"] == -1

    # residuals of the page = pair_residuals of the float32 coordinates the page holds
    P = V[template[:3]].astype(np.float32).astype(np.float64)
    Q = W[target[:3]].astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(st["residuals"], pair_residuals(P, Q), rtol=1e-4, atol=1e-6 * 3)
    assert browser.evaluate("document.querySelectorAll('#pairs tbody tr').length") == 3

    # a click on a picked vertex hits its dot, which selects the pair (Esc: no longer)
    click_vertex(browser, 0, template[1])
    assert state(browser)["active"] == 1
    browser.call("Input.dispatchKeyEvent", type="keyDown", key="Escape", code="Escape", windowsVirtualKeyCode=27)
    drawn(browser)
    assert state(browser)["active"] == -1
    # a vertex already used on a side is refused
    assert browser.evaluate(f"morphlibPicker.pick(0, {template[1]})") is False
    assert len(state(browser)["pairs"]) == 3
    assert "already in pair 2" in browser.evaluate("document.getElementById('status').textContent")

    # move pair 2: click its number, then its new template vertex; Esc ends the move
    click_element(browser, "#pairs .num", 1)
    assert state(browser)["active"] == 1
    click_vertex(browser, 0, template[3])
    browser.call("Input.dispatchKeyEvent", type="keyDown", key="Escape", code="Escape", windowsVirtualKeyCode=27)
    drawn(browser)
    st = state(browser)
    assert st["active"] == -1 and st["pairs"][1]["v"] == [template[3], target[1]]

    # a fourth pair, then delete it with its ✕
    click_vertex(browser, 0, template[4])
    click_vertex(browser, 1, target[4])
    assert len(state(browser)["pairs"]) == 4
    click_element(browser, "#pairs .delete", 3)
    st = state(browser)
    assert len(st["pairs"]) == 3
    expected = [[template[0], target[0]], [template[3], target[1]], [template[2], target[2]]]
    assert [p["v"] for p in st["pairs"]] == expected

    # the dots: one per pair and side, at the picked vertices (lifted along the normal)
    dots = browser.evaluate("(function(){var d=document.getElementById('picker').data;"
                            "return [2, 3].map(t => [...d[t].x].map((x, k) => [x, d[t].y[k], d[t].z[k]]));})()")
    for side, M, column in ((0, V, 0), (1, W, 1)):
        lift = np.linalg.norm(np.asarray(dots[side]) - M[[e[column] for e in expected]], axis=1)
        diagonal = np.linalg.norm(M.max(0) - M.min(0))
        np.testing.assert_allclose(lift, 0.004 * diagonal, rtol=0.02)

    # left/right: swap in every name (and back); ⇄ on left_eye selects its existing counterpart
    click_element(browser, "#swap-all")
    assert [p["name"] for p in state(browser)["pairs"]] == ["right_eye", "left_eye", "landmark_3"]
    click_element(browser, "#swap-all")
    assert browser.evaluate("morphlibPicker.mirrorName('Left_Ear')") == "Right_Ear"
    click_element(browser, "#pairs .mirror", 0)
    assert state(browser)["active"] == 1
    browser.call("Input.dispatchKeyEvent", type="keyDown", key="Escape", code="Escape", windowsVirtualKeyCode=27)
    drawn(browser)

    # pairs are renamed in the table
    browser.evaluate("(function(){var i=document.querySelectorAll('#pairs input.name')[2]; i.value='nose';"
                     "i.dispatchEvent(new Event('change'));})()")
    # a fourth pair for morph's minimum
    click_vertex(browser, 0, template[5])
    click_vertex(browser, 1, target[5])
    expected.append([template[5], target[5]])
    names = ["left_eye", "right_eye", "nose", "landmark_4"]
    assert [p["name"] for p in state(browser)["pairs"]] == names

    png = browser.screenshot()
    figures = ROOT / "results" / "report" / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    (figures / "landmarks.png").write_bytes(png)
    pixels = image(png)
    assert pixels.std() > 5 and len(np.unique(pixels.reshape(-1, 3), axis=0)) > 200

    # download for real: the file read back by read_landmarks is the pairs picked
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    try:
        browser.call("Browser.setDownloadBehavior", behavior="allow", downloadPath=str(downloads))
    except RuntimeError:
        browser.call("Page.setDownloadBehavior", behavior="allow", downloadPath=str(downloads))
    click_element(browser, "#download")
    saved = downloads / "ellipsoid_landmarks.json"
    deadline = time.monotonic() + 60
    while not (saved.is_file() and saved.stat().st_size) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert saved.is_file(), f"no download in {downloads}: {list(downloads.iterdir())}"
    assert json.loads(saved.read_text()) == {**browser.evaluate("morphlibPicker.exported()")}
    pairs, read_names = read_landmarks(saved, len(V), len(W), return_names=True)
    np.testing.assert_array_equal(pairs, expected)
    assert read_names == names
    assert browser.errors == []


def test_loaded_landmarks_show_their_dots(browser, tmp_path):
    from morphlib.cli import main
    from morphlib.io.meshfiles import write_mesh

    V, F, W, G = meshes()
    np.savez(tmp_path / "db.npz", vertices=np.stack([V, 1.1 * V]), faces=F, names=np.array(["sphere", "big"]))
    write_mesh(tmp_path / "ellipsoid.obj", W, G)
    eye = [1.0, 0.3, 1.7]  # direction of the page's initial view (azimuth 30°, elevation 15°, y up)
    template, target = front_vertices(V, F, eye), front_vertices(W, G, eye)
    lm = tmp_path / "lm.json"
    lm.write_text(json.dumps({"pairs": [[a, b] for a, b in zip(template, target)],
                              "names": ["left_ear", "right_ear", "nose", "chin"]}))
    page = tmp_path / "loaded.html"
    assert main(["landmarks", "--database", str(tmp_path / "db.npz"), "--input", str(tmp_path / "ellipsoid.obj"),
                 "--landmarks", str(lm), "--out", str(page), "--quiet"]) == 0
    open_page(browser, page)
    st = state(browser)
    assert [p["v"] for p in st["pairs"]] == [[a, b] for a, b in zip(template, target)]
    assert [p["name"] for p in st["pairs"]] == ["left_ear", "right_ear", "nose", "chin"]
    assert all(r is not None for r in st["residuals"])
    assert browser.evaluate("document.getElementById('picker').data[2].x.filter(x => x !== null).length") == 4
    # the dots are drawn: pair 1's colour (#e6194b) around its projected position on both meshes
    pixels = image(browser.screenshot())
    for side, vertex in ((0, template[0]), (1, target[0])):
        x, y, _ = browser.evaluate(f"morphlibPicker.project({side}, {vertex})")
        patch = pixels[int(y) - 8:int(y) + 9, int(x) - 8:int(x) + 9]
        close = np.abs(patch - [230, 25, 75]).max(axis=2) < 40
        assert close.sum() >= 10, f"no dot of pair 1 at ({x:.0f}, {y:.0f}) on side {side}"
    assert browser.errors == []


def test_lion_to_cat_page(browser, tmp_path):
    """The lion → cat case with the project's landmark file: its 12 pairs shown, each with a residual;
    this screenshot replaces the synthetic one as ``landmarks.png``."""
    from morphlib.io.database import load_database
    from morphlib.io.meshfiles import write_mesh
    from tests.conftest import DATASETS

    cat = DATASETS / "sumner_cat_poses" / "sumner_cat_poses.npz"
    lion = DATASETS / "sumner_lion_poses" / "sumner_lion_poses.npz"
    if not (cat.is_file() and lion.is_file()):
        pytest.skip(f"no Sumner cat and lion in {DATASETS}")
    from morphlib.cli import main

    lions = load_database(lion, validate=False)
    write_mesh(tmp_path / "lion-reference.obj", lions.vertices[0], lions.faces)
    page = tmp_path / "lion_to_cat.html"
    landmarks = ROOT / "config" / "landmarks" / "lion_to_cat.json"
    assert main(["landmarks", "--database", str(cat), "--input", str(tmp_path / "lion-reference.obj"),
                 "--landmarks", str(landmarks), "--out", str(page), "--quiet"]) == 0
    open_page(browser, page)
    st = state(browser)
    assert len(st["pairs"]) == 12 and all(r is not None for r in st["residuals"])
    assert browser.evaluate("[2, 3].map(t => document.getElementById('picker').data[t].x"
                            ".filter(x => x !== null).length)") == [12, 12]
    png = browser.screenshot()
    assert image(png).std() > 5
    figures = ROOT / "results" / "report" / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    (figures / "landmarks.png").write_bytes(png)
    assert browser.errors == []

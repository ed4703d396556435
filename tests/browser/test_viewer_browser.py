"""The viewer page in a real browser: headless Chromium (Debian's ``chromium``) over the DevTools protocol.

Runs with ``make test-browser`` (``MORPHLIB_BROWSER=1``); skipped otherwise, and where chromium is
absent. The page is the workflow's viewer of a showcase experiment when ``make run`` has written it,
else a small synthetic page. The screenshot after moving the slider is saved as
``results/report/figures/viewer.png``.
"""

import io
import os
from pathlib import Path

import numpy as np
import pytest

from tests.browser.cdp import Browser, chromium_binary

ROOT = Path(__file__).resolve().parents[2]
SHOWCASE = ("arms_down_to_overhead", "stride_to_mirror", "twist_past_90")

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(os.environ.get("MORPHLIB_BROWSER") != "1",
                       reason="browser test: run `make test-browser` (MORPHLIB_BROWSER=1)"),
    pytest.mark.skipif(chromium_binary() is None, reason="chromium not found (Debian: apt-get install chromium)"),
]


def synthetic_page(path):
    """Four methods bending a sphere differently, with faces marked as self-intersecting in some frames."""
    from morphlib.output.viewer import write_viewer
    from morphlib.synthetic import icosphere

    V, F = icosphere(3)
    K = 12

    def bend(s):
        W = V.copy()
        W[:, 0] += s * np.sin(3 * V[:, 1])
        return W

    methods = ["datadriven", "arap", "poisson", "linear"]
    morphs = {m: np.stack([bend((i + 1) * 0.5 * t) for t in np.linspace(0, 1, K)]) for i, m in enumerate(methods)}
    marked = np.zeros((K, len(F)), dtype=bool)
    marked[:, : len(F) // 3] = True
    intersections = {m: marked for m in methods}
    refs = morphs["datadriven"][[0, 6, 11]]
    return write_viewer(path, morphs, F, references=refs, reference_times=[0.0, 0.55, 1.0], title="synthetic",
                        intersections=intersections)


def page_under_test(tmp_path):
    override = os.environ.get("MORPHLIB_VIEWER_PAGE")
    if override:
        return Path(override).resolve()
    for name in SHOWCASE:
        page = ROOT / "results" / "viewer" / "default" / f"{name}.html"
        if page.is_file():
            return page
    return synthetic_page(tmp_path / "viewer.html")


def image(png):
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def assert_not_blank(pixels):
    # a blank page is one colour; the viewer has surfaces with shading
    assert pixels.std() > 5
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 200


def animation_done(gd):
    """A JavaScript test: no animation frame of plotly is queued (the queue exists only while
    an animation runs)."""
    return f"!(({gd}._transitionData || {{}})._frameQueue || []).length"


def drawn(browser):
    """Wait for two animation frames (the WebGL scenes redraw on the next frame)."""
    browser.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))")


def rect(browser, selector, text=None):
    """Centre-left geometry [left, top, width, height] of the first element matching ``selector``."""
    return browser.evaluate(
        "(function(){var els=[...document.querySelectorAll(%r)].filter(e => %s);"
        "var r=els[0].getBoundingClientRect(); return [r.left, r.top, r.width, r.height];})()"
        % (selector, "true" if text is None else f"e.textContent.includes({text!r})"))


@pytest.fixture(scope="module")
def browser():
    b = Browser(chromium_binary(), width=1400, height=1000)
    yield b
    b.close()


def test_viewer_page_in_headless_chromium(browser, tmp_path):
    page = page_under_test(tmp_path)
    browser.navigate(page.as_uri(), timeout=600)
    browser.wait_for("!!(window.morphlibViewer && document.getElementById('viewer')._fullLayout"
                     " && document.querySelectorAll('#viewer .gl-container canvas').length)", timeout=600)
    drawn(browser)
    assert browser.errors == []
    gd = "document.getElementById('viewer')"
    n_frames = browser.evaluate("window.morphlibViewer.frames")
    scenes = browser.evaluate("window.morphlibViewer.scenes")
    assert n_frames >= 2 and len(scenes) >= 2
    first = image(browser.screenshot())
    assert_not_blank(first)

    # move the slider: a real click on its rail, 85 % along
    left, top, width, height = rect(browser, "#viewer .slider-rail-rect")
    browser.click(left + 0.85 * width, top + height / 2)
    browser.wait_for(f"{gd}._fullLayout.sliders[0].active > 0", timeout=60)
    active = browser.evaluate(f"{gd}._fullLayout.sliders[0].active")
    assert abs(active - 0.85 * (n_frames - 1)) <= 1.5
    browser.wait_for(animation_done(gd), timeout=60)
    drawn(browser)
    second_png = browser.screenshot()
    second = image(second_png)
    assert_not_blank(second)
    changed = (np.abs(first - second).max(axis=2) > 30).mean()
    assert changed > 0.002, f"only {changed:.4%} of the pixels changed between frames 0 and {active}"

    # one orbit camera: dragging the first view turns every view the same way
    before = browser.evaluate(f"JSON.stringify({gd}._fullLayout.scene2.camera.eye)")
    domain = browser.evaluate(f"(function(){{var g={gd}, b=g.getBoundingClientRect(), s=g._fullLayout._size,"
                              "d=g._fullLayout.scene.domain; return [b.left + s.l + d.x[0] * s.w,"
                              "b.top + s.t + (1 - d.y[1]) * s.h, (d.x[1] - d.x[0]) * s.w, (d.y[1] - d.y[0]) * s.h];})()")
    x, y = domain[0] + domain[2] / 2, domain[1] + domain[3] / 2
    browser.call("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
    browser.call("Input.dispatchMouseEvent", type="mousePressed", x=x, y=y, button="left", buttons=1, clickCount=1)
    for step in range(1, 11):
        browser.call("Input.dispatchMouseEvent", type="mouseMoved", x=x + 12 * step, y=y + 3 * step, button="left",
                     buttons=1)
    browser.call("Input.dispatchMouseEvent", type="mouseReleased", x=x + 120, y=y + 30, button="left", buttons=0,
                 clickCount=1)
    browser.wait_for(f"JSON.stringify({gd}._fullLayout.scene2.camera.eye) !== {before!r}", timeout=60)
    eyes = browser.evaluate(f"{scenes!r}.map(s => {gd}._fullLayout[s].camera.eye)")
    for eye in eyes[1:]:
        assert eye == pytest.approx(eyes[0], abs=1e-9)

    # the self-intersection toggle shows the highlight traces (and hides them again)
    n_methods = browser.evaluate(f"{gd}.data.filter(t => t.name.endsWith('self-intersections')).length")
    left, top, width, height = rect(browser, "#viewer .updatemenu-button", text="self-intersections")
    browser.click(left + width / 2, top + height / 2)
    browser.wait_for(f"{gd}.data.filter(t => t.name.endsWith('self-intersections') && t.visible === true).length"
                     f" === {n_methods}", timeout=60)
    drawn(browser)
    highlighted_png = browser.screenshot()
    highlighted = image(highlighted_png)
    assert_not_blank(highlighted)
    faces_marked = browser.evaluate(f"{gd}._fullData.filter(t => t.name.endsWith('self-intersections'))"
                                    ".reduce((n, t) => n + (t.i ? t.i.length : 0), 0)")
    if faces_marked:
        def red(p):
            return ((p[..., 0] > 200) & (p[..., 1] < 80) & (p[..., 2] < 80)).sum()
        assert red(highlighted) > red(second) + 100
    figures = ROOT / "results" / "report" / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    (figures / "viewer.png").write_bytes(second_png)
    (figures / "viewer_intersections.png").write_bytes(highlighted_png)
    # the highlight stays on while the frames change
    rail = rect(browser, "#viewer .slider-rail-rect")
    browser.click(rail[0] + 0.3 * rail[2], rail[1] + rail[3] / 2)
    browser.wait_for(f"{gd}._fullLayout.sliders[0].active < {active}", timeout=60)
    browser.wait_for(animation_done(gd), timeout=60)
    assert browser.evaluate(f"{gd}.data.filter(t => t.name.endsWith('self-intersections') && t.visible === true)"
                            ".length") == n_methods
    browser.click(left + width / 2, top + height / 2)
    browser.wait_for(f"{gd}.data.filter(t => t.name.endsWith('self-intersections') && t.visible === true).length"
                     " === 0", timeout=60)
    assert browser.errors == []

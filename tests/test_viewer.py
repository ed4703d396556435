"""The viewer page: its figure (frames, highlight, references), the display copy's quantisation, its size."""

import base64
import re

import numpy as np
import pytest

from morphlib.errors import MorphlibError
from morphlib.output.viewer import LEVELS, MAX_REFERENCES, Quantiser, intersection_masks, viewer_figure, write_viewer
from morphlib.synthetic import icosphere

pytest.importorskip("plotly")

_DTYPES = {"i2": "<i2", "u2": "<u2", "u4": "<u4", "i4": "<i4", "f4": "<f4", "f8": "<f8", "u1": "u1"}


def decode(spec):
    """A plotly.js typed-array spec back to numpy."""
    return np.frombuffer(base64.b64decode(spec["bdata"]), dtype=_DTYPES[spec["dtype"]])


def morph_set(level=2, K=5, methods=("datadriven", "arap", "linear")):
    V, F = icosphere(level)
    frames = {m: np.stack([V * (1 + 0.2 * i * t) + [0.0, t, 0.0] for t in np.linspace(0, 1, K)])
              for i, m in enumerate(methods)}
    return frames, F


def crossing_triangles():
    """Two triangles piercing each other (no shared vertex): one intersecting pair."""
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0.5, 0.5, -1], [0.5, 0.5, 1], [1.5, 1.5, 0.0]], dtype=float)
    return V, np.array([[0, 1, 2], [3, 4, 5]])


def test_every_frame_of_every_method_is_rebuilt_from_the_page_within_the_quantisation_step():
    morphs, F = morph_set()
    figure, scenes = viewer_figure(morphs, F, intersections={m: np.zeros((5, len(F)), bool) for m in morphs})
    quantiser = Quantiser(np.concatenate([s.reshape(-1, 3) for s in morphs.values()]))
    assert len(figure["frames"]) == 5 and scenes[:3] == ["scene", "scene2", "scene3"]
    for k, frame in enumerate(figure["frames"]):
        assert frame["traces"] == list(range(6))
        for trace, (name, frames) in zip(frame["data"], morphs.items()):
            shown = np.stack([decode(trace[a]) for a in "xyz"], axis=1) / quantiser.scale + quantiser.lo
            assert np.abs(shown - frames[k]).max() <= quantiser.error() + 1e-12
    extent = np.ptp(np.concatenate([s.reshape(-1, 3) for s in morphs.values()]), axis=0).max()
    assert quantiser.error() == pytest.approx(0.5 * extent / LEVELS)
    faces = np.stack([decode(figure["data"][0][a]) for a in "ijk"], axis=1)
    np.testing.assert_array_equal(faces, F)


def test_the_highlight_holds_exactly_the_self_intersecting_faces_of_each_frame():
    V, F = crossing_triangles()
    apart = V + np.array([[0, 0, 0]] * 3 + [[5, 0, 0]] * 3)  # the second triangle moved away
    frames = np.stack([apart, V, apart])
    masks = intersection_masks(frames, F)
    np.testing.assert_array_equal(masks, [[False, False], [True, True], [False, False]])
    # counts from the metrics table: frames counted 0 are not searched again
    np.testing.assert_array_equal(intersection_masks(frames, F, counts=[0, 0, 0]), np.zeros((3, 2), bool))
    figure, _ = viewer_figure({"linear": frames}, F)
    highlight = [frame["data"][1] for frame in figure["frames"]]
    assert [len(decode(h["i"])) for h in highlight] == [0, 2, 0]
    assert "1 self-intersecting faces" not in str(figure["frames"][1]["layout"])
    assert "2 self-intersecting faces" in str(figure["frames"][1]["layout"])
    assert figure["data"][1]["visible"] is False  # off until the toggle


def test_toggle_shows_the_highlight_and_play_and_slider_drive_the_frames():
    morphs, F = morph_set(level=1, K=4)
    figure, _ = viewer_figure(morphs, F, intersections={m: np.zeros((4, len(F)), bool) for m in morphs}, fps=5.0)
    layout = figure["layout"]
    steps = layout["sliders"][0]["steps"]
    assert [s["args"][0] for s in steps] == [["0"], ["1"], ["2"], ["3"]]
    play, pause = layout["updatemenus"][0]["buttons"]
    assert play["args"][0] is None and play["args"][1]["frame"]["duration"] == pytest.approx(200.0)
    toggle = layout["updatemenus"][1]["buttons"][0]
    on, traces = toggle["args"]
    assert traces == [3, 4, 5, 0, 1, 2] and on["visible"][:3] == [True] * 3
    assert toggle["args2"][0]["visible"][:3] == [False] * 3


def test_references_are_shown_in_a_row_at_most_max_references():
    morphs, F = morph_set(level=1, K=4)
    refs = np.stack([morphs["datadriven"][0]] * 12)
    figure, scenes = viewer_figure(morphs, F, references=refs, reference_times=np.linspace(0, 1, 12),
                                   intersections={m: np.zeros((4, len(F)), bool) for m in morphs})
    assert len(scenes) == 3 + MAX_REFERENCES
    names = [t["name"] for t in figure["data"] if t["name"].startswith("reference")]
    assert names[0] == "reference t=0.00" and names[-1] == "reference t=1.00" and len(names) == MAX_REFERENCES
    assert f"({MAX_REFERENCES} of 12, evenly chosen)" in str(figure["layout"]["annotations"])
    domains = [figure["layout"][s]["domain"]["y"] for s in scenes]
    assert all(d == domains[3] for d in domains[3:]) and domains[3][1] < domains[0][0]


def test_mismatched_methods_are_a_one_line_error_naming_the_file(tmp_path):
    morphs, F = morph_set(level=1, K=4)
    morphs["linear"] = morphs["linear"][:3]
    with pytest.raises(MorphlibError, match=r"page\.html: viewer: every method must have the same number"):
        write_viewer(tmp_path / "page.html", morphs, F)
    assert not list(tmp_path.iterdir())


def test_a_10k_vertex_22_frame_4_method_page_is_self_contained_and_under_15_mb(tmp_path):
    V, F = icosphere(5)
    assert len(V) > 10000
    methods = ["datadriven", "arap", "poisson", "linear"]
    morphs = {m: np.stack([V + [0.0, 0.3 * i * t, 0.0] + 0.1 * t * np.sin(3 * V) for t in np.linspace(0, 1, 22)])
              for i, m in enumerate(methods)}
    no = {m: np.zeros((22, len(F)), bool) for m in methods}
    path = write_viewer(tmp_path / "big.html", morphs, F, references=morphs["datadriven"][[0, 7, 14, 21]],
                        reference_times=[0, 1 / 3, 2 / 3, 1], intersections=no, title="big")
    size = path.stat().st_size
    assert size < 15e6, f"{size / 1e6:.1f} MB"
    text = path.read_text()
    assert not re.search(r"<script[^>]+src=", text)  # plotly.js embedded, no network needed
    assert "plotly_relayout" in text and text.count('"name":"') >= 22


def test_report_links_the_viewer_pages_relative_to_the_report_folder(tmp_path):
    from morphlib.stages.report import viewer_link

    page = tmp_path / "results" / "viewer" / "default" / "twist.html"
    assert viewer_link(page, tmp_path / "results" / "report") == "../viewer/default/twist.html"

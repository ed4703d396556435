"""The landmark picking page (``morphlib landmarks``, :mod:`morphlib.output.picker`): the page's data,
the similarity-fit residuals against :func:`morphlib.geometry.align.similarity_transform`, the file the page
downloads read back by :func:`morphlib.foreign.landmarks.read_landmarks`, one-line errors, and the page's
pure JavaScript run by node where it is installed (the page itself: tests/browser)."""

import base64
import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from morphlib.cli import main
from morphlib.foreign.landmarks import read_landmarks
from morphlib.geometry.align import similarity_transform
from morphlib.io.meshfiles import write_mesh
from morphlib.output.picker import math_js, mirror_name, pair_residuals, similarity_fit
from morphlib.synthetic import icosphere, random_rotation


def page_data(html):
    match = re.search(r'<script type="application/json" id="picker-data">(.*?)</script>', html, re.S)
    return json.loads(match.group(1))


def decode(spec):
    dtype = {"f4": "<f4", "u2": "<u2", "u4": "<u4"}[spec["dtype"]]
    return np.frombuffer(base64.b64decode(spec["bdata"]), dtype=dtype)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A database of 3 spheres (642 vertices) and an input ellipsoid of another connectivity."""
    folder = tmp_path_factory.mktemp("picker")
    V, F = icosphere(3)
    models = np.stack([V, V * [1.0, 1.2, 1.0], V * [1.1, 1.0, 0.9]])
    np.savez(folder / "db.npz", vertices=models, faces=F, names=np.array(["round", "tall", "flat"]))
    W, G = icosphere(2)
    W = 2.5 * W * [1.3, 1.0, 0.8] + [4.0, -1.0, 2.0]
    write_mesh(folder / "blob.obj", W, G)
    return folder, models, F, W, G


def write_page(scene, tmp_path, *extra):
    folder = scene[0]
    out = tmp_path / "picker.html"
    code = main(["landmarks", "--database", str(folder / "db.npz"), "--input", str(folder / "blob.obj"),
                 "--out", str(out), "--quiet", *extra])
    assert code == 0
    return out


def test_page_embeds_both_meshes_whole_and_needs_no_network(scene, tmp_path):
    _, models, F, W, G = scene
    out = write_page(scene, tmp_path, "--template", "tall")
    html = out.read_text(encoding="utf-8")
    data = page_data(html)
    np.testing.assert_array_equal(decode(data["template"]["xyz"]).reshape(-1, 3), models[1].astype(np.float32))
    np.testing.assert_array_equal(decode(data["template"]["faces"]).reshape(-1, 3), F)
    np.testing.assert_allclose(decode(data["input"]["xyz"]).reshape(-1, 3), W.astype(np.float32), rtol=1e-6)
    np.testing.assert_array_equal(decode(data["input"]["faces"]).reshape(-1, 3), G)
    assert data["template"]["name"] == "tall" and data["input"]["name"] == "blob.obj"
    assert data["pairs"] == [] and data["download"] == "blob_landmarks.json"
    assert "Plotly.newPlot" in html and "window.morphlibPicker" in html and "morphlibMath" in html
    # self-contained: plotly inlined, nothing fetched
    assert not re.search(r'<script[^>]+src=|<link[^>]+href=', html)
    assert len(html) > 4_000_000


def test_preloaded_landmarks_are_embedded_with_their_names(scene, tmp_path):
    lm = tmp_path / "lm.json"
    lm.write_text(json.dumps({"_comment": "x", "left_ear": [3, 5], "right_ear": [7, 9], "nose": [11, 13],
                              "tail": [20, 21]}))
    data = page_data(write_page(scene, tmp_path, "--landmarks", str(lm)).read_text(encoding="utf-8"))
    assert data["pairs"] == [[3, 5], [7, 9], [11, 13], [20, 21]]
    assert data["names"] == ["left_ear", "right_ear", "nose", "tail"]
    csv = tmp_path / "lm.csv"
    csv.write_text("template,target\n1,2\n3,4\n5,6\n7,8\n")
    data = page_data(write_page(scene, tmp_path, "--landmarks", str(csv)).read_text(encoding="utf-8"))
    assert data["pairs"] == [[1, 2], [3, 4], [5, 6], [7, 8]]
    assert data["names"] == ["landmark_1", "landmark_2", "landmark_3", "landmark_4"]


def test_downloaded_layout_is_what_morph_reads(tmp_path):
    # the page's exported(): {"pairs", "names", "_comment"}; duplicate names are allowed in this layout
    path = tmp_path / "blob_landmarks.json"
    exported = {"pairs": [[0, 4], [10, 11], [5, 2], [33, 40]], "names": ["left_ear", "right_ear", "nose", "nose"],
                "_comment": "morphlib landmarks: ..."}
    path.write_text(json.dumps(exported, indent=1) + "\n")
    pairs, names = read_landmarks(path, 642, 162, return_names=True)
    np.testing.assert_array_equal(pairs, exported["pairs"])
    assert names == exported["names"]


@pytest.mark.parametrize("args, message", [
    (["--input", "{f}/missing.obj"], "{f}/missing.obj: file not found"),
    (["--landmarks", "{f}/bad_index.json"], "{f}/bad_index.json: landmark 'd': target vertex index 9999 out of range"),
    (["--landmarks", "{f}/bad.json"], "{f}/bad.json: not valid JSON"),
    (["--landmarks", "{f}/few.json"], "{f}/few.json: too few landmarks: 2"),
    (["--template", "7"], "no such model"),
    (["--out", "{f}/page.txt"], "{f}/page.txt: the picking page is written as .html"),
])
def test_errors_are_one_line_naming_the_file(scene, tmp_path, args, message):
    folder = scene[0]
    (folder / "bad_index.json").write_text(json.dumps({"a": [0, 1], "b": [2, 3], "c": [4, 5], "d": [6, 9999]}))
    (folder / "bad.json").write_text('{"a": [0, 1],')
    (folder / "few.json").write_text(json.dumps({"pairs": [[0, 1], [2, 3]]}))
    base = {"--database": str(folder / "db.npz"), "--input": str(folder / "blob.obj"), "--out": str(tmp_path / "p.html")}
    given = dict(zip(args[::2], [a.format(f=folder) for a in args[1::2]]))
    argv = [x for key, value in {**base, **given}.items() for x in (key, value)]
    result = subprocess.run([sys.executable, "-m", "morphlib", "landmarks", *argv], capture_output=True, text=True)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("morphlib: error: ")
    assert message.format(f=folder) in lines[0]
    assert not (tmp_path / "p.html").exists()


def noisy_pairs(seed, k=12, noise=0.01, reflect=False):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(k, 3)) * [3.0, 1.0, 0.5]
    R = random_rotation(rng)
    if reflect:
        R = R @ np.diag([1.0, 1.0, -1.0])
    Q = 2.7 * P @ R.T + [5.0, -2.0, 1.0] + noise * rng.normal(size=(k, 3))
    return P, Q


@pytest.mark.parametrize("seed, noise, reflect", [(0, 0.0, False), (1, 0.05, False), (2, 0.3, False),
                                                  (3, 0.05, True)])
def test_similarity_fit_equals_umeyama(seed, noise, reflect):
    P, Q = noisy_pairs(seed, noise=noise, reflect=reflect)
    M = similarity_fit(P, Q)
    np.testing.assert_allclose(M, similarity_transform(P, Q), atol=1e-9)
    assert np.linalg.det(M[:3, :3]) > 0
    U = similarity_transform(P, Q)
    np.testing.assert_allclose(pair_residuals(P, Q), np.linalg.norm(P @ U[:3, :3].T + U[:3, 3] - Q, axis=1),
                               atol=1e-9)


def test_a_wrong_pair_has_the_largest_residual():
    P, Q = noisy_pairs(4, k=10, noise=0.01)
    Q[6] = Q[2]  # pair 6 clicked on the point of pair 2
    r = pair_residuals(P, Q)
    assert np.argmax(r) == 6 and r[6] > 3 * np.median(r)
    assert np.all(np.isnan(pair_residuals(P[:2], Q[:2])))
    assert len(pair_residuals(np.zeros((0, 3)), np.zeros((0, 3)))) == 0


def test_mirror_name():
    assert mirror_name("left_ear") == "right_ear"
    assert mirror_name("Right-Hand") == "Left-Hand"
    assert mirror_name("EAR_LEFT") == "EAR_RIGHT"
    assert mirror_name("leftEar") == "rightEar"
    assert mirror_name("nose") == "nose"


@pytest.mark.skipif(shutil.which("node") is None, reason="node not installed")
def test_page_javascript_matches_python(tmp_path):
    cases = [noisy_pairs(seed, noise=noise, reflect=reflect)
             for seed, noise, reflect in [(0, 0.0, False), (1, 0.05, False), (2, 0.3, False), (3, 0.05, True)]]
    P, Q = noisy_pairs(4, k=10, noise=0.01)
    Q[6] = Q[2]
    cases += [(P, Q), (P[:3], Q[:3]), (P[:2], Q[:2])]
    names = ["left_ear", "Right-Hand", "EAR_LEFT", "leftEar", "nose"]
    script = tmp_path / "check.js"
    script.write_text(math_js() + "\nvar cases = " + json.dumps([[P.tolist(), Q.tolist()] for P, Q in cases]) +
                      ";\nvar names = " + json.dumps(names) + ";\nconsole.log(JSON.stringify({"
                      "residuals: cases.map(c => morphlibMath.pairResiduals(c[0], c[1]).map(x => isNaN(x) ? null : x)),"
                      "fits: cases.slice(0, 6).map(c => morphlibMath.similarityFit(c[0], c[1])),"
                      "names: names.map(morphlibMath.mirrorName)}));\n")
    out = json.loads(subprocess.run(["node", str(script)], capture_output=True, text=True, check=True).stdout)
    for (P, Q), r, in zip(cases, out["residuals"]):
        expected = pair_residuals(P, Q)
        if np.all(np.isnan(expected)):
            assert r == [None] * len(P)
        else:
            np.testing.assert_allclose(r, expected, atol=1e-9)
    for (P, Q), M in zip(cases, out["fits"]):
        np.testing.assert_allclose(M, similarity_transform(P, Q), atol=1e-9)
    assert out["names"] == [mirror_name(n) for n in names]

"""Suggested landmark pairs (:mod:`morphlib.foreign.suggest`, ``morphlib landmarks --suggest``): a
moved, scaled and renumbered copy of a template gets its own vertices back; among several poses the
input's own is fitted; farthest-point sampling spreads; the page carries the suggestions; and the
lion -> cat suggestions fall near the hand-checked landmarks when the datasets are present."""

import json
import re

import numpy as np
import pytest

from morphlib import synthetic
from morphlib.cli import main
from morphlib.errors import LandmarkError
from morphlib.foreign.suggest import farthest_point_vertices, global_fit, shape_distribution, suggest_landmarks
from morphlib.geometry.mesh import bounding_box_diagonal
from morphlib.io.meshfiles import write_mesh

from tests.conftest import real_dataset


def tapered_bend(angle):
    """A bent cylinder whose radius grows along it: no rotation maps it onto itself."""
    V, F = synthetic.cylinder(n_around=12, n_along=24)
    z = (V[:, 2] - V[:, 2].min()) / np.ptp(V[:, 2])
    V = V * np.c_[1.0 + 0.8 * z, 1.0 + 0.8 * z, np.ones(len(V))]
    return synthetic.bend_cylinder(V, angle), F


def moved_copy(V, F, seed):
    """``V`` turned, scaled by 3 and moved, its vertices renumbered: ``(W, G, order)`` with
    ``W[k] = moved V[order[k]]``."""
    rng = np.random.default_rng(seed)
    R = synthetic.random_rotation(rng)
    order = rng.permutation(len(V))
    inverse = np.argsort(order)
    W = 3.0 * V[order] @ R.T + [5.0, -2.0, 1.0]
    return W, inverse[F], order


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_moved_renumbered_copy_gets_its_own_vertices_back(seed):
    V, F = tapered_bend(0.9)
    W, G, order = moved_copy(V, F, seed)
    picked = farthest_point_vertices(V, 10)
    pairs, distances, fit = suggest_landmarks(V, F, W, G, picked)
    np.testing.assert_array_equal(pairs[:, 0], picked)
    np.testing.assert_array_equal(order[pairs[:, 1]], picked)  # the input vertex that is the template's
    assert distances.max() < 0.02 and fit.distance < 0.01  # the two meshes are sampled apart: ICP is near, not exact


def test_among_poses_the_inputs_own_is_fitted():
    poses = [tapered_bend(a) for a in (0.0, 0.6, 1.2, 1.8)]
    F = poses[0][1]
    templates = np.stack([V for V, _ in poses])
    W, G, _ = moved_copy(templates[2], F, 4)
    assert global_fit(templates, F, W, G).pose == 2
    # the D2 distribution does not see the motion, nor the scale
    moved = 3.0 * templates[2] @ synthetic.random_rotation(np.random.default_rng(0)).T + 7.0
    np.testing.assert_allclose(shape_distribution(templates[2]), shape_distribution(moved), atol=1e-12)


def test_farthest_point_sampling_starts_at_an_extremity_and_spreads():
    V, _ = tapered_bend(0.9)
    picked = farthest_point_vertices(V, 12)
    assert picked[0] == np.argmax(((V - V.mean(0)) ** 2).sum(1)) and len(set(picked.tolist())) == 12
    # each new sample is the farthest from the earlier ones, so these distances never grow
    gaps = [np.sqrt(((V[picked[:k]] - V[picked[k]]) ** 2).sum(1)).min() for k in range(1, 12)]
    assert all(a >= b - 1e-12 for a, b in zip(gaps, gaps[1:]))
    assert len(farthest_point_vertices(V[:5], 12)) == 5


def test_out_of_range_template_vertices_are_refused():
    V, F = tapered_bend(0.5)
    with pytest.raises(LandmarkError, match="must lie in 0"):
        suggest_landmarks(V, F, V, F, [len(V)])


def page_data(path):
    html = path.read_text(encoding="utf-8")
    found = re.search(r'<script type="application/json" id="picker-data">(.*?)</script>', html, re.S)
    return json.loads(found.group(1))


def test_the_page_carries_the_suggested_pairs(tmp_path):
    poses = [tapered_bend(a) for a in (0.0, 0.7, 1.4)]
    F = poses[0][1]
    np.savez(tmp_path / "db.npz", vertices=np.stack([V for V, _ in poses]), faces=F,
             names=np.array(["straight", "bent", "curled"]))
    W, G, order = moved_copy(poses[1][0], F, 7)
    write_mesh(tmp_path / "input.obj", W, G)
    base = ["landmarks", "--database", str(tmp_path / "db.npz"), "--input", str(tmp_path / "input.obj"), "--quiet"]
    assert main(base + ["--suggest", "--suggest-count", "6", "--out", str(tmp_path / "a.html")]) == 0
    data = page_data(tmp_path / "a.html")
    pairs = np.asarray(data["pairs"])
    assert len(pairs) == 6 and data["names"] == [f"suggested_{k}" for k in range(1, 7)]
    np.testing.assert_array_equal(order[pairs[:, 1]], pairs[:, 0])
    # with a landmark file: its template vertices and names, new input vertices
    lm = tmp_path / "lm.json"
    lm.write_text(json.dumps({"tip": [3, 1], "base": [200, 2], "side": [100, 4], "mid": [150, 5]}))
    assert main(base + ["--suggest", "--landmarks", str(lm), "--out", str(tmp_path / "b.html")]) == 0
    data = page_data(tmp_path / "b.html")
    pairs = np.asarray(data["pairs"])
    assert pairs[:, 0].tolist() == [3, 200, 100, 150] and data["names"] == ["tip", "base", "side", "mid"]
    np.testing.assert_array_equal(order[pairs[:, 1]], pairs[:, 0])


def test_a_suggestion_count_below_one_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "c.html"
    code = main(["landmarks", "--database", str(tmp_path / "absent.npz"), "--input", str(tmp_path / "absent.obj"),
                 "--suggest", "--suggest-count", "0", "--out", str(out)])
    assert code != 0 and not out.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["morphlib: error: --suggest-count must be at least 1, not 0"]


@pytest.mark.realdata
def test_lion_suggestions_fall_near_the_hand_checked_landmarks():
    from morphlib.foreign.landmarks import read_landmarks
    from morphlib.io.database import load_database

    cat, lion = real_dataset("sumner_cat_poses"), real_dataset("sumner_lion_poses")
    database = load_database(cat, validate=False)
    lions = load_database(lion, validate=False)
    hand = read_landmarks("config/landmarks/lion_to_cat.json", database.n_vertices, lions.n_vertices)
    for pose in (0, 5):  # standing, and leaping (another database pose fits it)
        V = np.asarray(lions.vertices[pose], dtype=np.float64)
        pairs, _, fit = suggest_landmarks(database.vertices, database.faces, V, lions.faces, hand[:, 0])
        error = np.linalg.norm(V[pairs[:, 1]] - V[hand[:, 1]], axis=1) / bounding_box_diagonal(V)
        assert np.median(error) < 0.03 and error.max() < 0.08, (pose, np.round(error, 3))

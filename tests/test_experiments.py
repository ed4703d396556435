import numpy as np
import pytest

from morphlib.errors import MorphlibError
from morphlib.io.database import MeshDatabase
from morphlib.offline.distance import distance_matrix
from morphlib.evaluation.experiments import (experiment_names, farthest_pairs, resolve_experiments, sequences,
                                  variant_exclusion, variant_names)
from morphlib.synthetic import bent_cylinder_database

EVALUATION = {"plausibility": {"pairs": 2, "keep_every": 2}, "fidelity": {"pairs": 2, "gap": 3}}


@pytest.fixture(scope="module")
def sequence_db():
    vertices, faces = bent_cylinder_database(angles=np.linspace(0, 1.4, 10))
    return MeshDatabase(vertices, faces, [f"f{i}" for i in range(10)])


def test_farthest_pairs_are_greedy_and_disjoint():
    dbar = np.abs(np.subtract.outer(np.arange(6.0), np.arange(6.0)))
    assert farthest_pairs(dbar, np.arange(6), 3) == [(0, 5), (1, 4), (2, 3)]


def test_sequence_protocols(sequence_db):
    spec = {"sequence": [0, 9], "experiments": [{"name": "ends", "source": 0, "target": "f9"}],
            "protocols": ["plausibility", "fidelity"]}
    experiments = resolve_experiments(sequence_db, spec, EVALUATION, distance_matrix(sequence_db.vertices))
    assert list(experiments) == experiment_names(spec, EVALUATION)
    assert experiments["ends"].target == 9 and experiments["ends"].variant == "full"
    p = experiments["plausibility-1"]
    assert p.heldout == [1, 3, 5, 7, 9] and p.exclude == p.heldout
    assert p.source not in p.heldout and p.target not in p.heldout
    assert (p.source, p.target) == (0, 8)  # the farthest kept frames
    for k in (1, 2):
        f = experiments[f"fidelity-{k}"]
        assert f.target - f.source == 3 and f.truth == list(range(f.source + 1, f.target))
        assert f.exclude == f.truth and f.variant == f"fidelity-{k}"
        assert variant_exclusion(experiments, f.variant) == f.truth
    assert experiments["fidelity-1"].source != experiments["fidelity-2"].source
    assert variant_names(spec, EVALUATION) == ["full", "plausibility", "fidelity-1", "fidelity-2"]


def test_cyclic_sequence_removes_copies_of_held_out_and_removed_frames():
    """A motion that repeats (frames 6-11 copy frames 0-5, like the horse gallop): the copy of
    a removed in-between frame, or of a held-out one, must not stay in the database."""
    vertices, faces = bent_cylinder_database(angles=np.linspace(0, 1.4, 6))
    vertices = np.concatenate([vertices, vertices])
    db = MeshDatabase(vertices, faces, [f"f{i}" for i in range(12)])
    spec = {"sequence": [0, 11], "protocols": ["plausibility", "fidelity"]}
    evaluation = {"plausibility": {"pairs": 1, "keep_every": 2}, "fidelity": {"pairs": 1, "gap": 3}}
    experiments = resolve_experiments(db, spec, evaluation, distance_matrix(db.vertices))
    f = experiments["fidelity-1"]
    copies = [c + 6 if c < 6 else c - 6 for c in f.truth]
    assert set(f.exclude) == set(f.truth) | set(copies)
    assert f.source not in f.exclude and f.target not in f.exclude
    # frames 8, 9 repeat 1, 2: removed frame 1 repeats kept frame 8 (not held out), and removed
    # frame 9 repeats kept frame 2
    distinct, _ = bent_cylinder_database(angles=np.linspace(0, 1.4, 8))
    db10 = MeshDatabase(distinct[np.r_[0:8, 1, 2]], faces, [f"f{i}" for i in range(10)])
    spec10 = {"sequence": [0, 9], "protocols": ["plausibility"]}
    p = resolve_experiments(db10, spec10, evaluation, distance_matrix(db10.vertices))["plausibility-1"]
    assert p.exclude == [1, 3, 5, 7, 9]
    assert p.heldout == [3, 5, 7]


def test_procedural_style_actions_and_heldout(sequence_db):
    extras = {"action": np.array(["a"] * 5 + ["b"] * 5), "frame": np.r_[np.arange(5), np.arange(5)][::-1].copy(),
              "heldout_vertices": sequence_db.vertices[:2] + 0.01}
    db = MeshDatabase(sequence_db.vertices, sequence_db.faces, sequence_db.names, extras)
    seqs = sequences(db, {})
    assert [s.tolist() for s in seqs] == [[4, 3, 2, 1, 0], [9, 8, 7, 6, 5]]
    spec = {"protocols": ["plausibility", "fidelity"]}
    experiments = resolve_experiments(db, spec, EVALUATION)
    assert experiments["plausibility-1"].variant == "full" and not experiments["plausibility-1"].exclude
    assert variant_names(spec, EVALUATION) == ["full", "fidelity-1", "fidelity-2"]
    f1, f2 = experiments["fidelity-1"], experiments["fidelity-2"]
    assert {f1.source, f2.source} <= set(range(10)) and f1.truth != f2.truth


def test_clear_errors(sequence_db):
    with pytest.raises(MorphlibError, match="plausibility needs a held-out set"):
        resolve_experiments(sequence_db, {"protocols": ["plausibility"]}, EVALUATION)
    with pytest.raises(MorphlibError, match="fidelity needs a sequence longer than gap=20"):
        resolve_experiments(sequence_db, {"sequence": [0, 9], "protocols": ["fidelity"]},
                            {**EVALUATION, "fidelity": {"pairs": 1, "gap": 20}})
    with pytest.raises(MorphlibError, match="not stored with the database"):
        resolve_experiments(sequence_db, {"experiments": [{"name": "nope"}]}, EVALUATION)

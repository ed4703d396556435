"""Inputs outside the database (Sec. 3.5) end to end: similarity invariance, open meshes, one
registration for inputs of one connectivity."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from morphlib.foreign.correspondence import carry, correspondence, mesh_boundary
from morphlib.foreign.inputs import remesh_inputs
from morphlib.foreign.morph import morph_foreign
from morphlib.geometry.align import rigid_align
from morphlib.geometry.closest import closest_points
from morphlib.geometry.meshing import isotropic_remesh
from morphlib.io.database import MeshDatabase
from morphlib.io.meshfiles import write_mesh
from morphlib.synthetic import bend_cylinder, bent_cylinder_database, cylinder, random_rotation

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets"
SCALES = (0.004, 1.0, 250.0)


def diag(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


def quiet(*_):
    pass


@pytest.fixture(scope="module")
def tubes():
    """A database of bent cylinders and a foreign pair: a thicker cylinder of its own
    connectivity, straight and bent by 60 degrees (one connectivity), with landmarks."""
    db, F = bent_cylinder_database(np.linspace(0.0, np.pi / 2, 7), n_around=12, n_along=16)
    V, G = cylinder(n_around=12, n_along=16)
    W, H = isotropic_remesh(V * [1.0, 1.3, 1.3], G, 0.09)
    ends = np.stack([W, bend_cylinder(W, np.pi / 3)])
    idx = np.linspace(0, len(db[0]) - 3, 14).astype(int)
    lm = np.c_[idx, cKDTree(W).query(db[0][idx] * [1.0, 1.3, 1.3])[1]]
    database = MeshDatabase(db, F, np.array([f"bend{k}" for k in range(len(db))]))
    return database, ends, H, lm


def write_inputs(folder, ends, H, lm, c, R, t):
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, V in enumerate(ends):
        path = folder / f"end{k}.obj"
        write_mesh(path, c * V @ R.T + t, H)
        paths.append(str(path))
    np.savetxt(folder / "lm.csv", lm, fmt="%d", delimiter=",", header="template,target", comments="")
    return paths, str(folder / "lm.csv")


def run_foreign(database, paths, landmarks, n_frames=5):
    return morph_foreign(database, paths[0], paths[1], landmarks=landmarks, n_frames=n_frames, say=quiet,
                         show_progress=False, max_size=10)


def test_foreign_morph_is_invariant_to_similarity_transforms(tubes, tmp_path):
    """Inputs scaled by 0.004, 1 and 250 and moved rigidly give the same references and the same
    frames up to that transform."""
    database, ends, H, lm = tubes
    rng = np.random.default_rng(5)
    runs = {}
    for c in SCALES:
        R, t = (np.eye(3), np.zeros(3)) if c == 1.0 else (random_rotation(rng), rng.normal(size=3) * 10 * c)
        paths, lm_file = write_inputs(tmp_path / f"s{c}", ends, H, lm, c, R, t)
        runs[c] = (c, R, t) + run_foreign(database, paths, lm_file)
    _, _, _, base, base_summary = runs[1.0]
    assert base.references is not None and len(base.references) >= 3  # the database guided it
    for c in SCALES:
        _, R, t, result, summary = runs[c]
        assert summary["closest_models"] == base_summary["closest_models"]
        assert [r["members"] for r in result.summary()["references"]] == \
            [r["members"] for r in base.summary()["references"]]
        for mine, ref in ((result.frames, base.frames), (result.references, base.references)):
            expected = c * ref @ R.T + t
            err = np.abs(mine - expected).max() / (c * diag(ref[0]))
            assert err <= 1e-6, (c, err)
    # frames come back in the input's own scale and placement: the first frame is the input
    c, R, t, result, _ = runs[250.0]
    d, _, _ = closest_points(result.frames[0], c * ends[0] @ R.T + t, H)
    assert d.max() / (c * diag(ends[0])) < 0.01


def test_inputs_of_one_connectivity_are_registered_once(tubes):
    database, ends, H, lm = tubes
    F = database.faces
    templates = database.vertices
    remeshed, quality = remesh_inputs(templates, F, [(ends[0], H), (ends[1], H)], [lm, lm], say=quiet)
    assert [q["mode"] for q in quality] == ["registered", "carried"]
    # the carried target lies on the bent input and matches a registration from scratch
    M = np.asarray(quality[1]["to_input"])
    back = remeshed[1] @ M[:3, :3].T + M[:3, 3]
    d, _, _ = closest_points(back, ends[1], H)
    # on the surface but where the untangling of the carried mesh relaxed a fold
    assert np.median(d) / diag(ends[1]) < 1e-5 and d.max() / diag(ends[1]) < 0.01
    scratch, q2 = remesh_inputs(templates, F, [(ends[1], H)], [lm], say=quiet)
    # (tangentially the two differ a little: a registration from scratch slides on the surface)
    gap = np.linalg.norm(scratch[0] - remeshed[1], axis=1) / diag(ends[1])
    assert gap.mean() < 0.01 and gap.max() < 0.05, (gap.mean(), gap.max())
    # another connectivity: registered, starting from the source's remeshing
    V2, G2 = isotropic_remesh(ends[1], H, 0.11)
    lm2 = np.c_[lm[:, 0], cKDTree(V2).query(ends[1][lm[:, 1]])[1]]
    other, q3 = remesh_inputs(templates, F, [(ends[0], H), (V2, G2)], [lm, lm2], say=quiet)
    assert [q["mode"] for q in q3] == ["registered", "registered_from_source"]
    gap = np.linalg.norm(other[1] - remeshed[1], axis=1) / diag(ends[1])
    assert gap.mean() < 0.01 and gap.max() < 0.05, (gap.mean(), gap.max())


def test_correspondence_carries_exactly_under_similarity():
    V, F = cylinder(n_around=10, n_along=8)
    rng = np.random.default_rng(2)
    X = V[:5] + rng.normal(scale=0.01, size=(5, 3))  # off the surface
    face = closest_points(X, V, F)[1]
    corr = correspondence(X, V, F, face)
    assert np.allclose(carry(corr, V, F), X, atol=1e-12)
    R, c, t = random_rotation(rng), 3.7, np.array([1.0, -2.0, 0.5])
    assert np.allclose(carry(corr, c * V @ R.T + t, F), c * X @ R.T + t, atol=1e-10)


def test_open_mesh_morph_covers_the_hole(tubes, tmp_path):
    """A foreign input with a hole (faces removed) and an open-ended database morph end to end;
    the template spans the hole close to where the surface was."""
    database, ends, H, lm = tubes
    W = ends[0]
    centre = W[np.argmin(np.abs(W[:, 0] + 0.5) + np.abs(W[:, 1] - 0.19))]
    hole = np.linalg.norm(W[H].mean(1) - centre, axis=1) < 0.12
    H_open = H[~hole]
    assert mesh_boundary(len(W), H_open).n_edges >= 6
    # an open database: the tube without its caps
    n_ring = 12 * 16
    tube_faces = database.faces[: 2 * 12 * 15]
    open_db = MeshDatabase(database.vertices[:, :n_ring], tube_faces, database.names)
    lm_open = lm[lm[:, 0] < n_ring]
    lm_open = lm_open[np.isin(lm_open[:, 1], np.unique(H_open))]
    paths, lm_file = write_inputs(tmp_path, ends, H_open, lm_open, 1.0, np.eye(3), np.zeros(3))
    result, summary = run_foreign(open_db, paths, lm_file)
    assert np.isfinite(result.frames).all() and result.frames.shape[1] == n_ring
    q = summary["remeshing"][0]
    assert q["unprojected_vertices"] > 0
    # every remeshed vertex, the ones across the hole included, lies near the closed surface
    d, _, _ = closest_points(result.frames[0], W, H)
    assert d.max() / diag(W) < 0.01, d.max() / diag(W)
    # the last frame is the remeshed bent input (up to the rigid motion onto the source's
    # placement), which lies on the bent input, across the hole too
    remeshed, quality = remesh_inputs(open_db.vertices, tube_faces, [(W, H_open), (ends[1], H_open)],
                                      [lm_open, lm_open], say=quiet)
    M = np.asarray(quality[1]["to_input"])
    target = remeshed[1] @ M[:3, :3].T + M[:3, 3]
    d, _, _ = closest_points(target, ends[1], H)
    assert d.max() / diag(W) < 0.01, d.max() / diag(W)
    assert np.abs(rigid_align(result.frames[-1], target) - target).max() / diag(W) < 1e-3


@pytest.mark.realdata
@pytest.mark.slow
def test_horse_poses_against_the_rescaled_gallop_database(tmp_path):
    """The original-scale Sumner horse poses as OBJ files, scaled by 0.004, 1 and 250 and moved,
    against the rescaled gallop database: same references, same frames up to the transform."""
    gallop = DATA / "sumner_horse_gallop" / "sumner_horse_gallop.npz"
    poses = DATA / "sumner_horse_poses" / "sumner_horse_poses.npz"
    if not (gallop.is_file() and poses.is_file()):
        pytest.skip(f"sumner_horse_gallop or sumner_horse_poses not found under {DATA}")
    with np.load(gallop) as data:
        database = MeshDatabase(data["vertices"][::4].astype(np.float64), data["faces"].astype(np.int64),
                                data["names"][::4])
    with np.load(poses) as data:
        ends = data["vertices"][[0, 3]].astype(np.float64)
        H = data["faces"].astype(np.int64)
    idx = np.linspace(0, ends.shape[1] - 1, 16).astype(int)
    lm = np.c_[idx, idx]
    rng = np.random.default_rng(7)
    runs = {}
    for c in SCALES:
        R, t = (np.eye(3), np.zeros(3)) if c == 1.0 else (random_rotation(rng), rng.normal(size=3) * c)
        paths, lm_file = write_inputs(tmp_path / f"s{c}", ends, H, lm, c, R, t)
        runs[c] = (c, R, t) + run_foreign(database, paths, lm_file, n_frames=4)
    base = runs[1.0][3]
    for c in SCALES:
        _, R, t, result, summary = runs[c]
        assert [q["mode"] for q in summary["remeshing"]] == ["registered", "carried"]
        for mine, ref in ((result.frames, base.frames), (result.references, base.references)):
            err = np.abs(mine - (c * ref @ R.T + t)).max() / (c * diag(ref[0]))
            assert err <= 1e-6, (c, err)


def test_refusals_name_the_file_and_its_role(tubes, tmp_path):
    from morphlib.errors import LandmarkError, RegistrationError

    database, ends, H, lm = tubes
    paths, lm_file = write_inputs(tmp_path, ends, H, lm, 1.0, np.eye(3), np.zeros(3))
    small = tmp_path / "small.obj"
    write_mesh(small, ends[1][:40], H[np.all(H < 40, axis=1)])
    with pytest.raises(LandmarkError, match=r"lm\.csv.*landmarks of the target mesh .*small\.obj.*--target-landmarks"):
        run_foreign(database, [paths[0], str(small)], lm_file)
    # a registration that cannot converge names the input and what to check
    from morphlib.foreign.remesh import remesh_to_template

    with pytest.raises(RegistrationError, match=r"^source mesh a\.obj: non-rigid registration.*check the landmarks"):
        remesh_to_template(database.vertices[0], database.faces, ends[1], H, lm, stiffness=[1e4],
                           max_residual=1e-4, name="source mesh a.obj")

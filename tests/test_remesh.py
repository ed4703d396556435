"""Correspondence remeshing (Sec. 3.5) and landmark files."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from morphlib.errors import LandmarkError, MeshTopologyError, MorphlibError, RegistrationError
from morphlib.foreign.landmarks import read_landmarks, validate_landmarks
from morphlib.foreign.remesh import mesh_topology, remesh_to_template
from morphlib.geometry.align import similarity_transform
from morphlib.geometry.meshing import isotropic_remesh
from morphlib.synthetic import bent_cylinder_database, icosphere, random_rotation, unit_cube


DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets"
LANDMARKS = Path(__file__).resolve().parents[1] / "config" / "landmarks" / "lion_to_cat.json"


def nearest_landmarks(V_true, W, idx):
    """Pairs [template vertex i, target vertex nearest to the true position of i]."""
    return np.c_[idx, cKDTree(W).query(V_true[idx])[1]]


def diag(V):
    return float(np.linalg.norm(V.max(0) - V.min(0)))


@pytest.fixture(scope="module")
def cylinders():
    return bent_cylinder_database(angles=[0.0, np.pi / 6], n_around=16, n_along=24)


# ------------------------------------------------------------------ landmarks


def test_validate_landmarks_errors():
    ok = np.array([[0, 1], [2, 3], [4, 5], [6, 7]])
    assert validate_landmarks(ok, 10, 10).dtype == np.int64
    with pytest.raises(LandmarkError, match="too few landmarks: 3"):
        validate_landmarks(ok[:3], 10, 10)
    with pytest.raises(LandmarkError, match="target vertex index 7 out of range.*6 vertices"):
        validate_landmarks(ok, 10, 6)
    with pytest.raises(LandmarkError, match="template vertex index -1"):
        validate_landmarks(np.r_[ok, [[-1, 8]]], 10, 10)
    with pytest.raises(LandmarkError, match="duplicate template vertex index 2"):
        validate_landmarks(np.r_[ok, [[2, 9]]], 10, 10)
    with pytest.raises(LandmarkError, match="duplicate target vertex index 5"):
        validate_landmarks(np.r_[ok, [[9, 5]]], 10, 10)
    with pytest.raises(LandmarkError, match="integers"):
        validate_landmarks(ok + 0.5, 10, 10)
    with pytest.raises(LandmarkError, match=r"\(L, 2\)"):
        validate_landmarks(np.arange(8), 10, 10)


def test_read_landmarks_formats(tmp_path):
    named = tmp_path / "named.json"
    named.write_text(json.dumps({"_comment": "ignored", "a": [0, 9], "b": [1, 8], "c": [2, 7],
                                 "d": [3, 6]}))
    L, names = read_landmarks(named, 4, 10, return_names=True)
    assert L.tolist() == [[0, 9], [1, 8], [2, 7], [3, 6]] and names == ["a", "b", "c", "d"]
    pairs = tmp_path / "pairs.json"
    pairs.write_text(json.dumps({"pairs": [[0, 9], [1, 8], [2, 7], [3, 6]]}))
    assert read_landmarks(pairs, 4, 10).tolist() == L.tolist()
    table = tmp_path / "lm.csv"
    table.write_text("name,template,target\na,0,9\nb,1,8\nc,2,7\nd,3,6\n")
    L2, names2 = read_landmarks(table, 4, 10, return_names=True)
    assert L2.tolist() == L.tolist() and names2 == names


def test_read_landmarks_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"nose": [0, 99], "b": [1, 8], "c": [2, 7], "d": [3, 6]}))
    with pytest.raises(LandmarkError, match=r"bad\.json: landmark 'nose': target vertex index 99"):
        read_landmarks(bad, 4, 10)
    few = tmp_path / "few.csv"
    few.write_text("template,target\n0,1\n1,2\n")
    with pytest.raises(LandmarkError, match=r"few\.csv: too few landmarks: 2"):
        read_landmarks(few, 4, 10)
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(LandmarkError, match=r"broken\.json: not valid JSON"):
        read_landmarks(broken, 4, 10)
    nocol = tmp_path / "nocol.csv"
    nocol.write_text("a,b\n0,1\n")
    with pytest.raises(LandmarkError, match=r"nocol\.csv:.*'template' and 'target'"):
        read_landmarks(nocol, 4, 10)
    with pytest.raises(LandmarkError, match=r"lm\.txt: unknown landmark file type"):
        read_landmarks(tmp_path / "lm.txt", 4, 10)
    with pytest.raises(LandmarkError, match="cannot read"):
        read_landmarks(tmp_path / "missing.json", 4, 10)


# ------------------------------------------------------------------ helpers


def test_similarity_transform_recovers_known_similarity():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(10, 3))
    R = random_rotation(rng)
    Q = 2.5 * P @ R.T + [1.0, -2.0, 3.0]
    M = similarity_transform(P, Q)
    assert np.allclose(P @ M[:3, :3].T + M[:3, 3], Q)
    assert np.allclose(M[:3, :3], 2.5 * R)


def test_mesh_topology_counts():
    V, F = unit_cube()
    topo = mesh_topology(len(V), F)
    assert topo.closed_single_component
    V2 = np.r_[V, V + 3.0]
    topo2 = mesh_topology(len(V2), np.r_[F, F + 8])
    assert topo2.n_components == 2 and topo2.n_boundary_edges == 0
    topo3 = mesh_topology(len(V), F[1:])
    assert topo3.n_components == 1 and topo3.n_boundary_edges == 3


def test_closed_meshes_are_required_only_on_request():
    V, F = icosphere(1)
    lm = np.c_[np.arange(6), np.arange(6)]
    two = (np.r_[V, V + 5.0], np.r_[F, F + len(V)])
    with pytest.raises(MeshTopologyError, match="target mesh is not.*2 connected component"):
        remesh_to_template(V, F, *two, lm, require_closed=True)
    with pytest.raises(MeshTopologyError, match="template is not.*3 boundary edge"):
        remesh_to_template(V, F[1:], V, F, lm, require_closed=True)
    # by default an open template (one face missing) is accepted
    r = remesh_to_template(V, F[1:], V, F, lm)
    assert np.allclose(r.V, V, atol=1e-6 * diag(V))
    with pytest.raises(LandmarkError, match="out of range"):
        remesh_to_template(V, F, V, F, np.r_[lm, [[6, 10 ** 6]]])


def test_registration_that_cannot_converge_reports_the_residual(cylinders):
    db, F = cylinders
    W, G = isotropic_remesh(db[1], F, 0.05)
    lm = nearest_landmarks(db[1], W, np.linspace(0, len(db[0]) - 3, 12).astype(int))
    # a single, nearly rigid stage cannot follow the bend
    with pytest.raises(RegistrationError, match=r"residual 0\.\d+ .*> max_residual 0\.0050"):
        remesh_to_template(db[0], F, W, G, lm, stiffness=[1e4], max_residual=0.005)


# ------------------------------------------------------------------ round trips


def test_round_trip_same_geometry_recovers_vertices(cylinders):
    """Remesh a model to another connectivity and back: original positions come back."""
    db, F = cylinders
    V = db[1]
    W, G = isotropic_remesh(V, F, 0.05)
    assert len(W) != len(V)
    lm = nearest_landmarks(V, W, np.linspace(0, len(V) - 3, 12).astype(int))
    r = remesh_to_template(V, F, W, G, lm)
    err = np.linalg.norm(r.V - V, axis=1) / diag(V)
    assert err.max() < 0.01, err.max()
    assert r.F is not F and np.array_equal(r.F, F)
    assert r.mean_template_to_target < 2e-3 and r.mean_target_to_template < 2e-3
    assert r.max_template_to_target < 0.01 and r.max_target_to_template < 0.01
    assert r.n_flipped == 0 and r.n_degenerate == 0
    assert r.residual < 0.005


def test_round_trip_other_proportions_and_pose():
    """Template: unit icosphere; target: a rotated, stretched, shifted and remeshed copy."""
    V, F = icosphere(3)
    rng = np.random.default_rng(3)
    R = random_rotation(rng)
    truth = (V * [1.6, 1.0, 0.7]) @ R.T + [2.0, -1.0, 0.5]
    W, G = isotropic_remesh(truth, F, 0.08)
    lm = nearest_landmarks(truth, W, np.arange(12))
    r = remesh_to_template(V, F, W, G, lm)
    err = np.linalg.norm(r.V - truth, axis=1) / diag(truth)
    # residual tangential error comes from landmarks snapped to the nearest target vertex
    assert err.mean() < 0.01 and err.max() < 0.03, (err.mean(), err.max())
    assert r.mean_template_to_target < 2e-3 and r.mean_target_to_template < 2e-3
    assert r.n_flipped == 0


def test_round_trip_changed_pose(cylinders):
    """Straight cylinder template onto a remeshed bent cylinder (30 degrees)."""
    db, F = cylinders
    W, G = isotropic_remesh(db[1], F, 0.05)
    lm = nearest_landmarks(db[1], W, np.linspace(0, len(db[0]) - 3, 12).astype(int))
    r = remesh_to_template(db[0], F, W, G, lm)
    err = np.linalg.norm(r.V - db[1], axis=1) / diag(db[1])
    assert err.mean() < 0.03, err.mean()
    assert r.mean_template_to_target < 3e-3 and r.mean_target_to_template < 3e-3
    assert r.n_flipped == 0
    # the registration moved the template far from its initial alignment
    assert np.linalg.norm(r.V - db[0], axis=1).max() > 0.2


# ------------------------------------------------------------------ real data


@pytest.mark.realdata
def test_lion_to_cat_landmark_file_fits_the_meshes():
    cat, lion = DATA / "sumner_cat_poses", DATA / "sumner_lion_poses"
    if not (cat.is_dir() and lion.is_dir()):
        pytest.skip(f"real datasets not found under {DATA}")
    C = np.load(cat / "sumner_cat_poses.npz")["vertices"][0].astype(np.float64)
    L = np.load(lion / "sumner_lion_poses.npz")["vertices"][0].astype(np.float64)
    lm, names = read_landmarks(LANDMARKS, len(C), len(L), return_names=True)
    assert len(lm) >= 8 and "nose_tip" in names and "tail_tip" in names
    # after a similarity fit the landmark pairs agree to a few percent of the diagonal
    M = similarity_transform(C[lm[:, 0]], L[lm[:, 1]])
    moved = C[lm[:, 0]] @ M[:3, :3].T + M[:3, 3]
    assert np.linalg.norm(moved - L[lm[:, 1]], axis=1).max() < 0.1 * diag(L)


def test_errors_are_morphlib_errors():
    assert issubclass(LandmarkError, MorphlibError)
    assert issubclass(RegistrationError, MorphlibError)
    assert issubclass(MeshTopologyError, MorphlibError)


def test_closest_pose_by_landmarks_picks_the_matching_pose():
    from morphlib.foreign.inputs import closest_pose_by_landmarks

    V, F = bent_cylinder_database(np.linspace(0, np.pi / 2, 6), n_around=8, n_along=10)
    rng = np.random.default_rng(3)
    pairs = np.stack([np.arange(0, V.shape[1], 7)] * 2, 1)
    # the input: model 4, scaled, rotated and moved (a similarity must not change the choice)
    moved = 1.7 * V[4] @ random_rotation(rng).T + np.array([3.0, -1.0, 2.0])
    index, rms = closest_pose_by_landmarks(V, moved, pairs)
    assert index == 4
    assert rms[4] < 1e-12 and np.all(np.delete(rms, 4) > 1e-3)


# ------------------------------------------------------------------ flip repair


def test_flip_repair_unfolds_folded_faces_on_the_surface():
    """A few vertices of a sphere remeshing pushed across their 1-ring (folded faces, still on
    the sphere) come out of the local flip repair with no flipped face, on the surface."""
    from morphlib.evaluation.intersections import self_intersections
    from morphlib.foreign.correspondence import CompatibleClosestPoints
    from morphlib.foreign.remesh import CorrespondenceRemesher, faces_against_surface
    from morphlib.geometry.closest import closest_points

    V, F = icosphere(3)
    R = CorrespondenceRemesher(V, F)
    target = CompatibleClosestPoints(V, F, R.cos_normal)
    X = V.copy()
    nbr = R._avg
    for v in (0, 40, 200, 500):  # far apart
        ring = nbr[v].indices
        p = X[v] + 1.6 * (X[ring[0]] - X[v])  # past its first neighbour: its faces fold
        X[v] = p / np.linalg.norm(p)
    before = faces_against_surface(X, F, V, F, target.N).sum()
    assert before >= 4
    Y = R._repair_flips(X, target, 0.01)
    assert faces_against_surface(Y, F, V, F, target.N).sum() == 0
    assert self_intersections(Y, F) <= self_intersections(X, F)
    d, _, _ = closest_points(Y, V, F)
    assert d.max() < 1e-6


def test_flipped_faces_on_an_edge_use_the_pseudo_normal():
    """A face above an edge of a cube (its centroid's closest point on the edge) is judged by the
    edge's pseudo-normal, not by whichever of the two cube faces the search returns."""
    from morphlib.foreign.remesh import faces_against_surface
    from morphlib.geometry.mesh import face_normals

    V, F = unit_cube()
    lo, hi = V.min(0), V.max(0)
    edge_mid = np.array([0.5 * (lo[0] + hi[0]), hi[1], hi[2]])  # the edge y = z = max
    c = edge_mid + 0.01 * np.array([0.0, 1.0, 1.0]) / np.sqrt(2)  # closest point: the edge
    for normal, flipped in (((0.0, -0.3, 1.0), False), ((0.0, 1.0, -0.3), False),
                            ((0.0, 0.3, -1.0), True)):
        n = np.array(normal) / np.linalg.norm(normal)
        u = np.array([1.0, 0.0, 0.0])
        w = np.cross(n, u)
        T = c + 0.01 * np.array([u, w, -u - w])
        tri = np.array([[0, 1, 2]])
        if face_normals(T, tri)[0] @ n < 0:
            tri = tri[:, ::-1]
        assert faces_against_surface(T, tri, V, F, face_normals(V, F))[0] == flipped, normal


# ------------------------------------------------------------------ stages called alone


def flat_grid(k=5):
    """A k x k vertex grid in the plane z = 0 (unit square), two triangles per cell, normals +z."""
    x, y = np.meshgrid(np.linspace(0.0, 1.0, k), np.linspace(0.0, 1.0, k), indexing="ij")
    V = np.c_[x.ravel(), y.ravel(), np.zeros(k * k)]
    idx = np.arange(k * k).reshape(k, k)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.r_[np.c_[a, b, c], np.c_[a, c, d]].astype(np.int64)
    return V, F


def test_flip_repair_stage_unfolds_a_folded_vertex_on_a_plane():
    """The flip repair alone (no remesher): one interior vertex of a flat grid pushed across its
    neighbour folds its faces; the repair puts it back inside its 1-ring, on the plane."""
    from morphlib.foreign.correspondence import CompatibleClosestPoints, mesh_boundary
    from morphlib.foreign.flip_repair import repair_flips
    from morphlib.foreign.surface_fit import neighbour_average_matrix
    from morphlib.foreign.surface_queries import faces_against_surface
    from morphlib.geometry.mesh import face_areas

    V, F = flat_grid(5)
    target = CompatibleClosestPoints(V, F, np.cos(np.radians(60)))
    centre = 12  # (0.5, 0.5): interior, its 1-ring the 6 vertices around it
    X = V.copy()
    X[centre] = [0.5 + 0.4, 0.5, 0.0]  # past its neighbour (0.75, 0.5): faces turn over
    flipped = faces_against_surface(X, F, V, F, target.N)
    assert flipped.sum() >= 2
    Y = repair_flips(X, F, V, neighbour_average_matrix(F, len(V)), target, 0.01)
    assert not faces_against_surface(Y, F, V, F, target.N).any()
    assert np.allclose(Y[:, 2], 0.0)  # lifted onto the target plane
    assert np.all(face_areas(Y, F) > 0.0)
    # only the patch moved: the grid's border stays
    assert np.array_equal(Y[mesh_boundary(len(V), F).vertex], V[mesh_boundary(len(V), F).vertex])
    # nothing flipped: the input comes back as it is
    assert repair_flips(V, F, V, neighbour_average_matrix(F, len(V)), target, 0.01) is V


def test_outlier_pull_puts_a_held_back_vertex_onto_the_surface_but_not_onto_a_rim():
    """The outlier pull alone: an interior vertex of a flat grid left 0.05 above the plane goes
    onto it (no face flips, nothing else moves); a border vertex past the target's border, whose
    closest point is on the rim, stays where it is."""
    from morphlib.foreign.correspondence import CompatibleClosestPoints
    from morphlib.foreign.flip_repair import pull_outliers
    from morphlib.foreign.surface_queries import faces_against_surface

    V, F = flat_grid(5)
    target = CompatibleClosestPoints(V, F, np.cos(np.radians(60)))
    X = V.copy()
    X[12, 2] = 0.05  # (0.5, 0.5), interior
    Y = pull_outliers(X, F, target, 0.004)
    assert abs(Y[12, 2]) < 1e-12 and np.allclose(Y[12, :2], X[12, :2])
    assert np.array_equal(np.delete(Y, 12, 0), np.delete(X, 12, 0))
    assert not faces_against_surface(Y, F, V, F, target.N).any()
    border = int(np.flatnonzero(np.isclose(V[:, 0], V[:, 0].max()) & np.isclose(V[:, 1], 0.5))[0])
    X = V.copy()
    X[border] += [0.2, 0.0, 0.1]  # beyond the edge x = max: its closest point lies on the rim
    assert np.array_equal(pull_outliers(X, F, target, 0.004), X)


def test_cover_stage_holds_back_the_step_that_would_fold():
    """The coverage step alone: a fit that would take a shrunk sphere onto the unit sphere but
    push one vertex across its neighbour is taken everywhere except around that vertex (the
    flip-aware line search), so no face flips and the sphere is covered closer than before."""
    from morphlib.foreign.correspondence import CompatibleClosestPoints
    from morphlib.foreign.surface_fit import neighbour_average_matrix
    from morphlib.foreign.surface_queries import flipped_on_target, surface_samples
    from morphlib.foreign.untangle import cover
    from morphlib.geometry.closest import closest_points

    V, F = icosphere(2)
    target = CompatibleClosestPoints(V, F, np.cos(np.radians(60)))
    start = 0.9 * V
    nbr = neighbour_average_matrix(F, len(V))[0].indices
    goal = V.copy()
    p = V[0] + 1.6 * (V[nbr[0]] - V[0])  # past its first neighbour, on the sphere
    goal[0] = p / np.linalg.norm(p)

    def gap(X):
        return max(closest_points(surface_samples(X, F), V, F)[0].max(),
                   closest_points(surface_samples(V, F), X, F)[0].max())

    assert flipped_on_target(goal, F, target, plain=True).any()  # the full step folds
    X = cover(start, F, target, lambda _: goal, rounds=1, snap_distance=0.0)
    assert not flipped_on_target(X, F, target, plain=True).any()
    assert gap(X) < gap(start)
    away = np.ones(len(V), dtype=bool)
    away[0] = False
    away[nbr] = False
    far_side = away & (V @ V[0] < 0.0)  # well away from the folding vertex: on the target
    assert np.allclose(np.linalg.norm(X[far_side], axis=1), 1.0)
    assert np.linalg.norm(X[0]) < 1.0 - 1e-6  # the folding vertex was held back
    assert cover(start, F, target, lambda _: goal, rounds=0, snap_distance=0.0) is start


def test_untangle_stage_opens_a_fold_and_leaves_clean_meshes_alone():
    """The untangling alone: a sphere remeshing with one vertex pushed across its 1-ring (still
    on the sphere) comes back with no face flipped against it; a clean one comes back as given."""
    from morphlib.foreign.correspondence import CompatibleClosestPoints
    from morphlib.foreign.surface_fit import neighbour_average_matrix
    from morphlib.foreign.surface_queries import faces_on_target, flipped_on_target
    from morphlib.foreign.untangle import untangle
    from morphlib.geometry.closest import closest_points

    V, F = icosphere(2)
    avg = neighbour_average_matrix(F, len(V))
    target = CompatibleClosestPoints(V, F, np.cos(np.radians(60)))
    X = V.copy()
    p = V[0] + 1.6 * (V[avg[0].indices[0]] - V[0])
    X[0] = p / np.linalg.norm(p)
    face, ok = faces_on_target(X, target)
    assert flipped_on_target(X, F, target, plain=True).any()
    Y, face_y, ok_y = untangle(X, face, ok, F, avg, target, iterations=50, patience=10, snap_distance=0.0)
    assert not flipped_on_target(Y, F, target, plain=True).any()
    assert ok_y.all() and closest_points(Y, V, F)[0].max() < 1e-9  # back on the target
    face0, ok0 = faces_on_target(V, target)
    out = untangle(V, face0, ok0, F, avg, target, iterations=50, patience=10, snap_distance=0.0)
    assert out[0] is V and out[1] is face0 and out[2] is ok0


# ------------------------------------------------------------------ fit figures and search structures


def grid_square(k=10):
    """A unit square in z = 0 as a (k x k) grid of 2 k^2 triangles."""
    x, y = np.meshgrid(np.linspace(0, 1, k + 1), np.linspace(0, 1, k + 1))
    V = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    i = np.arange(k)[:, None] * (k + 1) + np.arange(k)[None, :]
    a, b, c, d = i.ravel(), i.ravel() + 1, i.ravel() + k + 1, i.ravel() + k + 2
    return V, np.r_[np.c_[a, b, d], np.c_[a, d, c]].astype(np.int64)


def test_uncovered_area_is_the_share_of_the_input_away_from_the_remeshing():
    from morphlib.foreign.remesh import uncovered_area

    V, F = grid_square(10)
    assert uncovered_area(V, F, V, F) == 0.0
    # the remeshing covers the left half only: the right half's faces (whole grid cells) are off
    left = F[(V[F][:, :, 0] <= 0.5 + 1e-12).all(1)]
    assert uncovered_area(V, F, V, left) == pytest.approx(0.5)
    # moved off the plane by twice the tolerance: nothing is covered; by half of it: all is
    lifted = V + [0.0, 0.0, 2 * 0.002 * np.sqrt(2)]
    assert uncovered_area(V, F, lifted, F) == 1.0
    assert uncovered_area(V, F, V + [0.0, 0.0, 0.5 * 0.002 * np.sqrt(2)], F) == 0.0


def test_nearby_distances_equal_the_whole_surface_search():
    from morphlib.foreign.surface_queries import nearby_distances
    from morphlib.geometry.closest import closest_points, SurfaceTree

    V, F = icosphere(3)
    rng = np.random.default_rng(4)
    lo, hi = np.array([0.2, -0.3, 0.5]), np.array([0.6, 0.1, 0.9])
    P = lo + rng.random((200, 3)) * (hi - lo)
    whole = closest_points(P, V, F)
    assert np.array_equal(nearby_distances(P, V, F, lo, hi, 0.4), whole[0])
    # a reach too short for some points: the whole surface is searched, same distances
    assert np.array_equal(nearby_distances(P, V, F, lo, hi, 1e-3), whole[0])
    tree = SurfaceTree(V, F)
    for a, b in zip(tree.closest(P), whole):
        assert np.array_equal(a, b)


def test_remeshing_reports_the_seconds_of_every_stage(cylinders):
    db, F = cylinders
    W, G = isotropic_remesh(db[1], F, 0.05)
    lm = nearest_landmarks(db[1], W, np.linspace(0, len(db[1]) - 3, 12).astype(int))
    r = remesh_to_template(db[0], F, W, G, lm)
    stages = {"registration_s", "fit_s", "untangle_s", "cover_s", "repair_s", "tips_s", "checks_s"}
    assert stages == set(r.timings) and all(s >= 0 for s in r.timings.values())
    assert sum(r.timings.values()) <= r.time_s


def test_a_restart_registers_from_another_start_and_keeps_the_fewest_flipped_faces(cylinders, monkeypatch):
    """A remeshing with more flipped faces than ``restart_flipped`` is run again from the aligned
    template moved by RESTART_JITTER (seeded: the same every time), and the better one is kept."""
    from morphlib.foreign import remesh as remesh_module
    from morphlib.foreign.remesh import RESTART_JITTER, CorrespondenceRemesher

    db, F = cylinders
    W, G = isotropic_remesh(db[1], F, 0.05)
    lm = nearest_landmarks(db[1], W, np.linspace(0, len(db[1]) - 3, 12).astype(int))
    remesher = CorrespondenceRemesher(db[0], F)
    plain = remesher.remesh(W, G, lm)
    assert plain.attempts == [plain.n_flipped] == [0]  # nothing flipped: registered once
    starts = []
    original = remesh_module.register_nonrigid
    monkeypatch.setattr(remesh_module, "register_nonrigid", lambda V0, *a, **k: (starts.append(V0.copy()),
                                                                                original(V0, *a, **k))[1])
    again = [remesher._remesh_attempt(W, G, lm, "target", 1) for _ in range(2)]
    first = remesher._remesh_attempt(W, G, lm, "target", 0)
    moved = np.abs(starts[0] - starts[2])
    assert 0 < moved.max() < 10 * RESTART_JITTER and np.array_equal(starts[0], starts[1])
    assert np.array_equal(again[0].V, again[1].V) and np.array_equal(first.V, plain.V)
    assert again[0].hausdorff < 0.01 and again[0].n_flipped == 0

    # the choice: attempts in order until one is within restart_flipped (20), at most restarts (2)
    # more, the fewest flipped faces kept (the first on a tie), the seconds of all added up
    outcomes = {0: 30, 1: 7, 2: 1}  # flipped faces of each attempt

    def attempt(self, V, G_, pairs, name, k, setup=None):
        return first.__class__(**{**first.__dict__, "n_flipped": outcomes[k], "landmark_error": k,
                                  "timings": {"registration_s": 1.0}})

    monkeypatch.setattr(CorrespondenceRemesher, "_remesh_attempt", attempt)
    kept = remesher.remesh(W, G, lm)
    assert kept.attempts == [30, 7] and kept.landmark_error == 1 and kept.timings["registration_s"] == 2.0
    outcomes.update({1: 40, 2: 30})
    kept = remesher.remesh(W, G, lm)  # both restarts worse or level: the first is kept
    assert kept.attempts == [30, 40, 30] and kept.landmark_error == 0 and kept.timings["registration_s"] == 3.0
    outcomes[2] = 25
    assert remesher.remesh(W, G, lm).landmark_error == 2
    outcomes[0] = 20
    assert remesher.remesh(W, G, lm).attempts == [20]  # at restart_flipped: no restart
    outcomes[0] = 21
    assert CorrespondenceRemesher(db[0], F, restarts=1).remesh(W, G, lm).attempts == [21, 40]
    assert CorrespondenceRemesher(db[0], F, restarts=0).remesh(W, G, lm).attempts == [21]
    with pytest.raises(MorphlibError, match="restarts"):
        CorrespondenceRemesher(db[0], F, restarts=-1)

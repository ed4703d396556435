"""Deformation transfer [SP04] and the closest-model ARAP fit (Eq. 8) of Sec. 3.5."""

import numpy as np
import pytest

from morphlib.errors import TransferError
from morphlib.geometry.gradients import face_frames
from morphlib.synthetic import (bent_cylinder_database, icosphere, random_rotation,
                                single_triangle, unit_cube)
from morphlib.foreign.transfer import (DeformationTransfer, closest_model, deformation_transfer,
                               fit_closest_model)

METHODS = ["poisson", "sumner"]


@pytest.fixture(scope="module")
def database():
    return bent_cylinder_database(angles=np.linspace(0.0, np.pi / 2, 5), n_around=12,
                                  n_along=16)


def centred(X):
    return X - X.mean(axis=-2, keepdims=True)


def test_fourth_vertex_of_single_triangle():
    V, F = single_triangle()
    frame = face_frames(V, F)[0]
    # e1, e2 and the normal scaled by 1 / sqrt(|e1 x e2|) = 1
    assert np.allclose(frame, [[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    frame2 = face_frames(4.0 * V, F)[0]
    assert np.allclose(frame2, 4.0 * frame)  # v4 offset scales linearly


@pytest.mark.parametrize("method", METHODS)
def test_identity_deformation_gives_target_rest(database, method):
    db, F = database
    rng = np.random.default_rng(0)
    target = db[0] * [1.0, 1.4, 0.8] + 0.005 * rng.normal(size=db[0].shape)
    dt = DeformationTransfer(db[0], target, F, method=method)
    assert np.allclose(dt.transfer(db[0]), target, atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_rigid_motion_is_transferred(database, method):
    db, F = database
    rng = np.random.default_rng(1)
    target = db[2] * [1.2, 1.0, 0.9]
    R = random_rotation(rng)
    t = np.array([0.3, -2.0, 1.0])
    dt = DeformationTransfer(db[0], target, F, method=method)
    out = dt.transfer(db[0] @ R.T + t)
    assert np.allclose(centred(out), centred(target) @ R.T, atol=1e-9)
    # translation convention: the centroid moves by the source centroid's offset
    offset = (db[0] @ R.T + t).mean(0) - db[0].mean(0)
    assert np.allclose(out.mean(0), target.mean(0) + offset)


@pytest.mark.parametrize("method", METHODS)
def test_self_transfer_reproduces_deformation(database, method):
    """Source == target: the transferred deformation is the deformed source itself."""
    db, F = database
    dt = DeformationTransfer(db[0], db[0], F, method=method)
    assert np.allclose(dt.transfer(db[3]), db[3], atol=1e-8)


@pytest.mark.parametrize("method", METHODS)
def test_scaled_target_gets_scaled_deformation(database, method):
    db, F = database
    dt = DeformationTransfer(db[0], 2.0 * db[0], F, method=method)
    out = dt.transfer_many(db[1:4])
    assert np.allclose(centred(out), 2.0 * centred(db[1:4]), atol=1e-8)


@pytest.mark.parametrize("method", METHODS)
def test_transfer_many_matches_transfer(method):
    V, F = icosphere(2)
    rng = np.random.default_rng(2)
    target = V * [1.5, 1.0, 0.6]
    deformed = V[None] + 0.05 * rng.normal(size=(3,) + V.shape)
    dt = DeformationTransfer(V, target, F, method=method)
    many = dt.transfer_many(deformed)
    assert many.shape == (3,) + V.shape
    for k in range(3):
        assert np.allclose(many[k], dt.transfer(deformed[k]), atol=1e-10)
    assert np.allclose(deformation_transfer(V, target, F, deformed, method=method), many)


def test_bend_transfers_to_a_thicker_cylinder(database):
    """A thicker cylinder receives the bend: its axis follows the source's axis."""
    db, F = database
    thick = db[0] * [1.0, 2.0, 2.0]
    out = DeformationTransfer(db[0], thick, F).transfer(db[4])
    rings = lambda X: X[:-2].reshape(16, 12, 3).mean(1)  # noqa: E731
    axis_src, axis_out = rings(db[4]), rings(out)
    axis_out += axis_src.mean(0) - axis_out.mean(0)
    assert np.abs(axis_out - axis_src).max() < 0.05
    radius = np.linalg.norm(out[:-2].reshape(16, 12, 3) - rings(out)[:, None], axis=2)
    assert np.allclose(radius[[0, -1]], 0.3, atol=0.02)  # the ends keep their new thickness


def test_transfer_input_errors():
    V, F = unit_cube()
    with pytest.raises(TransferError, match="target rest shape has 7 vertices"):
        DeformationTransfer(V, V[:7], F)
    with pytest.raises(TransferError, match="unknown deformation transfer method"):
        DeformationTransfer(V, V, F, method="magic")
    dt = DeformationTransfer(V, V, F)
    with pytest.raises(TransferError, match=r"must be \(8, 3\)"):
        dt.transfer(V[:5])
    with pytest.raises(TransferError, match="NaN"):
        dt.transfer(np.full_like(V, np.nan))


# ------------------------------------------------------------------ closest model, Eq. 8


def test_closest_model_finds_rigidly_moved_member(database):
    db, _ = database
    rng = np.random.default_rng(4)
    R = random_rotation(rng)
    query = db[3] @ R.T + [5.0, -1.0, 2.0]
    index, dbar = closest_model(query, db, return_distances=True)
    assert index == 3
    assert dbar[3] < 1e-10 and np.all(np.delete(dbar, 3) > 1e-3)
    # the distance grows with the bend-angle difference
    assert np.all(np.diff(dbar[3:]) > 0) and np.all(np.diff(dbar[:4]) < 0)


def test_closest_model_shape_error(database):
    db, _ = database
    with pytest.raises(TransferError, match="database must be"):
        closest_model(db[0][:-1], db)


def test_fit_closest_model_large_lambda_returns_the_input(database):
    db, F = database
    rng = np.random.default_rng(5)
    R = random_rotation(rng)
    remeshed = (db[2] * [1.0, 1.3, 1.3]) @ R.T + [1.0, 2.0, 3.0]
    index, fitted = fit_closest_model(remeshed, db, F, lam=1e6)
    assert index == 2
    assert np.abs(fitted - remeshed).max() < 1e-3


def test_fit_closest_model_keeps_database_shape_for_small_lambda(database):
    """Eq. 8: small lambda keeps S_S's local shape (thin cylinder), large follows the input."""
    db, F = database
    R = random_rotation(np.random.default_rng(6))
    remeshed = (db[2] * [1.0, 1.3, 1.3]) @ R.T
    radius = lambda X: np.linalg.norm(  # noqa: E731
        centred(X[:-2].reshape(16, 12, 3)), axis=2).mean()
    _, soft = fit_closest_model(remeshed, db, F, lam=0.2)
    _, firm = fit_closest_model(remeshed, db, F, lam=1e5)
    r_db, r_in = radius(db[2]), radius(remeshed)
    assert abs(radius(soft) - r_db) < abs(radius(soft) - r_in)
    assert abs(radius(firm) - r_in) < 0.02 * r_in


@pytest.mark.parametrize("method", METHODS)
def test_degenerate_target_faces_are_tolerated(method):
    """A remeshed input may contain collapsed faces; the system must stay solvable."""
    V, F = icosphere(2)
    target = V * [1.3, 1.0, 0.8]
    a, b = F[0, 0], F[0, 1]
    target[a] = target[b] + 1e-12  # collapses the faces around edge (a, b)
    dt = DeformationTransfer(V, target, F, method=method)
    assert np.abs(dt.transfer(V) - target).max() < 1e-6
    R = random_rotation(np.random.default_rng(7))
    assert np.allclose(centred(dt.transfer(V @ R.T)), centred(target) @ R.T, atol=1e-6)

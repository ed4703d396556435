"""Part-aware correspondences (issue 14, item 4): where two parts come close, closest points
restricted by geodesic consistency with the landmarks do not jump to the other part."""

import numpy as np
import pytest

from morphlib.foreign.correspondence import CompatibleClosestPoints, GeodesicConsistency, landmark_geodesics
from morphlib.foreign.remesh import CorrespondenceRemesher, remesh_to_template
from morphlib.geometry.closest import closest_points
from morphlib.geometry.mesh import vertex_normals
from morphlib.synthetic import cylinder, rotation_matrix

N_AROUND, N_ALONG = 12, 30


def fold(V, angle, y0, softness=0.15):
    """Fold the right half (x > 0) of a cylinder along x by ``angle`` about the z axis through
    ``(0, y0, 0)``: at 180 degrees it lies parallel above the left half, centres ``2 y0`` apart."""
    w = np.clip((V[:, 0] + softness) / (2 * softness), 0.0, 1.0)
    w = w * w * (3 - 2 * w)
    out = V.copy()
    for i in np.nonzero(w > 0)[0]:
        out[i] = rotation_matrix((0.0, 0.0, 1.0), w[i] * angle) @ (V[i] - [0.0, y0, 0.0]) + [0.0, y0, 0.0]
    return out


@pytest.fixture(scope="module")
def hairpin():
    """A thin tube folded into a hairpin: two arms 0.04 apart (radius 0.1), landmarks at both
    tips, at the elbow and along both arms; arm labels -1 (left), +1 (folded), 0 (elbow)."""
    V, F = cylinder(N_AROUND, N_ALONG, radius=0.1, length=2.0)
    rest_x = V[:, 0]
    S = fold(V, np.pi, 0.12)
    rings = [3, 15, 26]
    idx = np.array([len(V) - 2, len(V) - 1] + [r * N_AROUND for r in rings])
    lm = np.c_[idx, idx]
    part = np.where(rest_x < -0.25, -1, np.where(rest_x > 0.25, 1, 0))
    return S, F, lm, part


def wrong_part(part, F_target, face):
    """(n,) bool: vertices of an arm whose closest point lies on a face touching the other arm."""
    on = part[F_target[face]]
    return (part != 0) & np.any(on == -part[:, None], axis=1)


def thickened_left_arm(S, F, part, by=0.2):
    """The hairpin with its left arm pushed out along the normals by ``by`` (a thicker body after
    alignment, as between two characters): its top passes the folded arm's centre line."""
    X = S.copy()
    left = part < 0
    X[left] += by * vertex_normals(S, F)[left]
    return X


def test_landmark_geodesics_follow_the_surface(hairpin):
    S, F, lm, part = hairpin
    G = landmark_geodesics(S, F, lm[:, 1])
    assert G.shape == (len(S), len(lm)) and np.all(np.isfinite(G))
    assert np.allclose(G[lm[:, 1], np.arange(len(lm))], 0.0)
    # the two tips are close in space (the arms lie side by side) but far along the surface
    tip_a, tip_b = lm[0, 1], lm[1, 1]
    scale = np.median(G[lm[:, 1]][G[lm[:, 1]] > 0])  # 1: the unit of the distances
    assert np.isclose(scale, 1.0)
    assert np.linalg.norm(S[tip_a] - S[tip_b]) < 0.3  # the tube is 2 long
    assert G[tip_b, 0] >= 1.0  # as far as the typical pair of landmarks


def test_closest_points_do_not_jump_to_the_other_part(hairpin):
    """Template vertices of the thickened left arm lie nearer the folded arm's top (agreeing
    normal) than their own arm: plain compatible closest points jump, restricted ones do not."""
    S, F, lm, part = hairpin
    X = thickened_left_arm(S, F, part)
    N = vertex_normals(X, F)
    left = part < 0
    plain = CompatibleClosestPoints(S, F, np.cos(np.radians(60)))
    _, face, _, ok = plain.query(X, N)
    jumped = wrong_part(part, F, face) & ok
    assert jumped[left].mean() > 0.15, jumped[left].mean()  # the case does provoke jumps
    geo = GeodesicConsistency.of_meshes(S, F, S, F, lm)
    restricted = CompatibleClosestPoints(S, F, np.cos(np.radians(60)), geodesic=geo)
    _, face_r, _, ok_r = restricted.query(X, N, G_P=geo.G_template)
    assert not np.any(wrong_part(part, F, face_r) & ok_r)
    # and the restriction keeps the matches on the right part
    right = ok & ~wrong_part(part, F, face)
    assert ok_r[right].mean() > 0.95, ok_r[right].mean()


@pytest.mark.parametrize("tolerance, expect_jumps", [(None, True), (0.5, False)])
def test_registration_correspondences_stay_on_their_part(hairpin, tolerance, expect_jumps):
    """The correspondences of a registration iteration (template -> target and target ->
    template) from the thickened template: with the geodesic restriction no accepted pair joins
    the two arms."""
    S, F, lm, part = hairpin
    X = thickened_left_arm(S, F, part)
    rm = CorrespondenceRemesher(X, F, geodesic_tolerance=tolerance)
    geo = None if tolerance is None else GeodesicConsistency.of_meshes(X, F, S, F, lm, tolerance=tolerance)
    target = CompatibleClosestPoints(S, F, rm.cos_normal, geodesic=geo)
    w, C, ws, Bs, _ = rm._correspondences(X, target, vertex_normals(S, F), S)
    _, face, _ = closest_points(C, S, F)
    bad_fwd = (w > 0) & wrong_part(part, F, face)
    # target vertex j pulls the template points of the row's faces: the other arm's?
    rows, cols = Bs.nonzero()
    bad_back = (ws[rows] > 0) & (part[rows] * part[cols] < 0)
    if expect_jumps:
        assert bad_fwd[part < 0].mean() > 0.15
    else:
        assert not bad_fwd.any() and not bad_back.any()


def test_registration_of_the_hairpin_keeps_its_parts(hairpin):
    """A whole registration onto the hairpin from a half-open fold of a thicker tube: every template
    vertex ends on its own arm."""
    S, F, lm, part = hairpin
    V, _ = cylinder(N_AROUND, N_ALONG, radius=0.16, length=2.0)
    T = fold(V, np.radians(120), 0.17)
    r = remesh_to_template(T, F, S, F, lm, max_residual=1.0)
    assert not wrong_part(part, F, r.correspondence.face).any()

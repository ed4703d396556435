import numpy as np
import pytest
import scipy.sparse as sp

from morphlib import synthetic
from morphlib.errors import MorphlibError
from morphlib.geometry import mesh as g


def flat_grid(k=5):
    xs = np.linspace(0.0, 1.0, k)
    V = np.array([[x, y, 0.0] for y in xs for x in xs])
    F = []
    for r in range(k - 1):
        for c in range(k - 1):
            a, b = r * k + c, r * k + c + 1
            d, e = a + k, b + k
            F += [(a, b, e), (a, e, d)]
    return V, np.array(F, dtype=np.int64)


def obtuse_pair():
    """Two triangles sharing edge (0, 1), each with a 120 degree angle opposite it."""
    h = 0.5 / np.sqrt(3.0)  # apex height giving 120 degrees at the apex
    V = np.array([[-0.5, 0, 0], [0.5, 0, 0], [0, h, 0], [0, -h, 0]])
    F = np.array([[0, 1, 2], [1, 0, 3]], dtype=np.int64)
    return V, F


def test_edges_counts():
    _, F = synthetic.single_triangle()
    assert g.edges(F).tolist() == [[0, 1], [0, 2], [1, 2]]
    _, F = synthetic.unit_cube()
    assert len(g.edges(F)) == 18
    V, F = synthetic.icosphere(2)
    E = g.edges(F)
    assert len(E) == 3 * len(F) // 2
    assert np.all(E[:, 0] < E[:, 1])
    assert len(V) - len(E) + len(F) == 2  # Euler characteristic of a sphere


def test_edge_face_counts():
    V, F = synthetic.icosphere(2)
    E, counts, forward = g.edge_face_counts(F, len(V))
    assert np.array_equal(E, g.edges(F))
    assert np.all(counts == 2) and np.all(forward == 1)  # closed, consistently wound
    E, counts, forward = g.edge_face_counts(F[1:], len(V))
    assert counts.sum() == 3 * (len(F) - 1) and np.sum(counts == 1) == 3
    assert g.directed_edges(F[:1]).tolist() == [[F[0, 0], F[0, 1]], [F[0, 1], F[0, 2]],
                                                [F[0, 2], F[0, 0]]]


def test_cotangent_weights_right_triangle():
    V, F = synthetic.single_triangle()
    W = g.cotangent_weights(V, F).toarray()
    # right angle at vertex 0 is opposite edge (1, 2); 45 degrees at 1 and 2
    expected = np.array([[0, 1, 1], [1, 0, 0], [1, 0, 0]], dtype=float)
    np.testing.assert_allclose(W, expected, atol=1e-12)


def test_cotangent_weights_equilateral():
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    F = np.array([[0, 1, 2]])
    W = g.cotangent_weights(V, F).toarray()
    off = ~np.eye(3, dtype=bool)
    np.testing.assert_allclose(W[off], 1 / np.sqrt(3), atol=1e-12)
    assert np.all(np.diag(W) == 0)


def test_cotangent_weights_symmetric_and_summed_over_two_faces():
    V, F = synthetic.unit_cube()
    W = g.cotangent_weights(V, F)
    assert abs(W - W.T).max() < 1e-14
    # cube diagonal of a face: opposite angles are two right angles -> 0; cube edges get
    # cot(45) from each adjacent face (or from the diagonal split), a positive value
    E, w = g.edge_weights(V, F)
    np.testing.assert_allclose(np.asarray(W[E[:, 0], E[:, 1]]).ravel(), w)


def test_negative_weights_kept_by_default_and_clamped_on_request():
    V, F = obtuse_pair()
    E, w = g.edge_weights(V, F)
    shared = np.where((E[:, 0] == 0) & (E[:, 1] == 1))[0][0]
    np.testing.assert_allclose(w[shared], 2 / np.tan(np.radians(120)), atol=1e-12)
    assert w[shared] < 0
    # kept negatives still give a positive semi-definite Laplacian (P1 stiffness matrix)
    L = g.cotangent_laplacian(V, F).toarray()
    assert np.linalg.eigvalsh(L).min() > -1e-12
    _, wc = g.edge_weights(V, F, clamp=1e-3)
    assert wc[shared] == pytest.approx(1e-3)
    np.testing.assert_allclose(np.delete(wc, shared), np.delete(w, shared))
    Wc = g.cotangent_weights(V, F, clamp=1e-3)
    assert Wc[0, 1] == pytest.approx(1e-3) and Wc[1, 0] == pytest.approx(1e-3)


def test_laplacian_annihilates_constants_cube():
    V, F = synthetic.unit_cube()
    L = g.cotangent_laplacian(V, F)
    assert sp.issparse(L)
    np.testing.assert_allclose(L @ np.ones(8), 0.0, atol=1e-12)
    assert abs(L - L.T).max() < 1e-14


def test_laplacian_quadratic_form_is_weighted_edge_energy():
    V, F = synthetic.icosphere(1)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(len(V), 3))
    L = g.cotangent_laplacian(V, F)
    E, w = g.edge_weights(V, F)
    energy = (w * ((x[E[:, 0]] - x[E[:, 1]]) ** 2).sum(1)).sum()
    assert np.einsum("ij,ij->", x, L @ x) == pytest.approx(energy, rel=1e-12)


def test_laplacian_linear_precision_on_flat_grid():
    V, F = flat_grid(5)
    L = g.cotangent_laplacian(V, F)
    interior = [i for i in range(len(V)) if 0 < V[i, 0] < 1 and 0 < V[i, 1] < 1]
    np.testing.assert_allclose((L @ V)[interior], 0.0, atol=1e-12)


def test_areas_normals_volume_bbox():
    V, F = synthetic.single_triangle()
    assert g.face_areas(V, F) == pytest.approx([0.5])
    np.testing.assert_allclose(g.face_normals(V, F), [[0, 0, 1]])
    np.testing.assert_allclose(g.vertex_normals(V, F), [[0, 0, 1]] * 3)
    V, F = synthetic.unit_cube()
    assert g.face_areas(V, F).sum() == pytest.approx(6.0)
    assert g.mesh_volume(V, F) == pytest.approx(1.0)
    assert g.mesh_volume(V, F[:, ::-1]) == pytest.approx(-1.0)
    assert g.bounding_box_diagonal(V) == pytest.approx(np.sqrt(3))
    N = g.vertex_normals(V, F)
    outward = (V - 0.5) / np.linalg.norm(V - 0.5, axis=1, keepdims=True)
    assert np.all(np.einsum("ij,ij->i", N, outward) > 0.5)
    np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0)


def test_sphere_area_volume_normals_converge():
    V, F = synthetic.icosphere(4, radius=2.0)
    assert g.face_areas(V, F).sum() == pytest.approx(4 * np.pi * 4, rel=2e-3)
    assert g.mesh_volume(V, F) == pytest.approx(4 / 3 * np.pi * 8, rel=3e-3)
    N = g.vertex_normals(V, F)
    assert np.einsum("ij,ij->i", N, V / 2.0).min() > 0.999


def test_edge_difference_operator():
    V, F = synthetic.icosphere(1)
    E = g.edges(F)
    D = g.edge_difference_operator(E, len(V))
    np.testing.assert_allclose(D @ V, V[E[:, 0]] - V[E[:, 1]])


def test_bad_input_raises():
    with pytest.raises(MorphlibError):
        g.cotangent_weights(np.zeros((3, 2)), np.array([[0, 1, 2]]))
    with pytest.raises(MorphlibError):
        g.face_areas(np.zeros((3, 3)), np.array([[0, 1, 5]]))

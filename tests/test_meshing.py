import numpy as np

from morphlib.geometry.meshing import isotropic_remesh
from morphlib.io.validate import check_database
from morphlib.synthetic import icosphere


def test_remeshing_does_not_depend_on_earlier_calls():
    # pymeshlab keeps a filter's parameters between calls: ours must pass them all.
    V, F = icosphere(3)
    first = isotropic_remesh(V, F, 0.1)
    isotropic_remesh(V, F, 0.07, iterations=3, feature_angle=180.0, max_surface_distance=0.001, adaptive=True)
    again = isotropic_remesh(V, F, 0.1)
    assert first[0].shape == again[0].shape
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])


def test_remeshed_sphere_is_a_valid_closed_mesh_near_the_sphere():
    V, F = icosphere(3)
    W, G = isotropic_remesh(V, F, 0.1)
    assert len(W) != len(V)
    assert check_database(np.stack([W, W]), G).ok
    np.testing.assert_allclose(np.linalg.norm(W, axis=1), 1.0, atol=0.02)

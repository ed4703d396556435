"""Isotropic remeshing through pymeshlab, with every filter parameter given explicitly.

pymeshlab remembers a filter's parameters between calls in one process: a parameter left out
takes the value of the previous call, not its documented default. Passing all of them keeps the
result independent of what ran before (and so deterministic).
"""

import numpy as np


def isotropic_remesh(V, F, target_length, iterations=10, feature_angle=30.0, max_surface_distance=None,
                     adaptive=False):
    """Remesh a triangle mesh towards edges of length ``target_length`` (absolute units).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    target_length : float
    iterations : int
    feature_angle : float
        Dihedral angle in degrees above which an edge is kept as a feature (180: none).
    max_surface_distance : float, optional
        Reject changes that move the surface farther than this (default: ``target_length``).
    adaptive : bool

    Returns
    -------
    V : (p, 3) float64
    F : (q, 3) int64
    """
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(V, dtype=np.float64),
                               face_matrix=np.asarray(F, dtype=np.int32)))
    ms.meshing_isotropic_explicit_remeshing(
        iterations=int(iterations), adaptive=bool(adaptive), selectedonly=False,
        targetlen=pymeshlab.PureValue(float(target_length)), featuredeg=float(feature_angle),
        checksurfdist=True,
        maxsurfdist=pymeshlab.PureValue(float(target_length if max_surface_distance is None
                                              else max_surface_distance)),
        splitflag=True, collapseflag=True, swapflag=True, smoothflag=True, reprojectflag=True)
    mesh = ms.current_mesh()
    return np.asarray(mesh.vertex_matrix(), dtype=np.float64), np.asarray(mesh.face_matrix(), dtype=np.int64)

"""Shape, index and topology checks of the meshes given to remeshing (Sec. 3.5).

:func:`check_mesh` validates a template or target before :mod:`morphlib.foreign.remesh` works on
it; :func:`mesh_topology` counts its components and boundary and non-manifold edges.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from morphlib.errors import MeshTopologyError, RemeshError
from morphlib.geometry.mesh import as_mesh_arrays, edge_face_counts


@dataclass
class MeshTopology:
    """Counts describing the topology of a triangle mesh."""

    n_components: int
    n_boundary_edges: int
    n_nonmanifold_edges: int
    n_unreferenced: int

    @property
    def closed_single_component(self):
        return (self.n_components == 1 and self.n_boundary_edges == 0
                and self.n_nonmanifold_edges == 0 and self.n_unreferenced == 0)


def mesh_topology(n_vertices, F):
    """Connected components (through edges) and edge-use counts of a triangle mesh.

    Parameters
    ----------
    n_vertices : int
    F : (m, 3) int

    Returns
    -------
    MeshTopology
        Unreferenced vertices are counted separately and not as components.
    """
    F = np.asarray(F, dtype=np.int64)
    E, counts, _ = edge_face_counts(F, n_vertices)
    used = np.zeros(n_vertices, dtype=bool)
    used[F.ravel()] = True
    adj = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n_vertices, n_vertices))
    _, labels = connected_components(adj, directed=False)
    return MeshTopology(n_components=len(np.unique(labels[used])),
                        n_boundary_edges=int(np.sum(counts == 1)),
                        n_nonmanifold_edges=int(np.sum(counts > 2)),
                        n_unreferenced=int(np.sum(~used)))


def check_mesh(V, F, what="mesh", require_closed=False):
    """Validate array shapes, index ranges and (optionally) closedness of one mesh.

    Parameters
    ----------
    V : (n, 3) array_like
    F : (m, 3) array_like of int
    what : str
        Name used in error messages: the mesh's role and file (``"source mesh lion0.obj"``).
    require_closed : bool
        Require a single closed edge-manifold component without unreferenced vertices (default
        off: remeshing, the Eq. 8 fit, transfer and interpolation all accept open meshes).

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64

    Raises
    ------
    RemeshError, MeshTopologyError
    """
    F = np.asarray(F)
    if F.dtype.kind not in "iu":
        raise RemeshError(f"{what} faces must be an integer array, got dtype {F.dtype}")
    V, F = as_mesh_arrays(V, F, what=what, error=RemeshError)
    if len(V) < 4 or len(F) == 0:
        raise RemeshError(f"{what} needs at least 4 vertices and one face, got {len(V)} and "
                          f"{len(F)}")
    if not np.all(np.isfinite(V)):
        raise RemeshError(f"{what} vertices contain NaN or infinite values")
    if require_closed:
        topo = mesh_topology(len(V), F)
        if not topo.closed_single_component:
            raise MeshTopologyError(
                f"{what} is not a single closed component: {topo.n_components} connected "
                f"component(s), {topo.n_boundary_edges} boundary edge(s), "
                f"{topo.n_nonmanifold_edges} non-manifold edge(s), {topo.n_unreferenced} "
                f"unreferenced vertex(es); leave require_closed off to remesh open meshes")
    return V, F

"""Distortion of deformed shapes against a reference: rigidity energy, edge lengths, areas, volume, angles."""

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.evaluation._common import _diag
from morphlib.geometry.mesh import as_mesh_arrays


class DistortionMetrics:
    """Distortion of deformed shapes against one reference mesh (precomputed once).

    Parameters
    ----------
    V_ref : (n, 3) float64
        Reference (rest) shape, normally the morph source.
    F : (m, 3) int64
    clamp : float
        Lower bound of the cotangent weights of the rigidity energy (0 keeps it non-negative).
    """

    def __init__(self, V_ref, F, clamp=0.0):
        from morphlib.geometry.mesh import face_areas, mesh_volume

        self.V_ref, self.F = as_mesh_arrays(V_ref, F)
        self.scale = _diag(self.V_ref)
        self.clamp = clamp
        self.a_ref = face_areas(self.V_ref, self.F)
        self.vol_ref = mesh_volume(self.V_ref - self.V_ref.mean(0), self.F)
        self._face_areas, self._mesh_volume = face_areas, mesh_volume

    def _prepare_edges(self):
        """The edges, their cotangent weights and rest vectors (on the first edge metric)."""
        from morphlib.geometry.mesh import edge_weights
        from morphlib.solvers import kernels

        if hasattr(self, "E"):
            return
        self.E, w = edge_weights(self.V_ref, self.F, clamp=self.clamp)
        # Directed edges i -> j and j -> i, each weighted by w_ij (Eq. 8 rigidity term).
        self._i = np.concatenate([self.E[:, 0], self.E[:, 1]])
        self._j = np.concatenate([self.E[:, 1], self.E[:, 0]])
        self._w = np.concatenate([w, w])
        self._wsum = float(np.abs(self._w).sum())
        self._e_ref = self.V_ref[self._i] - self.V_ref[self._j]
        self.l_ref = np.linalg.norm(self.V_ref[self.E[:, 0]] - self.V_ref[self.E[:, 1]], axis=1)
        self._ring = None
        if kernels.AVAILABLE:  # the directed one-rings of the compiled energy
            indptr, indices, weights = kernels.one_ring_csr(self.E, w, len(self.V_ref))
            self._ring = (indptr, indices, weights, kernels.weighted_rest_edges(indptr, indices, weights, self.V_ref))

    def _as_mesh(self, V):
        V = np.asarray(V, dtype=np.float64)
        if V.shape != self.V_ref.shape:
            raise MorphlibError(f"shape {V.shape} differs from reference shape {self.V_ref.shape}")
        return V

    def arap_energy(self, V):
        """Rigidity energy ``sum_i sum_j w_ij ||e'_ij - R_i e_ij||^2`` with optimal ``R_i``.

        Normalised by ``scale^2 * sum |w_ij|`` (a mean squared edge misfit in bounding-box units).
        Returns float (0 for a rigid motion).
        """
        from morphlib.solvers.rotations import best_rotations

        V = self._as_mesh(V)
        self._prepare_edges()
        if self._ring is not None:
            E = self._compiled_arap_energy(V)
            return max(E, 0.0) / (self.scale**2 * max(self._wsum, 1e-300))
        e_def = V[self._i] - V[self._j]
        C = (self._w[:, None, None] * self._e_ref[:, :, None] * e_def[:, None, :]).reshape(-1, 9)
        # per-vertex sums in edge order: the additions of np.add.at, at a tenth of its cost
        P = np.stack([np.bincount(self._i, weights=C[:, k], minlength=len(V)) for k in range(9)],
                     axis=1).reshape(-1, 3, 3)
        R = best_rotations(P)
        r = e_def - np.einsum("kab,kb->ka", R[self._i], self._e_ref)
        E = float(np.dot(self._w, np.einsum("ka,ka->k", r, r)))
        return max(E, 0.0) / (self.scale**2 * max(self._wsum, 1e-300))

    def _compiled_arap_energy(self, V):
        """The unnormalised energy of :meth:`arap_energy` by the compiled one-ring kernels (the
        same covariances, rotations and residuals, summed per vertex)."""
        from morphlib.solvers.kernels import local_step as local_step_kernels
        from morphlib.solvers.rotations import best_rotations_stacked

        indptr, indices, weights, wE = self._ring
        X = np.ascontiguousarray(V)
        P = np.empty((3, len(X), 3))
        local_step_kernels.covariances(indptr, indices, wE, X, P)
        R = np.ascontiguousarray(best_rotations_stacked(P))
        return float(local_step_kernels.arap_residual(indptr, indices, weights, self.V_ref, X, R))

    def edge_length_distortion(self, V):
        """Mean over edges of ``|l / l_ref - 1|`` (edges of zero rest length skipped). Float."""
        V = self._as_mesh(V)
        self._prepare_edges()
        l = np.linalg.norm(V[self.E[:, 0]] - V[self.E[:, 1]], axis=1)
        ok = self.l_ref > 0
        return float(np.mean(np.abs(l[ok] / self.l_ref[ok] - 1.0))) if ok.any() else 0.0

    def area_distortion(self, V):
        """Mean over faces of ``|A / A_ref - 1|`` (faces of zero rest area skipped). Float."""
        A = self._face_areas(self._as_mesh(V), self.F)
        ok = self.a_ref > 0
        return float(np.mean(np.abs(A[ok] / self.a_ref[ok] - 1.0))) if ok.any() else 0.0

    def volume_change(self, V):
        """Signed relative volume change ``vol / vol_ref - 1`` (divergence theorem). Float.

        Volumes are taken about each shape's vertex centroid (this matters only for open meshes).
        """
        V = self._as_mesh(V)
        if self.vol_ref == 0:
            raise MorphlibError("reference mesh encloses zero volume")
        return float(self._mesh_volume(V - V.mean(0), self.F) / self.vol_ref - 1.0)

    def volume_change_symmetric(self, V):
        """``r + 1/r - 2``, ``r = vol / vol_ref`` (see :func:`volume_change_symmetric`). Float."""
        V = self._as_mesh(V)
        return _symmetric_volume_ratio(self._mesh_volume(V - V.mean(0), self.F), self.vol_ref,
                                       self.scale)

    def conformal_distortion_mean(self, V, clamp=10.0):
        """Reference-area-weighted mean of :func:`conformal_distortion` over the faces. Float.

        Faces of (near) zero rest area are left out (nan if every face is).
        """
        if not hasattr(self, "_rest_grams"):
            self._rest_grams, self._rest_normals, ok = _rest_edge_grams(self.V_ref, self.F, self.scale)
            self._conformal_ok = ok
            self._conformal_faces = np.flatnonzero(ok)
            self._conformal_w = self.a_ref[self._conformal_faces]
        c = _conformal_from_grams(self._as_mesh(V), self.F, self._rest_grams, self._rest_normals,
                                  self._conformal_ok, clamp)
        w = self._conformal_w
        return float(np.dot(w, c.take(self._conformal_faces)) / w.sum()) if w.sum() > 0 else float("nan")


def arap_energy(V, V_ref, F, clamp=0.0):
    """Normalised rigidity energy of ``V`` against ``V_ref`` (see :class:`DistortionMetrics`)."""
    return DistortionMetrics(V_ref, F, clamp=clamp).arap_energy(V)


def edge_length_distortion(V, V_ref, F):
    """Mean ``|l / l_ref - 1|`` over the edges. Returns float."""
    return DistortionMetrics(V_ref, F).edge_length_distortion(V)


def area_distortion(V, V_ref, F):
    """Mean ``|A / A_ref - 1|`` over the faces. Returns float."""
    return DistortionMetrics(V_ref, F).area_distortion(V)


def volume_change(V, V_ref, F):
    """Relative signed volume change ``vol(V) / vol(V_ref) - 1``. Returns float."""
    return DistortionMetrics(V_ref, F).volume_change(V)


def _symmetric_volume_ratio(vol, vol_ref, scale, rtol=1e-12):
    """``r + 1/r - 2`` for ``r = vol / vol_ref``; nan if ``|vol_ref| <= rtol * scale**3``, inf if
    ``r <= 0`` (collapsed or inverted volume)."""
    if not abs(vol_ref) > rtol * scale**3:
        return float("nan")
    r = vol / vol_ref
    return float(r + 1.0 / r - 2.0) if r > 0 else float("inf")


def volume_change_symmetric(V, V_ref, F):
    """Symmetric volume change ``V_t / V_0 + V_0 / V_t - 2`` of ``V`` against ``V_ref``.

    Unlike :func:`volume_change` (``V_t / V_0 - 1``, which lies in ``[-1, inf)``), shrinking and
    growing by the same factor score the same: with ``r = V_t / V_0``, ``f(r) = f(1 / r)``;
    ``f >= 0`` with equality iff ``r = 1``, and a uniform scale by ``s`` gives ``s^3 + s^-3 - 2``.

    Parameters
    ----------
    V : (n, 3) float64
        Deformed shape.
    V_ref : (n, 3) float64
        Reference shape (normally the morph source).
    F : (m, 3) int64

    Returns
    -------
    float
        Signed volumes (:func:`morphlib.geometry.mesh.mesh_volume`, about each shape's vertex
        centroid, as :func:`volume_change`). nan if the reference encloses (nearly) zero volume
        (``|V_0| <= 1e-12 diag^3``, e.g. an open surface); inf if ``V_t / V_0 <= 0`` (the volume
        collapsed or turned inside out).
    """
    from morphlib.geometry.mesh import bounding_box_diagonal, mesh_volume

    V_ref, F = as_mesh_arrays(V_ref, F)
    V = np.asarray(V, dtype=np.float64)
    if V.shape != V_ref.shape:
        raise MorphlibError(f"shape {V.shape} differs from reference shape {V_ref.shape}")
    return _symmetric_volume_ratio(mesh_volume(V - V.mean(0), F),
                                   mesh_volume(V_ref - V_ref.mean(0), F),
                                   bounding_box_diagonal(V_ref))


def _rest_edge_grams(V_ref, F, scale, rtol=1e-12):
    """Per face of the rest shape: the Gram entries ``(h11, h12, h22)`` of its edges
    ``e1 = v2 - v1``, ``e2 = v3 - v1`` as an (m, 3) array, the normal length ``|e1 x e2|`` (m,),
    and the (m,) mask of faces with ``|n| > rtol * scale**2``."""
    e1, e2, n = _edges_and_normal_length(V_ref, F)
    grams = np.stack([np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e1, e2),
                      np.einsum("ij,ij->i", e2, e2)], axis=1)
    return grams, n, n > rtol * scale**2


def _edges_and_normal_length(V, F):
    v0 = V[F[:, 0]]
    e1, e2 = V[F[:, 1]] - v0, V[F[:, 2]] - v0
    return e1, e2, np.linalg.norm(np.cross(e1, e2), axis=1)


def _conformal_from_grams(V, F, grams, n_ref, ok, clamp):
    # With L the in-plane map of a face (see conformal_distortion), tr(A^T A) / det(A)^(2/3) - 3
    # = |L|_F^2 / det L - 2, and with the rest Gram H, the deformed Gram G and the normal lengths
    # |n|, |n'|: |L|_F^2 = tr(G H^-1) = (g11 h22 - 2 g12 h12 + g22 h11) / |n|^2 and
    # det L = |n'| / |n|.
    e1, e2, n = _edges_and_normal_length(V, F)
    cross_trace = (np.einsum("ij,ij->i", e1, e1) * grams[:, 2]
                   - 2.0 * np.einsum("ij,ij->i", e1, e2) * grams[:, 1]
                   + np.einsum("ij,ij->i", e2, e2) * grams[:, 0])
    out = np.full(len(F), float(clamp))
    pos = (n > 0) & ok
    out[pos] = cross_trace[pos] / (n_ref[pos] * n[pos]) - 2.0
    out = np.clip(out, 0.0, clamp)
    out[~ok] = np.nan
    return out


def conformal_distortion(V, V_ref, F, clamp=10.0):
    """Per-face conformal (angle) distortion of ``V`` against ``V_ref``.

    With the 3x3 deformation gradient ``A = frames(V) @ inv(frames(V_ref))`` of Sumner & Popović
    2004 (:func:`morphlib.geometry.gradients.face_frames`: columns ``e1, e2, n / sqrt|n|``,
    ``n = e1 x e2``), the value is ``tr(A^T A) / det(A)^(2/3) - 3``, clamped to ``[0, clamp]``.

    Why this is the in-plane conformal distortion: let ``L`` be the 2x2 in-plane map taking the
    rest edges to the deformed ones, in orthonormal bases ``(t1, t2)`` of the rest plane and
    ``(t1', t2')`` of the deformed plane with ``t1 x t2 = n / |n|``, ``t1' x t2' = n' / |n'|``;
    its singular values are ``s1 >= s2 > 0`` and ``det L = s1 s2 = |n'| / |n|``. ``A`` maps the
    rest unit normal ``u`` to ``sqrt(|n'| / |n|) u' = sqrt(s1 s2) u'``, so in the bases
    ``(t1, t2, u)`` and ``(t1', t2', u')`` it is ``diag(L, sqrt(s1 s2))``. Hence
    ``tr(A^T A) = s1^2 + s2^2 + s1 s2`` and ``det A = (s1 s2)^(3/2)``, and

        tr(A^T A) / det(A)^(2/3) - 3 = (s1^2 + s2^2) / (s1 s2) + 1 - 3 = s1/s2 + s2/s1 - 2.

    This is 0 iff ``s1 = s2``, i.e. the face moves by a similarity (rotation, translation and
    uniform scale), so the measure sees angle distortion only, not size: it is scale invariant.
    Because the SP04 normal follows the deformed face, ``det A > 0`` for every non-degenerate
    deformed face and a face that flips over is scored by its in-plane shape only; ``det A <= 0``
    (a collapsed face) gets ``clamp``.

    Parameters
    ----------
    V : (n, 3) float64
        Deformed shape.
    V_ref : (n, 3) float64
        Reference (rest) shape, normally the morph source.
    F : (m, 3) int64
    clamp : float
        Upper bound of the per-face value (near-degenerate faces would otherwise dominate).

    Returns
    -------
    (m,) float64
        Per-face distortion in ``[0, clamp]``; nan for faces of (near) zero rest area
        (``|n| <= 1e-12 diag^2``).
    """
    from morphlib.geometry.mesh import bounding_box_diagonal

    V_ref, F = as_mesh_arrays(V_ref, F)
    V = np.asarray(V, dtype=np.float64)
    if V.shape != V_ref.shape:
        raise MorphlibError(f"shape {V.shape} differs from reference shape {V_ref.shape}")
    grams, n_ref, ok = _rest_edge_grams(V_ref, F, bounding_box_diagonal(V_ref))
    return _conformal_from_grams(V, F, grams, n_ref, ok, clamp)

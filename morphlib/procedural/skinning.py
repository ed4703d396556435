"""Skinning weights (diffused body-part segmentation) and dual-quaternion skinning.

Weights: every vertex starts fully bound to the bone that owns its body part (one-hot ``P``);
the segmentation is then diffused over the surface by the screened Poisson equation

    (M + w² L) W = M P,

with ``L`` the (positive semi-definite) cotangent Laplacian, ``M`` the lumped mass matrix and
``w`` the blend width in metres. Because ``L 1 = 0`` the rows of ``W`` sum to one; weights are
clipped at zero, reduced to the strongest ``max_influences`` per vertex and renormalised. (Bone
heat weights with ``H = 1 / d²`` spread the arm into the chest and bulged at raised arms.)

Dual-quaternion skinning (Kavan et al. 2008) blends unit dual quaternions, which keeps the volume
at joints and avoids the candy-wrapper collapse of linear blend skinning under twist.
"""

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from morphlib.geometry.mesh import face_areas


def _cotangent_laplacian(V, F):
    # L (n, n) positive semi-definite, L_ij = -(cot a_ij + cot b_ij) / 2
    n = len(V)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = F[:, k], F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        u, v = V[i] - V[o], V[j] - V[o]
        cot = np.einsum("ij,ij->i", u, v) / np.maximum(np.linalg.norm(np.cross(u, v), axis=1), 1e-20)
        rows += [i, j]
        cols += [j, i]
        vals += [-0.5 * cot, -0.5 * cot]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    L = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
    return L - sp.diags(np.asarray(L.sum(axis=1)).ravel())


def _lumped_mass(V, F):
    area = face_areas(V, F)
    return np.bincount(F.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(V))


def diffused_weights(V, F, owner, n_bones, width=0.025, max_influences=4, min_weight=1e-3):
    """Skinning weights from a body-part segmentation.

    Parameters
    ----------
    V : (n, 3) float64; F : (m, 3) int64
    owner : (n,) int
        Bone index of each vertex (the bone whose body part the vertex lies on).
    n_bones : int
    width : float
        Blend width ``w`` (metres) of the screened Poisson diffusion.
    max_influences : int
    min_weight : float
        Weights below this are dropped before renormalising.

    Returns
    -------
    W : (n, n_bones) float64, non-negative, rows summing to one
    """
    n, B = len(V), int(n_bones)
    P = np.zeros((n, B))
    P[np.arange(n), owner] = 1.0
    M = _lumped_mass(V, F)
    A = (sp.diags(M) + width * width * _cotangent_laplacian(V, F)).tocsc()
    W = np.clip(splu(A).solve(M[:, None] * P), 0.0, None)
    if max_influences < B:
        cut = np.partition(W, B - max_influences, axis=1)[:, B - max_influences][:, None]
        W[W < cut] = 0.0
    W /= W.sum(axis=1, keepdims=True)
    W[W < min_weight] = 0.0
    return W / W.sum(axis=1, keepdims=True)


# --------------------------------------------------------------------------- quaternions


def quat_from_matrix(R):
    """Unit quaternions ``(w, x, y, z)`` of rotation matrices ``(..., 3, 3)``."""
    R = np.asarray(R, dtype=float)
    m = R.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    # the four candidate squared components; pick the largest for stability
    cand = np.stack([1 + tr, 1 + 2 * m[:, 0, 0] - tr, 1 + 2 * m[:, 1, 1] - tr, 1 + 2 * m[:, 2, 2] - tr], 1)
    k = cand.argmax(axis=1)
    q = np.empty((len(m), 4))
    s = np.sqrt(np.maximum(cand[np.arange(len(m)), k], 1e-300))
    for case in range(4):
        sel = k == case
        if not sel.any():
            continue
        r, ss = m[sel], s[sel]
        if case == 0:
            q[sel] = np.stack([ss, (r[:, 2, 1] - r[:, 1, 2]) / ss, (r[:, 0, 2] - r[:, 2, 0]) / ss,
                               (r[:, 1, 0] - r[:, 0, 1]) / ss], 1)
        elif case == 1:
            q[sel] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / ss, ss, (r[:, 0, 1] + r[:, 1, 0]) / ss,
                               (r[:, 0, 2] + r[:, 2, 0]) / ss], 1)
        elif case == 2:
            q[sel] = np.stack([(r[:, 0, 2] - r[:, 2, 0]) / ss, (r[:, 0, 1] + r[:, 1, 0]) / ss, ss,
                               (r[:, 1, 2] + r[:, 2, 1]) / ss], 1)
        else:
            q[sel] = np.stack([(r[:, 1, 0] - r[:, 0, 1]) / ss, (r[:, 0, 2] + r[:, 2, 0]) / ss,
                               (r[:, 1, 2] + r[:, 2, 1]) / ss, ss], 1)
    q *= 0.5
    return q.reshape(R.shape[:-2] + (4,))


def quat_mul(a, b):
    """Hamilton product of ``(..., 4)`` quaternions ``(w, x, y, z)``."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def dual_quaternions(R, t):
    """Unit dual quaternions ``(real (..., 4), dual (..., 4))`` of rigid maps ``x -> R x + t``."""
    q0 = quat_from_matrix(R)
    tq = np.concatenate([np.zeros(t.shape[:-1] + (1,)), t], axis=-1)
    return q0, 0.5 * quat_mul(tq, q0)


def dual_quaternion_skinning(V, W, R, t, chunk=32):
    """Dual-quaternion skinning.

    Parameters
    ----------
    V : (n, 3) rest vertices
    W : (n, B) weights (rows sum to one; the 4 strongest per vertex are used)
    R : (B, 3, 3) or (N, B, 3, 3); t : (B, 3) or (N, B, 3)
        Bone transforms, rest to posed.

    Returns
    -------
    (n, 3) or (N, n, 3) float64
    """
    single = np.ndim(R) == 3
    R = np.reshape(R, (-1,) + np.shape(R)[-3:])
    t = np.reshape(t, (-1,) + np.shape(t)[-2:])
    W = np.asarray(W, dtype=float)
    k = min(4, W.shape[1])
    idx = np.argsort(-W, axis=1)[:, :k]                     # (n, k) strongest bones, dominant first
    w = np.take_along_axis(W, idx, axis=1)                  # (n, k)
    out = np.empty((len(R), len(V), 3))
    for start in range(0, len(R), chunk):
        real, dual = dual_quaternions(R[start:start + chunk], t[start:start + chunk])  # (c, B, 4)
        qr, qd = real[:, idx], dual[:, idx]                 # (c, n, k, 4)
        # blend in the hemisphere of each vertex's dominant bone (antipodality)
        sign = np.sign(np.einsum("cnkq,cnq->cnk", qr, qr[:, :, 0]))
        sign[sign == 0] = 1.0
        ws = w[None] * sign
        b0 = np.einsum("cnk,cnkq->cnq", ws, qr)
        be = np.einsum("cnk,cnkq->cnq", ws, qd)
        norm = np.linalg.norm(b0, axis=-1, keepdims=True)
        b0, be = b0 / norm, be / norm
        s0, v = b0[..., :1], b0[..., 1:]
        se, ve = be[..., :1], be[..., 1:]
        x = V[None]
        # rotate: x + 2 v × (v × x + s x); translate: 2 (s ve - se v + v × ve)
        rotated = x + 2.0 * np.cross(v, np.cross(v, x) + s0 * x)
        out[start:start + chunk] = rotated + 2.0 * (s0 * ve - se * v + np.cross(v, ve))
    return out[0] if single else out

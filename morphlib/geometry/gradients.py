"""Per-face deformation frames [Sumner & Popović 2004] and the piecewise-linear gradient operator.

Both deformation transfer (:mod:`morphlib.foreign.transfer`) and Poisson shape interpolation
(:mod:`morphlib.evaluation.baselines.poisson`) compare triangles through these two operators.
"""

import numpy as np
import scipy.sparse as sp


def face_frames(V, F):
    """Per-face frames ``[v2 - v1, v3 - v1, v4 - v1]`` as columns (SP04 fourth vertex).

    The auxiliary fourth vertex is ``v4 = v1 + n / sqrt|n|`` with ``n = (v2 - v1) x (v3 - v1)``,
    so that the frame scales like the triangle; degenerate faces get ``v4 = v1``.

    Parameters
    ----------
    V : (n, 3) or (K, n, 3) float
    F : (m, 3) int

    Returns
    -------
    (m, 3, 3) or (K, m, 3, 3) float64
        Column j of frame f is the j-th edge vector of face f.
    """
    V = np.asarray(V, dtype=np.float64)
    e1 = V[..., F[:, 1], :] - V[..., F[:, 0], :]
    e2 = V[..., F[:, 2], :] - V[..., F[:, 0], :]
    cr = np.cross(e1, e2)
    norm = np.sqrt(np.linalg.norm(cr, axis=-1, keepdims=True))
    e3 = np.divide(cr, norm, out=np.zeros_like(cr), where=norm > 0)
    return np.stack([e1, e2, e3], axis=-1)


def gradient_operator(V, F, degenerate=None):
    """Per-face gradient of piecewise-linear functions: sparse (3m, n), row ``3 f + d``.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    degenerate : (m,) bool, optional
        Faces whose rows are zero (default: faces of zero area).

    Returns
    -------
    G : (3m, n) scipy.sparse.csr_matrix
        ``(G @ x)[3 f : 3 f + 3]`` is the gradient on face ``f`` of the hat-function interpolant
        of ``x (n,)``.
    """
    P = V[F]
    n2 = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])  # 2 A N
    dbl = np.linalg.norm(n2, axis=1)
    if degenerate is None:
        degenerate = dbl <= 0.0
    scale = np.divide(1.0, dbl**2, out=np.zeros_like(dbl), where=~degenerate & (dbl > 0))
    m = len(F)
    vals = []
    for k in range(3):
        # grad phi_k = N x (p_{k+2} - p_{k+1}) / (2A) = n2 x e / (2A)^2
        e = P[:, (k + 2) % 3] - P[:, (k + 1) % 3]
        vals.append(np.cross(n2, e) * scale[:, None])
    vals = np.stack(vals, axis=1)  # (m, 3 corners, 3 dims)
    rows = (3 * np.arange(m)[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
    cols = np.broadcast_to(F[:, :, None], (m, 3, 3))
    return sp.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * m, len(V)))

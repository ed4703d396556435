"""Humanoid skeleton: joints, anatomical rotation axes and limits, forward kinematics.

Conventions. Y is up, the character faces +z, its left side is +x. Joint angles are *anatomical*:
an ``(J, 3)`` array of ``[flexion, twist, abduction]`` in radians per joint, where the
anatomical zero pose stands upright with the arms hanging straight down and the legs straight.
The local rotation of joint ``j`` is

    R_j(a) = Rot(X_j, a_0) · Rot(Z_j, a_2) · Rot(Y_j, a_1)

(twist about the bone first, then abduction, then flexion), with the axes ``X_j, Y_j, Z_j`` given
in the zero pose for the left and centre joints. A right-side joint uses the mirror image
``M R_j(a) M`` with ``M = diag(-1, 1, 1)``, so the same angles give the mirrored motion on both
sides and both sides share the same limits. Positive angles mean: flexion forward (hip, shoulder:
limb forward; knee: shin backward; elbow: forearm forward; ankle: toes up; spine: bend forward),
twist = internal rotation (limbs) or turning to the left (spine), abduction = limb away from the
body (spine: bend to the left; clavicle: shoulder up).

The rest mesh is modelled in a rest pose (an A-pose: arms 45 degrees from the body, legs slightly
apart) given by :data:`REST_ANGLES`, so that no two body parts touch; skinning maps the rest pose to
any other pose.
"""

from dataclasses import dataclass

import numpy as np

JOINT_NAMES = (
    "pelvis", "spine", "chest", "neck", "head",
    "l_clavicle", "l_shoulder", "l_elbow", "l_wrist",
    "r_clavicle", "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "l_knee", "l_ankle",
    "r_hip", "r_knee", "r_ankle",
)
J = len(JOINT_NAMES)
INDEX = {name: k for k, name in enumerate(JOINT_NAMES)}
PARENTS = np.array([-1, 0, 1, 2, 3, 2, 5, 6, 7, 2, 9, 10, 11, 0, 13, 14, 0, 16, 17])

MIRROR = np.diag([-1.0, 1.0, 1.0])
_X, _Y, _Z = np.eye(3)

# Anatomical axes (flexion X, twist Y, abduction Z) of the left / centre joints in the zero pose.
_AXES = {
    "pelvis": (_X, _Y, -_Z),
    "spine": (_X, _Y, -_Z),
    "chest": (_X, _Y, -_Z),
    "neck": (_X, _Y, -_Z),
    "head": (_X, _Y, -_Z),
    "clavicle": (-_Y, _X, _Z),
    "shoulder": (-_X, -_Y, _Z),
    "elbow": (-_X, -_Y, _Z),
    "wrist": (-_X, -_Y, _Z),
    "hip": (-_X, -_Y, _Z),
    "knee": (_X, -_Y, _Z),
    "ankle": (-_X, -_Y, _Z),
}

# Limits in degrees: [[flex_lo, flex_hi], [twist_lo, twist_hi], [abd_lo, abd_hi]].
_LIMITS_DEG = {
    "pelvis": [[-15, 30], [-30, 30], [-10, 10]],
    "spine": [[-25, 45], [-35, 35], [-25, 25]],
    "chest": [[-20, 30], [-35, 35], [-20, 20]],
    "neck": [[-40, 50], [-60, 60], [-35, 35]],
    "head": [[-30, 30], [-30, 30], [-20, 20]],
    "clavicle": [[-20, 25], [0, 0], [-10, 40]],
    "shoulder": [[-60, 180], [-90, 80], [-20, 180]],
    "elbow": [[0, 150], [0, 0], [0, 0]],
    "wrist": [[-70, 70], [0, 0], [-25, 35]],
    "hip": [[-25, 125], [-40, 40], [-25, 50]],
    "knee": [[0, 145], [0, 0], [0, 0]],
    "ankle": [[-45, 35], [0, 0], [-20, 20]],
}


def _kind(name):
    return name[2:] if name[:2] in ("l_", "r_") else name


#: (J,) True for right-side joints (mirrored axes).
IS_RIGHT = np.array([n.startswith("r_") for n in JOINT_NAMES])
#: (J, 3, 3) rows X, Y, Z: anatomical axes of each joint (left version for right joints).
AXES = np.array([np.array(_AXES[_kind(n)], dtype=float) for n in JOINT_NAMES])
#: (J, 3, 2) lower / upper limit in radians.
LIMITS = np.deg2rad(np.array([_LIMITS_DEG[_kind(n)] for n in JOINT_NAMES], dtype=float))
#: (J,) index of the mirror partner (itself for centre joints).
MIRROR_PARTNER = np.array([INDEX.get(("r_" + n[2:]) if n.startswith("l_") else ("l_" + n[2:]), k)
                           if n[:2] in ("l_", "r_") else k for k, n in enumerate(JOINT_NAMES)])


def _rest_angles():
    a = np.zeros((J, 3))
    for side in "lr":
        a[INDEX[f"{side}_shoulder"], 2] = np.deg2rad(45.0)
        a[INDEX[f"{side}_hip"], 2] = np.deg2rad(5.0)
    return a


#: (J, 3) anatomical angles of the rest (modelling) pose.
REST_ANGLES = _rest_angles()


def axis_angle_matrices(axes, angles):
    """Rotation matrices about unit axes (Rodrigues).

    Parameters
    ----------
    axes : (..., 3) unit vectors
    angles : (...) radians

    Returns
    -------
    (..., 3, 3) float64
    """
    axes = np.asarray(axes, dtype=float)
    angles = np.asarray(angles, dtype=float)
    c, s = np.cos(angles)[..., None, None], np.sin(angles)[..., None, None]
    x, y, z = axes[..., 0], axes[..., 1], axes[..., 2]
    zero = np.zeros_like(x)
    K = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2)
    outer = axes[..., :, None] * axes[..., None, :]
    eye = np.broadcast_to(np.eye(3), K.shape)
    return c * eye + s * K + (1.0 - c) * outer


def local_rotations(angles):
    """Local joint rotations for anatomical angles.

    Parameters
    ----------
    angles : (..., J, 3) radians ``[flexion, twist, abduction]``

    Returns
    -------
    (..., J, 3, 3) float64
    """
    angles = np.asarray(angles, dtype=float)
    Rx = axis_angle_matrices(np.broadcast_to(AXES[:, 0], angles.shape), angles[..., 0])
    Ry = axis_angle_matrices(np.broadcast_to(AXES[:, 1], angles.shape), angles[..., 1])
    Rz = axis_angle_matrices(np.broadcast_to(AXES[:, 2], angles.shape), angles[..., 2])
    R = Rx @ Rz @ Ry
    R[..., IS_RIGHT, :, :] = MIRROR @ R[..., IS_RIGHT, :, :] @ MIRROR
    return R


def clip_to_limits(angles):
    """Clip ``(..., J, 3)`` anatomical angles to :data:`LIMITS`."""
    return np.clip(angles, LIMITS[..., 0], LIMITS[..., 1])


def within_limits(angles, tol=1e-9):
    """True where every angle of ``(..., J, 3)`` lies within :data:`LIMITS` (up to ``tol``)."""
    angles = np.asarray(angles)
    ok = (angles >= LIMITS[..., 0] - tol) & (angles <= LIMITS[..., 1] + tol)
    return ok.all(axis=(-1, -2))


def mirror_angles(angles):
    """Angles of the mirror-image pose (left and right swapped across the x = 0 plane).

    Parameters
    ----------
    angles : (..., J, 3)

    Returns
    -------
    (..., J, 3)
    """
    out = np.asarray(angles, dtype=float)[..., MIRROR_PARTNER, :].copy()
    centre = ~np.array([n[:2] in ("l_", "r_") for n in JOINT_NAMES])
    out[..., centre, 1:] *= -1.0  # a centre joint's twist and side bend change sign
    return out


@dataclass
class Skeleton:
    """Joint positions of a character in the anatomical zero pose.

    Attributes
    ----------
    joints : (J, 3) float64
        Joint positions, zero pose (arms down).
    tips : (J, 3) float64
        End point of the bone that each joint drives (its child joint, or an end site: head top,
        hand tip, toe), zero pose.
    """

    joints: np.ndarray
    tips: np.ndarray

    def forward(self, angles):
        """Forward kinematics.

        Parameters
        ----------
        angles : (J, 3) or (N, J, 3) anatomical angles

        Returns
        -------
        G : (..., J, 3, 3) global joint rotations (relative to the zero pose)
        P : (..., J, 3) global joint positions
        """
        R = local_rotations(angles)
        G = np.empty_like(R)
        P = np.empty(R.shape[:-1])
        for j in range(J):
            p = PARENTS[j]
            if p < 0:
                G[..., j, :, :] = R[..., j, :, :]
                P[..., j, :] = self.joints[j]
            else:
                G[..., j, :, :] = G[..., p, :, :] @ R[..., j, :, :]
                offset = self.joints[j] - self.joints[p]
                P[..., j, :] = P[..., p, :] + G[..., p, :, :] @ offset
        return G, P

    def posed_points(self, angles, points, joint):
        """Zero-pose points carried rigidly by joint ``joint`` into the pose ``angles`` (J, 3)."""
        G, P = self.forward(angles)
        return (np.asarray(points) - self.joints[joint]) @ G[joint].T + P[joint]

    def bone_transforms(self, angles, rest_angles=REST_ANGLES):
        """Rigid transforms taking the rest pose to the pose ``angles``.

        Parameters
        ----------
        angles : (J, 3) or (N, J, 3)
        rest_angles : (J, 3)

        Returns
        -------
        R : (..., J, 3, 3), t : (..., J, 3) with ``x_posed = R @ x_rest + t`` for the bone of each
        joint.
        """
        G0, P0 = self.forward(rest_angles)
        G, P = self.forward(angles)
        R = G @ np.swapaxes(G0, -1, -2)
        t = P - np.einsum("...jab,jb->...ja", R, P0)
        return R, t

    def rest_bones(self, rest_angles=REST_ANGLES):
        """Bone segments in the rest pose: ``(starts (J, 3), ends (J, 3))``."""
        G, P = self.forward(rest_angles)
        ends = P + np.einsum("jab,jb->ja", G, self.tips - self.joints)
        return P, ends

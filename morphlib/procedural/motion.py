"""Motion model: actions as joint-angle curves over a phase ``t`` in [0, 1].

Every action maps ``(t, amplitude)`` to anatomical angles ``(J, 3)`` (radians, see
:mod:`morphlib.procedural.skeleton`); ``amplitude`` scales the main movement (1 = nominal).
Non-cyclic actions run from the neutral stance (``t = 0``) to the extreme pose (``t = 1``); the
walk and the wave are cyclic (``t = 0`` and ``t = 1`` coincide).

=============== ===================================================================
action          movement
=============== ===================================================================
walk            one gait cycle; ``t = 0`` left leg forward, ``t = 0.5`` its mirror
arms_forward    both arms raised forward from the sides to overhead (flexion)
arms_sideways   both arms raised sideways from the sides to overhead (abduction)
squat           standing to a deep squat, arms reaching forward
twist           torso twisted fully right (``t = 0``) to fully left (``t = 1``)
wave            right hand raised beside the head, waving twice
=============== ===================================================================
"""

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.procedural import skeleton as sk

ACTIONS = ("walk", "arms_forward", "arms_sideways", "squat", "twist", "wave")
CYCLIC = {"walk": True, "arms_forward": False, "arms_sideways": False, "squat": False,
          "twist": False, "wave": True}
FLEX, TWIST, ABD = 0, 1, 2


class _Pose:
    # degrees by joint name; converted to a (J, 3) radian array
    def __init__(self):
        self.a = np.zeros((sk.J, 3))
        for side in "lr":  # relaxed stance: arms a little away from the body, elbows soft
            self.set(f"{side}_shoulder", abd=14.0)
            self.set(f"{side}_elbow", flex=8.0)
            self.set(f"{side}_hip", abd=4.0)

    def set(self, joint, flex=None, twist=None, abd=None):
        for k, v in ((FLEX, flex), (TWIST, twist), (ABD, abd)):
            if v is not None:
                self.a[sk.INDEX[joint], k] = v
        return self

    def both(self, kind, **kw):
        return self.set("l_" + kind, **kw).set("r_" + kind, **kw)

    def radians(self):
        return np.deg2rad(self.a)


def _walk(t, amp):
    p = _Pose()
    phi = 2.0 * np.pi * t
    for side, shift in (("l", 0.0), ("r", np.pi)):
        f = phi + shift
        swing = max(0.0, -np.sin(f))  # swing phase: the leg travels forward off the ground
        p.set(f"{side}_hip", flex=amp * 24.0 * np.cos(f) + 4.0)
        p.set(f"{side}_knee", flex=6.0 + amp * (8.0 * max(0.0, np.sin(f)) ** 2 + 55.0 * swing ** 1.5))
        p.set(f"{side}_ankle", flex=amp * (8.0 * swing - 14.0 * np.exp(-((np.angle(np.exp(1j * (f - np.pi)))) / 0.5) ** 2)))
        p.set(f"{side}_shoulder", flex=-amp * 20.0 * np.cos(f) + 3.0, abd=14.0)
        p.set(f"{side}_elbow", flex=18.0 + amp * 14.0 * max(0.0, -np.cos(f)))
    p.set("pelvis", flex=3.0, twist=-amp * 6.0 * np.cos(phi))
    p.set("spine", twist=amp * 3.0 * np.cos(phi))
    p.set("chest", twist=amp * 5.0 * np.cos(phi))
    return p


def _arms_forward(t, amp):
    p = _Pose()
    f = amp * 170.0 * t
    # scapulohumeral rhythm: above the horizontal the clavicle takes part of the elevation; the
    # shoulder abducts by as much so that the arm stays in its plane
    c = 36.0 * max(0.0, (f - 80.0) / 90.0)
    p.both("shoulder", flex=f, abd=14.0 - 8.0 * t + c)
    p.both("clavicle", abd=c, flex=6.0 * np.sin(np.pi * t))
    p.both("elbow", flex=8.0 - 4.0 * t)
    p.set("chest", flex=-6.0 * t)
    return p


def _arms_sideways(t, amp):
    p = _Pose()
    a = 14.0 + amp * 146.0 * t
    c = 36.0 * max(0.0, (a - 80.0) / 80.0)
    p.both("shoulder", abd=a - c, flex=8.0 * np.sin(np.pi * t))
    p.both("clavicle", abd=c)
    p.both("elbow", flex=8.0 - 4.0 * t)
    p.both("wrist", abd=-10.0 * t)
    return p


def _squat(t, amp):
    p = _Pose()
    s = amp * t
    p.set("pelvis", flex=10.0 * s)
    p.both("hip", flex=80.0 * s, abd=4.0 + 10.0 * s, twist=-8.0 * s)
    p.both("knee", flex=98.0 * s)
    p.both("ankle", flex=28.0 * s)
    p.set("spine", flex=12.0 * s)
    p.set("chest", flex=6.0 * s)
    p.set("neck", flex=-12.0 * s)
    p.both("shoulder", flex=105.0 * s, abd=14.0)
    p.both("elbow", flex=8.0 + 6.0 * s)
    return p


def _twist(t, amp):
    p = _Pose()
    s = amp * (2.0 * t - 1.0)
    # feet stay planted: each hip twists against the pelvis (internal on one side, external on the other)
    p.set("pelvis", twist=15.0 * s)
    p.set("l_hip", twist=15.0 * s).set("r_hip", twist=-15.0 * s)
    p.set("spine", twist=27.0 * s)
    p.set("chest", twist=27.0 * s)
    p.set("neck", twist=18.0 * s)
    p.set("head", twist=8.0 * s)
    p.both("shoulder", flex=35.0, abd=22.0)
    p.both("elbow", flex=80.0)
    p.set("l_shoulder", twist=25.0 + 10.0 * s).set("r_shoulder", twist=25.0 - 10.0 * s)
    return p


def _wave(t, amp):
    p = _Pose()
    w = np.sin(4.0 * np.pi * t)  # two waves
    p.set("r_clavicle", abd=12.0)
    p.set("r_shoulder", abd=88.0, flex=12.0, twist=-82.0)
    p.set("r_elbow", flex=70.0 + amp * 25.0 * w)
    p.set("r_wrist", abd=amp * 18.0 * w)
    p.set("neck", abd=-5.0, twist=-8.0)
    p.set("spine", abd=3.0)
    p.set("l_shoulder", abd=14.0)
    return p


_ACTIONS = {"walk": _walk, "arms_forward": _arms_forward, "arms_sideways": _arms_sideways,
            "squat": _squat, "twist": _twist, "wave": _wave}


def action_angles(action, t, amplitude=1.0):
    """Anatomical angles of ``action`` at phase ``t``.

    Parameters
    ----------
    action : str, one of :data:`ACTIONS`
    t : float in [0, 1]
    amplitude : float

    Returns
    -------
    (J, 3) float64, radians, within the joint limits
    """
    if action not in _ACTIONS:
        raise MorphlibError(f"unknown action {action!r} (known: {', '.join(ACTIONS)})")
    return sk.clip_to_limits(_ACTIONS[action](float(t), float(amplitude)).radians())


def action_phases(action, n_frames):
    """Evenly spaced phases of ``n_frames`` consecutive frames (a cycle omits its repeated end)."""
    if CYCLIC[action]:
        return np.arange(n_frames) / n_frames
    return np.linspace(0.0, 1.0, n_frames)


def perturb(angles, rng, sigma_deg=1.5):
    """Add seeded Gaussian joint-angle noise (free degrees of freedom only) and clip to the limits.

    Parameters
    ----------
    angles : (..., J, 3) radians
    rng : numpy.random.Generator
    sigma_deg : float

    Returns
    -------
    (..., J, 3)
    """
    free = sk.LIMITS[..., 1] > sk.LIMITS[..., 0]
    noise = rng.normal(0.0, np.deg2rad(sigma_deg), size=np.shape(angles)) * free
    return sk.clip_to_limits(angles + noise)

"""The procedural database: action sequences, held-out poses, default experiments, landmarks."""

import json
from pathlib import Path

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.procedural import motion
from morphlib.procedural import skeleton as sk
from morphlib.procedural.character import generate_character

#: Relative share of the database of each action (the walk gets more frames: it is cyclic).
ACTION_SHARE = {"walk": 1.5, "arms_forward": 1.0, "arms_sideways": 1.0, "squat": 1.0, "twist": 1.0, "wave": 1.0}
MIN_FRAMES = 4


def split_counts(total, shares=ACTION_SHARE, minimum=1):
    """Split ``total`` into integer counts: ``minimum`` each, the rest proportional to ``shares``."""
    names = list(shares)
    spare = total - minimum * len(names)
    if spare < 0:
        raise MorphlibError(f"procedural: {total} models are too few for {len(names)} actions "
                            f"(need at least {minimum} per action)")
    w = np.array([shares[k] for k in names], dtype=float)
    exact = spare * w / w.sum()
    counts = np.floor(exact).astype(int)
    for k in np.argsort(-(exact - counts), kind="stable")[: spare - counts.sum()]:
        counts[k] += 1
    return dict(zip(names, (counts + minimum).tolist()))


def database_poses(seed=0, n_models=80, sigma_deg=1.5):
    """Joint angles of the database: consecutive frames of every action.

    Returns
    -------
    angles : (N, J, 3) radians; action : (N,) str; frame : (N,) int; phase : (N,) float
    """
    rng = np.random.default_rng([seed, 1])
    counts = split_counts(n_models, minimum=MIN_FRAMES)
    angles, actions, frames, phases = [], [], [], []
    for name, count in counts.items():
        for k, t in enumerate(motion.action_phases(name, count)):
            angles.append(motion.action_angles(name, t))
            actions.append(name)
            frames.append(k)
            phases.append(t)
    angles = motion.perturb(np.array(angles), rng, sigma_deg)
    return angles, np.array(actions), np.array(frames, dtype=np.int64), np.array(phases)


def heldout_poses(seed=0, n_heldout=200, sigma_deg=3.0):
    """Other plausible poses: random phases and amplitudes of every action, more noise.

    Returns
    -------
    angles : (H, J, 3) radians; action : (H,) str; frame : (H,) int (-1: not a database frame);
    phase : (H,) float
    """
    rng = np.random.default_rng([seed, 2])
    counts = split_counts(n_heldout, minimum=0) if n_heldout else {k: 0 for k in ACTION_SHARE}
    angles, actions, phases = [], [], []
    for name, count in counts.items():
        for t, amp in zip(rng.uniform(0.0, 1.0, count), rng.uniform(0.8, 1.05, count)):
            angles.append(motion.action_angles(name, t, amp))
            actions.append(name)
            phases.append(t)
    angles = np.array(angles).reshape(-1, sk.J, 3)
    angles = motion.perturb(angles, rng, sigma_deg)
    return angles, np.array(actions, dtype=str), -np.ones(len(actions), dtype=np.int64), np.array(phases)


def default_experiments(action, frame):
    """Source/target pairs (indices into the database) for the default experiments.

    Parameters
    ----------
    action : (N,) str; frame : (N,) int

    Returns
    -------
    list of dict ``{"name", "source", "target", "kind", "description"}`` (+ ``"between"`` for
    sequence pairs: the database indices of the real in-between frames, in order).
    """
    action, frame = np.asarray(action), np.asarray(frame)

    def index(name, k):
        idx = np.nonzero(action == name)[0]
        return int(idx[np.clip(k, 0, len(idx) - 1)])

    def count(name):
        return int(np.sum(action == name))

    walk = count("walk")
    ex = [
        dict(name="arms_down_to_overhead", source=index("arms_forward", 0),
             target=index("arms_forward", count("arms_forward") - 1), kind="large",
             description="arms hanging at the sides to raised forward-up overhead"),
        dict(name="arms_down_to_sideways_overhead", source=index("arms_sideways", 0),
             target=index("arms_sideways", count("arms_sideways") - 1), kind="large",
             description="arms hanging at the sides to raised overhead through the sides"),
        dict(name="stride_to_mirror", source=index("walk", 0), target=index("walk", walk // 2), kind="large",
             description="walking stride (left leg forward) to its mirror (right leg forward)"),
        dict(name="twist_past_90", source=index("twist", 0), target=index("twist", count("twist") - 1),
             kind="large", description="torso twisted fully right to fully left (shoulders turn by about 130 degrees)"),
        dict(name="stand_to_squat", source=index("squat", 0), target=index("squat", count("squat") - 1),
             kind="large", description="standing to a deep squat"),
    ]
    for name, lo, hi in (("arms_sideways", 0.2, 0.8), ("walk", 0.0, 0.35), ("squat", 0.15, 0.75),
                         ("arms_forward", 0.1, 0.6)):
        n = count(name)
        a, b = int(round(lo * (n - 1))), int(round(hi * (n - 1)))
        if b - a >= 2:
            ex.append(dict(name=f"{name}_{a}_to_{b}", source=index(name, a), target=index(name, b),
                           kind="sequence", between=[index(name, k) for k in range(a + 1, b)],
                           description=f"frames {a} and {b} of {name}; frames {a + 1}..{b - 1} are the real in-betweens"))
    return ex


def generate_database(seed=0, n_models=80, n_heldout=200, character="default", target_vertices=None):
    """Generate the procedural database of posed models of one character.

    Parameters
    ----------
    seed : int
    n_models : int
        Database size (at least 4 frames per action, so >= 24).
    n_heldout : int
        Number of held-out plausible poses (not in the database).
    character : {"default", "stocky"}
    target_vertices : int, optional
        Mesh resolution override.

    Returns
    -------
    dict with ``vertices (N, n, 3) float64``, ``faces (m, 3) int64``, ``names (N,) str``,
    ``joint_angles (N, J, 3)``, ``action (N,)``, ``frame (N,) int64``, ``phase (N,)``,
    ``heldout_vertices (H, n, 3)``, ``heldout_joint_angles (H, J, 3)``, ``heldout_action (H,)``,
    ``heldout_frame (H,)`` (-1), ``heldout_phase (H,)``, ``experiments`` (JSON string),
    ``joint_names (J,)``, ``joint_limits (J, 3, 2)``, ``rest_vertices (n, 3)``, ``character``.
    """
    if int(n_models) < MIN_FRAMES * len(motion.ACTIONS):
        raise MorphlibError(f"procedural: n_models must be at least {MIN_FRAMES * len(motion.ACTIONS)}, got {n_models}")
    if int(n_heldout) < 0:
        raise MorphlibError(f"procedural: n_heldout must be non-negative, got {n_heldout}")
    char = generate_character(character, target_vertices)
    angles, action, frame, phase = database_poses(seed, int(n_models))
    h_angles, h_action, h_frame, h_phase = heldout_poses(seed, int(n_heldout))
    n = len(char.vertices)
    return {
        "vertices": char.pose(angles),
        "faces": np.array(char.faces, dtype=np.int64),
        "names": np.array([f"{a}_{k:03d}" for a, k in zip(action, frame)]),
        "joint_angles": angles,
        "action": action,
        "frame": frame,
        "phase": phase,
        "heldout_vertices": char.pose(h_angles) if len(h_angles) else np.zeros((0, n, 3)),
        "heldout_joint_angles": h_angles,
        "heldout_action": h_action,
        "heldout_frame": h_frame,
        "heldout_phase": h_phase,
        "experiments": json.dumps(default_experiments(action, frame)),
        "joint_names": np.array(sk.JOINT_NAMES),
        "joint_limits": sk.LIMITS.copy(),
        "rest_vertices": np.array(char.vertices),
        "character": np.array(char.name),
    }


def posed_models(angles, character="stocky"):
    """Pose any character with joint angles from the shared motion model.

    Parameters
    ----------
    angles : (J, 3) or (N, J, 3) anatomical angles (e.g. ``data["joint_angles"][[s, t]]``)
    character : str

    Returns
    -------
    vertices : (N, n, 3) float64 (or (n, 3)), faces : (m, 3) int64, rest : (n, 3)
    """
    char = generate_character(character)
    return char.pose(np.asarray(angles, dtype=float)), np.array(char.faces), np.array(char.vertices)


def experiment_poses(data, experiment, character="stocky"):
    """Source and target poses of a default experiment on another character.

    Parameters
    ----------
    data : dict from :func:`generate_database` (any character)
    experiment : str (an experiment name) or dict
    character : str

    Returns
    -------
    dict ``{"vertices": (2, n, 3), "faces", "rest", "joint_angles": (2, J, 3), "experiment"}``
    """
    exps = json.loads(str(data["experiments"]))
    if isinstance(experiment, str):
        match = [e for e in exps if e["name"] == experiment]
        if not match:
            raise MorphlibError(f"procedural: no experiment {experiment!r} (known: {', '.join(e['name'] for e in exps)})")
        experiment = match[0]
    angles = np.asarray(data["joint_angles"])[[experiment["source"], experiment["target"]]]
    V, F, rest = posed_models(angles, character)
    return {"vertices": V, "faces": F, "rest": rest, "joint_angles": angles, "experiment": experiment}


# Landmarks: (joint, offset in units of the character's height, as a zero-pose direction)
_LANDMARKS = {
    "head_top": ("head", (0.0, 0.25, 0.0)),
    "nose": ("head", (0.0, 0.05, 0.15)),
    "chin": ("neck", (0.0, 0.03, 0.12)),
    "chest_front": ("chest", (0.0, 0.08, 0.2)),
    "upper_back": ("chest", (0.0, 0.08, -0.2)),
    "pelvis_front": ("pelvis", (0.0, 0.0, 0.2)),
    "pelvis_back": ("pelvis", (0.0, -0.02, -0.2)),
}
for _side, _sx in (("l", 1.0), ("r", -1.0)):
    _LANDMARKS.update({
        f"{_side}_shoulder_top": (f"{_side}_shoulder", (0.0, 0.05, 0.0)),
        f"{_side}_elbow": (f"{_side}_elbow", (0.0, 0.0, -0.15)),
        f"{_side}_hand_tip": (f"{_side}_wrist", (0.0, -0.2, 0.0)),
        f"{_side}_hip_side": (f"{_side}_hip", (0.08 * _sx, 0.0, 0.0)),
        f"{_side}_knee": (f"{_side}_knee", (0.0, 0.0, 0.15)),
        f"{_side}_heel": (f"{_side}_ankle", (0.0, -0.04, -0.15)),
        f"{_side}_toe": (f"{_side}_ankle", (0.0, -0.03, 0.25)),
    })


def skeleton_landmarks(character="default"):
    """Vertex indices at anatomical points of one character's rest mesh.

    Each landmark is the vertex nearest to a point placed relative to a joint (offset in units of
    the character's height, carried into the rest pose by that joint), so it lands on the body
    surface in the offset's direction.

    Returns
    -------
    dict name -> vertex index
    """
    char = generate_character(character)
    V, skel = char.vertices, char.skeleton
    height = V[:, 1].max() - V[:, 1].min()
    G, P = skel.forward(sk.REST_ANGLES)
    out = {}
    for name, (joint, offset) in _LANDMARKS.items():
        j = sk.INDEX[joint]
        point = P[j] + G[j] @ (height * np.asarray(offset))
        out[name] = int(np.argmin(np.sum((V - point) ** 2, axis=1)))
    return out


def character_landmarks(source="default", target="stocky"):
    """Landmark correspondences between the rest meshes of two characters.

    Returns
    -------
    dict name -> [index on ``source``, index on ``target``] (22 landmarks: head top, nose, chin,
    chest, upper back, pelvis front/back, and per side shoulder top, elbow, hand tip, hip side,
    knee, heel, toe). ``np.array(list(d.values()))`` is the ``(L, 2)`` array of
    :mod:`morphlib.foreign.landmarks`.
    """
    a, b = skeleton_landmarks(source), skeleton_landmarks(target)
    return {name: [a[name], b[name]] for name in a}


def save_database_npz(path, data):
    """Write a database dict with ``np.savez_compressed`` atomically (temporary file + rename)."""
    from morphlib.io.meshfiles import atomic_output

    path = Path(path)
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **{k: np.asarray(v) for k, v in data.items()})
    return path

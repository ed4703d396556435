"""Embedded procedural character database (runs anywhere, no downloads).

A humanoid (Y up, facing +z, feet on y = 0, about 1.8 m) is modelled as a smooth union of round
cones and ellipsoids, meshed (marching cubes, isotropic remeshing: one closed, outward-oriented
2-manifold of about 3,500 vertices), rigged with a 19-joint skeleton (anatomical joint limits,
bone-heat skinning weights) and posed by dual-quaternion skinning from a motion model of six
actions (walk, arms_forward, arms_sideways, squat, twist, wave). Because the poses come from
known joint angles, the data carries a ground truth that real datasets lack: which shapes are
plausible (the held-out poses) and which database frames lie between two others.

Public API
----------
``generate_database(seed=0, n_models=80, n_heldout=200, character="default")`` -> dict
    ``vertices (N, n, 3)``, ``faces (m, 3) int64``, ``names (N,)``, ``joint_angles (N, J, 3)``
    (anatomical ``[flexion, twist, abduction]`` in radians, see :mod:`.skeleton`), ``action (N,)``,
    ``frame (N,)`` (index within the action; consecutive frames of one action are in-betweens),
    ``phase (N,)``, ``heldout_vertices (H, n, 3)``, ``heldout_joint_angles``, ``heldout_action``,
    ``heldout_frame`` (-1), ``heldout_phase``, ``experiments`` (JSON list of ``{"name", "source",
    "target", "kind": "large" | "sequence", "between" (sequence only), "description"}``),
    ``joint_names``, ``joint_limits (J, 3, 2)``, ``rest_vertices``, ``character``.
    ``character="stocky"`` gives the second character (longer limbs, heavier torso, its own mesh
    connectivity) posed by the same motion model.
``save_database_npz(path, data)``
    Atomic ``np.savez_compressed``.
``generate_character(character="default")`` -> :class:`~.character.Character`
    Rest mesh ``vertices``/``faces``, ``skeleton``, skinning ``weights (n, J)``, ``pose(angles)``.
``character_landmarks(source="default", target="stocky")`` -> ``{name: [i_source, i_target]}``
    22 landmark correspondences between the rest meshes (head top, nose, chin, chest, upper back,
    pelvis front/back; per side shoulder top, elbow, hand tip, hip side, knee, heel, toe), each the
    vertex nearest to a joint-relative point. ``np.array(list(d.values()))`` is an ``(L, 2)``
    landmark array for :mod:`morphlib.foreign.landmarks`.
``posed_models(angles, character="stocky")`` -> ``(vertices, faces, rest)``;
``experiment_poses(data, name, character="stocky")``
    Source and target poses of a default experiment on another character (deformation transfer).
``plot_database_grid(data, path, n=24)``
    PNG grid of database poses.
"""

from morphlib.procedural.character import Character, CharacterSpec, generate_character  # noqa: F401
from morphlib.procedural.figure import plot_database_grid  # noqa: F401
from morphlib.procedural.generate import (  # noqa: F401
    character_landmarks,
    default_experiments,
    experiment_poses,
    generate_database,
    posed_models,
    save_database_npz,
    skeleton_landmarks,
)
from morphlib.procedural.motion import ACTIONS, action_angles  # noqa: F401
from morphlib.procedural.skeleton import JOINT_NAMES, LIMITS  # noqa: F401

"""Procedural humanoid characters: proportions, implicit body, meshing.

The body is the smooth union (log-sum-exp smooth minimum) of round cones and ellipsoids attached to
the bones of :mod:`morphlib.procedural.skeleton`, modelled in the rest pose. Its zero level set is
extracted with marching cubes, the largest component is kept and the surface is remeshed
isotropically (pymeshlab) to the requested vertex count. Each primitive belongs to one bone; the
primitive closest to a vertex names the bone that the skinning weights start from.
"""

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from scipy.special import logsumexp

from morphlib.errors import MorphlibError
from morphlib.geometry.mesh import face_areas, mesh_volume
from morphlib.procedural import skeleton as sk


@dataclass(frozen=True)
class CharacterSpec:
    """Proportions of a character (metres). ``target_vertices`` sets the mesh resolution."""

    name: str = "default"
    target_vertices: int = 3500
    grid_spacing: float = 0.009
    blend: float = 0.012
    torso_blend: float = 0.04
    blend_width: float = 0.05  # skinning weight blend width (metres)
    # lengths
    ankle_height: float = 0.08
    shin: float = 0.42
    thigh: float = 0.43
    hip_half_width: float = 0.09
    pelvis_above_hip: float = 0.02
    spine_length: float = 0.13
    chest_length: float = 0.17
    chest_to_neck: float = 0.25
    neck_length: float = 0.10
    head_length: float = 0.20
    clavicle_height: float = 0.20
    shoulder_height: float = 0.21
    shoulder_half_width: float = 0.195
    upper_arm: float = 0.29
    forearm: float = 0.26
    hand: float = 0.18
    foot_forward: float = 0.17
    # radii
    thigh_radii: tuple = (0.085, 0.052)
    shin_radii: tuple = (0.05, 0.035)
    upper_arm_radii: tuple = (0.052, 0.041)
    forearm_radii: tuple = (0.041, 0.03)
    hand_radii: tuple = (0.024, 0.09, 0.048)      # thickness, half length, half width
    foot_radii: tuple = (0.045, 0.04, 0.125)       # half width, half height, half length
    pelvis_radii: tuple = (0.16, 0.125, 0.11)
    abdomen_radii: tuple = (0.14, 0.16, 0.10)
    chest_radii: tuple = (0.158, 0.17, 0.115)
    neck_radius: float = 0.055
    head_radii: tuple = (0.085, 0.11, 0.10)
    deltoid_radius: float = 0.055


SPECS = {
    "default": CharacterSpec(),
    # Longer limbs, heavier torso, its own resolution (hence its own connectivity).
    "stocky": CharacterSpec(
        name="stocky", target_vertices=4300, shin=0.47, thigh=0.48, hip_half_width=0.105,
        upper_arm=0.33, forearm=0.29, hand=0.19, shoulder_half_width=0.235, chest_to_neck=0.26,
        thigh_radii=(0.088, 0.058), shin_radii=(0.058, 0.04), upper_arm_radii=(0.056, 0.045),
        forearm_radii=(0.045, 0.033), pelvis_radii=(0.19, 0.12, 0.14),
        abdomen_radii=(0.185, 0.14, 0.145), chest_radii=(0.19, 0.17, 0.135), neck_radius=0.06,
        head_radii=(0.09, 0.112, 0.104), deltoid_radius=0.065, foot_radii=(0.05, 0.042, 0.135),
    ),
}


def character_spec(character):
    """The :class:`CharacterSpec` named ``character`` (``"default"`` or ``"stocky"``)."""
    if isinstance(character, CharacterSpec):
        return character
    if character not in SPECS:
        raise MorphlibError(f"unknown procedural character {character!r} (known: {', '.join(SPECS)})")
    return SPECS[character]


def build_skeleton(spec):
    """Zero-pose :class:`~morphlib.procedural.skeleton.Skeleton` of a character spec."""
    s = spec
    hip_y = s.ankle_height + s.shin + s.thigh
    pelvis_y = hip_y + s.pelvis_above_hip
    spine_y = pelvis_y + s.spine_length
    chest_y = spine_y + s.chest_length
    neck_y = chest_y + s.chest_to_neck
    head_y = neck_y + s.neck_length
    shoulder_y = chest_y + s.shoulder_height
    joints = np.zeros((sk.J, 3))
    tips = np.zeros((sk.J, 3))
    I = sk.INDEX
    joints[I["pelvis"]] = (0, pelvis_y, 0)
    joints[I["spine"]] = (0, spine_y, 0)
    joints[I["chest"]] = (0, chest_y, 0)
    joints[I["neck"]] = (0, neck_y, 0)
    joints[I["head"]] = (0, head_y, 0)
    for side, sx in (("l", 1.0), ("r", -1.0)):
        joints[I[f"{side}_clavicle"]] = (0.02 * sx, chest_y + s.clavicle_height, 0)
        joints[I[f"{side}_shoulder"]] = (s.shoulder_half_width * sx, shoulder_y, 0)
        joints[I[f"{side}_elbow"]] = (s.shoulder_half_width * sx, shoulder_y - s.upper_arm, 0)
        joints[I[f"{side}_wrist"]] = (s.shoulder_half_width * sx, shoulder_y - s.upper_arm - s.forearm, 0)
        tips[I[f"{side}_wrist"]] = joints[I[f"{side}_wrist"]] - (0, s.hand, 0)
        joints[I[f"{side}_hip"]] = (s.hip_half_width * sx, hip_y, 0)
        joints[I[f"{side}_knee"]] = (s.hip_half_width * sx, hip_y - s.thigh, 0)
        joints[I[f"{side}_ankle"]] = (s.hip_half_width * sx, s.ankle_height, 0)
        tips[I[f"{side}_ankle"]] = (s.hip_half_width * sx, 0.02, s.foot_forward)
    tips[I["head"]] = joints[I["head"]] + (0, s.head_length, 0)
    # every other bone ends at its (first) child joint; the chest ends at the neck
    for j in range(sk.J):
        if not tips[j].any():
            children = np.nonzero(sk.PARENTS == j)[0]
            tips[j] = joints[children[0]]
    return sk.Skeleton(joints=joints, tips=tips)


# --------------------------------------------------------------------------- primitives


@dataclass
class Primitives:
    """Round cones and ellipsoids of a body in the rest pose, each owned by one bone.

    Attributes
    ----------
    cones : (C, 8) rows ``[a (3), b (3), ra, rb]``
    cone_bones : (C,) int
    torso : frozenset of primitive indices (cones first) blended with the larger torso blend
    ellipsoids_center : (E, 3); ellipsoids_axes : (E, 3, 3) (columns = principal axes);
    ellipsoids_radii : (E, 3); ellipsoid_bones : (E,) int
    """

    cones: np.ndarray
    cone_bones: np.ndarray
    ellipsoids_center: np.ndarray
    ellipsoids_axes: np.ndarray
    ellipsoids_radii: np.ndarray
    ellipsoid_bones: np.ndarray
    torso: frozenset = frozenset()

    @property
    def bones(self):
        return np.concatenate([self.cone_bones, self.ellipsoid_bones])


def body_primitives(spec, skel, rest_angles=sk.REST_ANGLES):
    """Primitives of ``spec`` in the rest pose (zero-pose shapes carried by their bone)."""
    s, I, J0 = spec, sk.INDEX, skel.joints
    R, t = skel.bone_transforms(rest_angles, rest_angles=np.zeros((sk.J, 3)))  # zero -> rest
    cones, cone_bones, ells = [], [], []

    def cone(bone, a, b, ra, rb):
        a, b = R[bone] @ a + t[bone], R[bone] @ b + t[bone]
        cones.append(np.r_[a, b, ra, rb])
        cone_bones.append(bone)

    def ellipsoid(bone, center, radii, axes=np.eye(3)):
        ells.append((R[bone] @ np.asarray(center, float) + t[bone], R[bone] @ axes, np.asarray(radii, float), bone))

    up = np.array([0.0, 1.0, 0.0])
    ellipsoid(I["pelvis"], J0[I["pelvis"]] + (0, -0.01, -0.005), s.pelvis_radii)
    ellipsoid(I["spine"], J0[I["spine"]] + (0, 0.04, 0), s.abdomen_radii)
    ellipsoid(I["chest"], J0[I["chest"]] + (0, 0.09, 0), s.chest_radii)
    cone(I["neck"], J0[I["neck"]] - 0.04 * up, J0[I["head"]] + 0.03 * up, s.neck_radius, s.neck_radius * 0.9)
    ellipsoid(I["head"], J0[I["head"]] + (0, s.head_length - s.head_radii[1], 0.012), s.head_radii)
    for side, sx in (("l", 1.0), ("r", -1.0)):
        sh, el, wr = J0[I[f"{side}_shoulder"]], J0[I[f"{side}_elbow"]], J0[I[f"{side}_wrist"]]
        cone(I[f"{side}_clavicle"], J0[I["neck"]] + (0.03 * sx, -0.04, -0.01), sh + (-0.02 * sx, 0.01, -0.01),
             s.neck_radius * 0.95, s.deltoid_radius * 0.8)
        ellipsoid(I[f"{side}_shoulder"], sh + (0.005 * sx, -0.02, 0), (s.deltoid_radius,) * 3)
        cone(I[f"{side}_shoulder"], sh, el, *s.upper_arm_radii)
        cone(I[f"{side}_elbow"], el, wr, *s.forearm_radii)
        hand_axes = np.eye(3)  # thickness along x (palm faces the thigh), length along -y, width z
        ellipsoid(I[f"{side}_wrist"], wr - (0, s.hand * 0.5, 0), s.hand_radii, hand_axes)
        hp, kn, an = J0[I[f"{side}_hip"]], J0[I[f"{side}_knee"]], J0[I[f"{side}_ankle"]]
        cone(I[f"{side}_hip"], hp, kn, *s.thigh_radii)
        cone(I[f"{side}_knee"], kn, an, *s.shin_radii)
        fr = s.foot_radii
        ellipsoid(I[f"{side}_ankle"], (an[0], fr[1], s.foot_forward - fr[2] + 0.02), fr)
    E = len(ells)
    return Primitives(
        cones=np.array(cones), cone_bones=np.array(cone_bones, dtype=np.int64),
        ellipsoids_center=np.array([e[0] for e in ells]).reshape(E, 3),
        ellipsoids_axes=np.array([e[1] for e in ells]).reshape(E, 3, 3),
        ellipsoids_radii=np.array([e[2] for e in ells]).reshape(E, 3),
        ellipsoid_bones=np.array([e[3] for e in ells], dtype=np.int64),
        torso=frozenset(len(cones) + k for k, e in enumerate(ells) if e[3] in (I["pelvis"], I["spine"], I["chest"])),
    )


def _round_cone_sdf(p, a, b, r1, r2):
    # exact distance to a round cone (two spheres and their tangent cone), after I. Quilez
    ba = b - a
    l2 = ba @ ba
    rr = r1 - r2
    a2 = l2 - rr * rr
    il2 = 1.0 / l2
    pa = p - a
    y = pa @ ba
    z = y - l2
    x2 = np.sum((pa * l2 - y[:, None] * ba) ** 2, axis=1)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    d_mid = (np.sqrt(np.maximum(x2 * a2 * il2, 0.0)) + y * rr) * il2 - r1
    d = np.where(np.sign(y) * a2 * y2 < k, np.sqrt(x2 + y2) * il2 - r1, d_mid)
    return np.where(np.sign(z) * a2 * z2 > k, np.sqrt(x2 + z2) * il2 - r2, d)


def _ellipsoid_sdf(p, center, axes, radii):
    # first-order distance estimate k0 (k0 - 1) / k1 (Quilez); exact on the surface
    q = (p - center) @ axes
    k0 = np.linalg.norm(q / radii, axis=1)
    k1 = np.linalg.norm(q / radii**2, axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def _primitive_list(prims):
    # (sdf, params, bounding box lo, hi) of every primitive, cones first
    out = []
    for c in prims.cones:
        r = max(c[6], c[7])
        out.append((_round_cone_sdf, (c[0:3], c[3:6], c[6], c[7]),
                    np.minimum(c[0:3], c[3:6]) - r, np.maximum(c[0:3], c[3:6]) + r))
    for c, A, r in zip(prims.ellipsoids_center, prims.ellipsoids_axes, prims.ellipsoids_radii):
        ext = np.abs(A) @ r
        out.append((_ellipsoid_sdf, (c, A, r), c - ext, c + ext))
    return out


def primitive_distances(prims, points):
    """Signed distance of ``points (P, 3)`` to every primitive: ``(C + E, P)`` (cones first)."""
    points = np.asarray(points, dtype=float)
    return np.array([f(points, *args) for f, args, _, _ in _primitive_list(prims)])


def _smooth_union(D, torso, blend, torso_blend):
    # log-sum-exp smooth minimum; the torso parts first blend among themselves more softly
    T = np.array(sorted(torso), dtype=int)
    rest = np.setdiff1d(np.arange(len(D)), T)
    terms = [-D[rest] / blend]
    if len(T):
        terms.append((torso_blend * logsumexp(-D[T] / torso_blend, axis=0) / blend)[None])
    return -blend * logsumexp(np.concatenate(terms), axis=0)


def body_field(prims, points, blend, torso_blend):
    """Smooth union of the primitives at ``points (P, 3)``: ``(P,)``.

    ``-blend · log(Σ_limbs exp(-d_i / blend) + exp(-t / blend))`` with the torso field
    ``t = -torso_blend · log Σ_torso exp(-d_i / torso_blend)``.
    """
    return _smooth_union(primitive_distances(prims, points), prims.torso, blend, torso_blend)


def body_field_grid(prims, axes, blend, torso_blend, margin=0.12):
    """:func:`body_field` on the grid ``axes[0] × axes[1] × axes[2]``.

    Each primitive is evaluated only inside its bounding box grown by ``margin`` (beyond it its
    term ``exp(-d / blend)`` is negligible and is dropped); grid points that no box covers get the
    value ``margin``.

    Returns
    -------
    (len(axes[0]), len(axes[1]), len(axes[2])) float64
    """
    shape = tuple(len(a) for a in axes)
    limbs, torso = np.zeros(shape), np.zeros(shape)
    for k, (f, args, lo, hi) in enumerate(_primitive_list(prims)):
        sl = tuple(slice(np.searchsorted(a, lo[d] - margin), np.searchsorted(a, hi[d] + margin, side="right"))
                   for d, a in enumerate(axes))
        sub = [a[s] for a, s in zip(axes, sl)]
        if min(len(x) for x in sub) == 0:
            continue
        pts = np.stack(np.meshgrid(*sub, indexing="ij"), axis=-1).reshape(-1, 3)
        d = f(pts, *args).reshape(tuple(len(x) for x in sub))
        if k in prims.torso:
            torso[sl] += np.exp(-d / torso_blend)
        else:
            limbs[sl] += np.exp(-d / blend)
    with np.errstate(divide="ignore"):
        t = -torso_blend * np.log(torso)
        field = -blend * np.log(limbs + np.exp(-t / blend))
    return np.minimum(field, margin)


# --------------------------------------------------------------------------- meshing


def _largest_component(V, F):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(V)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    _, label = connected_components(coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n)), directed=False)
    C = label[F[:, 0]]
    keep = F[C == np.bincount(C).argmax()]
    used, inverse = np.unique(keep, return_inverse=True)
    return V[used], inverse.reshape(-1, 3).astype(np.int64)


def mesh_implicit(prims, blend, torso_blend, spacing, target_vertices):
    """Marching cubes + largest component + isotropic remeshing of the body's zero level set.

    Returns
    -------
    V : (n, 3) float64, F : (m, 3) int64 (outward oriented)
    """
    from skimage.measure import marching_cubes

    from morphlib.geometry.meshing import isotropic_remesh

    lo = np.minimum(prims.cones[:, 0:3].min(0), prims.cones[:, 3:6].min(0)) - 0.12
    hi = np.maximum(prims.cones[:, 0:3].max(0), prims.cones[:, 3:6].max(0)) + 0.12
    lo = np.minimum(lo, (prims.ellipsoids_center - prims.ellipsoids_radii.max(1, keepdims=True)).min(0) - 0.03)
    hi = np.maximum(hi, (prims.ellipsoids_center + prims.ellipsoids_radii.max(1, keepdims=True)).max(0) + 0.03)
    axes = [lo[d] + spacing * np.arange(int(np.ceil((hi[d] - lo[d]) / spacing)) + 1) for d in range(3)]
    volume = body_field_grid(prims, axes, blend, torso_blend)
    V, F, _, _ = marching_cubes(volume, level=0.0, spacing=(spacing,) * 3)
    V = V + lo
    F = F.astype(np.int64)
    V, F = _largest_component(V, F)
    if mesh_volume(V, F) < 0:
        F = F[:, ::-1].copy()
    area = face_areas(V, F).sum()
    # a closed triangle mesh has about 2 n faces; equilateral faces of edge l have area sqrt(3)/4 l^2
    # (0.965: the remesher ends slightly coarser than its target length)
    length = 0.965 * np.sqrt(4.0 * area / (np.sqrt(3.0) * 2.0 * target_vertices))
    V, F = isotropic_remesh(V, F, length, iterations=8, feature_angle=180.0, max_surface_distance=0.3 * length)
    V, F = _largest_component(V, F)
    if mesh_volume(V, F) < 0:
        F = F[:, ::-1].copy()
    return V, F


# --------------------------------------------------------------------------- character


@dataclass
class Character:
    """A meshed, rigged character.

    Attributes
    ----------
    spec : CharacterSpec
    skeleton : Skeleton
    vertices : (n, 3) float64 rest mesh (feet on y = 0, facing +z)
    faces : (m, 3) int64
    primitives : Primitives (rest pose, same frame as ``vertices``)
    owner : (n,) int64 bone of the primitive nearest to each vertex
    weights : (n, J) float64 skinning weights (rows sum to one)
    """

    spec: CharacterSpec
    skeleton: sk.Skeleton
    vertices: np.ndarray
    faces: np.ndarray
    primitives: Primitives
    owner: np.ndarray
    weights: np.ndarray

    @property
    def name(self):
        return self.spec.name

    def pose(self, angles):
        """Skinned vertices for anatomical angles ``(J, 3)`` or ``(N, J, 3)``, feet on the ground.

        Returns
        -------
        (n, 3) or (N, n, 3) float64
        """
        from morphlib.procedural.skinning import dual_quaternion_skinning

        R, t = self.skeleton.bone_transforms(angles)
        V = dual_quaternion_skinning(self.vertices, self.weights, R, t)
        return ground(V)


def ground(V):
    """Translate each model vertically so that its lowest vertex lies on y = 0."""
    V = np.array(V, dtype=float, copy=True)
    V[..., 1] -= V[..., 1].min(axis=-1, keepdims=True)
    return V


@lru_cache(maxsize=4)
def _generate_cached(spec):
    from morphlib.procedural.skinning import diffused_weights

    skel = build_skeleton(spec)
    prims = body_primitives(spec, skel)
    V, F = mesh_implicit(prims, spec.blend, spec.torso_blend, spec.grid_spacing, spec.target_vertices)
    # feet on y = 0: shift mesh, skeleton and primitives together
    shift = np.array([0.0, -V[:, 1].min(), 0.0])
    V = V + shift
    skel = sk.Skeleton(joints=skel.joints + shift, tips=skel.tips + shift)
    prims = body_primitives(spec, skel)
    D = primitive_distances(prims, V)
    owner = prims.bones[np.argmin(D, axis=0)]
    W = diffused_weights(V, F, owner, sk.J, width=spec.blend_width)
    for a in (V, F, W, owner):
        a.setflags(write=False)
    return Character(spec=spec, skeleton=skel, vertices=V, faces=F, primitives=prims, owner=owner, weights=W)


def generate_character(character="default", target_vertices=None):
    """Mesh and rig a procedural character (deterministic, cached per process).

    Parameters
    ----------
    character : {"default", "stocky"} or CharacterSpec
    target_vertices : int, optional
        Override the spec's vertex count (3,000–8,000 recommended).

    Returns
    -------
    Character
    """
    spec = character_spec(character)
    if target_vertices is not None:
        spec = replace(spec, target_vertices=int(target_vertices))
    return _generate_cached(spec)

"""Animated glTF 2.0 binary (``.glb``) of a morph: one mesh, one morph target per frame, one animation.

The file holds the first frame as the base mesh (``POSITION``, float32, relative to the node's
translation, the centre of the morph's bounding box, which JSON keeps in float64), one morph target
per frame (``POSITION`` displacements from the base, float32; the first is zero) and an animation
whose ``weights`` channel puts weight 1 on target ``k`` at time ``k / fps`` (LINEAR sampler: the
frames are blended linearly in between). Blender imports it as one object with a shape key per frame
(named ``frame_000``, ...), three.js's ``GLTFLoader`` as one mesh with ``morphTargetInfluences`` and
one ``AnimationClip``.

Precision: a rebuilt frame ``translation + base + target_k`` is within about ``1e-7`` of the bounding
box diagonal of the float64 frames (two float32 roundings of values at most the half diagonal).

Written by hand after the glTF 2.0 specification (GLB container, accessors, morph targets,
animation samplers): no dependency.
"""

import json
import struct
from pathlib import Path

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.io.meshfiles import atomic_output

#: glTF component types and targets (specification, 3.6 and 3.7)
_FLOAT, _UINT32 = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TRIANGLES = 4


def morph_gltf(frames, faces, fps=24.0, name="morph"):
    """The glTF JSON document and binary buffer of a morph.

    Parameters
    ----------
    frames : (K, n, 3) float64
        The morph's frames; frame 0 is the base mesh.
    faces : (m, 3) int64
    fps : float
        Frames per second of the animation (frame ``k`` at ``k / fps`` seconds).
    name : str
        Name of the node, mesh and animation.

    Returns
    -------
    document : dict
        The glTF JSON (``buffers[0]`` is the GLB binary chunk, without ``uri``).
    binary : bytes
        The binary buffer, 4-byte aligned.
    """
    frames = np.asarray(frames, dtype=np.float64)
    faces = np.asarray(faces)
    if frames.ndim != 3 or frames.shape[2] != 3 or len(frames) < 1 or frames.shape[1] < 1:
        raise MorphlibError(f"glTF export: frames must have shape (K, n, 3), got {frames.shape}")
    if not np.isfinite(frames).all():
        raise MorphlibError("glTF export: frames hold NaN or infinite coordinates")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) < 1:
        raise MorphlibError(f"glTF export: faces must have shape (m, 3), got {faces.shape}")
    if faces.min() < 0 or faces.max() >= frames.shape[1]:
        raise MorphlibError(f"glTF export: face indices outside 0-{frames.shape[1] - 1}")
    if not fps > 0:
        raise MorphlibError(f"glTF export: fps must be positive, got {fps}")
    K = len(frames)
    lo, hi = frames.reshape(-1, 3).min(axis=0), frames.reshape(-1, 3).max(axis=0)
    centre = (lo + hi) / 2
    base = (frames[0] - centre).astype(np.float32)
    chunks, views, accessors = [], [], []

    def add(array, component, kind, target=None, bounds=False):
        data = np.ascontiguousarray(array).tobytes()
        offset = sum(len(c) for c in chunks)
        chunks.append(data + b"\0" * (-len(data) % 4))
        view = {"buffer": 0, "byteOffset": offset, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        views.append(view)
        accessor = {"bufferView": len(views) - 1, "componentType": component, "count": int(len(array)),
                    "type": kind}
        if bounds:
            accessor["min"] = [float(v) for v in np.atleast_1d(array.min(axis=0))]
            accessor["max"] = [float(v) for v in np.atleast_1d(array.max(axis=0))]
        accessors.append(accessor)
        return len(accessors) - 1

    position = add(base, _FLOAT, "VEC3", _ARRAY_BUFFER, bounds=True)
    indices = add(faces.astype(np.uint32).reshape(-1), _UINT32, "SCALAR", _ELEMENT_ARRAY_BUFFER)
    targets = []
    for V in frames:
        # displacement in float64, rounded once: base + target_k is frame k to float32 precision
        targets.append({"POSITION": add((V - centre - base).astype(np.float32), _FLOAT, "VEC3", _ARRAY_BUFFER,
                                        bounds=True)})
    times = add((np.arange(K) / float(fps)).astype(np.float32), _FLOAT, "SCALAR", bounds=True)
    weights = add(np.eye(K, dtype=np.float32).reshape(-1), _FLOAT, "SCALAR")
    binary = b"".join(chunks)
    target_names = [f"frame_{k:03d}" for k in range(K)]
    document = {
        "asset": {"version": "2.0", "generator": "morphlib"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": name, "mesh": 0, "translation": [float(c) for c in centre]}],
        "meshes": [{"name": name, "primitives": [{"attributes": {"POSITION": position}, "indices": indices,
                                                   "mode": _TRIANGLES, "targets": targets}],
                    "weights": [1.0] + [0.0] * (K - 1), "extras": {"targetNames": target_names}}],
        "animations": [{"name": name, "samplers": [{"input": times, "output": weights, "interpolation": "LINEAR"}],
                        "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(binary)}],
    }
    return document, binary


def glb_bytes(document, binary):
    """A GLB container (header, JSON chunk padded with spaces, BIN chunk padded with zeros)."""
    text = json.dumps(document, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    binary = binary + b"\0" * (-len(binary) % 4)
    length = 12 + 8 + len(text) + 8 + len(binary)
    return b"".join([struct.pack("<4sII", b"glTF", 2, length), struct.pack("<I4s", len(text), b"JSON"), text,
                     struct.pack("<I4s", len(binary), b"BIN\0"), binary])


def write_morph_glb(path, frames, faces, fps=24.0, name="morph"):
    """Write a morph as an animated ``.glb`` atomically (see :func:`morph_gltf`).

    Parameters
    ----------
    path : str or Path
    frames : (K, n, 3) float64
    faces : (m, 3) int64
    fps : float
    name : str

    Returns
    -------
    Path
    """
    path = Path(path)
    try:
        data = glb_bytes(*morph_gltf(frames, faces, fps=fps, name=name))
    except MorphlibError as error:
        raise MorphlibError(f"{path}: {error}") from None
    with atomic_output(path) as tmp:
        Path(tmp).write_bytes(data)
    return path

"""Animated glTF export: read back with pygltflib (an independent reader), rebuild every frame."""

import json
import struct

import numpy as np
import pytest

from morphlib.errors import MorphlibError
from morphlib.output.gltf import write_morph_glb
from morphlib.synthetic import bent_cylinder_database, icosphere

pygltflib = pytest.importorskip("pygltflib")

_DTYPES = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}


def read_accessor(gltf, blob, index):
    """An accessor as a numpy array, decoded from the spec's fields (offsets, stride, type)."""
    accessor = gltf.accessors[index]
    view = gltf.bufferViews[accessor.bufferView]
    dtype = np.dtype(_DTYPES[accessor.componentType])
    width = _WIDTH[accessor.type]
    start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
    stride = view.byteStride or dtype.itemsize * width
    assert stride == dtype.itemsize * width
    out = np.frombuffer(blob, dtype=dtype, count=accessor.count * width, offset=start)
    return out.reshape(accessor.count, width) if width > 1 else out


def rebuild_frames(path):
    """Every keyframe of the file's animation, as world-space vertices (K, n, 3) float64."""
    gltf = pygltflib.GLTF2().load_binary(str(path))
    blob = gltf.binary_blob()
    assert len(gltf.meshes) == 1 and len(gltf.nodes) == 1 and len(gltf.animations) == 1
    node = gltf.nodes[0]
    primitive = gltf.meshes[node.mesh].primitives[0]
    base = read_accessor(gltf, blob, primitive.attributes.POSITION).astype(np.float64)
    targets = np.stack([read_accessor(gltf, blob, t["POSITION"]).astype(np.float64) for t in primitive.targets])
    faces = read_accessor(gltf, blob, primitive.indices).reshape(-1, 3).astype(np.int64)
    animation = gltf.animations[0]
    (channel,) = animation.channels
    assert channel.target.path == "weights" and channel.target.node == 0
    sampler = animation.samplers[channel.sampler]
    times = read_accessor(gltf, blob, sampler.input)
    weights = read_accessor(gltf, blob, sampler.output).astype(np.float64).reshape(len(times), len(targets))
    translation = np.asarray(node.translation or [0.0, 0.0, 0.0])
    frames = translation + base + np.einsum("kt,tnc->knc", weights, targets)
    return frames, faces, times, gltf


def test_round_trip_rebuilds_every_frame(tmp_path):
    frames, faces = bent_cylinder_database()
    path = write_morph_glb(tmp_path / "morph.glb", frames, faces, fps=10.0)
    rebuilt, F, times, gltf = rebuild_frames(path)
    assert rebuilt.shape == frames.shape
    np.testing.assert_array_equal(F, faces)
    np.testing.assert_allclose(times, np.arange(len(frames)) / 10.0, rtol=1e-6)
    # the tolerance: 1e-6 absolute here (diagonal ~ 2-3) and 1e-6 of the bounding-box diagonal in general
    assert np.abs(rebuilt - frames).max() <= 1e-6
    assert gltf.meshes[0].extras["targetNames"][3] == "frame_003"
    assert gltf.animations[0].samplers[0].interpolation == "LINEAR"


def test_far_from_origin_and_large_scale_stays_within_1e_6_of_the_diagonal(tmp_path):
    V, F = icosphere(2)
    rng = np.random.default_rng(1)
    frames = np.stack([V * 100.0 * (1 + 0.1 * t) + rng.normal(scale=1.0, size=V.shape) for t in range(5)])
    frames += np.array([5.0e4, -3.0e4, 1.0e3])
    path = write_morph_glb(tmp_path / "far.glb", frames, F)
    rebuilt = rebuild_frames(path)[0]
    diagonal = np.linalg.norm(frames.reshape(-1, 3).max(0) - frames.reshape(-1, 3).min(0))
    assert np.abs(rebuilt - frames).max() / diagonal <= 1e-6


def test_file_follows_the_glb_container_and_accessor_rules(tmp_path):
    V, F = icosphere(1)
    frames = np.stack([V, V * 1.5, V * 0.5])
    data = write_morph_glb(tmp_path / "m.glb", frames, F).read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    json_length, json_type = struct.unpack_from("<I4s", data, 12)
    assert json_type == b"JSON" and json_length % 4 == 0
    document = json.loads(data[20:20 + json_length])
    bin_length, bin_type = struct.unpack_from("<I4s", data, 20 + json_length)
    assert bin_type == b"BIN\0" and bin_length % 4 == 0 and bin_length >= document["buffers"][0]["byteLength"]
    primitive = document["meshes"][0]["primitives"][0]
    for accessor in [primitive["attributes"]["POSITION"]] + [t["POSITION"] for t in primitive["targets"]]:
        assert "min" in document["accessors"][accessor] and "max" in document["accessors"][accessor]
    for view in document["bufferViews"]:
        assert view["byteOffset"] % 4 == 0
    # the keyframe weights are one-hot: frame k plays target k only
    assert len(primitive["targets"]) == 3 and document["meshes"][0]["weights"] == [1.0, 0.0, 0.0]


def test_bad_input_is_a_one_line_error_naming_the_file(tmp_path):
    V, F = icosphere(0)
    with pytest.raises(MorphlibError, match=r"bad\.glb: .*face indices"):
        write_morph_glb(tmp_path / "bad.glb", np.stack([V, V]), F + len(V))
    with pytest.raises(MorphlibError, match=r"nan\.glb: .*NaN"):
        write_morph_glb(tmp_path / "nan.glb", np.stack([V, V * np.nan]), F)
    assert not list(tmp_path.iterdir())


def test_cli_morph_format_glb_writes_one_animated_file(tmp_path, tiny_database):
    from morphlib.cli import main

    out = tmp_path / "out"
    assert main(["morph", "--database", str(tiny_database), "--source", "bend0", "--target", "bend6", "--frames", "7",
                 "--out", str(out), "--format", "glb", "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["frames.npz", "morph.glb", "summary.json"]
    with np.load(out / "frames.npz") as data:
        frames, faces = data["vertices"], data["faces"]
    rebuilt, F, times, gltf = rebuild_frames(out / "morph.glb")
    np.testing.assert_array_equal(F, faces)
    assert len(gltf.meshes[0].primitives[0].targets) == 7 and len(times) == 7
    assert np.abs(rebuilt - frames).max() <= 1e-6
    # an obj run over it replaces the glb (only files the tool wrote are removed)
    assert main(["morph", "--database", str(tiny_database), "--source", "0", "--target", "1", "--frames", "3",
                 "--out", str(out), "--method", "linear", "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["frame_000.obj", "frame_001.obj", "frame_002.obj", "frames.npz",
                                                     "summary.json"]


def test_workflow_glb_of_a_showcase_morph_loads_back():
    """The export of a showcase morph of the default workflow (after ``make run``), against its npz."""
    from pathlib import Path

    from morphlib.io import results

    glbs = sorted((Path(__file__).resolve().parents[1] / "results/morph/default").glob("*/datadriven.glb"))
    showcase = [p for p in glbs if not p.parent.name.startswith(("fidelity-", "plausibility-"))]
    if not showcase:
        pytest.skip("no results/morph/default/*/datadriven.glb: run `make run` first")
    path = showcase[0]
    frames, faces = results.load_morph(path.with_suffix(".npz"))
    rebuilt, F, _, _ = rebuild_frames(path)
    np.testing.assert_array_equal(F, faces)
    diagonal = np.linalg.norm(frames.reshape(-1, 3).max(0) - frames.reshape(-1, 3).min(0))
    assert np.abs(rebuilt - frames).max() <= 1e-6 * max(diagonal, 1.0)

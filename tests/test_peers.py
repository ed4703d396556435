"""The peer-library baselines (morphomatics 4.x, optional extra ``[peers]``)."""

import numpy as np
import pytest

from morphlib.errors import MorphlibError
from morphlib.evaluation.baselines import morphomatics as mm
from morphlib.evaluation.baselines.run import baseline
from morphlib.geometry.align import procrustes
from morphlib.online.result import METHODS, PEER_METHODS
from morphlib.synthetic import bent_cylinder_database

needs_peers = pytest.mark.skipif(not mm.available(), reason="morphomatics not installed (extra [peers])")


def cylinder_pair():
    V, F = bent_cylinder_database(angles=np.linspace(0, 1.0, 2), n_around=8, n_along=6)
    return V[0], V[1], F


def rotation(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_methods_are_offered():
    assert set(PEER_METHODS) <= set(METHODS)


def test_missing_extra_is_a_one_line_error(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_morphomatics(name, *args, **kwargs):
        if name.split(".")[0] == "morphomatics":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_morphomatics)
    with pytest.raises(MorphlibError, match=r"^--method morphomatics-dcm needs the \[peers\] extra") as info:
        mm.import_morphomatics("morphomatics-dcm")
    assert "\n" not in str(info.value)


@needs_peers
@pytest.mark.parametrize("method", PEER_METHODS)
def test_geodesic_ends_at_source_and_target(method):
    source, target, F = cylinder_pair()
    result = baseline(method, source, target, F, n_frames=5)
    assert result.frames.shape == (5,) + source.shape and result.method == method
    scale = np.ptp(source, axis=0).max()
    np.testing.assert_allclose(result.frames[0], source, atol=1e-6 * scale)
    np.testing.assert_allclose(result.frames[-1], target, atol=1e-6 * scale)
    # the middle frame is a real in-between: neither end, not the vertex average of the two
    middle = result.frames[2]
    assert np.abs(middle - source).max() > 1e-2 * scale and np.abs(middle - target).max() > 1e-2 * scale


@needs_peers
def test_fcm_geodesic_of_a_rigid_rotation_stays_rigid():
    """FCM is invariant under rigid motions: between a shape and its rotated copy the geodesic is
    constant in shape, so the middle frame is the shape itself rigidly moved (a vertex average
    would shrink it: the check fails for linear interpolation)."""
    source, _, F = cylinder_pair()
    target = (source - source.mean(axis=0)) @ rotation(np.pi / 2).T + source.mean(axis=0) + [0.3, 0, 0]
    frames = baseline("morphomatics-fcm", source, target, F, n_frames=3).frames
    R, t = procrustes(source, frames[1])
    scale = np.ptp(source, axis=0).max()
    np.testing.assert_allclose(source @ R.T + t, frames[1], atol=1e-6 * scale)
    np.testing.assert_allclose(np.rad2deg(np.arccos((np.trace(R) - 1) / 2)), 45.0, atol=1e-3)
    linear = baseline("linear", source, target, F, n_frames=3).frames[1]
    R, t = procrustes(source, linear)
    assert np.abs(source @ R.T + t - linear).max() > 1e-2 * scale


@needs_peers
def test_cli_offers_the_peer_methods(tmp_path, capsys):
    from morphlib.cli import main

    V, F = bent_cylinder_database(angles=np.linspace(0, 1.2, 4), n_around=6, n_along=5)
    db = tmp_path / "db.npz"
    np.savez(db, vertices=V, faces=F, names=np.array([f"m{i}" for i in range(len(V))]))
    status = main(["morph", "--database", str(db), "--source", "0", "--target", "3", "--method", "morphomatics-dcm",
                   "--frames", "3", "--quiet", "--out", str(tmp_path / "out")])
    assert status == 0, capsys.readouterr().err
    frames = np.load(tmp_path / "out" / "frames.npz")["vertices"]
    assert frames.shape == (3,) + V.shape[1:]
    R, t = procrustes(V[3], frames[-1])  # the last frame is the target, placed with the source
    np.testing.assert_allclose(V[3] @ R.T + t, frames[-1], atol=1e-6)


@needs_peers
def test_compiled_kernels_are_cached_on_disk(tmp_path, monkeypatch):
    import os
    import subprocess
    import sys

    cache = tmp_path / "jax"
    script = ("import numpy as np; from morphlib.synthetic import bent_cylinder_database; "
              "from morphlib.evaluation.baselines.morphomatics import morphomatics_interpolate; "
              "V, F = bent_cylinder_database(angles=np.linspace(0, 1.0, 2), n_around=8, n_along=6); "
              "morphomatics_interpolate(V[0], V[1], F, [0.0, 0.5, 1.0], method='morphomatics-dcm')")
    env = {**os.environ, "MORPHLIB_JAX_CACHE": str(cache), "JAX_PLATFORMS": "cpu"}
    subprocess.run([sys.executable, "-c", script], check=True, env=env, capture_output=True)
    assert cache.is_dir() and any(cache.iterdir())
    monkeypatch.setenv("MORPHLIB_JAX_CACHE", "")
    assert mm.jax_cache_dir() is None

"""A table of machine faults (issue 28): full disks at every write point, refused folders, memory,
interrupted writes, and damaged or truncated files read back.

Each write-point case runs :func:`morphlib.cli.main` (or a workflow saver inside the job wrapper
:class:`morphlib.stages.common.logged`) in a forked child, so that the real fault can be made
there: the file-size limit (``RLIMIT_FSIZE``, EFBIG) or a filled tmpfs (ENOSPC, where mounting is
permitted), set off by an audit hook the moment the named file is opened for writing; a read-only
remount (EROFS), another user (EACCES), a removed folder (ENOENT), ``RLIMIT_AS`` (MemoryError) or
SIGTERM. Every case asserts one stderr line ``morphlib: error: <path>: ...`` naming the file, the
exit status and that nothing (no partial file, no temporary file) is left behind.
"""

import fnmatch
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from morphlib.synthetic import bent_cylinder_database

ROOT = os.geteuid() == 0


def _can_mount():
    if not ROOT or not shutil.which("mount"):
        return False
    probe = tempfile.mkdtemp(prefix="morphlib-mount-")
    try:
        ok = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", probe], capture_output=True).returncode == 0
        if ok:
            subprocess.run(["umount", probe], capture_output=True)
        return ok
    finally:
        os.rmdir(probe)


CAN_MOUNT = _can_mount()


# ------------------------------------------------------------------------------------ harness
def fork_run(target, hook=None, address_space=None, user=None, timeout=120):
    """Run ``target()`` (returns an exit status) in a forked child: ``(status, stderr)``."""
    read_end, write_end = os.pipe()  # a pipe: no file-size limit applies to it
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 99
        try:
            os.close(read_end)
            os.dup2(write_end, 2)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            sys.stderr = open(2, "w", buffering=1, closefd=False)
            sys.stdout = open(1, "w", closefd=False)
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG, not death, beyond RLIMIT_FSIZE
            if user is not None:
                os.setgroups([])
                os.setgid(user)
                os.setuid(user)
            if address_space is not None:
                resource.setrlimit(resource.RLIMIT_AS, (vm_size() + address_space, resource.RLIM_INFINITY))
            if hook is not None:
                sys.addaudithook(hook)
            code = target()
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:
            import traceback

            traceback.print_exc()
        finally:
            sys.stderr.flush()
            os._exit(code)
    os.close(write_end)
    import time

    deadline = time.monotonic() + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            raise AssertionError("the child ran past its timeout")
        time.sleep(0.02)
    with os.fdopen(read_end) as handle:
        err = handle.read()
    return os.waitstatus_to_exitcode(status), err


def vm_size():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmSize")


def cli(argv):
    from morphlib.cli import main

    return lambda: main([str(a) for a in argv])


def at_open(pattern, action):
    """An audit hook calling ``action()`` once, when a file whose name matches ``pattern`` is
    opened for writing (the open then proceeds into the fault)."""
    fired = []

    def hook(event, args):
        if event != "open" or fired or not isinstance(args[0], (str, bytes, os.PathLike)):
            return
        mode, flags = args[1], args[2]
        writes = (isinstance(mode, str) and any(c in mode for c in "wax+")) or \
            (isinstance(flags, int) and flags & (os.O_WRONLY | os.O_RDWR))
        if writes and fnmatch.fnmatch(os.path.basename(os.fsdecode(args[0])), pattern):
            fired.append(True)
            action()
    return hook


def file_size_limit():
    resource.setrlimit(resource.RLIMIT_FSIZE, (64, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))


def fill(mount):
    """Take every free block of the tmpfs ``mount``."""
    def action():
        fd = os.open(os.path.join(mount, "filler"), os.O_WRONLY | os.O_CREAT)
        chunk, offset = 1 << 20, 0
        while chunk >= 512:
            try:
                os.posix_fallocate(fd, offset, chunk)
                offset += chunk
            except OSError:
                chunk //= 2
        os.close(fd)
    return action


@pytest.fixture
def disk(tmp_path):
    """A folder for the outputs: a tmpfs of its own where mounting is permitted, else tmp_path."""
    if not CAN_MOUNT:
        yield tmp_path / "disk", False
        return
    mount = Path(tempfile.mkdtemp(prefix="morphlib-faults-"))
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mount)], check=True)
    try:
        yield mount, True
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=True)
        os.rmdir(mount)


def snapshot(*roots):
    return sorted(str(p) for root in roots if Path(root).exists() for p in Path(root).rglob("*")
                  if p.name != "filler")


def assert_one_line(status, err, path, phrase, expected=2):
    assert status == expected, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("morphlib: error: "), err
    assert str(path) in lines[0], err
    assert phrase in lines[0], err
    assert "Traceback" not in err


def small_db(path, n_models=6, n_around=6, n_along=5):
    V, F = bent_cylinder_database(angles=np.linspace(0, 1.2, n_models), n_around=n_around, n_along=n_along)
    np.savez(path, vertices=V, faces=F, names=np.array([f"m{i}" for i in range(len(V))]))
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A tiny database, its prepared spaces (paper variant) and a landmark file, world-readable."""
    root = Path(tempfile.mkdtemp(prefix="morphlib-faults-in-"))
    os.chmod(root, 0o755)
    db = small_db(root / "db.npz")
    from morphlib.cli import main

    assert main(["prepare", "--database", str(db), "--out", str(root / "spaces.npz"), "--quiet", "--cores", "1"]) == 0
    os.chmod(root / "spaces.npz", 0o644)
    os.chmod(db, 0o644)
    yield SimpleNamespace(root=root, db=db, spaces=root / "spaces.npz")
    shutil.rmtree(root)


# ----------------------------------------------------------------- full disk at every write point
def morph_argv(inputs, out, fmt="obj", frames=3):
    return ["morph", "--database", inputs.db, "--source", "0", "--target", "3", "--method", "linear",
            "--frames", frames, "--format", fmt, "--quiet", "--out", out]


def job(saver):
    """A workflow job (script wrapper :class:`logged`) whose work is ``saver(out)``."""
    def build(out, log):
        def target():
            from morphlib.stages.common import logged

            with logged(SimpleNamespace(log=[str(log)], output=[str(out)])):
                saver(out)
            return 0
        return target
    return build


def _db():
    return bent_cylinder_database(angles=np.linspace(0, 1.2, 4), n_around=6, n_along=5)


def _save_npz(out):
    from morphlib.io import results

    results.save_distances(out, np.eye(3), np.array(["a", "b", "c"]))


def _save_json(out):
    from morphlib.io import results

    results.save_json(out, {"dataset": "tiny", "values": list(range(200))})


def _save_table(out):
    import pandas as pd

    from morphlib.io import results

    results.save_table(out, pd.DataFrame({"a": np.arange(100), "b": np.linspace(0, 1, 100)}), sep=",")


def _save_text(out):
    from morphlib.io import results

    results.save_text(out, "# report\n" + "line\n" * 100)


def _save_morph(out):
    from morphlib.io import results

    V, F = _db()
    results.save_morph(out, V, F, np.linspace(0, 1, len(V)))


def _save_database(out):
    from morphlib.io.database import MeshDatabase

    V, F = _db()
    MeshDatabase(V, F, np.array([f"m{i}" for i in range(len(V))]), {}, None).save_npz(out)


def _save_procedural(out):
    from morphlib.procedural.generate import save_database_npz

    V, F = _db()
    save_database_npz(out, {"vertices": V, "faces": F, "names": np.array(["a", "b", "c", "d"])})


def _save_figure(out):
    from morphlib.output.figures import _new_figure, _save_figure

    fig = _new_figure(2, 2, 50)
    fig.add_subplot().plot([0, 1], [1, 0])
    _save_figure(fig, out)


def _save_mesh(out):
    from morphlib.io.meshfiles import write_mesh

    V, F = _db()
    write_mesh(out, V[0], F)


def _save_spaces(out):
    from morphlib.io import results
    from morphlib.io.database import MeshDatabase
    from morphlib.offline.prepare import prepare

    V, F = _db()
    results.save_spaces(out, prepare(MeshDatabase(V, F, np.array(["a", "b", "c", "d"]), {}, None), show_progress=False))


# (id, builder(inputs, out) -> (target, out path, file named), name pattern of the write point)
WRITE_POINTS = [
    ("morph-frames-npz", lambda i, d, log: (cli(morph_argv(i, d / "out")), d / "out" / "frames.npz"), "frames.npz"),
    ("morph-obj-frame", lambda i, d, log: (cli(morph_argv(i, d / "out")), d / "out" / "frame_001.obj"),
     "*frame_001.obj*"),
    ("morph-ply-frame", lambda i, d, log: (cli(morph_argv(i, d / "out", "ply")), d / "out" / "frame_000.ply"),
     "*frame_000.ply*"),
    ("morph-off-frame", lambda i, d, log: (cli(morph_argv(i, d / "out", "off")), d / "out" / "frame_002.off"),
     "*frame_002.off*"),
    ("morph-glb", lambda i, d, log: (cli(morph_argv(i, d / "out", "glb")), d / "out" / "morph.glb"), "*morph.glb*"),
    ("morph-summary", lambda i, d, log: (cli(morph_argv(i, d / "out")), d / "out" / "summary.json"), "summary.json"),
    ("prepare-spaces", lambda i, d, log: (cli(["prepare", "--database", i.db, "--out", d / "sp.npz", "--quiet",
                                               "--cores", "1"]), d / "sp.npz"), "*sp.npz*"),
    ("prepare-spaces-paper-2-cores", lambda i, d, log: (cli(["prepare", "--database", i.db, "--out", d / "sp.npz",
                                                             "--quiet", "--cores", "2", "--path-variant", "paper"]),
                                                        d / "sp.npz"), "*sp.npz*"),
]
for _name, _saver, _file in [("npz", _save_npz, "a.npz"), ("json", _save_json, "a.json"),
                             ("table", _save_table, "a.csv"), ("text", _save_text, "index.md"),
                             ("morph", _save_morph, "m.npz"), ("database", _save_database, "db.npz"),
                             ("procedural", _save_procedural, "gen.npz"), ("figure", _save_figure, "f.png"),
                             ("mesh", _save_mesh, "m.obj"), ("spaces", _save_spaces, "s.npz")]:
    WRITE_POINTS.append((f"job-{_name}", (lambda saver, file: lambda i, d, log: (
        job(saver)(d / "results" / file, log), d / "results" / file))(_saver, _file), f"*{_file}*"))

FULL_DISK = [("file-size-limit", "file too large"), ("full-tmpfs", "no space left on the device")]


@pytest.mark.parametrize("kind", FULL_DISK, ids=[k[0] for k in FULL_DISK])
@pytest.mark.parametrize("case", WRITE_POINTS, ids=[c[0] for c in WRITE_POINTS])
def test_full_disk_at_every_write_point(case, kind, inputs, disk, tmp_path):
    name, build, pattern = case
    mechanism, phrase = kind
    folder, mounted = disk
    if mechanism == "full-tmpfs" and not mounted:
        pytest.skip("mounting a tmpfs is not permitted here")
    folder.mkdir(exist_ok=True)
    log = tmp_path / "job.log"
    target, named = build(inputs, folder, log)
    action = file_size_limit if mechanism == "file-size-limit" else fill(folder)
    before = snapshot(folder, inputs.root)
    status, err = fork_run(target, hook=at_open(pattern, action))
    assert_one_line(status, err, named, phrase)
    assert "free some space or write elsewhere" in err or "raise the limit" in err
    assert snapshot(folder, inputs.root) == before  # no partial output, no temporary file
    if name.startswith("job-") and mechanism == "full-tmpfs":  # (the size limit refuses the log too)
        assert log.read_text().splitlines()[-1] == err.strip()  # the job's log ends with the line


# ------------------------------------------------- folders that refuse files, before any work
def _ro_mount(disk):
    folder, mounted = disk
    subprocess.run(["mount", "-o", "remount,ro", str(folder)], check=True)
    return folder


REFUSED = [
    # (id, needs, output under, phrase)
    ("proc", None, lambda disk: Path("/proc"), "proc filesystem"),
    ("sys", None, lambda disk: Path("/sys/kernel"), "sysfs filesystem"),
    ("read-only", "mount", _ro_mount, "read-only filesystem"),
    ("permission-denied", "user", lambda disk: disk[0], "permission denied"),
    ("parent-is-a-file", None, lambda disk: (disk[0] / "afile").write_text("x") and disk[0] / "afile",
     "is not a folder"),
]


@pytest.mark.parametrize("command", ["morph", "prepare"])
@pytest.mark.parametrize("case", REFUSED, ids=[c[0] for c in REFUSED])
def test_refused_output_folder(case, command, inputs, disk, monkeypatch):
    name, needs, where, phrase = case
    if needs == "mount" and not disk[1]:
        pytest.skip("mounting a tmpfs is not permitted here")
    disk[0].mkdir(exist_ok=True)
    os.chmod(disk[0], 0o755)
    user = None
    if needs == "user":
        if ROOT:
            user = 65534  # nobody: root writes anywhere
        else:
            os.chmod(disk[0], 0o555)
    parent = where(disk)
    out = parent / ("relprobe_out" if command == "morph" else "relprobe.npz")
    argv = morph_argv(inputs, out) if command == "morph" else ["prepare", "--database", inputs.db, "--out", out,
                                                               "--quiet", "--cores", "1"]
    import morphlib.io.database

    before = snapshot(disk[0])
    monkeypatch.setattr(morphlib.io.database, "load_database", lambda *a, **k: pytest.fail("computed first"))
    status, err = fork_run(cli(argv), user=user)
    if needs == "user" and not ROOT:
        os.chmod(disk[0], 0o755)
    assert_one_line(status, err, out, phrase)
    assert "cannot write here" in err and snapshot(disk[0]) == before and not out.exists()


# ----------------------------------------------------- faults in the middle of writing
def _remove(folder):
    return lambda: shutil.rmtree(folder)


def _terminate():
    os.kill(os.getpid(), signal.SIGTERM)


MIDWAY = [
    # (id, argv builder, pattern, action builder, named, phrase, status)
    ("morph-folder-removed", lambda i, d: morph_argv(i, d / "sub" / "out"), "*frame_001.obj*",
     lambda d: _remove(d / "sub"), lambda d: d / "sub" / "out" / "frame_001.obj", "does not exist", 2),
    ("prepare-folder-removed", lambda i, d: ["prepare", "--database", i.db, "--out", d / "sub" / "sp.npz", "--quiet",
                                             "--cores", "1"], "*sp.npz*", lambda d: _remove(d / "sub"),
     lambda d: d / "sub" / "sp.npz", "does not exist", 2),
    ("morph-terminated-writing-frames", lambda i, d: morph_argv(i, d / "out"), "*frame_001.obj*", lambda d: _terminate,
     lambda d: d / "out" / "frame_001.obj", "terminated while writing", 143),
    ("morph-terminated-writing-npz", lambda i, d: morph_argv(i, d / "out"), "frames.npz", lambda d: _terminate,
     lambda d: d / "out" / "frames.npz", "terminated while writing", 143),
    ("prepare-terminated-writing", lambda i, d: ["prepare", "--database", i.db, "--out", d / "sp.npz", "--quiet",
                                                 "--cores", "1"], "*sp.npz*", lambda d: _terminate,
     lambda d: d / "sp.npz", "terminated while writing", 143),
]


@pytest.mark.parametrize("case", MIDWAY, ids=[c[0] for c in MIDWAY])
def test_fault_in_the_middle_of_writing(case, inputs, tmp_path):
    name, argv, pattern, action, named, phrase, expected = case
    (tmp_path / "sub").mkdir()
    status, err = fork_run(cli(argv(inputs, tmp_path)), hook=at_open(pattern, action(tmp_path)))
    assert_one_line(status, err, named(tmp_path), phrase, expected)
    leftover = [p for p in tmp_path.rglob("*") if p.name != "sub"]
    assert leftover == [], leftover


# ------------------------------------------------------------------------------------- memory
def _big_db(path):
    return small_db(path, n_models=4, n_around=40, n_along=60)


MEMORY = [
    # (id, target builder, margin, named, step phrase)
    ("morph-frames", lambda d: cli(["morph", "--database", _big_db(d / "big.npz"), "--source", "0", "--target", "3",
                                    "--method", "linear", "--frames", "3000", "--quiet", "--out", d / "out"]),
     48 << 20, lambda d: d / "out", "out of memory while morphing (linear, 3000 frames of 2402 vertices) (it needed 165 MiB more"),
    ("job", lambda d: job(lambda out: np.ones((1 << 30,)))(d / "results" / "a.npz", d / "job.log"),
     48 << 20, lambda d: d / "results" / "a.npz", "out of memory while computing (it needed 8.00 GiB more"),
]


@pytest.mark.parametrize("case", MEMORY, ids=[c[0] for c in MEMORY])
def test_out_of_memory_names_the_step_and_the_size(case, tmp_path):
    name, target, margin, named, phrase = case
    import morphlib.evaluation.baselines  # noqa: F401 - shared libraries cannot be mapped under the limit
    import morphlib.foreign.morph  # noqa: F401
    import morphlib.offline.upsample  # noqa: F401
    import morphlib.online.morph  # noqa: F401

    target = target(tmp_path)
    before = snapshot(tmp_path)
    status, err = fork_run(target, address_space=margin, timeout=60)
    assert_one_line(status, err, named(tmp_path), phrase)
    assert "ulimit -v" in err and "free memory" in err
    assert [p for p in snapshot(tmp_path) if p not in before and not p.endswith(".log")] == []


# ---------------------------------------------------------- damaged files read back (in-process)
def flip(path, n=200, seed=0, start=0.25):
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(seed)
    lo = int(len(data) * start)
    for k in rng.choice(np.arange(lo, len(data)), n, replace=False):
        data[k] ^= 0xFF
    path.write_bytes(bytes(data))


def truncate(path, fraction=0.5):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])


def run_main(argv, capsys):
    from morphlib.cli import main

    capsys.readouterr()
    status = main([str(a) for a in argv])
    return status, capsys.readouterr().err


def spaces_copy(inputs, tmp_path):
    path = tmp_path / "sp.npz"
    shutil.copy(inputs.spaces, path)
    return path


def _rewrite_spaces(path, drop=(), **meta_changes):
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k not in drop}
    meta = json.loads(str(arrays["meta"][()]))
    meta.update(meta_changes)
    arrays["meta"] = np.array(json.dumps(meta))
    if "checksum" in arrays:
        from morphlib.io.results import spaces_checksum

        arrays["checksum"] = np.array(spaces_checksum(arrays))
    np.savez(path, **arrays)


def flip_member(path, member, n=200):
    """Flip the last ``n`` bytes of one npz member's data (zip structure and headers intact)."""
    import zipfile

    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(member)
    data = bytearray(path.read_bytes())
    local = data[info.header_offset:info.header_offset + 30]
    start = info.header_offset + 30 + int.from_bytes(local[26:28], "little") + int.from_bytes(local[28:30], "little")
    end = start + info.compress_size
    for k in range(end - n, end):
        data[k] ^= 0x01
    path.write_bytes(bytes(data))


SPACES_DAMAGE = [
    # (id, damage, phrase)
    ("flip-200-bytes", lambda p: flip(p, 200), "damaged prepared spaces"),
    ("flip-200-bytes-seed-1", lambda p: flip(p, 200, seed=1, start=0.5), "damaged prepared spaces"),
    # memory-mapped members bypass the zip's CRC-32: the content checksum finds these
    ("flip-one-bit-of-the-gram-matrix", lambda p: flip_member(p, "gram.npy", 1), "damaged prepared spaces"),
    ("flip-model-data-only", lambda p: flip_member(p, "vertices.npy"), "damaged prepared spaces"),
    ("flip-meta-only", lambda p: flip_member(p, "meta.npy", 3), "damaged prepared spaces"),
    ("truncate-half", lambda p: truncate(p, 0.5), "damaged prepared spaces"),
    ("truncate-last-byte", lambda p: truncate(p, (p.stat().st_size - 1) / p.stat().st_size),
     "damaged prepared spaces"),
    ("truncate-to-nothing", lambda p: truncate(p, 0.0), "damaged prepared spaces"),
    ("future-version", lambda p: _rewrite_spaces(p, version=9), "format version 9, newer than this morphlib"),
    ("old-version", lambda p: _rewrite_spaces(p, drop=("checksum",), version=1), "format version 1, no longer read"),
    ("checksum-removed", lambda p: _rewrite_spaces(p, drop=("checksum",)), "version 3 without its checksum"),
]


@pytest.mark.parametrize("mmap", [True, False], ids=["morph-mmap", "load"])
@pytest.mark.parametrize("case", SPACES_DAMAGE, ids=[c[0] for c in SPACES_DAMAGE])
def test_damaged_prepared_spaces(case, mmap, inputs, tmp_path, capsys):
    name, damage, phrase = case
    path = spaces_copy(inputs, tmp_path)
    damage(path)
    if mmap:
        status, err = run_main(["morph", "--spaces", path, "--source", "0", "--target", "3", "--quiet",
                                "--out", tmp_path / "out"], capsys)
        assert_one_line(status, err, path, phrase)
        assert "run morphlib prepare again" in err and not (tmp_path / "out").exists()
        if "-only" in name or "gram" in name:
            assert "content checksum differs" in err
    else:
        from morphlib.errors import MorphlibError
        from morphlib.io.results import load_spaces

        with pytest.raises(MorphlibError) as info:
            load_spaces(path)
        assert str(info.value).startswith(f"{path}: ") and phrase in str(info.value)


def test_legacy_version_2_spaces_without_checksum_still_load(inputs, tmp_path, capsys):
    from morphlib.io.results import SPACES_LEGACY_VERSIONS, load_spaces

    path = spaces_copy(inputs, tmp_path)
    _rewrite_spaces(path, drop=("checksum",), version=2)  # what the code before issue 28 wrote
    assert SPACES_LEGACY_VERSIONS == (2,)
    prepared = load_spaces(path, mmap=True)
    assert prepared.meta["version"] == 2
    status, err = run_main(["morph", "--spaces", path, "--source", "0", "--target", "3", "--quiet", "--frames", "3",
                            "--out", tmp_path / "out"], capsys)
    assert status == 0, err
    fresh = load_spaces(inputs.spaces, mmap=True)
    np.testing.assert_array_equal(np.asarray(prepared.space_db.vertices), np.asarray(fresh.space_db.vertices))


def test_spaces_from_another_database_are_refused(inputs, tmp_path, capsys):
    other = tmp_path / "other.npz"
    V, F = bent_cylinder_database(angles=np.linspace(0, 1.3, 6), n_around=6, n_along=5)
    np.savez(other, vertices=V, faces=F, names=np.array([f"m{i}" for i in range(len(V))]))
    status, err = run_main(["morph", "--spaces", inputs.spaces, "--database", other, "--source", "0", "--target", "3",
                            "--quiet", "--out", tmp_path / "out"], capsys)
    assert_one_line(status, err, inputs.spaces, "prepared from another database")
    assert not (tmp_path / "out").exists()


def _artifact(kind, path):
    from morphlib.io import results

    V, F = _db()
    if kind == "morph":
        results.save_morph(path, V, F, np.linspace(0, 1, 4), V[:2], np.array([0.0, 1.0]))
        return lambda: results.load_morph(path)
    if kind == "path":
        results.save_path(path, V, np.arange(3.0), V[:2], 0, 3)
        return lambda: results.load_path(path)
    if kind == "distances":
        results.save_distances(path, np.eye(4), np.array(list("abcd")))
        return lambda: results.load_distances(path)
    if kind == "upsampled":
        results.save_npz(path, vertices=V, faces=F, provenance=np.zeros((4, 2), np.int64), kept=np.arange(4),
                         upsample_labels=np.full(4, -1))
        return lambda: results.load_upsampled(path)
    if kind == "remeshed":
        results.save_remeshed(path, V[:2], F, V[0], V[1], F, np.zeros((4, 2), np.int64))
        return lambda: results.load_remeshed(path)
    if kind == "transferred":
        results.save_npz(path, database_references=V, transferred=V, faces=F)
        return lambda: results.load_transferred(path)
    if kind == "experiments":
        results.save_json(path, {"experiments": {}, "names": list("abcd"), "pad": list(range(100))})
        return lambda: results.load_experiments(path)
    raise AssertionError(kind)


#: artifact -> the member its loader reads (bytes flipped there)
ARTIFACTS = {"morph": "frames.npy", "path": "references.npy", "distances": "dbar.npy", "upsampled": "vertices.npy",
             "remeshed": "remeshed.npy", "transferred": "database_references.npy", "experiments": None}
DAMAGE = [("flip", lambda p, member: flip_member(p, member, 20) if member else flip(p, 20, start=0.3)),
          ("truncate", lambda p, member: truncate(p, 0.6))]


@pytest.mark.parametrize("damage", DAMAGE, ids=[d[0] for d in DAMAGE])
@pytest.mark.parametrize("kind", ARTIFACTS)
def test_damaged_workflow_artifact_ends_the_job_in_one_line(kind, damage, tmp_path, capfd):
    from morphlib.stages.common import logged

    suffix = ".json" if kind == "experiments" else ".npz"
    path = tmp_path / f"{kind}{suffix}"
    load = _artifact(kind, path)
    load()  # intact: reads
    damage[1](path, ARTIFACTS[kind])
    log = tmp_path / "job.log"
    capfd.readouterr()
    with pytest.raises(SystemExit) as info:
        with logged(SimpleNamespace(log=[str(log)], output=[str(tmp_path / "next.npz")])):
            load()
    assert info.value.code == 2
    lines = capfd.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"morphlib: error: {path}: damaged or truncated"), lines
    assert "delete it and run again" in lines[0]
    assert log.read_text().splitlines()[-1] == lines[0]
    assert not (tmp_path / "next.npz").exists()


LANDMARK_DAMAGE = [
    ("json-flip", ".json", lambda p: flip(p, 3, start=0.4)),
    ("json-truncate", ".json", lambda p: truncate(p, 0.5)),
    ("csv-flip", ".csv", lambda p: flip(p, 3, start=0.4)),
    ("csv-truncate-mid-row", ".csv", lambda p: p.write_text(p.read_text()[:-3])),
]


@pytest.mark.parametrize("case", LANDMARK_DAMAGE, ids=[c[0] for c in LANDMARK_DAMAGE])
def test_damaged_landmark_file(case, inputs, tmp_path, capsys):
    from morphlib.io.meshfiles import write_mesh

    name, suffix, damage = case
    V, F = bent_cylinder_database(angles=np.linspace(0, 1.2, 6), n_around=6, n_along=5)
    write_mesh(tmp_path / "in.obj", V[1] + 0.01, F)
    pairs = [[k, k] for k in range(0, V.shape[1], 3)]
    lm = tmp_path / f"lm{suffix}"
    if suffix == ".json":
        lm.write_text(json.dumps({"pairs": pairs}))
    else:
        lm.write_text("template,input\n" + "".join(f"{a},{b}\n" for a, b in pairs))
    damage(lm)
    status, err = run_main(["morph", "--database", inputs.db, "--source", tmp_path / "in.obj", "--target", "3",
                            "--landmarks", lm, "--method", "linear", "--frames", "3", "--quiet",
                            "--out", tmp_path / "out"], capsys)
    assert_one_line(status, err, lm.name, "")
    assert not (tmp_path / "out").exists()


DATABASE_DAMAGE = [("flip", lambda p: flip(p, 20, start=0.3)), ("truncate", lambda p: truncate(p, 0.7))]


@pytest.mark.parametrize("case", DATABASE_DAMAGE, ids=[c[0] for c in DATABASE_DAMAGE])
def test_damaged_database_npz(case, inputs, tmp_path, capsys):
    path = tmp_path / "db.npz"
    shutil.copy(inputs.db, path)
    case[1](path)
    status, err = run_main(morph_argv(SimpleNamespace(db=path), tmp_path / "out"), capsys)
    assert_one_line(status, err, path, "")
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------ the issue's own
def test_a_3_mb_disk(inputs, disk, tmp_path):
    folder, mounted = disk
    if not mounted:
        pytest.skip("mounting a tmpfs is not permitted here")
    subprocess.run(["mount", "-o", "remount,size=3m", str(folder)], check=True)
    out = folder / "out"
    status, err = fork_run(cli(morph_argv(inputs, out, frames=1500)))
    assert_one_line(status, err, out, "no space left on the device")
    assert snapshot(folder) == []


def test_fault_table_size():
    cases = (len(WRITE_POINTS) * len(FULL_DISK) + 2 * len(REFUSED) + len(MIDWAY) + len(MEMORY)
             + 2 * len(SPACES_DAMAGE) + 2 + len(ARTIFACTS) * len(DAMAGE) + len(LANDMARK_DAMAGE)
             + len(DATABASE_DAMAGE) + 1)
    assert cases >= 95, cases


# ------------------------------------------------------------------------ killed parents
def test_upsampling_workers_end_when_their_parent_is_killed(tmp_path):
    """SIGKILL to ``morphlib prepare`` while its upsampling pool works: no worker is alive 5 s later."""
    import time

    db = small_db(tmp_path / "db.npz", n_models=12, n_around=24, n_along=30)
    proc = subprocess.Popen([sys.executable, "-m", "morphlib", "prepare", "--database", str(db), "--out",
                             str(tmp_path / "sp.npz"), "--path-variant", "paper", "--cores", "2", "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def children():
        out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(proc.pid)], capture_output=True, text=True).stdout
        return [int(p) for p in out.split()]

    deadline, workers = time.monotonic() + 60, []
    while time.monotonic() < deadline and len(workers) < 2 and proc.poll() is None:
        time.sleep(0.05)
        workers = children()
    assert len(workers) >= 2, "the upsampling pool never started"
    proc.kill()
    proc.wait()
    time.sleep(5)
    alive = [pid for pid in workers if Path(f"/proc/{pid}").exists()
             and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"]
    assert alive == [], f"workers {alive} outlived their killed parent"
    assert not (tmp_path / "sp.npz").exists()

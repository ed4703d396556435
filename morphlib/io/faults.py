"""Faults of the machine rather than of the input: failed file operations, memory, killed runs.

One home for turning them into the one-line contract (``<path>: <what happened>; <what to do>``,
:class:`~morphlib.errors.StorageError`, :class:`~morphlib.errors.OutOfMemoryError`) and for the
worker processes that must not outlive their parent (:func:`die_with_parent`).
"""

import contextlib
import errno
import os
import re
import tempfile
from pathlib import Path

from morphlib.errors import OutOfMemoryError, StorageError

#: kernel filesystems that hold no ordinary files (writing there fails with odd errors)
SPECIAL_FILESYSTEMS = frozenset({
    "proc", "sysfs", "devpts", "cgroup", "cgroup2", "debugfs", "securityfs", "tracefs", "configfs", "pstore",
    "bpf", "efivarfs", "mqueue", "hugetlbfs", "fusectl", "binfmt_misc", "autofs", "nsfs", "rpc_pipefs"})


def filesystem_type(path):
    """The type of the filesystem ``path`` (or its nearest existing folder) lies on, e.g.
    ``"ext4"``, ``"tmpfs"``, ``"proc"``; None where unknown (not Linux)."""
    probe = Path(os.path.abspath(path))
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    real = os.path.realpath(probe)
    best, kind = "", None
    try:
        with open("/proc/self/mountinfo", encoding="utf-8", errors="replace") as handle:
            for line in handle:
                fields = line.split()
                if "-" not in fields:
                    continue
                point = fields[4].encode().decode("unicode_escape")
                fstype = fields[fields.index("-") + 1]
                inside = real == point or real.startswith(point.rstrip("/") + "/")
                if inside and len(point) >= len(best):
                    best, kind = point, fstype
    except OSError:
        return None
    return kind


def _size(n):
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 2**10:.0f} KiB"


def os_error_message(path, exc, writing=True):
    """``"<path>: <what happened>; <what to do>"`` for the OSError ``exc`` met on ``path``."""
    code = getattr(exc, "errno", None)
    fstype = filesystem_type(path)
    if fstype in SPECIAL_FILESYSTEMS:
        return f"{path}: is on a {fstype} filesystem, which holds no ordinary files; choose a folder on a disk"
    if code in (errno.ENOSPC, errno.EDQUOT):
        what = "no space left on the device" if code == errno.ENOSPC else "disk quota exceeded"
        try:
            probe = Path(os.path.abspath(path))
            while not probe.exists() and probe != probe.parent:
                probe = probe.parent
            stat = os.statvfs(probe)
            what += f" ({_size(stat.f_bavail * stat.f_frsize)} free of {_size(stat.f_blocks * stat.f_frsize)})"
        except OSError:
            pass
        return f"{path}: {what}; nothing was written: free some space or write elsewhere, then run again"
    if code == errno.EFBIG:
        return (f"{path}: file too large for the file-size limit (ulimit -f) or the filesystem; nothing was "
                "written: raise the limit or write elsewhere")
    if code in (errno.EACCES, errno.EPERM):
        return (f"{path}: permission denied; " + ("choose a folder you can write to" if writing
                                                   else "check the file's permissions"))
    if code == errno.EROFS:
        return f"{path}: read-only filesystem; choose a writable folder"
    if code == errno.ENOENT:
        return (f"{path}: a folder on its way does not exist (removed while writing?); nothing was written: "
                "check the path and run again") if writing else f"{path}: no such file"
    if code == errno.ENOTDIR:
        return f"{path}: a part of the path is not a folder; choose another path"
    if code == errno.EISDIR:
        return f"{path}: is a folder; give a file name"
    if code == errno.EIO:
        return f"{path}: input/output error (a failing disk or a lost network mount?); check the device and run again"
    if code in (errno.EMFILE, errno.ENFILE):
        return f"{path}: too many open files; raise the limit (ulimit -n) and run again"
    if code == errno.ENAMETOOLONG:
        return f"{path}: file name too long; choose a shorter path"
    reason = exc.strerror or str(exc) or type(exc).__name__
    return f"{path}: {'cannot write' if writing else 'cannot read'} ({reason}); check the folder and run again"


@contextlib.contextmanager
def writing(path):
    """Any OSError inside becomes a :class:`StorageError` naming ``path``; an interruption
    (SIGTERM, Ctrl-C) carries ``path`` as its ``morphlib_path`` (the command names it)."""
    try:
        yield
    except OSError as exc:
        raise StorageError(os_error_message(path, exc)) from None
    except BaseException as exc:
        if not isinstance(exc, Exception) and getattr(exc, "morphlib_path", None) is None:
            try:
                exc.morphlib_path = path
            except AttributeError:  # pragma: no cover
                pass
        raise


def check_writable(out):
    """Refuse, before any work, an output ``out`` (file or folder, new or not) whose nearest
    existing folder cannot take a new file: a real probe file is created and removed, so a
    read-only, special or permission-denied folder is found whoever runs the tool."""
    out = Path(out)
    probe = Path(os.path.abspath(out)).parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise StorageError(f"{out}: cannot write here ({probe} is not a folder); choose another path")
    fstype = filesystem_type(probe)
    if fstype in SPECIAL_FILESYSTEMS:
        raise StorageError(f"{out}: cannot write here ({probe} is on a {fstype} filesystem, which holds no "
                           "ordinary files); choose a folder on a disk")
    try:
        fd, name = tempfile.mkstemp(prefix=".morphlib-probe.", dir=probe)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        detail = os_error_message(probe, exc).split(": ", 1)[1]
        raise StorageError(f"{out}: cannot write here ({probe}: {detail})") from None


# ----------------------------------------------------------------------------------- memory
_STEPS = []


@contextlib.contextmanager
def step(name):
    """Name the step a MemoryError happens in (the innermost one counts): see :func:`memory_message`."""
    _STEPS.append(name)
    try:
        yield
    except MemoryError as exc:
        if not hasattr(exc, "morphlib_step"):
            try:
                exc.morphlib_step = name
            except AttributeError:  # pragma: no cover - a MemoryError without a __dict__
                pass
        raise
    finally:
        _STEPS.pop()


def memory_message(path, exc):
    """``"<path>: out of memory while <step> (an array of 1.2 GiB ...); <what to do>"``."""
    name = getattr(exc, "morphlib_step", None) or (_STEPS[-1] if _STEPS else "computing")
    text = str(exc)
    match = re.search(r"allocate ([0-9.]+ [KMGTP]?i?B)", text)
    needed = f"it needed {match.group(1).replace('. ', ' ')} more" if match else "an allocation failed"
    limit = ""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            limit = f", the process is limited to {_size(soft)} (ulimit -v)"
    except (ImportError, OSError, ValueError):
        pass
    return (f"{path}: out of memory while {name} ({needed}{limit}); free memory, use a smaller input "
            "(fewer --frames or --cores) or a larger machine")


def out_of_memory(path, exc):
    """The :class:`OutOfMemoryError` of :func:`memory_message`."""
    return OutOfMemoryError(memory_message(path, exc))


# ---------------------------------------------------------------------------- killed parents
PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid, interval=1.0):
    """Make this (worker) process end when process ``parent_pid`` ends, whatever signal ended it.

    On Linux the kernel sends SIGKILL on the parent's death (``prctl(PR_SET_PDEATHSIG)``); a
    daemon thread polling the parent's id covers the rest (other systems, a parent that died
    before the call). SIGTERM gets its default action back (a forked worker inherits the
    command's handler, which would only raise inside the worker)."""
    import signal
    import threading

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
    if os.getppid() != parent_pid:
        os._exit(1)

    def watch():
        import time

        while True:
            time.sleep(interval)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="morphlib-parent-watch", daemon=True).start()

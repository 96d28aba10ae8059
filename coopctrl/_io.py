"""Atomic results (private): each file written to a temporary file beside the target, then
renamed; a whole result set written into a staging folder, then renamed into place. And a
private folder that does not outlive its process (:func:`private_folder`)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from .errors import ConfigurationError, SimulationDivergedError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def _remove_stale(parent: Path, prefix: str) -> None:
    """Remove what a killed writer left in ``parent``: entries named ``prefix<pid>-...`` (a
    staging folder, an old result set, a temporary file) whose process ``pid`` is gone."""
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for entry in entries:
        name = entry.name
        if not name.startswith(prefix):
            continue
        pid = name[len(prefix) :].split("-", 1)[0]
        if not pid.isdigit() or _alive(int(pid)):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)


def _atomic(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    prefix = f".{path.name}.tmp-"
    _remove_stale(path.parent, prefix)
    fd, tmp = tempfile.mkstemp(prefix=f"{prefix}{os.getpid()}-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_stream(path: Path, write) -> Path:
    """Write ``path`` atomically by ``write(handle)`` into a binary file open for writing."""
    return _atomic(path, write)


def write_bytes(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return _atomic(path, lambda handle: handle.write(data))


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: Path, obj) -> Path:
    """Write ``obj`` as indented, valid JSON (no NaN or inf: see :func:`check_finite`) to
    ``path`` atomically."""
    return write_text(path, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")


def check_finite(obj, what: str = "metrics") -> None:
    """Raise :class:`~coopctrl.errors.SimulationDivergedError` naming the first number of
    ``obj`` (nested dicts and lists; ``None`` allowed) that is NaN or infinite: a run whose
    results are not finite has failed, and its results are not written."""

    def walk(x, path):
        if isinstance(x, dict):
            for k, v in x.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(x, (list, tuple)):
            for i, v in enumerate(x):
                walk(v, f"{path}[{i}]")
        elif isinstance(x, float) and not math.isfinite(x):
            raise SimulationDivergedError(f"the run diverged: {what} {path} = {x}")

    walk(obj, "")


def check_output_folder(path) -> Path:
    """``path`` as a results folder, checked before anything runs: every name on the way
    short enough for the file system (the folder's own with room for its staging folder's,
    :func:`write_result_set`), not empty, not an existing file, not under a file, and writable
    (a file is created and removed in its nearest existing ancestor).

    Raises:
        ConfigurationError: naming ``--out`` and what is wrong.
    """
    if path is None or not str(path).strip():
        raise ConfigurationError("--out: must name a folder, got an empty path")
    out = Path(path)
    parts = out.absolute().parts
    name_max = os.pathconf(parts[0], "PC_NAME_MAX")
    for i, part in enumerate(parts[1:], start=2):
        last = i == len(parts)
        room = name_max - (_STAGING_OVERHEAD if last else 0)
        if len(os.fsencode(part)) > room:
            staging = " with its staging folder's suffix ('.staging-<pid>-<8 characters>')"
            raise ConfigurationError(
                f"--out: the folder name {part[:40]!r}... is {len(os.fsencode(part))} bytes; at"
                f" most {room} fit the file system{staging if last else ''}"
            )
    if out.exists() and not out.is_dir():
        raise ConfigurationError(f"--out: {out} exists and is not a folder")
    existing = out
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigurationError(f"--out: {out} is under {existing}, which is a file")
    try:
        fd, probe = tempfile.mkstemp(prefix=".coopctrl-probe-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigurationError(f"--out: cannot write into {existing}: {exc.strerror}") from None
    return out


#: What the staging folder's name adds to the result set's (``.<name>.staging-<pid>-`` and
#: mkdtemp's 8 random characters, for a pid of up to 7 digits); its ``.old-`` twin is shorter.
_STAGING_OVERHEAD = len(".") + len(".staging-") + 7 + len("-") + 8


def write_result_set(out_dir, write) -> Path:
    """Write a whole result set: ``write(folder)`` fills a staging folder beside ``out_dir``,
    which then replaces ``out_dir``. A failure on the way (a full disk, a crash in a figure)
    leaves the previous ``out_dir`` as it was and no staging folder behind; what a killed
    writer left (its staging folder, the set it was replacing) is removed by the next."""
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale(out.parent, f".{out.name}.staging-")
    if out.exists():
        _remove_stale(out.parent, f".{out.name}.old-")
    pid = os.getpid()
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-{pid}-", dir=out.parent))
    try:
        write(staging)
        os.chmod(staging, 0o777 & ~_umask())
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-{pid}-", dir=out.parent))
            os.rmdir(old)
            os.replace(out, old)
            try:
                os.replace(staging, out)
            except BaseException:
                os.replace(old, out)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out


def write_figure(path: Path, figure, dpi: int = 130) -> Path:
    """Save a matplotlib figure as PNG to ``path`` atomically."""
    return _atomic(path, lambda handle: figure.savefig(handle, format="png", dpi=dpi))


# The reaper of a private folder: a grandchild of its owner (re-parented at once, so no one's
# child), blocked on a pipe whose only write end the owner holds. The kernel closes it however
# the owner ends (kill -9 included): the read returns empty and the folder goes.
_REAPER = """
import os, shutil, sys
if os.fork():
    os._exit(0)
os.setsid()
fd, folder = int(sys.argv[1]), sys.argv[2]
while os.read(fd, 64):
    pass
shutil.rmtree(folder, ignore_errors=True)
"""


@contextlib.contextmanager
def private_folder(prefix: str):
    """A new folder only this user can read (``mkdtemp``: mode 0700), removed when the block
    ends and, if this process dies without ending it (``kill -9``), by a reaper process that
    outlives it (its processes' secrets, such as a team's keys, are not left behind).

    Yields:
        The folder's path.
    """
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    read_end, write_end = os.pipe()
    try:
        try:
            reaper = subprocess.Popen(
                [sys.executable, "-S", "-c", _REAPER, str(read_end), str(folder)],
                pass_fds=(read_end,), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )  # fmt: skip
            reaper.wait()  # the intermediate child, gone once the reaper runs on its own
        finally:
            os.close(read_end)  # once: a second close could close a file opened since
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)
        os.close(write_end)  # the reaper ends

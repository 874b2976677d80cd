"""Writing output files so that a reader never sees half of one.

Every file is first written under a unique temporary name in the folder it belongs to
(``tempfile``, so two processes never share one), flushed and ``fsync``'ed, then moved over the
target with ``os.replace`` (atomic on POSIX and Windows) and the folder entry ``fsync``'ed: a
process killed at any moment leaves the old file or the new one, never a mix, and at worst a
hidden temporary (``.NAME.XXXXXXXX.tmp``) that :func:`clean_temporaries` removes.

Failures (the target's folder is a file, is not writable, the disk is full) raise
:class:`~slamkit.errors.OutputError` with one line naming the path and the reason.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from slamkit.errors import OutputError

__all__ = [
    "TEMP_PREFIX",
    "atomic_path",
    "atomic_write",
    "clean_temporaries",
    "fsync_dir",
    "os_reason",
    "output_dir",
]

#: Temporary files start with this (and a dot: hidden); :func:`clean_temporaries` knows them.
TEMP_PREFIX = ".slamkit-"


def _umask() -> int:
    try:  # Linux says it without changing it
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: The mode a new file gets (``tempfile`` makes its files private: 0600).
_FILE_MODE = 0o666 & ~_umask()


def os_reason(exc: OSError) -> str:
    """An ``OSError`` as a short phrase: ``no space left on the device``, ``permission denied``."""
    known = {
        errno.ENOSPC: "no space left on the device",
        errno.EDQUOT: "the disk quota is exceeded",
        errno.EACCES: "permission denied",
        errno.EPERM: "operation not permitted",
        errno.EROFS: "the file system is read-only",
        errno.ENOTDIR: "a part of the path is a file, not a folder",
        errno.EISDIR: "it is a folder",
        errno.EEXIST: "it exists",
    }
    return known.get(exc.errno or -1, exc.strerror or str(exc))


def fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def output_dir(path: str | Path, what: str = "output folder") -> Path:
    """Create the folder ``path`` (and its parents) and check that a file can be made in it.

    Call it before long work, so that a bad ``--out`` is refused at the door.

    Raises
    ------
    OutputError
        When ``path`` or a parent is a file, or the folder cannot be created or written.
    """
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{what} {folder}: is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=".probe", dir=folder)
        os.close(fd)
        with contextlib.suppress(FileNotFoundError):  # a sweep cleaning the folder took it
            os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{what} {folder}: cannot write there ({os_reason(exc)})") from None
    return folder


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix, so writers that pick the format from it
    work) to write to; on a clean exit it replaces ``path``, on an error it is removed.

    Raises
    ------
    OutputError
        When the folder cannot take the file (the writer's own ``OSError`` included).
    """
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(
            prefix=f"{TEMP_PREFIX}{target.stem}.", suffix=target.suffix, dir=target.parent
        )
        os.close(fd)
        try:
            mode = target.stat().st_mode & 0o7777
        except OSError:
            mode = _FILE_MODE
        os.chmod(name, mode)
    except OSError as exc:
        raise OutputError(f"cannot write {target} ({os_reason(exc)})") from None
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise OutputError(f"cannot write {target} ({os_reason(exc)})") from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_dir(target.parent)


def atomic_write(path: str | Path, data: str | bytes | Callable[[Path], object]) -> Path:
    """Write ``data`` (text, bytes, or a function writing a given path) to ``path`` atomically
    (see the module doc); returns ``path``."""
    target = Path(path)
    with atomic_path(target) as tmp:
        if callable(data):
            data(tmp)
        elif isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            tmp.write_bytes(data)
    return target


def clean_temporaries(folder: str | Path) -> list[Path]:
    """Remove the temporaries a killed writer left in ``folder`` and below; returns them.

    Only for a folder no other process is writing (a sweep holding its lock)."""
    removed = []
    for p in Path(folder).rglob(f"{TEMP_PREFIX}*"):
        if p.is_file():
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    return removed

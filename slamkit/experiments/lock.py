"""One writer per sweep folder: a lock file that says who holds it.

:class:`FolderLock` takes an exclusive, non-blocking OS lock (``flock``; ``msvcrt.locking`` on
Windows) on ``FOLDER/.lock`` and writes into it who holds it: the process id, the host, the start
time and the command. A second sweep on the folder fails at once with :class:`LockHeldError`,
one line naming that holder. The OS drops the lock of a process that dies, however it dies
(SIGKILL included), so a lock left behind is never mistaken for a live one: the next sweep takes
it over and says whose it was. On release the file is removed.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import shlex
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

from slamkit.errors import OutputError, SlamkitError
from slamkit.files import os_reason

__all__ = ["LOCK_NAME", "FolderLock", "LockHeldError", "holder_line"]

LOCK_NAME = ".lock"

#: How long to wait for a holder that has just taken the lock to write who it is.
_RECORD_WAIT_S = 2.0


class LockHeldError(SlamkitError):
    """Another live process holds the folder's lock; ``holder`` is its record (may be empty)."""

    def __init__(self, message: str, holder: dict[str, Any]) -> None:
        super().__init__(message)
        self.holder = holder


def _try_lock(fd: int) -> bool:
    try:
        import fcntl
    except ImportError:  # Windows: lock one byte far past the record
        import msvcrt

        os.lseek(fd, 1 << 20, os.SEEK_SET)
        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)  # type: ignore[attr-defined]
        except OSError:
            return False
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError as exc:  # a file system without locks
        os.close(fd)
        raise OutputError(f"cannot lock {LOCK_NAME} there ({os_reason(exc)})") from None
    return True


def _read_record(fd: int) -> dict[str, Any]:
    os.lseek(fd, 0, os.SEEK_SET)
    data = os.read(fd, 65536)
    try:
        record = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return record if isinstance(record, dict) else {}


def holder_line(record: dict[str, Any]) -> str:
    """``pid 123 on host, since 2026-01-01T10:00:00: `slamkit compare ...```."""
    if not record:
        return "a process that has not said who it is"
    return (
        f"pid {record.get('pid')} on {record.get('host')}, since {record.get('started')}: "
        f"`{record.get('command')}`"
    )


def _alive(pid: Any) -> bool:
    try:
        os.kill(int(pid), 0)
    except (OSError, ValueError, TypeError):
        return False
    return True


class FolderLock:
    """The lock of ``folder`` (see the module doc); a context manager.

    ``command`` is what the record shows (default: this process's command line); ``say``
    receives the one line about a stale lock taken over.
    """

    def __init__(
        self,
        folder: str | Path,
        command: str | None = None,
        say: Callable[[str], None] | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.command = command if command is not None else shlex.join(sys.argv)
        self.say = say
        self._fd: int | None = None
        #: the record of a dead holder this lock was taken over from
        self.taken_over: dict[str, Any] | None = None

    def record(self) -> dict[str, Any]:
        return {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": _dt.datetime.now().isoformat(timespec="seconds"),
            "command": self.command,
        }

    def acquire(self) -> FolderLock:
        """Take the lock.

        Raises
        ------
        LockHeldError
            When a live process holds it (the message names it).
        OutputError
            When the lock file cannot be made (the folder is a file, not writable, full).
        """
        if self._fd is not None:
            return self
        while True:
            try:
                self.folder.mkdir(parents=True, exist_ok=True)
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputError(f"{self.folder}: cannot lock it ({os_reason(exc)})") from None
            if not _try_lock(fd):
                record = _read_record(fd)
                deadline = time.monotonic() + _RECORD_WAIT_S
                while not record and time.monotonic() < deadline:  # it has just taken it
                    time.sleep(0.05)
                    record = _read_record(fd)
                os.close(fd)
                raise LockHeldError(
                    f"{self.folder} is in use by {holder_line(record)}; wait for it to finish "
                    "or use another --out",
                    record,
                )
            # the file may have been removed by its last holder between our open and our lock
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        previous = _read_record(fd)
        try:
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, (json.dumps(self.record()) + "\n").encode("utf-8"))
            os.fsync(fd)
        except OSError as exc:
            os.close(fd)
            raise OutputError(f"{self.folder}: cannot lock it ({os_reason(exc)})") from None
        self._fd = fd
        if previous:
            self.taken_over = previous
            state = "no longer running" if not _alive(previous.get("pid")) else "not holding it"
            if self.say is not None:
                self.say(
                    f"{self.folder}: taking over the stale lock of {holder_line(previous)} "
                    f"(that process is {state})"
                )
        return self

    def release(self) -> None:
        """Remove the lock file and drop the lock (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        os.close(self._fd)
        self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()

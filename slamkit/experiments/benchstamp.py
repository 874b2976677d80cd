"""What a benchmark result records about its run: the command, the date and the code revision.

Every file a benchmark writes under ``benchmarks/results/`` starts with one header line made by
:meth:`Stamp.header`::

    > command: `python benchmarks/accuracy.py run carpark` · date: 2026-12-24T10:00:00 · revision: c68696d

so a result says how to make it again and at which code. The revision is
``git rev-parse --short HEAD`` of the checkout slamkit is imported from, with ``+dirty`` when
tracked files under ``slamkit/`` or ``benchmarks/`` (results aside) differ from it; ``$SLAMKIT_REVISION``
overrides it (a run from a ``git archive`` export, which has no ``.git``), and outside a git
checkout it is ``unknown``.
"""

from __future__ import annotations

import datetime as _dt
import os
import shlex
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["REVISION_ENV", "Stamp", "repository_root", "revision", "stamp"]

#: The environment variable that names the revision where git cannot tell it.
REVISION_ENV = "SLAMKIT_REVISION"


def repository_root() -> Path:
    """The folder above the imported ``slamkit`` package (the repository in a checkout)."""
    return Path(__file__).resolve().parents[2]


def _git(root: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True)


def revision(root: Path | None = None) -> str:
    """The code revision of ``root`` (default: :func:`repository_root`), as the module doc says."""
    given = os.environ.get(REVISION_ENV)
    if given:
        return given
    root = repository_root() if root is None else root
    try:
        head = _git(root, "rev-parse", "--short", "HEAD")
    except OSError:  # no git on this machine
        return "unknown"
    if head.returncode != 0:
        return "unknown"
    code = ("slamkit", "benchmarks", ":(exclude)benchmarks/results")
    dirty = _git(root, "diff", "--quiet", "HEAD", "--", *code).returncode != 0
    return head.stdout.strip() + ("+dirty" if dirty else "")


@dataclass(frozen=True)
class Stamp:
    """A result's command, the time it started and the code revision it ran at."""

    command: str
    date: str
    revision: str

    def header(self) -> str:
        """The result file's first line (see the module doc)."""
        return f"> command: `{self.command}` · date: {self.date} · revision: {self.revision}"

    def as_dict(self) -> dict[str, str]:
        return {"command": self.command, "date": self.date, "revision": self.revision}


def stamp(command: str | Sequence[str], root: Path | None = None) -> Stamp:
    """The stamp of a run started now by ``command`` (a string, or an argument list that is
    quoted for a shell)."""
    if not isinstance(command, str):
        command = shlex.join(command)
    now = _dt.datetime.now().isoformat(timespec="seconds")
    return Stamp(command, now, revision(root))

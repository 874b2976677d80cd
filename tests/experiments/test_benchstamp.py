"""``slamkit.experiments.benchstamp``: a result's command, date and revision."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from slamkit.experiments.benchstamp import REVISION_ENV, Stamp, revision, stamp

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def _repo(tmp_path: Path) -> Path:
    """A one-commit repository with a tracked ``slamkit/x.py``."""
    root = tmp_path / "repo"
    (root / "slamkit").mkdir(parents=True)
    (root / "slamkit" / "x.py").write_text("a = 1\n")
    (root / "benchmarks" / "results").mkdir(parents=True)
    (root / "benchmarks" / "results" / "r.md").write_text("old\n")
    for args in (
        ["init", "-q"],
        ["add", "."],
        ["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "one"],
    ):
        subprocess.run(["git", "-C", str(root), *args], check=True)
    return root


@needs_git
def test_revision_is_the_short_head_and_says_when_tracked_code_differs_from_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(REVISION_ENV, raising=False)
    root = _repo(tmp_path)
    head = subprocess.run(
        ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert revision(root) == head
    (root / "notes.txt").write_text("untracked files do not count\n")
    (root / "benchmarks" / "results" / "r.md").write_text("a result is not code\n")
    assert revision(root) == head
    (root / "slamkit" / "x.py").write_text("a = 2\n")
    assert revision(root) == head + "+dirty"


def test_revision_outside_a_checkout_is_unknown_and_the_variable_overrides_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(REVISION_ENV, raising=False)
    assert revision(tmp_path) == "unknown"
    monkeypatch.setenv(REVISION_ENV, "abc1234")
    assert revision(tmp_path) == "abc1234"


def test_the_header_line_names_the_command_date_and_revision(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv(REVISION_ENV, "abc1234")
    s = stamp(["python", "benchmarks/accuracy.py", "run", "a b"])
    assert s.command == "python benchmarks/accuracy.py run 'a b'"
    assert s.revision == "abc1234"
    line = Stamp("slamkit compare --dataset plaza1", "2026-01-02T03:04:05", "abc1234").header()
    assert line == (
        "> command: `slamkit compare --dataset plaza1` · date: 2026-01-02T03:04:05 "
        "· revision: abc1234"
    )
    assert "\n" not in line

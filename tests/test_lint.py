"""The code as its configuration says it reads: ``ruff check`` and ``ruff format --check`` over the
package, the tests and the benchmarks, and ``mypy`` over the package (pyproject.toml configures
all three; the ``test`` extra installs the versions they are checked with)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TREES = ["slamkit", "tests", "benchmarks", "notebooks"]


def _run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)


def _tool(name: str) -> str:
    found = shutil.which(name, path=str(Path(sys.executable).parent)) or shutil.which(name)
    if found is None:
        pytest.fail(f"{name} is not installed (the test extra installs it)")
    return found


def test_ruff_check_is_clean() -> None:
    done = _run(_tool("ruff"), "check", *TREES)
    assert done.returncode == 0, done.stdout + done.stderr


def test_ruff_format_leaves_every_file_as_it_is() -> None:
    done = _run(_tool("ruff"), "format", "--check", *TREES)
    assert done.returncode == 0, done.stdout + done.stderr


def test_mypy_is_clean() -> None:
    done = _run(sys.executable, "-m", "mypy", "slamkit")
    assert done.returncode == 0, done.stdout + done.stderr

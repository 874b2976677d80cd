"""Helpers the benchmarks share: a module as it was at a git revision (to time or score the
current code against it in one process), and writing a result's ``.md`` and ``.json``."""

from __future__ import annotations

import json
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def module_at_revision(path: str, rev: str) -> types.ModuleType:
    """Import ``path`` (e.g. ``slamkit/filtering/fastslam.py``) as it was at ``rev``, under a
    fresh module name (its own imports resolve to the current package)."""
    src = subprocess.run(
        ["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    mod = types.ModuleType(f"_{Path(path).stem}_{rev}")
    sys.modules[mod.__name__] = mod  # dataclasses look their module up
    exec(compile(src, f"{Path(path).name}@{rev}", "exec"), mod.__dict__)
    return mod


def write_result(out: Path | None, text: str, payload: dict[str, Any]) -> None:
    """``out.md`` with ``text`` and ``out.json`` with ``payload`` (nothing when ``out`` is None)."""
    if out is None:
        return
    out.with_suffix(".md").write_text(text)
    out.with_suffix(".json").write_text(json.dumps(payload, indent=1))

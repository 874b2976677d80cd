"""Helpers the benchmarks share: a module as it was at a git revision (to time or score the
current code against it in one process), and writing a result's ``.md`` and ``.json``."""

from __future__ import annotations

import datetime as _dt
import json
import os
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"


def revision() -> str:
    """``git rev-parse --short HEAD`` plus ``+dirty`` when tracked files differ from it;
    ``$SLAMKIT_REVISION`` when set (a run from a clean ``git archive`` export, no .git)."""
    if os.environ.get("SLAMKIT_REVISION"):
        return os.environ["SLAMKIT_REVISION"]
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, cwd=ROOT).stdout.strip()  # fmt: skip
    dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "slamkit", "benchmarks"],
                           cwd=ROOT).returncode  # fmt: skip
    return head + ("+dirty" if dirty else "")


def run_record(stem: str, tag: str = "") -> tuple[Path, dict[str, Any]]:
    """Where a run's result goes, ``benchmarks/results/<stem>-<date>[-<tag>]`` (no suffix), and
    what every result records about its run: the command line, the start time and the code
    revision."""
    path = OUT / f"{stem}-{_dt.date.today().isoformat()}{'-' + tag if tag else ''}"
    header = {"command": f"/work/venv/bin/python benchmarks/{Path(sys.argv[0]).name} "
              + " ".join(sys.argv[1:]), "date": _dt.datetime.now().isoformat(timespec="seconds"),
              "revision": revision()}  # fmt: skip
    return path, header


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


def interleaved_cpu(
    impls: dict[str, Any], run: Any, repeats: int
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Time ``run(impl)`` (which returns ``(cpu_seconds, output)``) for every implementation,
    ``repeats`` rounds interleaved so that a slow spell of the shared machine hits all of them.
    Returns the row a speed table needs (``current_s`` and ``baseline_s``, the medians, their
    ``ratio`` and every time) and each implementation's last output."""
    import numpy as np

    cpu: dict[str, list[float]] = {name: [] for name in impls}
    out: dict[str, Any] = {}
    for _ in range(repeats):
        for name, impl in impls.items():
            seconds, out[name] = run(impl)
            cpu[name].append(seconds)
    cur, base = float(np.median(cpu["current"])), float(np.median(cpu["baseline"]))
    row = {"current_s": cur, "baseline_s": base, "ratio": base / cur,
           "cpu_current": cpu["current"], "cpu_baseline": cpu["baseline"]}  # fmt: skip
    return row, out

"""The results store of a sweep: one folder, one writer at a time, every file whole.

::

    OUT/.lock                        who is running the sweep (:mod:`slamkit.experiments.lock`)
    OUT/sweep.json                   what the sweep is (dataset, base seed, alignment, steps,
                                     each method's options); a rerun must agree with it
    OUT/results.csv                  one row per (method, run): identity, status, error, the
                                     method's configuration (JSON), every evaluation field
    OUT/estimates/METHOD/run-NNNN.npz   the estimates (for figures and ANEES), when kept
    OUT/errors/METHOD-run-NNNN.txt   the traceback of a failed run

Every file is written whole under a unique temporary name and moved into place
(:mod:`slamkit.files`): a sweep killed at any moment leaves each file as it was before the write or
after it. A run's row is merged into the rows already there (one row per (method, run), the
last one stored wins) and ``results.csv`` rewritten with all of them, sorted by the sweep's
method order and run, after each run: an interrupted sweep leaves every finished run on disk
exactly once. An unterminated last line (a file written by an older slamkit that was killed
mid-append) is dropped when the file is read. Floats are written with ``repr`` so they read back
bit for bit, and empty cells mean "not available" (the ``unavailable`` column says why).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.errors import OutputError, SlamkitError
from slamkit.evaluation import FIELDS
from slamkit.experiments.runner import ONLINE_FIELDS, RunResult
from slamkit.files import atomic_write, os_reason
from slamkit.types import Estimate

__all__ = [
    "COLUMNS",
    "ID_COLUMNS",
    "TIMING_COLUMNS",
    "ResultsStore",
    "comparable",
    "format_cell",
    "parse_cell",
]

#: Identity and outcome of a run.
ID_COLUMNS: tuple[str, ...] = (
    "dataset",
    "method",
    "family",
    "run",
    "seed",
    "data_seed",
    "steps",
    "status",
    "error",
    "config",
)
#: Every column of ``results.csv``, in order.
COLUMNS: tuple[str, ...] = (
    *ID_COLUMNS,
    *(f for f in FIELDS if f not in ("method", "dataset", "seed")),
    *ONLINE_FIELDS,
    "wall_s",
    "unavailable",
)
#: Columns that measure time: they differ between repetitions of the same run, nothing else does.
TIMING_COLUMNS: tuple[str, ...] = (
    "runtime_s",
    "runtime_step_mean",
    "runtime_step_median",
    "runtime_step_p90",
    "runtime_step_max",
    "wall_s",
)

_INT_COLUMNS = {"run", "seed", "data_seed", "steps"}


def format_cell(value: Any) -> str:
    """A CSV cell: ``""`` for None/NaN, ``repr`` for floats (exact round trip)."""
    if isinstance(value, np.generic):
        value = value.item()
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def parse_cell(column: str, text: str) -> Any:
    """The inverse of :func:`format_cell` for the known columns (numbers back to int/float)."""
    if text == "":
        return None
    if column in _INT_COLUMNS:
        return int(text)
    try:
        return int(text) if text.lstrip("-").isdigit() else float(text)
    except ValueError:
        return text


class ResultsStore:
    """The files of one sweep under ``root`` (see the module docstring)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.results_path = self.root / "results.csv"
        self.manifest_path = self.root / "sweep.json"
        self._rows: dict[tuple[str, int], dict[str, Any]] | None = None
        #: sha256 of ``results.csv`` as this store last wrote or read it
        self.results_sha256: str | None = None

    # ------------------------------------------------------------------ manifest

    def open(self, manifest: Mapping[str, Any]) -> None:
        """Create the folder, or check that an existing sweep there is the same sweep.

        The dataset, its loader options, base seed, alignment and steps must match, and a method already in the sweep
        must have the same options and the same resolved configuration (so a change of the
        method's defaults in the code is caught too); new methods and more runs extend it.
        """
        if self.root.exists() and not self.root.is_dir():
            raise OutputError(f"{self.root}: is a file, not a folder")
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{self.root}: cannot create it ({os_reason(exc)})") from None
        new = json.loads(json.dumps(dict(manifest)))
        if self.manifest_path.exists():
            try:
                old = json.loads(self.manifest_path.read_text())
            except json.JSONDecodeError as exc:
                raise SlamkitError(f"{self.manifest_path}: unreadable ({exc})") from None
            absent: dict[str, Any] = {
                "dataset_options": {}
            }  # a sweep from before dataset options had none
            for key in ("dataset", "dataset_options", "base_seed", "alignment", "steps"):
                was, now = old.get(key, absent.get(key)), new.get(key, absent.get(key))
                if was != now:
                    raise SlamkitError(
                        f"{self.root} holds a sweep with {key}={was!r}, not {now!r}: "
                        "use another --out (or delete the folder)"
                    )
            for method, opts in new.get("options", {}).items():
                before = old.get("options", {}).get(method)
                if before is not None and before != opts:
                    raise SlamkitError(
                        f"{self.root}: {method} ran there with options {before}, not {opts}: "
                        "use another --out"
                    )
            for method, conf in new.get("configs", {}).items():
                before = old.get("configs", {}).get(method)
                if before is not None and before != conf:
                    changed = sorted(k for k in {*before, *conf} if before.get(k) != conf.get(k))
                    diff = ", ".join(
                        f"{k}: {before.get(k)!r} there, {conf.get(k)!r} now" for k in changed
                    )
                    raise SlamkitError(
                        f"{self.root}: {method}'s configuration differs from the one its finished "
                        f"runs used ({diff}; the method's defaults changed?): use another --out"
                    )
            merged = dict(old)
            merged["options"] = {**old.get("options", {}), **new.get("options", {})}
            merged["configs"] = {**old.get("configs", {}), **new.get("configs", {})}
            merged["methods"] = list(
                dict.fromkeys([*old.get("methods", []), *new.get("methods", [])])
            )
            merged["runs"] = max(int(old.get("runs", 0)), int(new.get("runs", 0)))
            merged["commands"] = [*old.get("commands", []), *new.get("commands", [])]
            new = merged
        atomic_write(self.manifest_path, json.dumps(new, indent=2) + "\n")

    def manifest(self) -> dict[str, Any]:
        if not self.manifest_path.exists():
            raise SlamkitError(f"{self.root}: no sweep.json (not a slamkit compare folder)")
        data: dict[str, Any] = json.loads(self.manifest_path.read_text())
        return data

    # ------------------------------------------------------------------ rows

    def _read(self) -> dict[tuple[str, int], dict[str, Any]]:
        """The rows on disk by (method, run), the last of a pair recorded twice (a retried
        failure, or an append-only file of an older slamkit) winning."""
        p = self.results_path
        latest: dict[tuple[str, int], dict[str, Any]] = {}
        if not p.exists():
            return latest
        data = p.read_bytes()
        self.results_sha256 = hashlib.sha256(data).hexdigest()
        if data and not data.endswith(b"\n"):  # torn by a kill mid-append (older slamkit)
            data = data[: data.rfind(b"\n") + 1]
        reader = csv.reader(io.StringIO(data.decode("utf-8"), newline=""))
        header = next(reader, None)
        if header is None:
            return latest
        if tuple(header) != COLUMNS:
            raise SlamkitError(
                f"{p} was written with other columns (another slamkit version?): use another --out"
            )
        for i, cells in enumerate(reader, start=2):
            if len(cells) != len(COLUMNS):
                raise SlamkitError(f"{p}: line {i} has {len(cells)} cells, not {len(COLUMNS)}")
            row = {c: parse_cell(c, t) for c, t in zip(COLUMNS, cells, strict=True)}
            latest[(str(row["method"]), int(row["run"]))] = row
        return latest

    def rows(self) -> list[dict[str, Any]]:
        """Every row, one per (method, run), in the file's order (see :meth:`ordered`)."""
        if self._rows is None:
            self._rows = self._read()
        return list(self._rows.values())

    def finished(self, retry_failed: bool = False) -> set[tuple[str, int]]:
        """The (method, run) pairs not to run again: every recorded one, or only the successful
        ones with ``retry_failed``."""
        return {
            (str(r["method"]), int(r["run"]))
            for r in self.rows()
            if not retry_failed or r["status"] == "ok"
        }

    @staticmethod
    def _line(row: Mapping[str, Any]) -> str:
        unknown = set(row) - set(COLUMNS)
        if unknown:
            raise SlamkitError(f"results row has unknown columns {sorted(unknown)}")
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([format_cell(row.get(c)) for c in COLUMNS])
        return buf.getvalue()

    def append(self, result: RunResult, keep_estimate: bool = True) -> None:
        """Store one finished run: its estimate and traceback first, then its row, merged into
        the others and ``results.csv`` rewritten whole (so a row on disk always has its files).

        Raises
        ------
        OutputError
            When a file cannot be written (the disk is full, say); what was stored before stays.
        """
        spec = result.spec
        if result.estimate is not None and keep_estimate:
            atomic_write(self.estimate_path(spec.method, spec.run), result.estimate.save)
        if result.traceback:
            err = self.root / "errors" / f"{spec.method}-run-{spec.run:04d}.txt"
            atomic_write(err, result.traceback)
        self._line(result.row)  # unknown columns are refused before anything changes
        self.rows()
        assert self._rows is not None
        # the row as it reads back from the file, so rows in memory and on disk are alike
        row = {c: parse_cell(c, format_cell(result.row.get(c))) for c in COLUMNS}
        self._rows[(spec.method, spec.run)] = row
        self._write_rows()

    def ordered(self, method_order: Sequence[str] | None = None) -> list[dict[str, Any]]:
        """The rows sorted by (method order, run): by default the sweep's own method order
        (``sweep.json``). Completion order depends on the backend; this order does not."""
        if method_order is None:
            method_order = self.manifest().get("methods", []) if self.manifest_path.exists() else []
        rank = {m: i for i, m in enumerate(method_order)}
        return sorted(
            self.rows(),
            key=lambda r: (rank.get(str(r["method"]), len(rank)), str(r["method"]), int(r["run"])),
        )

    def _write_rows(self, method_order: Sequence[str] | None = None) -> list[dict[str, Any]]:
        rows = self.ordered(method_order)
        text = ",".join(COLUMNS) + "\n" + "".join(self._line(r) for r in rows)
        data = text.encode("utf-8")
        atomic_write(self.results_path, data)
        self.results_sha256 = hashlib.sha256(data).hexdigest()
        return rows

    def finalise(self, method_order: Sequence[str] | None = None) -> list[dict[str, Any]]:
        """Rewrite ``results.csv`` sorted by (method order, run), one row per pair; returns the
        rows."""
        return self._write_rows(method_order)

    # ------------------------------------------------------------------ estimates

    def estimate_path(self, method: str, run: int) -> Path:
        return self.root / "estimates" / method / f"run-{run:04d}.npz"

    def load_estimate(self, method: str, run: int) -> Estimate | None:
        p = self.estimate_path(method, run)
        return Estimate.load(p) if p.exists() else None


def comparable(rows: Iterable[Mapping[str, Any]]) -> list[tuple[Any, ...]]:
    """The rows without their timing columns, sorted: equal for two backends running one sweep."""
    cols = [c for c in COLUMNS if c not in TIMING_COLUMNS]
    return sorted(tuple(format_cell(r.get(c)) for c in cols) for r in rows)

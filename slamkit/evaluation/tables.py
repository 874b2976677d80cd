"""Many metric records as tables: a pandas DataFrame (:func:`records_to_frame`), CSV
(:func:`records_to_csv`) and GitHub markdown (:func:`markdown_table`), one row per record and one
column per field of :data:`~slamkit.evaluation.metrics.FIELDS`; pandas is imported at first use."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from slamkit.errors import EvaluationError
from slamkit.evaluation.metrics import FIELDS, KEY_FIELDS, Metrics

__all__ = ["markdown_table", "records_to_csv", "records_to_frame"]


def _as_dict(r: Metrics | Mapping[str, Any]) -> dict[str, Any]:
    return r.to_dict() if isinstance(r, Metrics) else dict(r)


def records_to_frame(records: Iterable[Metrics | Mapping[str, Any]]) -> Any:
    """A pandas DataFrame, one row per record, columns :data:`FIELDS` plus ``unavailable``
    (``"field: reason; ..."`` for the fields that could not be computed)."""
    import pandas as pd

    rows = []
    for r in records:
        d = _as_dict(r)
        reasons = d.pop("reasons", {}) or {}
        row = {k: d.get(k) for k in FIELDS}
        row["unavailable"] = "; ".join(f"{k}: {v}" for k, v in reasons.items() if d.get(k) is None)
        rows.append(row)
    return pd.DataFrame(rows, columns=[*FIELDS, "unavailable"])


def records_to_csv(records: Iterable[Metrics | Mapping[str, Any]], path: str | Path) -> Path:
    """Write :func:`records_to_frame` as CSV (empty cells where a metric is unavailable)."""
    path = Path(path)
    records_to_frame(records).to_csv(path, index=False)
    return path


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        if v == 0 or 1e-3 <= abs(v) < 1e5:
            return f"{v:.3f}"
        return f"{v:.3g}"
    return str(v)


def markdown_table(
    records: Iterable[Metrics | Mapping[str, Any]],
    columns: Sequence[str] = ("method", "dataset", *KEY_FIELDS),
) -> str:
    """A GitHub-flavoured markdown table of ``columns`` (``–`` where unavailable)."""
    unknown = [c for c in columns if c not in FIELDS]
    if unknown:
        raise EvaluationError(f"markdown_table: unknown columns {unknown}")
    rows = [_as_dict(r) for r in records]
    head = "| " + " | ".join(columns) + " |"
    rule = "|" + "|".join("---" if c in ("method", "dataset") else "---:" for c in columns) + "|"
    body = ["| " + " | ".join(_fmt(r.get(c)) for c in columns) + " |" for r in rows]
    return "\n".join([head, rule, *body])

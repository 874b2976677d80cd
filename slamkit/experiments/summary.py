"""The summary of a sweep: per method, the statistics over its runs of every metric, its ANEES
against the χ² bounds, and the table ``slamkit compare`` prints and ``summary.md`` holds.

:func:`summarise` turns the rows of ``results.csv`` into ``summary.json``'s methods;
:func:`anees_of_series` is the ANEES over runs (Herranz et al. 2016, eq. 26), with the bounds
``χ²_{Mn}(α/2)/M``, ``χ²_{Mn}(1−α/2)/M``; :func:`anees_verdict` marks it inside, above or below
them; :func:`summary_table` renders the table (terminal or markdown).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from slamkit.evaluation import KEY_FIELDS, anees, chi2_bounds
from slamkit.evaluation.metrics import Series

__all__ = [
    "ANEES_LEGEND",
    "ANEES_MARKS",
    "TABLE_FIELDS",
    "anees_of_series",
    "anees_verdict",
    "summarise",
    "summary_table",
]


def _stats(values: list[float]) -> dict[str, Any]:
    a = np.asarray(values, dtype=float)
    return {
        "n": len(a),
        "mean": float(a.mean()),
        "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
        "min": float(a.min()),
        "max": float(a.max()),
    }


def anees_of_series(series: Sequence[Series], alpha: float = 0.05) -> dict[str, Any]:
    """ANEES over the per-step NEES series of M runs of one method (each scored, with pose
    covariances): the time mean of ``(1/M) Σ_i ε_ik`` with its two-sided χ² bounds per step
    (see docs/evaluation.md), the share of steps inside them, and the per-step values; or the
    reason it is unavailable (runs of different lengths, no step usable in every run)."""
    M = len(series)
    lengths = {len(s.nees) for s in series if s.nees is not None}
    if len(lengths) != 1:
        return {"reason": f"the runs have different numbers of scored poses {sorted(lengths)}"}
    stack = np.stack([s.nees for s in series if s.nees is not None])
    dof = series[0].nees_dof
    assert dof is not None
    ok = np.isfinite(stack).all(axis=0)
    if not ok.any():
        return {"reason": "no step has a usable covariance in every run"}
    a = anees(stack[:, ok])
    table = {int(n): chi2_bounds(M, int(n), alpha) for n in np.unique(dof[ok])}
    b = np.array([table[int(n)] for n in dof[ok]])
    return {
        "value": float(a.mean()),
        "runs": M,
        "lo": float(b[:, 0].mean()),
        "hi": float(b[:, 1].mean()),
        "frac_inside": float(np.mean((a >= b[:, 0]) & (a <= b[:, 1]))),
        "steps_excluded": int((~ok).sum()),
        "times": series[0].times[ok].tolist(),
        "per_step": a.tolist(),
        "dof": dof[ok].tolist(),
    }


def summarise(
    rows: Sequence[Mapping[str, Any]],
    methods: Sequence[str],
    anees_by_method: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, dict[str, Any]]:
    """Per method: runs, failures, the configuration, and for each metric of docs/evaluation.md
    ``{n, mean, std, min, max}`` over the successful runs (``None`` where no run has it)."""
    out: dict[str, dict[str, Any]] = {}
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        ok = [r for r in mine if r["status"] == "ok"]
        metrics: dict[str, Any] = {}
        for key in KEY_FIELDS:
            vals = [float(r[key]) for r in ok if r.get(key) is not None]
            metrics[key] = _stats(vals) if vals else None
        for key in ("online_ate_mean", "wall_s"):
            vals = [float(r[key]) for r in ok if r.get(key) is not None]
            metrics[key] = _stats(vals) if vals else None
        entry: dict[str, Any] = {
            "family": next((r["family"] for r in mine if r.get("family")), None),
            "runs": len(mine),
            "ok": len(ok),
            "failed": len(mine) - len(ok),
            "errors": [f"run {r['run']}: {r['error']}" for r in mine if r["status"] != "ok"][:5],
            "config": json.loads(ok[0]["config"]) if ok and ok[0].get("config") else None,
            "metrics": metrics,
        }
        if anees_by_method and m in anees_by_method:
            a = {
                k: v for k, v in anees_by_method[m].items() if k not in ("times", "per_step", "dof")
            }
            entry["anees_over_runs"] = a
        entry["anees_bounds"] = anees_verdict(entry, ok)
        out[m] = entry
    return out


#: the ANEES cell's marker: inside, above or below its two-sided 95 % χ² bounds
ANEES_MARKS = {"inside": "✓", "above": "▲", "below": "▼"}
#: the line that explains the markers under every table that shows them
ANEES_LEGEND = (
    "ANEES vs its 95 % χ² bounds [χ²_Mn(0.025)/M, χ²_Mn(0.975)/M] (M runs, n dof): "
    "✓ inside, ▲ above (covariance too small for the error: overconfident), "
    "▼ below (too large: pessimistic)"
)


def anees_verdict(
    entry: Mapping[str, Any], ok_rows: Sequence[Mapping[str, Any]]
) -> dict[str, Any] | None:
    """The method's ANEES against its two-sided 95 % χ² bounds (Bar-Shalom et al. 2001 §5.4;
    :func:`slamkit.evaluation.chi2_bounds`): over the runs when there are several
    (``anees_over_runs``), else the one run's own (its row's ``anees``, ``anees_lo``,
    ``anees_hi``, M = 1). ``{"value", "lo", "hi", "runs", "mark"}`` with ``mark`` one of
    ``inside``, ``above``, ``below``; None where the method has no ANEES."""
    over = entry.get("anees_over_runs") or {}
    if "value" in over:
        value, lo, hi, runs = over["value"], over["lo"], over["hi"], over["runs"]
    elif len(ok_rows) == 1 and all(
        ok_rows[0].get(k) not in (None, "") for k in ("anees", "anees_lo", "anees_hi")
    ):
        row = ok_rows[0]
        value, lo, hi, runs = float(row["anees"]), float(row["anees_lo"]), float(row["anees_hi"]), 1
    else:
        return None
    mark = "above" if value > hi else "below" if value < lo else "inside"
    return {"value": value, "lo": lo, "hi": hi, "runs": runs, "mark": mark}


def _fmt(x: float, digits: int = 3) -> str:
    """Three significant digits, no exponent between 1e-4 and 1e5."""
    if x == 0 or 1e-4 <= abs(x) < 1e5:
        return f"{x:.{digits}g}" if abs(x) < 10**digits else f"{x:.0f}"
    return f"{x:.{digits - 1}e}"


TABLE_FIELDS: tuple[str, ...] = KEY_FIELDS


def summary_table(
    summary: Mapping[str, Any], fields: Sequence[str] = TABLE_FIELDS, *, markdown: bool = False
) -> str:
    """The terminal table: methods × metrics, ``mean ± std`` over the successful runs (the std
    only when there are two or more), ``–`` where unavailable; ``anees`` is the ANEES over the
    runs when there are several. ``markdown``: a GitHub table without the notes (what
    ``summary.md`` holds, for a README)."""
    methods = summary["methods"]
    header = ["method", "runs", *fields]
    body = []
    for name, entry in methods.items():
        cells = [name, f"{entry['ok']}/{entry['runs']}"]
        for key in fields:
            over = entry.get("anees_over_runs", {})
            verdict = entry.get("anees_bounds")
            if key == "anees" and verdict is not None:
                runs = f" (M={verdict['runs']})" if "value" in over else ""
                cells.append(f"{_fmt(verdict['value'])}{runs} {ANEES_MARKS[verdict['mark']]}")
                continue
            if key == "anees" and "value" in over:
                cells.append(f"{_fmt(over['value'])} (M={over['runs']})")
                continue
            s = entry["metrics"].get(key)
            if s is None:
                cells.append("–")
            elif s["n"] > 1:
                cells.append(f"{_fmt(s['mean'])} ± {_fmt(s['std'], 2)}")
            else:
                cells.append(_fmt(s["mean"]))
        body.append(cells)
    if markdown:
        rule = "|" + "|".join("---" if i == 0 else "---:" for i in range(len(header))) + "|"
        md = ["| " + " | ".join(header) + " |", rule]
        md += ["| " + " | ".join(r) + " |" for r in body]
        if "anees" in fields and any(e.get("anees_bounds") for e in methods.values()):
            md += ["", ANEES_LEGEND]
        return "\n".join(md)
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in body]
    notes = []
    if "anees" in fields and any(e.get("anees_bounds") for e in methods.values()):
        notes.append(ANEES_LEGEND)
    for name, entry in methods.items():
        over = entry.get("anees_over_runs", {})
        if "value" in over:
            notes.append(
                f"{name}: ANEES {over['value']:.3f}, 95 % bounds [{over['lo']:.3f}, "
                f"{over['hi']:.3f}], inside at {100 * over['frac_inside']:.0f} % of steps"
            )
        for err in entry["errors"]:
            notes.append(f"{name} failed: {err}")
    if summary.get("note"):
        notes.append(str(summary["note"]))
    return "\n".join(lines + (["", *notes] if notes else []))

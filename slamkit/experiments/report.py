"""``slamkit report DIR``: one self-contained HTML page of a ``slamkit compare`` folder.

:func:`write_report` reads ``summary.json``, ``sweep.json``, ``results.csv`` and
``figures/*.png`` and writes ``DIR/report.html``: the table of the summary's metrics per method
(mean ± sample std over the successful runs, the ANEES over runs with a mark saying whether it
lies inside its 95 % bounds), the failed runs, the figures embedded as base64 PNG, each
method's resolved configuration, the commands that made the folder, the versions (slamkit,
numpy, scipy, gtsam, python), the code revision and the dataset's provenance. Plain HTML with
inline CSS: no script, no file beside it, so the page can be mailed or attached as it is.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import platform
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from slamkit.errors import SlamkitError
from slamkit.files import atomic_write

__all__ = ["REPORT_NAME", "render_report", "versions", "write_report"]

REPORT_NAME = "report.html"

#: The figures in the order the page shows them (others follow by name).
_FIGURE_ORDER = ("trajectories", "error-time", "error-cdf", "nees", "anees", "runtime")

_CSS = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto;
       max-width: 1100px; color: #222; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.2em; margin-top: 1.8em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.5em 0; }
.wide { overflow-x: auto; }
#metrics td { white-space: nowrap; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f2f2f2; }
td:first-child, th:first-child { text-align: left; }
table.facts td { text-align: left; }
.inside { color: #17701c; } .outside { color: #b3261e; }
.failed { color: #b3261e; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; }
pre { background: #f7f7f7; padding: 0.6em; overflow-x: auto; }
code { background: #f2f2f2; padding: 0 0.2em; }
.note { color: #555; }
"""


def versions() -> dict[str, str | None]:
    """The versions a result depends on: slamkit, numpy, scipy, gtsam, python (None where a
    package is not installed)."""
    from importlib import metadata

    from slamkit import __version__

    out: dict[str, str | None] = {"slamkit": __version__}
    for package in ("numpy", "scipy", "gtsam"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = None
    out["python"] = platform.python_version()
    out["platform"] = platform.platform(terse=True)
    return out


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, json.JSONDecodeError) as exc:
        raise SlamkitError(f"{path}: unreadable ({exc})") from None


def _number(x: Any) -> str:
    if x is None:
        return "–"
    x = float(x)
    if x == 0 or 1e-4 <= abs(x) < 1e5:
        return f"{x:.3g}" if abs(x) < 1000 else f"{x:.0f}"
    return f"{x:.2e}"


def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _metric_cell(entry: Mapping[str, Any], key: str) -> str:
    over = entry.get("anees_over_runs") or {}
    if key == "anees" and "value" in over:
        inside = over["lo"] <= over["value"] <= over["hi"]
        mark, cls = ("✓ inside", "inside") if inside else ("✗ outside", "outside")
        bounds = f"[{_number(over['lo'])}, {_number(over['hi'])}]"
        return (
            f'<td class="{cls}" title="95 % bounds {bounds}, inside at '
            f'{100 * over["frac_inside"]:.0f} % of steps">{_number(over["value"])} '
            f"(M={over['runs']}) {mark} {bounds}</td>"
        )
    s = (entry.get("metrics") or {}).get(key)
    if s is None:
        return "<td>–</td>"
    text = _number(s["mean"])
    if s.get("n", 1) > 1:
        text += f" ± {_number(s['std'])}"
    return f"<td>{_esc(text)}</td>"


def _table(summary: Mapping[str, Any], fields: Sequence[str]) -> str:
    """Metrics down, methods across (a sweep has fewer methods than metrics)."""
    methods = summary.get("methods", {})
    head = "<th>metric</th>" + "".join(f"<th>{_esc(m)}</th>" for m in methods)
    runs = "".join(
        ('<td class="failed">' if e.get("failed") else "<td>")
        + f"{e.get('ok', 0)}/{e.get('runs', 0)}</td>"
        for e in methods.values()
    )
    body = [f'<tr data-metric="runs ok"><td>runs ok</td>{runs}</tr>']
    for key in fields:
        cells = "".join(_metric_cell(e, key) for e in methods.values())
        body.append(f'<tr data-metric="{_esc(key)}"><td>{_esc(key)}</td>{cells}</tr>')
    return (
        f'<div class="wide"><table id="metrics"><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(body)}</tbody></table></div>"
    )


def _facts(pairs: Sequence[tuple[str, Any]]) -> str:
    rows = "".join(
        f"<tr><td>{_esc(k)}</td><td>{_esc('–' if v is None else v)}</td></tr>" for k, v in pairs
    )
    return f'<table class="facts">{rows}</table>'


def _figures(folder: Path) -> list[tuple[str, bytes]]:
    d = folder / "figures"
    if not d.is_dir():
        return []
    files = {p.stem: p for p in d.glob("*.png") if not p.name.startswith(".")}
    order = [n for n in _FIGURE_ORDER if n in files] + sorted(set(files) - set(_FIGURE_ORDER))
    return [(n, files[n].read_bytes()) for n in order]


def render_report(folder: str | Path) -> str:
    """The HTML page of the compare folder ``folder`` (see the module doc).

    Raises
    ------
    SlamkitError
        When ``folder`` has no ``summary.json`` (not a ``slamkit compare`` folder).
    """
    from slamkit.evaluation import KEY_FIELDS

    root = Path(folder)
    summary = _read_json(root / "summary.json")
    if not isinstance(summary, dict):
        raise SlamkitError(f"{root}: no summary.json (not a `slamkit compare` folder)")
    sweep = _read_json(root / "sweep.json") or {}
    dataset = summary.get("dataset", "?")
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>slamkit compare: {_esc(dataset)}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>slamkit compare: {_esc(dataset)}</h1>",
        f'<p class="note">{_esc(summary.get("date", ""))} · {summary.get("runs")} run(s) per '
        f"method · base seed {_esc(summary.get('base_seed'))} · alignment "
        f"{_esc(summary.get('alignment'))}"
        + (f" · first {summary['steps']} steps" if summary.get("steps") else "")
        + "</p>",
    ]
    results = root / "results.csv"
    stated = (summary.get("results") or {}).get("sha256")
    if results.exists() and stated and hashlib.sha256(results.read_bytes()).hexdigest() != stated:
        parts.append(
            '<p class="failed">results.csv has changed since summary.json was '
            "written: rerun the sweep to rebuild the summary.</p>"
        )
    if summary.get("complete") is False:
        parts.append(
            '<p class="failed">The sweep had not finished when this summary was written.</p>'
        )
    parts += ["<h2>Metrics</h2>", _table(summary, KEY_FIELDS)]
    parts.append(
        '<p class="note">mean ± sample standard deviation over the successful runs; '
        "anees: the ANEES over the runs with its two-sided 95 % χ² bounds.</p>"
    )
    failures = [
        (m, e) for m, entry in summary.get("methods", {}).items() for e in entry.get("errors", [])
    ]
    if failures:
        items = "".join(f"<li>{_esc(m)} {_esc(e)}</li>" for m, e in failures)
        parts.append(f'<h2>Failed runs</h2><ul class="failed">{items}</ul>')
    if summary.get("note"):
        parts.append(f'<p class="note">{_esc(summary["note"])}</p>')
    figures = _figures(root)
    if figures:
        parts.append("<h2>Figures</h2>")
        for name, data in figures:
            b64 = base64.b64encode(data).decode("ascii")
            parts.append(
                f'<figure><img alt="{_esc(name)}" src="data:image/png;base64,{b64}">'
                f"<figcaption>{_esc(name)}</figcaption></figure>"
            )
    parts.append("<h2>Configurations</h2>")
    configs = sweep.get("configs") or {}
    for name, entry in summary.get("methods", {}).items():
        conf = configs.get(name, entry.get("config"))
        text = json.dumps(conf, indent=2, sort_keys=True)
        parts.append(f"<details><summary>{_esc(name)}</summary><pre>{_esc(text)}</pre></details>")
    prov = summary.get("provenance") or {}
    parts.append("<h2>Dataset</h2>")
    parts.append(
        _facts(
            [
                ("dataset", prov.get("dataset", dataset)),
                (
                    "loader options",
                    json.dumps(prov.get("options", summary.get("dataset_options", {}))),
                ),
                ("seed of run 0's data", prov.get("seed")),
                ("steps kept", prov.get("steps")),
                ("fingerprint of run 0's Log (sha256)", prov.get("fingerprint")),
                ("source", prov.get("source")),
            ]
        )
    )
    parts.append("<h2>How it was made</h2>")
    commands = summary.get("commands") or ([summary["command"]] if summary.get("command") else [])
    if commands:
        items = "".join(f"<li><code>{_esc(c)}</code></li>" for c in commands)
        parts.append(f"<p>Commands run into this folder:</p><ol>{items}</ol>")
    vers = summary.get("versions") or {}
    parts.append(
        _facts(
            [
                ("revision", summary.get("revision")),
                *vers.items(),
                ("backend", summary.get("backend")),
                ("workers", summary.get("workers")),
            ]
        )
    )
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_report(folder: str | Path, out: str | Path | None = None) -> Path:
    """Write :func:`render_report` of ``folder`` to ``out`` (default ``folder/report.html``)
    atomically; returns the path written.

    Raises
    ------
    SlamkitError
        When ``folder`` is not a compare folder.
    OutputError
        When the page cannot be written.
    """
    target = Path(out) if out is not None else Path(folder) / REPORT_NAME
    return atomic_write(target, render_report(folder))

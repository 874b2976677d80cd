"""Statistics over seeds for the particle filters' Victoria runs, from their result files.

Reads the JSON files that ``bench_realworld_filters.py`` and ``bench_realworld_unscented.py``
write and, per (dataset, method), summarises one column (default ``ate_rmse``) over the seeds:
the number of runs, their mean with its standard error and two-sided 95 % Student-t interval,
the median and range, and how many runs are at or below seed 000's Table 3 figure for the method
(FastSLAM 6.523 m, UFastSLAM 4.418 m, Hf SLAM 2.712 m; `bench_realworld_unscented.PAPER`). With
``--compare A B``, the two-sided Mann-Whitney U test of A's runs against B's on the same dataset
(the runs are independent: the two methods draw their random numbers differently, so equal
seeds do not pair them).

A file given as ``FILE.json:LABEL`` has ``+LABEL`` appended to every method name in it, for runs of
one method under another configuration (``--steering-walk``: ``fastslam2-ml+walk``), which the
result rows do not name.

Rows of ``bench_hfslam_victoria.py --part calibration`` name no method: theirs is the run's
(``hfslam/sim-floor`` → ``hfslam``, ``hfslam/no-ifls`` → ``hfslam-noifls``) labelled with the
Log's calibration (``hfslam+yaw``), so a raw-Log file of ``bench_realworld_unscented.py`` given
as ``FILE.json:raw`` meets the calibration runs' ``hfslam+raw`` (and must agree on shared seeds).

A run with a ``failure`` is listed as failed and left out of the statistics. A (dataset, method,
seed) found in more than one file must have the same value in each (the same code and seed
reproduce), or the script stops; it is counted once.

Run: ``/work/venv/bin/python benchmarks/seed_stats.py FILE.json[:LABEL]... [--compare A B]...
[--column ate_rmse] [--tag TAG] [--readme README.md]``. Writes
``benchmarks/results/seed-stats-<date>[-TAG].md/json`` with the command and the source files'
revisions; ``--readme``: the summary table too, with the command and the date, between the
``<!-- victoria:begin -->`` and ``<!-- victoria:end -->`` markers of that file.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_realworld import OUT
from bench_realworld_unscented import PAPER
from readme_results import replace_block

README_BEGIN, README_END = "<!-- victoria:begin -->", "<!-- victoria:end -->"

Key = tuple[str, str]  # (dataset, method)

#: ``bench_hfslam_victoria.py --part calibration``'s runs by ``bench_realworld_unscented``'s names
CALIBRATION_RUNS = {"hfslam/sim-floor": "hfslam", "hfslam/no-ifls": "hfslam-noifls"}


def row_method(row: dict[str, Any]) -> str:
    """A result row's method: its ``method``, or a calibration run's name with the Log's
    calibration as its label (``hfslam+yaw``)."""
    if "method" in row:
        return str(row["method"])
    return f"{CALIBRATION_RUNS[row['run']]}+{row['calibration']}"


def paper_figure(method: str) -> float | None:
    """Seed 000's figure for ``method``: the longest key of ``PAPER`` that the method's name
    starts with (``fastslam2-ml-pose`` → ``fastslam2``; a ``+label`` ignored); None for a method
    the paper has not."""
    method = method.split("+")[0]
    keys = [k for k in PAPER if method == k or method.startswith(k + "-")]
    return PAPER[max(keys, key=len)] if keys else None


def collect(
    files: list[dict[str, Any]], column: str, labels: list[str] | None = None
) -> dict[Key, dict[int, float | None]]:
    """Per (dataset, method), each seed's ``column``; None for a failed run. Rows without a seed
    (dead reckoning) are skipped; a seed repeated with another value raises ``ValueError``.
    ``labels[i]`` (if not empty) is appended to file ``i``'s method names as ``+label``."""
    runs: dict[Key, dict[int, float | None]] = defaultdict(dict)
    for i, data in enumerate(files):
        label = labels[i] if labels else ""
        for row in data["rows"]:
            if row.get("seed") in (None, ""):
                continue
            method = row_method(row) + (f"+{label}" if label else "")
            key = (row.get("dataset", "victoria-park"), method)
            value = None if row.get("failure") else float(row[column])
            seed = int(row["seed"])
            if seed in runs[key] and runs[key][seed] != value:
                raise ValueError(f"{key[1]} on {key[0]}, seed {seed}: {runs[key][seed]} in one "
                                 f"file, {value} in another")  # fmt: skip
            runs[key][seed] = value
    return dict(runs)


def summarise(values: np.ndarray, figure: float | None) -> dict[str, Any]:
    """n, mean, standard error, 95 % t interval, median, range and the count at or below
    ``figure`` of the runs ``values``."""
    n = len(values)
    mean = float(np.mean(values))
    se = float(np.std(values, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    half = float(stats.t.ppf(0.975, n - 1)) * se if n > 1 else math.nan
    return {
        "n": n, "mean": mean, "se": se, "ci_low": mean - half, "ci_high": mean + half,
        "median": float(np.median(values)), "min": float(np.min(values)),
        "max": float(np.max(values)), "paper": figure,
        "at_or_below_paper": None if figure is None else int(np.sum(values <= figure)),
    }  # fmt: skip


def mann_whitney(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided Mann-Whitney U p-value of ``a`` against ``b``."""
    return float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)


#: the columns seed 000's Table 3 figures are comparable with (an RMSE against the GPS)
PAPER_COLUMNS = ("ate_rmse", "ate_rmse_raw")


def analyse(
    runs: dict[Key, dict[int, float | None]], pairs: list[tuple[str, str]],
    with_paper: bool = True,
) -> dict[str, Any]:  # fmt: skip
    """The per-method summaries and the requested comparisons (on every dataset both have);
    ``with_paper=False``: no paper figure (a column that is not an RMSE, e.g. ``landmarks``)."""
    ok = {k: np.array([v for _, v in sorted(s.items()) if v is not None]) for k, s in runs.items()}
    summaries = []
    for (dataset, method), seeds in sorted(runs.items()):
        failed = sorted(s for s, v in seeds.items() if v is None)
        row = {"dataset": dataset, "method": method, "seeds": sorted(seeds), "failed": failed}
        if len(ok[(dataset, method)]):
            row |= summarise(ok[(dataset, method)], paper_figure(method) if with_paper else None)
        summaries.append(row)
    comparisons = []
    for a, b in pairs:
        datasets = sorted({d for d, m in ok if m == a} & {d for d, m in ok if m == b})
        if not datasets:
            raise ValueError(f"--compare {a} {b}: no dataset has runs of both")
        for d in datasets:
            x, y = ok[(d, a)], ok[(d, b)]
            comparisons.append({"dataset": d, "a": a, "b": b, "n_a": len(x), "n_b": len(y),
                                "mean_diff": float(np.mean(x) - np.mean(y)),
                                "p_mann_whitney": mann_whitney(x, y)})  # fmt: skip
    return {"summaries": summaries, "comparisons": comparisons}


def seed_ranges(seeds: list[int]) -> str:
    """``[0, 1, 2, 5]`` → ``0-2, 5``."""
    parts, start = [], None
    for i, s in enumerate(seeds):
        start = s if start is None else start
        if i + 1 == len(seeds) or seeds[i + 1] != s + 1:
            parts.append(f"{start}" if start == s else f"{start}-{s}")
            start = None
    return ", ".join(parts)


def summary_table(result: dict[str, Any]) -> list[str]:
    """The per-(dataset, method) table's lines."""
    lines = [
        "| dataset | method | seeds | n | mean ± SE | 95 % interval | median | min-max | paper "
        "| at or below | failed |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for s in result["summaries"]:
        if "n" not in s:
            lines.append(f"| {s['dataset']} | {s['method']} | {seed_ranges(s['seeds'])} | 0 | – "
                         f"| – | – | – | – | – | {seed_ranges(s['failed'])} |")  # fmt: skip
            continue
        paper = "–" if s["paper"] is None else f"{s['paper']:.3f}"
        below = "–" if s["paper"] is None else f"{s['at_or_below_paper']}/{s['n']}"
        spread, interval = ((f"{s['mean']:.3f} ± {s['se']:.3f}", f"{s['ci_low']:.3f} to {s['ci_high']:.3f}")
                            if s["n"] > 1 else (f"{s['mean']:.3f}", "–"))  # fmt: skip
        lines.append(
            f"| {s['dataset']} | {s['method']} | {seed_ranges(s['seeds'])} | {s['n']} "
            f"| {spread} | {interval} "
            f"| {s['median']:.3f} | {s['min']:.3f}-{s['max']:.3f} | {paper} | {below} "
            f"| {seed_ranges(s['failed']) or '–'} |"
        )
    return lines


def markdown(result: dict[str, Any], header: dict[str, Any]) -> str:
    lines = [
        f"# {header['column']} over seeds", "",
        f"Command: `{header['command']}`  ", f"Date: {header['date']}", "",
        "Source files (their code revision):", "",
        *(f"- `{name}` ({rev})" for name, rev in header["sources"]), "",
        "Mean ± standard error, the 95 % Student-t interval of the mean, and the runs at or "
        "below seed 000's Table 3 figure. Failed runs are listed and left out.", "",
        *summary_table(result),
    ]  # fmt: skip
    if result["comparisons"]:
        lines += ["", "Mann-Whitney U, two-sided (independent runs):", "",
                  "| dataset | A | B | n A / n B | mean A − mean B | p |", "|---|---|---|---|---|---|"]  # fmt: skip
        for c in result["comparisons"]:
            lines.append(f"| {c['dataset']} | {c['a']} | {c['b']} | {c['n_a']} / {c['n_b']} "
                         f"| {c['mean_diff']:+.3f} | {c['p_mann_whitney']:.3f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", help="result JSON files, each FILE or FILE:LABEL")
    parser.add_argument("--column", default="ate_rmse")
    parser.add_argument("--compare", nargs=2, action="append", default=[], metavar=("A", "B"))
    parser.add_argument("--tag", default="")
    parser.add_argument("--out", type=Path, default=OUT, help=argparse.SUPPRESS)
    parser.add_argument("--readme", type=Path, default=None,
                        help="also write the summary table into this file's victoria markers")  # fmt: skip
    args = parser.parse_args(argv)
    paths = [Path(f.rsplit(":", 1)[0] if f.count(":") else f) for f in args.files]
    labels = [f.rsplit(":", 1)[1] if f.count(":") else "" for f in args.files]
    files = [json.loads(p.read_text()) for p in paths]
    result = analyse(collect(files, args.column, labels), [tuple(p) for p in args.compare],
                     args.column in PAPER_COLUMNS)  # fmt: skip
    date = _dt.date.today().isoformat()
    header = {
        "command": "/work/venv/bin/python benchmarks/seed_stats.py "
        + " ".join(sys.argv[1:] if argv is None else argv),
        "date": date, "column": args.column,
        "sources": [(p.name + (f" (as +{lab})" if lab else ""), d.get("revision", d.get("code", "?")))
                    for p, lab, d in zip(paths, labels, files, strict=True)],
    }  # fmt: skip
    path = args.out / f"seed-stats-{date}{'-' + args.tag if args.tag else ''}"
    path.with_suffix(".json").write_text(json.dumps(header | result, indent=1) + "\n")
    path.with_suffix(".md").write_text(markdown(result, header))
    print(markdown(result, header))
    if args.readme is not None:
        shown = header["command"].replace("/work/venv/bin/python ", "python ")
        block = "\n".join([f"Generated {date} by `{shown}` (from the result files named in "
                            f"`benchmarks/results/{path.name}.md`).", "", *summary_table(result)])  # fmt: skip
        if not replace_block(args.readme, README_BEGIN, README_END, block, "seed_stats"):
            raise SystemExit(1)
    return path.with_suffix(".md")


if __name__ == "__main__":
    main()

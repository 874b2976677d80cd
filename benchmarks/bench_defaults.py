"""Every method on every shipped dataset at its defaults: ``slamkit compare`` with no option.

    python benchmarks/bench_defaults.py [--datasets NAME...] [--runs M] [--runs-of NAME=M...]
                                        [--work DIR] [--out FILE]

Runs ``slamkit compare --dataset NAME --runs M`` for each dataset (the real recordings need
``SLAMKIT_DATA`` for the Car Park and Victoria Park; a dataset whose data is not here is listed
as such), then writes one table, methods × datasets, each cell the mean over the runs of the
aligned ATE / map error [m] with the ANEES marker of ``slamkit compare`` (✓ inside its 95 %
χ² bounds, ▲ above, ▼ below), dead reckoning first as the reference row; a cell whose ATE is
above dead reckoning's is marked ``✗``, and a second table counts, per method and dataset, the
runs whose ATE is below dead reckoning's. Resumable: each dataset's folder under ``--work`` is
a ``slamkit compare`` folder, and a rerun skips the finished runs. The Victoria Park runs are
long (the unknown-association front ends take about 15 minutes): put them last.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import Any

from slamkit.datasets.registry import get
from slamkit.experiments.benchstamp import repository_root, stamp
from slamkit.experiments.compare import CompareConfig, run_compare
from slamkit.experiments.summary import ANEES_LEGEND, ANEES_MARKS

ROOT = repository_root()
DATASETS = (
    "plaza1",
    "plaza2",
    "goats15",
    "goats16",
    "carpark",
    "sim-beacons",
    "sim-floor",
    "sim-pythonrobotics",
    "sim-webmap",
    "sim-large",
    "victoria-park",
)


def _cell(entry: dict[str, Any], dr_ate: float | None) -> str:
    m = entry["metrics"]
    if not entry["ok"]:
        return "failed"
    ate = m.get("ate_mean")
    mp = m.get("map_mean")
    text = "–" if ate is None else f"{ate['mean']:.3g}"
    text += " / " + ("–" if mp is None else f"{mp['mean']:.3g}")
    verdict = entry.get("anees_bounds")
    if verdict is not None:
        text += " " + ANEES_MARKS[verdict["mark"]]
    if ate is not None and dr_ate is not None and ate["mean"] > dr_ate:
        text += " ✗"
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--datasets", nargs="+", default=list(DATASETS))
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument(
        "--runs-of",
        nargs="*",
        default=["victoria-park=1", "sim-large=1"],
        help="NAME=M: another number of runs for one dataset",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--work", default=str(ROOT / "runs" / "defaults"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "defaults.md"))
    args = ap.parse_args(argv)
    runs_of = {k: int(v) for k, _, v in (s.partition("=") for s in args.runs_of)}
    header = stamp(["python", "benchmarks/bench_defaults.py", *sys.argv[1:]]).header()
    summaries: dict[str, dict[str, Any]] = {}
    per_run: dict[str, dict[str, dict[int, float]]] = {}
    missing = []
    for name in args.datasets:
        if not get(name).available():
            missing.append(name)
            continue
        runs = runs_of.get(name, args.runs)
        cfg = CompareConfig(dataset=name, runs=runs, seed=args.seed, workers=1, figures=False)
        print(f"== {name}: {runs} run(s)", flush=True)
        res = run_compare(cfg, Path(args.work) / name)
        summaries[name] = res.summary
        ates: dict[str, dict[int, float]] = {}
        with open(res.out / "results.csv", newline="") as f:
            for row in csv.DictReader(f):
                if row["status"] == "ok" and row.get("ate_mean"):
                    ates.setdefault(row["method"], {})[int(row["run"])] = float(row["ate_mean"])
        per_run[name] = ates
    names = list(summaries)
    methods: list[str] = ["dead-reckoning"]
    for s in summaries.values():
        methods += [m for m in s["methods"] if m not in methods]
    lines = [header, "", "# Every method on every shipped dataset at its defaults", ""]
    lines += [
        "`slamkit compare --dataset NAME --runs M --seed "
        f"{args.seed}` with no other option, for each dataset below; M = {args.runs} "
        f"(" + ", ".join(f"{k} {v}" for k, v in runs_of.items()) + "; a method that draws "
        "no random number on a recorded dataset runs once). Each cell: aligned ATE mean / map "
        "mean [m], the mean over the runs, then the ANEES marker; ✗: ATE above dead "
        "reckoning's on that dataset; blank: the method does not apply.",
        "",
        ANEES_LEGEND,
        "",
    ]
    if missing:
        lines += [f"Not here (data missing): {', '.join(missing)}.", ""]
    lines.append("| method | " + " | ".join(names) + " |")
    lines.append("|---|" + "---|" * len(names))
    for m in methods:
        cells = []
        for n in names:
            entry = summaries[n]["methods"].get(m)
            dr = summaries[n]["methods"].get("dead-reckoning", {}).get("metrics", {})
            dr_ate = (dr.get("ate_mean") or {}).get("mean")
            cells.append("" if entry is None else _cell(entry, dr_ate))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Runs whose ATE is below dead reckoning's on the same data (of the runs made):",
        "",
    ]
    lines.append("| method | " + " | ".join(names) + " |")
    lines.append("|---|" + "---|" * len(names))
    for m in methods[1:]:
        cells = []
        for n in names:
            dr_runs = per_run[n].get("dead-reckoning")
            mine = per_run[n].get(m)
            if not mine or not dr_runs:
                cells.append("")
                continue
            # run i against dead reckoning's run i (a simulated world draws new data per run),
            # or against its one run (recorded data: dead reckoning runs once)
            below = sum(a < dr_runs.get(i, dr_runs[min(dr_runs)]) for i, a in mine.items())
            cells.append(f"{below}/{len(mine)}")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    notes = [f"- {n}: {s['note']}" for n, s in summaries.items() if s.get("note")]
    if notes:
        lines += ["", "Notes of `slamkit compare`:", "", *notes]
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

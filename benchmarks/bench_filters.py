"""Filters benchmark (issue 5): speed on sim-pythonrobotics and Plaza1/2 accuracy.

Usage: python benchmarks/bench_filters.py [--seeds S] [--datasets plaza2 plaza1]
Writes benchmarks/results/filters-<date>.md and .json with the command and date inside.
Scores come from slamkit.evaluation.evaluate (aligned ate_mean / map_mean).

Timings on the shared machine are noisy; each speed row also gives the ratio to dead reckoning
on the same log in the same process (``ratio_dr``).

EKF configurations on Plaza (the honest protocol: chosen on one run, applied to the other):
``default`` is EKFConfig(); ``cal-plaza2`` was chosen by comparing a handful of settings on
Plaza2 (range_bias none/global/beacon, control σ (0.05, 0.01, 0.02) / (0.05, 0.01, 0.005) /
(0.02, 0.005, 0.005)), so its Plaza2 row is in-sample and only its Plaza1 row is a fair test.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

import numpy as np

from slamkit.datasets import load
from slamkit.evaluation import evaluate
from slamkit.experiments.methods import run_method

CONFIGS: dict[str, dict[str, object]] = {
    "default": {},
    "cal-plaza2": {"range_bias": "global", "control_sigmas": (0.02, 0.005, 0.005)},
}


def _score(log, est):  # type: ignore[no-untyped-def]
    m = evaluate(est, log)
    return {k: m.values.get(k) for k in ("ate_mean", "ate_rmse", "map_mean", "runtime_s")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--datasets", nargs="*", default=["plaza2", "plaza1"])
    ap.add_argument("--skip-speed", action="store_true")
    args = ap.parse_args()
    rows = []
    if not args.skip_speed:
        log = load("sim-pythonrobotics")
        for name in ("fastslam1", "fastslam2"):
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                run_method("dead-reckoning", log, seed=seed)
                dr = time.perf_counter() - t0
                t0 = time.perf_counter()
                est = run_method(name, log, seed=seed, options={"particles": 100})
                wall = time.perf_counter() - t0
                rows.append({"dataset": log.name, "method": name, "config": "particles=100",
                             "seed": seed, "wall_s": wall, "ratio_dr": wall / dr,
                             **_score(log, est)})  # fmt: skip
    for ds in args.datasets:
        log = load(ds)
        runs = [("dead-reckoning", "default", {}, 1)]
        runs += [("ekf", c, o, 1) for c, o in CONFIGS.items()]
        runs += [("ro-fastslam", "default", {}, args.seeds)]
        for name, cname, opts, seeds in runs:
            for seed in range(seeds):
                t0 = time.perf_counter()
                est = run_method(name, log, seed=seed, options=dict(opts))
                wall = time.perf_counter() - t0
                rows.append({"dataset": ds, "method": name, "config": cname, "seed": seed,
                             "wall_s": wall, **_score(log, est)})  # fmt: skip
    date = datetime.datetime.now().isoformat(timespec="seconds")
    cmd = "python " + " ".join(sys.argv)
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    stem = out / f"filters-{date[:10]}"
    doc = {"command": cmd, "date": date, "configs": CONFIGS, "rows": rows}
    stem.with_suffix(".json").write_text(json.dumps(doc, indent=1, default=float))
    lines = [f"# filters benchmark\n\ncommand: `{cmd}`  \ndate: {date}\n",
             f"EKF configs: `{json.dumps(CONFIGS)}` (cal-plaza2 chosen on Plaza2)\n",
             "| dataset | method | config | seed | wall s | ×DR | ate_mean | ate_rmse | map_mean |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        f = lambda v: "—" if v is None else f"{v:.3f}"  # noqa: E731
        lines.append(f"| {r['dataset']} | {r['method']} | {r['config']} | {r['seed']} | "
                     f"{r['wall_s']:.2f} | {f(r.get('ratio_dr'))} | {f(r['ate_mean'])} | "
                     f"{f(r['ate_rmse'])} | {f(r['map_mean'])} |")  # fmt: skip
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["dataset"], r["method"], r["config"]), []).append(r)
    lines += ["", "| dataset | method | config | runs | wall s mean | ate_mean mean ± sd | "
              "map_mean mean ± sd |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for (ds, name, cname), rs in groups.items():
        a = np.array([r["ate_mean"] for r in rs], float)
        m = np.array([np.nan if r["map_mean"] is None else r["map_mean"] for r in rs], float)
        w = np.mean([r["wall_s"] for r in rs])
        lines.append(f"| {ds} | {name} | {cname} | {len(rs)} | {w:.2f} | {a.mean():.3f} ± {a.std():.3f} | "
                     f"{np.nanmean(m):.3f} ± {np.nanstd(m):.3f} |")  # fmt: skip
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

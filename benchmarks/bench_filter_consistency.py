"""Filter consistency (issue 5): ANEES of the pose over seeded Monte Carlo runs against the
two-sided χ² bounds (DESIGN §3; seed 003 eq. 25).

Usage: python benchmarks/bench_filter_consistency.py [--ekf-runs 50] [--fs-runs 10]
       [--fs-particles 100 500] [--seconds 20]
Writes benchmarks/results/filter-consistency-<date>.md, .json (with the command and date) and,
for the FastSLAM 2.0 curves, .npz (ANEES per step, the bounds).

- **EKF** on ``sim-pythonrobotics`` (benign: bearing-range, known ids, the true noise declared),
  seeds 1000 … 1000 + runs − 1 of the simulator, one filter run each (seed 0): the time mean of
  the per-step ANEES and the fraction of steps whose ANEES lies inside the 95 % bounds (so about
  5 % of steps fall outside by chance even for a consistent filter).
- **FastSLAM 2.0** on the first ``--seconds`` s of ``sim-webmap`` (Bailey's map; needs the shared
  data folder: ``$SLAMKIT_SHARED_DATA`` or ``<repo>/../shared/data``) with 100 and 500
  particles: the ANEES curve against the bounds, the claim checked being seed 001 Fig. 3
  (FastSLAM loses consistency over time, more slowly with more particles).

Errors are taken without alignment (``alignment="none"``): the simulated runs start at the true
pose, so an alignment would hide the drift the covariance must account for.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
from pathlib import Path

import numpy as np

from slamkit.datasets import load
from slamkit.evaluation import chi2_bounds, evaluate
from slamkit.experiments.methods import run_method
from slamkit.experiments.runner import head
from slamkit.types import Log


def shared_data() -> Path:
    env = os.environ.get("SLAMKIT_SHARED_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"


def nees_series(method: str, log: Log, options: dict[str, object]) -> np.ndarray:
    est = run_method(method, log, seed=0, options=options)
    m = evaluate(est, log, alignment="none")
    assert m.series is not None and m.series.nees is not None
    return np.asarray(m.series.nees, dtype=float)


def anees_summary(nees: np.ndarray) -> dict[str, object]:
    runs = nees.shape[0]
    valid = np.isfinite(nees).all(0)
    an = nees[:, valid].mean(0)
    lo, hi = chi2_bounds(runs, 3)
    thirds = np.array_split(an, 3)
    return {
        "runs": runs,
        "steps_checked": int(valid.sum()),
        "steps_invalid": int((~valid).sum()),
        "bounds_95": [lo, hi],
        "anees_mean": float(an.mean()),
        "anees_median": float(np.median(an)),
        "anees_by_third": [float(t.mean()) for t in thirds],
        "frac_inside": float(((an >= lo) & (an <= hi)).mean()),
        "frac_above": float((an > hi).mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ekf-runs", type=int, default=50)
    ap.add_argument("--fs-runs", type=int, default=10)
    ap.add_argument("--fs-particles", type=int, nargs="*", default=[100, 500])
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    out: dict[str, object] = {}
    ekf = np.stack([nees_series("ekf", load("sim-pythonrobotics", seed=1000 + r), {})
                    for r in range(args.ekf_runs)])  # fmt: skip
    out["ekf/sim-pythonrobotics"] = anees_summary(ekf)
    curves: dict[str, np.ndarray] = {}
    data = shared_data()
    if args.fs_runs > 0 and data.is_dir():
        logs = []
        for r in range(args.fs_runs):
            full = load("sim-webmap", data_dir=data, seed=1000 + r)
            steps = int(np.searchsorted(full.times, full.times[0] + args.seconds))
            logs.append(head(full, max(steps, 1)))
        for p in args.fs_particles:
            nees = np.stack([nees_series("fastslam2", lg, {"particles": p}) for lg in logs])
            out[f"fastslam2-{p}/sim-webmap-{args.seconds:g}s"] = anees_summary(nees)
            valid = np.isfinite(nees).all(0)
            curves[f"anees_{p}"] = np.where(valid, nees.mean(0), np.nan)
            curves[f"times_{p}"] = logs[0].times[: nees.shape[1]]
    elif args.fs_runs > 0:
        out["fastslam2/sim-webmap"] = f"skipped: no shared data folder at {data}"
    date = datetime.datetime.now().isoformat(timespec="seconds")
    cmd = "python " + " ".join(sys.argv)
    res = Path(__file__).parent / "results"
    res.mkdir(exist_ok=True)
    stem = res / f"filter-consistency-{date[:10]}"
    stem.with_suffix(".json").write_text(
        json.dumps({"command": cmd, "date": date, "results": out}, indent=1, default=float)
    )
    if curves:
        lo, hi = chi2_bounds(args.fs_runs, 3)
        np.savez_compressed(stem.with_suffix(".npz"), lo=lo, hi=hi, **curves)
    lines = [f"# filter consistency (ANEES, 95 % χ² bounds)\n\ncommand: `{cmd}`  \ndate: {date}\n",
             "| case | runs | bounds | ANEES mean | median | by third of the run | inside | above |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for k, v in out.items():
        if isinstance(v, str):
            lines.append(f"| {k} | {v} | | | | | | |")
            continue
        b = v["bounds_95"]
        thirds = " / ".join(f"{t:.2f}" for t in v["anees_by_third"])  # type: ignore[attr-defined]
        lines.append(f"| {k} | {v['runs']} | {b[0]:.2f}-{b[1]:.2f} | {v['anees_mean']:.2f} | "  # type: ignore[index]
                     f"{v['anees_median']:.2f} | {thirds} | {v['frac_inside']:.2f} | "
                     f"{v['frac_above']:.2f} |")  # fmt: skip
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

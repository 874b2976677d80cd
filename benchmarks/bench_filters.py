"""Filters benchmark (issue 5): speed on sim-pythonrobotics and Plaza1/2 accuracy.

Usage: python benchmarks/bench_filters.py [--seeds S] [--datasets plaza2 plaza1]
Writes benchmarks/results/filters-<date>.md and .json with the command and date inside.
Scores come from slamkit.evaluation.evaluate (aligned ate_mean / map_mean).

Timings on the shared machine are noisy; each speed row also gives the ratio to dead reckoning
on the same log in the same process (``ratio_dr``).

Configurations on Plaza (the honest protocol: chosen on one run, applied to the other, in both
directions): ``default`` is the method's own defaults. ``cal-<run>`` is calibrated on ``<run>``
only, by :func:`calibrate`: the range bias's prior mean and the range σ are the mean and standard
deviation of ``r − ‖m − s‖`` on that run's ground truth, and the control noise is the one of
``CONTROL_GRID`` with the lowest aligned ``ate_mean`` of the method on that run (seed 0). The
calibrated config is then run on the *other* run (the fair row); its own run's row is in-sample
and is written too, marked ``(in-sample)``.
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

CONTROL_GRID: dict[str, dict[str, object]] = {
    "step": {},
    "metre-0.05": {"control_noise_unit": "metre", "control_sigmas": (0.05, 0.05, 0.01),
                   "control_floor_sigmas": (0.001, 0.001, 0.0001)},
    "metre-0.1": {"control_noise_unit": "metre", "control_sigmas": (0.1, 0.1, 0.02),
                  "control_floor_sigmas": (0.001, 0.001, 0.0001)},
}  # fmt: skip
BIAS_MODE = {"ekf": "global", "ro-fastslam": "particle"}
BIAS_SIGMA = 0.5  # prior σ of the bias round the calibrated mean [m]


def range_residuals(log):  # type: ignore[no-untyped-def]
    """``r − ‖m − s‖`` of every range on the log's ground truth (calibration only)."""
    from slamkit.models import RangeSensor

    m, t = log.measurements, log.truth
    s = RangeSensor(log.sensor_offset).sensor_pose(t.poses[m.pose_index])[:, :2]
    lm = np.array([t.landmarks[int(i)] for i in m.landmark_id])
    return m.range - np.linalg.norm(lm - s, axis=1)


def calibrate(method: str, log, particles: int | None) -> tuple[dict[str, object], list]:  # type: ignore[no-untyped-def]
    """A config for ``method`` chosen on ``log`` alone (see the module docstring)."""
    res = range_residuals(log)
    base: dict[str, object] = {"range_bias": BIAS_MODE[method], "range_bias_mean": float(res.mean()),
                               "range_bias_sigma": BIAS_SIGMA, "range_sigma": float(res.std())}  # fmt: skip
    if particles is not None:
        base["particles"] = particles
    trials = []
    for cname, ctrl in CONTROL_GRID.items():
        est = run_method(method, log, seed=0, options={**base, **ctrl})
        trials.append((evaluate(est, log).values["ate_mean"], cname))
    best = min(trials)[1]
    return {**base, **CONTROL_GRID[best]}, trials


def _score(log, est):  # type: ignore[no-untyped-def]
    m = evaluate(est, log)
    return {k: m.values.get(k) for k in ("ate_mean", "ate_rmse", "map_mean", "runtime_s")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--datasets", nargs="*", default=["plaza2", "plaza1"])
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--particles", type=int, default=100, help="ro-fastslam path particles")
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
    configs: dict[str, dict[str, object]] = {}
    calib_trials: dict[str, list] = {}
    logs = {ds: load(ds) for ds in args.datasets}
    for ds, log in logs.items():
        for method in ("ekf", "ro-fastslam"):
            p = args.particles if method == "ro-fastslam" else None
            configs[f"{method}/cal-{ds}"], calib_trials[f"{method}/cal-{ds}"] = calibrate(
                method, log, p
            )
    for ds, log in logs.items():
        runs: list[tuple[str, str, dict[str, object], int]] = [("dead-reckoning", "default", {}, 1)]
        for method, seeds in (("ekf", 1), ("ro-fastslam", args.seeds)):
            base = {"particles": args.particles} if method == "ro-fastslam" else {}
            runs.append((method, "default", base, seeds))
            for cal in logs:
                tag = f"cal-{cal}" + (" (in-sample)" if cal == ds else "")
                runs.append((method, tag, configs[f"{method}/cal-{cal}"], seeds))
        for name, cname, opts, seeds in runs:
            for seed in range(seeds):
                t0 = time.perf_counter()
                est = run_method(name, log, seed=seed, options=dict(opts))
                wall = time.perf_counter() - t0
                rows.append({"dataset": ds, "method": name, "config": cname, "seed": seed,
                             "wall_s": wall, **_score(log, est),
                             "bias": est.params.get("range_bias_estimate")})  # fmt: skip
    date = datetime.datetime.now().isoformat(timespec="seconds")
    cmd = "python " + " ".join(sys.argv)
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    stem = out / f"filters-{date[:10]}"
    doc = {"command": cmd, "date": date, "configs": configs, "calibration": calib_trials,
           "rows": rows}  # fmt: skip
    stem.with_suffix(".json").write_text(json.dumps(doc, indent=1, default=float))
    lines = [
        f"# filters benchmark\n\ncommand: `{cmd}`  \ndate: {date}\n",
        "Calibrated configs (chosen on the named run only; ate_mean of each control-noise "
        "candidate on that run in brackets):\n",
    ]
    for k, v in configs.items():
        trials = ", ".join(f"{c} {a:.3f}" for a, c in calib_trials[k])
        lines.append(f"- `{k}`: `{json.dumps(v, default=float)}` [{trials}]")
    lines += ["",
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

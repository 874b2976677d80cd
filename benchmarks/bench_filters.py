"""Filters benchmark (issue 5): speed on sim-pythonrobotics and Plaza1/2 accuracy.

Usage: python benchmarks/bench_filters.py [--seeds S] [--cal-seeds C] [--datasets plaza2 plaza1]
Writes benchmarks/results/filters-<date>[-<tag>].md and .json with the command and date inside.
Scores come from slamkit.evaluation.evaluate (aligned ate_mean / map_mean).

Timings on the shared machine are noisy; each speed row also gives the ratio to dead reckoning
on the same log in the same process (``ratio_dr``).

Range model. The range residuals on the ground truth are measured first (:func:`range_model`,
written to the output): a constant bias ``r − d`` has mean ~2.8-2.9 m and σ 1.15-1.57 m, but the
residual grows with the distance; the fit ``r = a d + c`` gives ``a ≈ 1.07``, ``c ≈ 0`` and
σ ≈ 0.55 m on both runs and every beacon (a 7 % scale error, Gaussian: kurtosis ≈ 3, so an
outlier gate has nothing to remove). The output also gives the gap between each range's time
and its pose's time, and the residual σ with the truth interpolated to the range's time (which
bounds what propagating the filter to the range's time could gain).

Configurations on Plaza (the honest protocol: chosen on one run, applied to the other, in both
directions): ``default`` is the method's own defaults. ``cal-<run>`` is calibrated on ``<run>``
only, by :func:`calibrate`: ``range_scale``, the range bias's prior mean and the range σ are the
least-squares fit ``r = a d + c`` on that run's ground truth and its residual σ; the control
noise, the bias mode and (ro-fastslam) a heading-rate bias are the grid point (``METHOD_GRID``,
``BIAS_GRID``) with the lowest mean of ``ate_mean + map_mean`` over ``--cal-seeds`` seeds of
the method on that run. ``cal-<run>-const`` is the same config with the previous session's constant-bias range model (scale 1, bias mean and
σ of ``r − d``), to show what the scale buys. A calibrated config runs on the *other* run (the
fair rows, ``--seeds`` seeds for the particle filter); its own run's row is in-sample and is
written too, marked ``(in-sample)``, with ``--cal-seeds`` seeds.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.datasets import load
from slamkit.evaluation import evaluate
from slamkit.experiments.methods import run_method
from slamkit.geometry import wrap
from slamkit.types import Log

CONTROL_GRID: dict[str, dict[str, object]] = {
    "step": {},
    "metre-0.05": {"control_noise_unit": "metre", "control_sigmas": (0.05, 0.05, 0.01),
                   "control_floor_sigmas": (0.001, 0.001, 0.0001)},
    "metre-0.1": {"control_noise_unit": "metre", "control_sigmas": (0.1, 0.1, 0.02),
                  "control_floor_sigmas": (0.001, 0.001, 0.0001)},
}  # fmt: skip
BIAS_GRID = {"ekf": ("global", "none"), "ro-fastslam": ("particle", "none")}
#: per-method grid: control noise names, and extra options. The per-step control noise
#: ("step") is left out for ro-fastslam: it scored 3.7 / 5.3 (range bias on Plaza1 / Plaza2,
#: ate + map) and 5.9 / 7.1 (none) in this benchmark's 1-seed grid, 2026-12-13T02:43. The
#: per-particle heading-rate bias (``heading_bias_sigma=0.01``, ``--heading-bias``) is off the
#: grid by default: in results/filters-2026-12-13-range-scale.md Plaza2's grid chose it and it
#: failed on Plaza1 (ate 17.4 ± 3.8 m over 20 seeds; in 9 no beacon ever entered, in the others
#: the map was ~31 m off; 15-20 m in Plaza1's own grid): the particles' heading spread grows
#: before the beacons are mapped, and the start-up filter on the mean pose stalls or misplaces
#: them.
METHOD_GRID: dict[str, tuple[tuple[str, ...], dict[str, dict[str, object]]]] = {
    "ekf": (("step", "metre-0.05", "metre-0.1"), {"": {}}),
    "ro-fastslam": (("metre-0.05", "metre-0.1"), {"": {}}),
}  # fmt: skip
HEADING_BIAS_GRID: dict[str, dict[str, object]] = {"hb0.01": {"heading_bias_sigma": 0.01}}
BIAS_SIGMA = 0.5  # prior σ of the bias round the calibrated mean [m]
GOALS = {  # issue 5: aligned ate_mean / map_mean
    ("plaza1", "ekf"): (0.9, 1.0),
    ("plaza2", "ekf"): (1.2, 1.2),
    ("plaza1", "ro-fastslam"): (0.8, 0.9),
    ("plaza2", "ro-fastslam"): (1.0, 1.0),
}


def range_model(log: Log) -> dict[str, Any]:
    """Range residuals on the log's ground truth (calibration and diagnostics only)."""
    from slamkit.models import RangeSensor

    m, t = log.measurements, log.truth
    assert t is not None
    s = RangeSensor(log.sensor_offset).sensor_pose(t.poses[m.pose_index])[:, :2]
    lm = np.array([t.landmarks[int(i)] for i in m.landmark_id])
    d = np.linalg.norm(lm - s, axis=1)
    A = np.column_stack([d, np.ones_like(d)])
    (a, c), *_ = np.linalg.lstsq(A, m.range, rcond=None)
    res = m.range - A @ (a, c)
    const = m.range - d
    # truth interpolated to the range's own time (positions only; the offset is 0 on Plaza)
    xi = np.interp(m.time, t.times, t.poses[:, 0])
    yi = np.interp(m.time, t.times, t.poses[:, 1])
    di = np.hypot(lm[:, 0] - xi, lm[:, 1] - yi)
    (ai, ci), *_ = np.linalg.lstsq(np.column_stack([di, np.ones_like(di)]), m.range, rcond=None)
    gap = np.abs(m.time - log.times[m.pose_index])
    speed = np.hypot(*np.diff(t.poses[:, :2], axis=0).T) / log.dt
    per_beacon = {}
    for b in np.unique(m.landmark_id):
        sel = m.landmark_id == b
        (ab, cb), *_ = np.linalg.lstsq(A[sel], m.range[sel], rcond=None)
        per_beacon[str(int(b))] = {"n": int(sel.sum()), "scale": float(ab), "offset": float(cb),
                                   "const_bias": float(const[sel].mean()),
                                   "sd_scale_fit": float((m.range[sel] - A[sel] @ (ab, cb)).std())}  # fmt: skip
    z = (res - res.mean()) / res.std()
    # odometry heading against the truth: drift rate (least squares on dt) and per-step spread
    dth = wrap(np.diff(t.poses[:, 2])) - log.controls[:, 2]
    drift = float(dth @ log.dt / (log.dt @ log.dt))
    return {
        "scale": float(a), "offset": float(c), "sd": float(res.std()),
        "const_bias": float(const.mean()), "const_sd": float(const.std()),
        "kurtosis": float((z**4).mean()), "frac_beyond_3sd": float((np.abs(z) > 3).mean()),
        "sd_interp_time": float((m.range - ai * di - ci).std()),
        "gap_mean_s": float(gap.mean()), "gap_max_s": float(gap.max()),
        "speed_mean": float(speed.mean()), "gap_times_speed_mean_m": float((gap * speed[
            np.minimum(m.pose_index, len(speed) - 1)]).mean()),
        "heading_drift_rad_s": drift, "heading_step_sd": float((dth - drift * log.dt).std()),
        "heading_drift_total_rad": float(dth.sum()),
        "per_beacon": per_beacon,
    }  # fmt: skip


def _score(log: Log, est: Any) -> dict[str, Any]:
    m = evaluate(est, log)
    return {k: m.values.get(k) for k in ("ate_mean", "ate_rmse", "map_mean", "runtime_s")}


def calibrate(
    method: str, log: Log, particles: int | None, seeds: int, rm: dict[str, Any]
) -> tuple[dict[str, object], dict[str, object], list[tuple[float, float, float, str]]]:
    """Config for ``method`` chosen on ``log`` alone (module docstring): returns the scaled
    config, the same with the constant-bias range model, and the grid's trials
    ``(criterion, ate_mean, map_mean, name)`` (means over the seeds)."""
    base: dict[str, object] = {"range_scale": rm["scale"], "range_bias_mean": rm["offset"],
                               "range_bias_sigma": BIAS_SIGMA, "range_sigma": rm["sd"]}  # fmt: skip
    if particles is not None:
        base["particles"] = particles
    n_seeds = seeds if method == "ro-fastslam" else 1
    trials = []
    controls, extras = METHOD_GRID[method]
    for bias in BIAS_GRID[method]:
        for cname in controls:
            for xname, extra in extras.items():
                opts = {**base, "range_bias": bias, **CONTROL_GRID[cname], **extra}
                sc = [_score(log, run_method(method, log, seed=s, options=opts))
                      for s in range(n_seeds)]  # fmt: skip
                a = float(np.mean([v["ate_mean"] for v in sc]))
                # a run that mapped no beacon has no map_mean: that grid point cannot be chosen
                m = float(np.mean([np.inf if v["map_mean"] is None else v["map_mean"] for v in sc]))
                trials.append((a + m, a, m, "/".join(filter(None, (bias, cname, xname)))))
    best = min(trials)[3].split("/")
    bias, cname = best[:2]
    xname = best[2] if len(best) > 2 else ""
    cfg = {**base, "range_bias": bias, **CONTROL_GRID[cname], **extras[xname]}
    const = {**cfg, "range_scale": 1.0, "range_bias_mean": rm["const_bias"],
             "range_sigma": rm["const_sd"]}  # fmt: skip
    if bias == "none":
        const["range_bias"] = BIAS_GRID[method][0]  # a constant-bias model needs its bias
    return cfg, const, trials


def _fmt(v: float | None) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{v:.3f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20, help="ro-fastslam seeds on the fair rows")
    ap.add_argument("--cal-seeds", type=int, default=3, help="seeds for grid, in-sample, default")
    ap.add_argument("--datasets", nargs="*", default=["plaza2", "plaza1"])
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--particles", type=int, default=100, help="ro-fastslam path particles")
    ap.add_argument("--tag", default="", help="suffix of the output file name")
    ap.add_argument("--heading-bias", action="store_true",
                    help="put ro-fastslam's heading-rate bias on the calibration grid")  # fmt: skip
    args = ap.parse_args()
    if args.heading_bias:
        METHOD_GRID["ro-fastslam"][1].update(HEADING_BIAS_GRID)
    rows = []
    if not args.skip_speed:
        log = load("sim-pythonrobotics")
        for name in ("fastslam1", "fastslam2"):
            for seed in range(args.cal_seeds):
                t0 = time.perf_counter()
                run_method("dead-reckoning", log, seed=seed)
                dr = time.perf_counter() - t0
                t0 = time.perf_counter()
                est = run_method(name, log, seed=seed, options={"particles": 100})
                wall = time.perf_counter() - t0
                rows.append({"dataset": log.name, "method": name, "config": "particles=100",
                             "seed": seed, "wall_s": wall, "ratio_dr": wall / dr,
                             **_score(log, est)})  # fmt: skip
    logs = {ds: load(ds) for ds in args.datasets}
    models = {ds: range_model(log) for ds, log in logs.items()}
    configs: dict[str, dict[str, object]] = {}
    calib_trials: dict[str, list] = {}
    for ds, log in logs.items():
        for method in ("ekf", "ro-fastslam"):
            p = args.particles if method == "ro-fastslam" else None
            cfg, const, trials = calibrate(method, log, p, args.cal_seeds, models[ds])
            configs[f"{method}/cal-{ds}"] = cfg
            configs[f"{method}/cal-{ds}-const"] = const
            calib_trials[f"{method}/cal-{ds}"] = trials
    for ds, log in logs.items():
        runs: list[tuple[str, str, dict[str, object], int]] = [("dead-reckoning", "default", {}, 1)]
        for method in ("ekf", "ro-fastslam"):
            pf = method == "ro-fastslam"
            base = {"particles": args.particles} if pf else {}
            runs.append((method, "default", base, args.cal_seeds if pf else 1))
            for cal in logs:
                if cal == ds:
                    tag = f"cal-{cal} (in-sample)"
                    runs.append((method, tag, configs[f"{method}/cal-{cal}"],
                                 args.cal_seeds if pf else 1))  # fmt: skip
                    continue
                runs.append((method, f"cal-{cal}", configs[f"{method}/cal-{cal}"],
                             args.seeds if pf else 1))  # fmt: skip
                runs.append((method, f"cal-{cal}-const", configs[f"{method}/cal-{cal}-const"],
                             args.cal_seeds if pf else 1))  # fmt: skip
        for name, cname, opts, seeds in runs:
            for seed in range(seeds):
                t0 = time.perf_counter()
                est = run_method(name, log, seed=seed, options=dict(opts))
                wall = time.perf_counter() - t0
                rows.append({"dataset": ds, "method": name, "config": cname, "seed": seed,
                             "wall_s": wall, **_score(log, est),
                             "bias": est.params.get("range_bias_estimate"),
                             "not_converged": est.params.get("beacons_not_converged")})  # fmt: skip
    date = datetime.datetime.now().isoformat(timespec="seconds")
    cmd = "python " + " ".join(sys.argv)
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    stem = out / (f"filters-{date[:10]}" + (f"-{args.tag}" if args.tag else ""))
    doc = {"command": cmd, "date": date, "range_models": models, "configs": configs,
           "calibration": calib_trials, "rows": rows}  # fmt: skip
    stem.with_suffix(".json").write_text(json.dumps(doc, indent=1, default=float))
    lines = [f"# filters benchmark\n\ncommand: `{cmd}`  \ndate: {date}\n",
             "## Range residuals on the ground truth (d = true sensor-beacon distance)\n",
             "| run | r = a d + c: a | c | σ | const r − d: mean | σ | kurtosis | >3σ | "
             "σ, truth at range time | range−pose gap mean / max s | × speed m |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for ds, rm in models.items():
        lines.append(f"| {ds} | {rm['scale']:.4f} | {rm['offset']:.3f} | {rm['sd']:.3f} | "
                     f"{rm['const_bias']:.3f} | {rm['const_sd']:.3f} | {rm['kurtosis']:.2f} | "
                     f"{rm['frac_beyond_3sd']:.4f} | {rm['sd_interp_time']:.3f} | "
                     f"{rm['gap_mean_s']:.3f} / {rm['gap_max_s']:.3f} | "
                     f"{rm['gap_times_speed_mean_m']:.3f} |")  # fmt: skip
    lines.append("\nOdometry heading against the truth (true − odometry heading increments):\n")
    for ds, rm in models.items():
        lines.append(f"- {ds}: drift {rm['heading_drift_rad_s']:.5f} rad/s (total "
                     f"{rm['heading_drift_total_rad']:.3f} rad over the run), per-step σ about "
                     f"it {rm['heading_step_sd']:.5f} rad")  # fmt: skip
    lines.append("\nPer beacon (a, c, σ of its own fit; constant bias):\n")
    for ds, rm in models.items():
        pb = ", ".join(f"{b}: a {v['scale']:.4f} c {v['offset']:.3f} σ {v['sd_scale_fit']:.3f} "
                       f"(const {v['const_bias']:.2f})" for b, v in rm["per_beacon"].items())  # fmt: skip
        lines.append(f"- {ds}: {pb}")
    lines += ["\n## Calibrated configs\n",
              "Chosen on the named run only; grid trials (bias mode/control noise: mean ate_mean "
              "+ map_mean = ate + map over the calibration seeds) in brackets.\n"]  # fmt: skip
    for k, v in configs.items():
        trials = calib_trials.get(k)
        t = "" if trials is None else " [" + ", ".join(
            f"{n} {c:.3f} = {a:.3f} + {m:.3f}" for c, a, m, n in trials) + "]"  # fmt: skip
        lines.append(f"- `{k}`: `{json.dumps(v, default=float)}`{t}")
    lines += ["\n## Runs\n",
              "| dataset | method | config | seed | wall s | ×DR | ate_mean | ate_rmse | map_mean |",
              "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['dataset']} | {r['method']} | {r['config']} | {r['seed']} | "
                     f"{r['wall_s']:.2f} | {_fmt(r.get('ratio_dr'))} | {_fmt(r['ate_mean'])} | "
                     f"{_fmt(r['ate_rmse'])} | {_fmt(r['map_mean'])} |")  # fmt: skip
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["dataset"], r["method"], r["config"]), []).append(r)
    lines += ["\n## Summary (mean ± sd over seeds, [min, max])\n",
              "| dataset | method | config | runs | wall s mean | ate_mean | map_mean | goal ate / map |",
              "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for (ds, name, cname), rs in groups.items():
        a = np.array([r["ate_mean"] for r in rs], float)
        m = np.array([np.nan if r["map_mean"] is None else r["map_mean"] for r in rs], float)
        w = np.mean([r["wall_s"] for r in rs])
        goal = GOALS.get((ds, name))
        g = "—" if goal is None else f"{goal[0]} / {goal[1]}"
        ms = "—" if np.isnan(m).all() else (f"{m.mean():.3f} ± {m.std():.3f} "
                                            f"[{m.min():.3f}, {m.max():.3f}]")  # fmt: skip
        lines.append(f"| {ds} | {name} | {cname} | {len(rs)} | {w:.2f} | {a.mean():.3f} ± "
                     f"{a.std():.3f} [{a.min():.3f}, {a.max():.3f}] | {ms} | {g} |")  # fmt: skip
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

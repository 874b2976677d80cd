"""Benchmark of the smoothers: accuracy on Plaza1/Plaza2, iSAM2 = SAM, Victoria Park, wall time
against a bare GTSAM loop doing the same updates in the same process.

Run: ``/work/venv/bin/python benchmarks/bench_smoothing.py [--quick]``; writes
``benchmarks/results/smoothing-<date>.md`` and ``.json`` with the command and date inside.

Configuration per dataset, chosen without the truth of the evaluation run (cross-calibration on the
*other* Plaza run, same robot and radios):

- control noise per metre travelled (``control_noise_unit="metre"``: a standing robot does not
  diffuse), floor σ (0.001, 0.001, 0.0001) per step, per-beacon bias; σ per metre picked by
  ``ate_mean`` on the other run from the grid σ_xy ∈ {0.03, 0.06, 0.12} × σ_θ ∈ {0.0025, 0.005,
  0.01} (the 0.12 row and Plaza1 at (0.06, 0.01) were not reached; measured: Plaza2 ate 0.338 /
  0.335 / 0.391 at σ_xy 0.03, 0.596 / 0.596 / 0.632 at 0.06; Plaza1 0.920 / 0.929 / 0.939 at 0.03,
  0.922 / 0.926 at 0.06). The previous helper's per-step grid gave Plaza1 0.914, Plaza2 0.676;
- the range-bias prior mean is the other run's measured mean range excess over the true distance
  (Plaza1: 2.79 m, Plaza2: 2.93 m) with σ 0.3 m; each beacon's bias is still estimated in the graph.

Victoria Park has no truth; SAM starts from growing prefixes (``initial="incremental"``) because
LM from dead reckoning stops in a worse basin. The iSAM2 wall time is compared with a bare GTSAM
loop replaying exactly the ``(factors, values)`` batches isam2 recorded (``isam2(record=...)``).

Consistency: ANEES of SAM over 50 seeded runs of sim-beacons (seeds 1000-1049) against the χ²
bounds, and NEES / CI of SAM on Plaza1/2.
"""

from __future__ import annotations

import datetime as _dt
import json
import sys
import time
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

import slamkit.datasets as ds
from slamkit.datasets.victoria_gtsam import load_victoria_gtsam
from slamkit.datasets.worlds import DEFAULT_BEACONS, beacon_field
from slamkit.evaluation import chi2_bounds, evaluate
from slamkit.smoothing import Isam2Config, SamConfig, isam2, sam
from slamkit.smoothing.graph import build_graph, build_problem
from slamkit.smoothing.isam2 import Update, isam2_params
from slamkit.smoothing.sam import incremental_initial, solve_batch
from slamkit.types import Estimate

CONFIGS: dict[str, dict[str, Any]] = {
    # chosen on Plaza2's truth (best Plaza2 ate_mean 0.335 in the per-metre grid), applied to Plaza1
    "plaza1": dict(
        control_sigmas=(0.03, 0.03, 0.005), control_noise_unit="metre",
        control_floor_sigmas=(0.001, 0.001, 0.0001), range_bias="beacon", bias_prior_mean=2.93,
        bias_prior_sigma=0.3, landmark_init="grid",
    ),
    # chosen on Plaza1's truth (best Plaza1 ate_mean 0.920 in the per-metre grid), applied to Plaza2
    "plaza2": dict(
        control_sigmas=(0.03, 0.03, 0.0025), control_noise_unit="metre",
        control_floor_sigmas=(0.001, 0.001, 0.0001), range_bias="beacon", bias_prior_mean=2.79,
        bias_prior_sigma=0.3, landmark_init="grid",
    ),
    # no truth: nothing to tune on; the incremental start because LM from dead reckoning stops in
    # a worse basin (total error ~1.0e5 against 2.3e3)
    "victoria-park-gtsam": dict(initial="incremental", initial_chunk=200),
}  # fmt: skip


def bare_sam(log: Any, cfg: SamConfig) -> float:
    """Seconds of GTSAM alone: the same optimiser on the same graph from the same start (the
    graph is built first, outside the clock; an incremental start's prefix solves are included,
    as the seconds GTSAM spent in them inside :func:`sam`)."""
    problem = build_problem(log, cfg)
    if cfg.initial == "incremental":
        t0 = time.perf_counter()
        graph, values, _ = incremental_initial(problem, cfg)
        t_prefix = time.perf_counter() - t0
    else:
        graph, values = build_graph(problem)
        t_prefix = 0.0
    t0 = time.perf_counter()
    solve_batch(graph, values, cfg, "bare")
    return time.perf_counter() - t0 + t_prefix


def bare_isam2(updates: list[Update], cfg: Isam2Config) -> float:
    """Seconds of GTSAM alone: the exact ``(factors, values)`` batches that :func:`isam2` handed to
    ``ISAM2.update`` (recorded by it), replayed on a fresh ISAM2 with the same parameters, with the
    same newest-pose read after each update and the same final relinearisation rounds."""
    isam = gtsam.ISAM2(isam2_params(cfg))
    t0 = time.perf_counter()
    for g, v, k in updates:
        isam.update(g, v)
        isam.calculateEstimatePose2(X(k))
    for _ in range(cfg.final_iterations):
        isam.update()
    isam.calculateEstimate()
    return time.perf_counter() - t0


def _online(est: Estimate) -> Estimate:
    assert est.online_poses is not None
    return Estimate(times=est.times, poses=est.online_poses, method="isam2-online")


def run(quick: bool) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in ("plaza2", "plaza1", "victoria-park-gtsam"):
        log = load_victoria_gtsam() if name.startswith("victoria") else ds.load(name)
        opts = dict(CONFIGS[name])
        sam_only = {k: opts.pop(k) for k in ("initial", "initial_chunk") if k in opts}
        every = 1 if name == "plaza2" and not quick else 10
        scfg = SamConfig(covariances="all" if log.truth is not None else "none", **opts, **sam_only)
        icfg = Isam2Config(covariances="none", update_every=every, **opts)
        t0 = time.perf_counter()
        s = sam(log, scfg)
        t_sam = time.perf_counter() - t0
        updates: list[Update] = []
        t0 = time.perf_counter()
        i = isam2(log, icfg, record=updates)
        t_isam = time.perf_counter() - t0
        scfg_nocov = SamConfig(covariances="none", **opts, **sam_only)
        t0 = time.perf_counter()
        sam(log, scfg_nocov)
        t_sam_nocov = time.perf_counter() - t0
        b_sam = bare_sam(log, scfg_nocov)
        b_isam = bare_isam2(updates, icfg)
        del updates
        d = np.linalg.norm(s.poses[:, :2] - i.poses[:, :2], axis=1)
        rec: dict[str, Any] = {
            "config": {
                k: list(v) if isinstance(v, tuple) else v for k, v in {**opts, **sam_only}.items()
            },
            "isam2_update_every": every,
            "sam_seconds_with_marginals": t_sam,
            "sam_seconds": t_sam_nocov,
            "isam2_seconds": t_isam,
            "bare_gtsam_lm_seconds": b_sam,
            "bare_gtsam_isam2_seconds": b_isam,
            "sam_ratio_vs_bare": t_sam_nocov / b_sam,
            "isam2_ratio_vs_bare": t_isam / b_isam,
            "isam2_vs_sam_max_pose_diff_m": float(d.max()),
            "sam_final_error": s.params["final_error"],
            "isam2_final_error": i.params.get("final_error"),
            "isam2_failure": i.params.get("failure"),
            "range_bias_estimate": s.params["range_bias_estimate"],
            "weak_landmarks": len(s.params["observability"]["weak"]),
        }
        if i.params.get("final_error") is not None:
            rec["final_error_rel_diff"] = (
                abs(i.params["final_error"] - s.params["final_error"]) / (s.params["final_error"])
            )
        if log.truth is not None:
            ms = evaluate(s, log, alignment="se2")
            mi = evaluate(i, log, alignment="se2")
            mo = evaluate(_online(i), log, alignment="se2")
            rec.update(
                {
                    "sam_ate_mean": ms.ate_mean,
                    "sam_map_mean": ms.map_mean,
                    "sam_nees_mean": getattr(ms, "nees_mean", None),
                    "sam_ci_mean": getattr(ms, "ci_mean", None),
                    "isam2_ate_mean": mi.ate_mean,
                    "isam2_map_mean": mi.map_mean,
                    "isam2_online_ate_mean": mo.ate_mean,
                }
            )
        out[name] = rec
        print(name, json.dumps(rec, default=float), flush=True)
    out["anees-sim-beacons"] = anees_report(10 if quick else 50)
    print("anees", json.dumps(out["anees-sim-beacons"], default=float), flush=True)
    return out


def anees_report(runs: int) -> dict[str, Any]:
    """ANEES of SAM's pose marginals over ``runs`` seeded runs of sim-beacons (range-only, 16
    beacons, true noise declared), against the two-sided χ² bounds (DESIGN §3), every 20th pose.

    Seed 003 Fig. 8 claims SAM stays consistent where filters do not; this measures it.
    """
    world = beacon_field(DEFAULT_BEACONS)
    traj = ds.drive(world)
    cfg = SamConfig(covariances="poses", covariance_stride=20)
    ests, logs = [], []
    for r in range(runs):
        log = ds.simulate(world, np.random.default_rng(1000 + r), seed=1000 + r, trajectory=traj)
        ests.append(sam(log, cfg))
        logs.append(log)
    per_run = [evaluate(e, lg, alignment="se2") for e, lg in zip(ests, logs, strict=True)]
    nees = np.stack([np.asarray(m.series.nees) for m in per_run])
    valid = np.isfinite(nees).all(0)
    an = nees[:, valid].mean(0)
    lo, hi = chi2_bounds(runs, 3)
    return {
        "world": world.name,
        "runs": runs,
        "seeds": [1000, 1000 + runs - 1],
        "poses_checked": int(valid.sum()),
        "anees_mean": float(an.mean()),
        "anees_median": float(np.median(an)),
        "chi2_bounds": [lo, hi],
        "frac_inside": float(((an >= lo) & (an <= hi)).mean()),
        "frac_above": float((an > hi).mean()),
        "ate_mean": float(np.mean([m.ate_mean for m in per_run])),
        "map_mean": float(np.mean([m.map_mean for m in per_run])),
        "map_median_of_runs": float(np.median([m.map_mean for m in per_run])),
        "ci_mean": float(np.mean([m.ci_mean for m in per_run])),
    }


def main() -> None:
    quick = "--quick" in sys.argv
    started = _dt.datetime.now().isoformat(timespec="seconds")
    res = run(quick)
    cmd = "/work/venv/bin/python benchmarks/bench_smoothing.py" + (" --quick" if quick else "")
    doc = {"command": cmd, "date": started, "results": res}
    outdir = Path(__file__).parent / "results"
    outdir.mkdir(exist_ok=True)
    stem = outdir / f"smoothing-{started[:10]}"
    stem.with_suffix(".json").write_text(json.dumps(doc, indent=2, default=float))
    lines = [f"# smoothing benchmark\n\ncommand: `{cmd}`  \ndate: {started}\n"]
    lines.append("| dataset | key | value |\n|---|---|---|")
    for name, rec in res.items():
        for k, v in rec.items():
            lines.append(
                f"| {name} | {k} | {v:.4g} |" if isinstance(v, float) else f"| {name} | {k} | {v} |"
            )
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

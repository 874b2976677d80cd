"""Does batch SAM reach a sensible minimum on GOATS from its default start (dead reckoning, beacons
by grid vote)? The check beside ``slamkit compare --dataset goats15/16``.

Per run: SAM from the default start, from the incremental start, with beacon re-votes, and, as a
diagnostic only, from a start that puts the beacons at the given positions mapped into the
odometry frame by the default solution's own landmark fit (the given beacons play no part in the
other starts). For each: the final error ``F = Σ ½‖e‖²`` against its expectation (half the
residual degrees of freedom, ``(m + 3K + 3 − 3(K+1) − 2B)/2``, if the stated noise is right), the
range residuals in units of the stated σ, the map error after the rigid fit (the evaluator's
``map_*``), and an anchored score of the trajectory: the RMS range residual [m] to the *given*
beacons after the rigid motion (3 parameters, fitted on all ranges) that best puts the estimated
trajectory in the beacons' frame; dead reckoning is scored the same way.

With ``--compare DIR`` (the output of ``slamkit compare --dataset goats15 --out DIR``,
repeatable) it instead breaks that sweep down per method: how many beacons each run mapped (a
map error over 2 beacons has 1 degree of freedom left after the fit, so runs are comparable
only at equal counts), the map error over the runs that mapped them all, and the anchored range
RMS of every stored trajectory.

Run: ``python benchmarks/bench_goats.py [--compare DIR ...]``; prints markdown tables.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from slamkit.datasets import load
from slamkit.evaluation import evaluate
from slamkit.experiments.benchstamp import stamp
from slamkit.geometry import SE2Alignment, inverse, transform_points
from slamkit.models.motion import cumulative_compose
from slamkit.smoothing import SamConfig, sam
from slamkit.smoothing.graph import build_graph, start_values
from slamkit.smoothing.problem import build_problem
from slamkit.smoothing.sam import solve_batch
from slamkit.smoothing.solution import read_landmarks, read_poses, total_error
from slamkit.types import Estimate, Log


def anchored_rms(log: Log, poses: np.ndarray) -> float:
    """RMS range residual [m] of ``poses`` to the given beacons after the best rigid motion."""
    m = log.measurements
    assert log.truth is not None
    b = np.array([log.truth.landmarks[int(i)] for i in m.landmark_id])
    best = None
    for th in np.linspace(-np.pi, np.pi, 24, endpoint=False):  # the fit is not convex in θ
        c = b.mean(0) - transform_points([0, 0, th], poses[:, :2].mean(0))

        def res(x: np.ndarray) -> np.ndarray:
            p = transform_points(x, poses[m.pose_index, :2])
            return np.hypot(*(p - b).T) - m.range

        r = least_squares(res, [c[0], c[1], th])
        if best is None or r.cost < best.cost:
            best = r
    assert best is not None
    return float(np.sqrt(np.mean(best.fun**2)))


def range_sigmas(log: Log, est: Estimate) -> float:
    m = log.measurements
    lm = np.array([est.landmarks[int(i)] for i in m.landmark_id])
    d = np.hypot(*(lm - est.poses[m.pose_index, :2]).T) - m.range
    return float(np.sqrt(np.mean(d**2)) / np.sqrt(log.R()[0, 0]))


def row(log: Log, label: str, est: Estimate, seconds: float) -> dict[str, Any]:
    K, B = log.num_steps, len(log.measurements.landmark_ids)
    dof = len(log.measurements) + 3 * K + 3 - 3 * (K + 1) - 2 * B
    F = est.params.get("final_error")
    ev = evaluate(est, log)
    return {
        "run": log.name,
        "start": label,
        "final_error": F,
        "2F/dof": None if F is None else 2 * F / dof,
        "range_rms_sigma": range_sigmas(log, est) if est.landmarks else None,
        "map_mean": ev.map_mean,
        "map_n": ev.map_n,
        "anchored_rms_m": anchored_rms(log, est.poses),
        "seconds": seconds,
    }


def from_given_beacons(log: Log, default: Estimate) -> tuple[Estimate, float]:
    """SAM started with the beacons at the given positions in the odometry frame (diagnostic)."""
    assert log.truth is not None
    ev = evaluate(default, log)
    to_truth = SE2Alignment(float(ev.align_theta), (float(ev.align_tx), float(ev.align_ty)))
    back = inverse(to_truth.as_pose)
    lms = {b: transform_points(back, p) for b, p in log.truth.landmarks.items()}
    config = SamConfig(covariances="none")
    t0 = time.perf_counter()
    problem = build_problem(log, config)
    graph, initial = build_graph(problem)
    dr = cumulative_compose(log.initial_pose, log.controls)
    start = Estimate(times=log.times, poses=dr, method="start", landmarks=lms)
    result, _ = solve_batch(graph, start_values(initial, problem, start), config, "diagnostic")
    est = Estimate(
        times=log.times,
        poses=read_poses(result, problem.kept),
        method="sam",
        landmarks=read_landmarks(result, problem.landmark_ids),
        params={"final_error": total_error(graph, result)},
    )
    return est, time.perf_counter() - t0


def _mean_std(values: list[float]) -> str:
    if not values:
        return "–"
    spread = f" ± {np.std(values, ddof=1):.2g}" if len(values) > 1 else ""
    return f"{np.mean(values):.3g}{spread}"


def compare_breakdown(out: Path) -> None:
    """The per-method table of a ``slamkit compare`` folder on a GOATS run (see the docstring)."""
    rows = list(csv.DictReader((out / "results.csv").open()))
    log = load(rows[0]["dataset"])
    assert log.truth is not None
    B = len(log.truth.landmarks)
    print(f"\n{log.name} ({B} beacons), {out}\n")
    print(
        "| method | runs | beacons mapped: runs | map_mean, all runs [m] | map_mean, runs mapping "
        "all beacons [m] | anchored range RMS [m] | runtime [s] |"
    )
    print("|---|---:|---|---:|---:|---:|---:|")
    for m in dict.fromkeys(r["method"] for r in rows):
        ok = [r for r in rows if r["method"] == m and r["status"] == "ok"]
        n = [int(r["map_n"]) if r["map_n"] else 0 for r in ok]
        err = [float(r["map_mean"]) for r in ok if r["map_mean"]]
        full = [float(r["map_mean"]) for r, k in zip(ok, n, strict=True) if k == B]
        stored = sorted((out / "estimates" / m).glob("*.npz"))
        anchored = [anchored_rms(log, Estimate.load(f).poses) for f in stored]
        counts = ", ".join(f"{k}: {n.count(k)}" for k in sorted(set(n), reverse=True))
        print(
            f"| {m} | {len(ok)} | {counts} | {_mean_std(err)} | {_mean_std(full)} ({len(full)}) "
            f"| {_mean_std(anchored)} | {_mean_std([float(r['runtime_s']) for r in ok])} |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", action="append", type=Path, default=[], metavar="DIR")
    args = ap.parse_args()
    if args.compare:
        print(stamp(sys.argv).header())
        for out in args.compare:
            compare_breakdown(out)
        return
    rows: list[dict[str, Any]] = []
    for name in ("goats15", "goats16"):
        log = load(name)
        dr = cumulative_compose(log.initial_pose, log.controls)
        rows.append(
            {
                "run": name,
                "start": "dead reckoning (no SAM)",
                "anchored_rms_m": anchored_rms(log, dr),
            }
        )
        base = SamConfig(covariances="none")
        default = None
        for label, cfg in (
            ("default (dead reckoning + grid)", base),
            ("initial=incremental", dataclasses.replace(base, initial="incremental")),
            ("revote_rounds=3", dataclasses.replace(base, revote_rounds=3)),
        ):
            t0 = time.perf_counter()
            est = sam(log, cfg)
            rows.append(row(log, label, est, time.perf_counter() - t0))
            default = default or est
        assert default is not None
        est, secs = from_given_beacons(log, default)
        rows.append(row(log, "diagnostic: beacons from the given ones", est, secs))
    keys = list(dict.fromkeys(k for r in rows for k in r))
    print(stamp(sys.argv).header() + "\n")
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        cells = []
        for k in keys:
            v = r.get(k)
            cells.append("–" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v))
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

"""Cost against size (seed 003 Fig. 7): per-step time of ``ekf`` and ``fastslam2`` against the
number of landmarks, and of ``fastslam2`` against the number of particles.

Usage: python benchmarks/bench_filter_cost.py [--landmarks 4 10 25 50 100 200] [--steps 100]
       [--particles 100] [--particle-scan 10 30 100 300 1000] [--scan-landmarks 50]
Writes benchmarks/results/filter-cost-<date>.md and .json with the command and date inside.

The world: a unicycle on a circle (1 m/s, 0.1 s steps) among ``n`` landmarks drawn uniformly in
a 40 m square (seeded); every landmark is observed (bearing-range, known ids) at pose 0, so the
whole map is in the state from the first step, and then the 4 nearest at every step. The cost
reported is the median of the method's own ``step_seconds`` (predict + updates + resampling of
one step) over the second half of the run. The slope of ``log t`` against ``log n`` over the
largest sizes is written beside each curve: the EKF's update touches the whole ``n × n``
covariance (O(n²) per step, seed 003 §3), FastSLAM's touches ``N`` particles' copies of the map
arrays (O(N n) in this vectorised form; O(N log n) with Montemerlo's tree, which is not
implemented).
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

import numpy as np

from slamkit.experiments.methods import run_method
from slamkit.models import BearingRangeSensor, UnicycleModel
from slamkit.types import Log, Measurements, MotionSpec, Truth


def cost_world(n_landmarks: int, steps: int, rng: np.random.Generator, k_obs: int = 4) -> Log:
    """The world of the module docstring (``k_obs`` nearest landmarks per step)."""
    lm = rng.uniform(-20.0, 20.0, (n_landmarks, 2))
    model, sensor, dt = UnicycleModel(), BearingRangeSensor(), 0.1
    sig_v, sig_w, sig_r, sig_b = 0.05, 0.02, 0.1, 0.02
    u_true = np.tile([1.0, 0.1], (steps, 1))
    u_meas = u_true + rng.standard_normal((steps, 2)) * [sig_v, sig_w]
    x0 = np.array([0.0, -10.0, 0.0])
    truth = model.integrate(x0, u_true, dt)
    d = np.linalg.norm(truth[1:, None, :2] - lm[None], axis=-1)  # (steps, n)
    near = np.argsort(d, axis=1)[:, : min(k_obs, n_landmarks)]
    k = np.concatenate([np.zeros(n_landmarks, np.int64), np.repeat(np.arange(1, steps + 1),
                        near.shape[1])])  # fmt: skip
    ids = np.concatenate([np.arange(n_landmarks), near.ravel()])
    z = sensor.h(truth[k], lm[ids]) + rng.standard_normal((len(k), 2)) * [sig_r, sig_b]
    times = np.arange(steps + 1) * dt
    return Log(
        name=f"cost-{n_landmarks}",
        times=times,
        controls=u_meas,
        motion=MotionSpec("velocity"),
        control_cov=np.diag([sig_v**2, sig_w**2]),
        measurements=Measurements(k, ids, z[:, 0], z[:, 1], times[k]),
        meas_cov=np.diag([sig_r**2, sig_b**2]),
        initial_pose=x0,
        initial_cov=np.eye(3) * 1e-12,
        truth=Truth(times, truth, {i: lm[i] for i in range(n_landmarks)}),
    )


def step_cost(method: str, log: Log, options: dict[str, object]) -> float:
    est = run_method(method, log, seed=0, options=options)
    secs = np.asarray(est.step_seconds)
    return float(np.median(secs[len(secs) // 2 :]))


def slope(x: list[int], t: list[float]) -> float:
    """Least-squares slope of log t against log x over the upper half of the sizes."""
    h = min(len(x) // 2, len(x) - 2)
    return float(np.polyfit(np.log(x[h:]), np.log(t[h:]), 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--landmarks", type=int, nargs="*", default=[4, 10, 25, 50, 100, 200])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--particle-scan", type=int, nargs="*", default=[10, 30, 100, 300, 1000])
    ap.add_argument("--scan-landmarks", type=int, default=50)
    args = ap.parse_args()
    rows: list[dict[str, object]] = []
    curves: dict[str, tuple[list[int], list[float]]] = {"ekf": ([], []), "fastslam2": ([], [])}
    for n in args.landmarks:
        log = cost_world(n, args.steps, np.random.default_rng(n))
        for method, opts in (("ekf", {}), ("fastslam2", {"particles": args.particles})):
            t = step_cost(method, log, opts)
            curves[method][0].append(n)
            curves[method][1].append(t)
            rows.append({"scan": "landmarks", "method": method, "landmarks": n,
                         "particles": opts.get("particles"), "step_ms": 1e3 * t})  # fmt: skip
    scan_x: list[int] = []
    scan_t: list[float] = []
    log = cost_world(args.scan_landmarks, args.steps, np.random.default_rng(args.scan_landmarks))
    for p in args.particle_scan:
        t = step_cost("fastslam2", log, {"particles": p})
        scan_x.append(p)
        scan_t.append(t)
        rows.append({"scan": "particles", "method": "fastslam2", "landmarks": args.scan_landmarks,
                     "particles": p, "step_ms": 1e3 * t})  # fmt: skip
    slopes = {m: slope(*c) for m, c in curves.items() if len(c[0]) >= 2}
    slopes["fastslam2 vs particles"] = slope(scan_x, scan_t) if len(scan_x) >= 2 else float("nan")
    date = datetime.datetime.now().isoformat(timespec="seconds")
    cmd = "python " + " ".join(sys.argv)
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    stem = out / f"filter-cost-{date[:10]}"
    stem.with_suffix(".json").write_text(
        json.dumps({"command": cmd, "date": date, "rows": rows, "loglog_slopes": slopes}, indent=1)
    )
    lines = [f"# filter cost against size (seed 003 Fig. 7)\n\ncommand: `{cmd}`  \ndate: {date}\n",
             "Median per-step time (ms) over the second half of each run.\n",
             "| scan | method | landmarks | particles | step ms |", "|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['scan']} | {r['method']} | {r['landmarks']} | {r['particles'] or '—'} "
                     f"| {r['step_ms']:.3f} |")  # fmt: skip
    lines += ["", "log-log slope over the upper half of the sizes (2 = quadratic, 1 = linear):", ""]
    lines += [f"- {k}: {v:.2f}" for k, v in slopes.items()]
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

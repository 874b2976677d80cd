"""Issue 5 speed goal: FastSLAM 1.0 and 2.0 on sim-pythonrobotics (100 particles, 500 steps,
8 landmarks) in ≤ 0.5 s wall each.

The machine is shared, so the speed is reported as a ratio against earlier code measured in the
same process, interleaved: each baseline is ``slamkit/filtering/fastslam.py`` at a git revision
``--baseline`` (repeatable; loaded from ``git show`` as a separate module, with the current
sensor and motion models). ATE RMSE of every variant is reported too, over the same seeds: the
implementations differ by rounding and, since 2f3be6a, by the square root used to draw the
FastSLAM 2.0 proposal (the same distribution, different samples), so RMSE is compared as a mean
over the seeds.

Usage::

    python benchmarks/bench_fastslam_speed.py --runs 10 --baseline 9b68fbc --baseline 2f3be6a \
        --out benchmarks/results/fastslam-speed-2026-12-13b
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

import numpy as np

import slamkit.datasets as ds
from slamkit.evaluation import evaluate
from slamkit.filtering import fastslam as current

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _revision import module_at_revision, write_result

FASTSLAM = "slamkit/filtering/fastslam.py"

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument(
        "--baseline",
        action="append",
        default=None,
        help="git revision of fastslam.py to compare with (repeatable)",
    )
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    log = ds.load("sim-pythonrobotics", seed=0)
    revs = args.baseline or ["2f3be6a"]
    impls = {rev: module_at_revision(FASTSLAM, rev) for rev in revs}
    impls["current"] = current
    rows = []
    for variant in ("1.0", "2.0"):
        times: dict[str, list[float]] = {k: [] for k in impls}
        ate: dict[str, list[float]] = {k: [] for k in impls}
        for mod in impls.values():  # warm-up
            mod.run_fastslam(log, np.random.default_rng(0),
                             mod.FastSLAMConfig(particles=args.particles, variant=variant))  # fmt: skip
        for seed in range(args.runs):  # interleaved, so all see the same machine load
            for name, mod in impls.items():
                cfg = mod.FastSLAMConfig(particles=args.particles, variant=variant)
                t0 = time.perf_counter()
                est = mod.run_fastslam(log, np.random.default_rng(seed), cfg)
                times[name].append(time.perf_counter() - t0)
                ate[name].append(float(evaluate(est, log).to_dict()["ate_rmse"]))
        c = np.array(times["current"])
        for name in impls:
            t = np.array(times[name])
            rows.append({
                "variant": variant, "code": name,
                "s_median": float(np.median(t)), "s_min": float(t.min()), "s_max": float(t.max()),
                "current_speedup_median_of_ratios": float(np.median(t / c)),
                "ate_rmse_mean": float(np.mean(ate[name])),
                "ate_rmse_std": float(np.std(ate[name], ddof=1)) if args.runs > 1 else 0.0,
                "times": t.tolist(), "ate": ate[name],
            })  # fmt: skip
    cmd = "python " + " ".join(sys.argv)
    lines = [
        "# FastSLAM speed on sim-pythonrobotics (issue 5)",
        "",
        f"Command: `{cmd}`  ",
        f"Date: {datetime.datetime.now().isoformat(timespec='seconds')}  ",
        f"{args.particles} particles, {log.num_steps} steps, seeds 0-{args.runs - 1}; baselines = "
        f"fastslam.py at {', '.join(revs)}, run interleaved with the current code in the same "
        "process (shared 2-core machine: absolute times vary with load, the ratio less so). "
        "Wall time of `run_fastslam` per run.",
        "",
        "| variant | code | s (median) | s min-max | current speed-up over it (median of "
        "per-seed ratios) | ATE RMSE mean ± sd over seeds |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['code']} | {r['s_median']:.3f} | "
            f"{r['s_min']:.3f}-{r['s_max']:.3f} | "
            f"{r['current_speedup_median_of_ratios']:.2f}× | "
            f"{r['ate_rmse_mean']:.4f} ± {r['ate_rmse_std']:.4f} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    write_result(args.out, text, {"command": cmd, "rows": rows})


if __name__ == "__main__":
    main()

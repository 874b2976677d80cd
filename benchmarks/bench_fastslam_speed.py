"""Issue 5 speed goal: FastSLAM 1.0 and 2.0 on sim-pythonrobotics (100 particles, 500 steps,
8 landmarks) in ≤ 0.5 s wall each.

The machine is shared, so the speed is reported as a ratio against the pre-change code measured
in the same process, interleaved: the baseline is ``slamkit/filtering/fastslam.py`` at git
revision ``--baseline`` (loaded from ``git show`` as a separate module). ATE RMSE of both is
reported too (the same seeds; the two differ only by rounding, amplified by resampling).

Usage::

    python benchmarks/bench_fastslam_speed.py --runs 5 --out benchmarks/results/fastslam-speed-2026-12-13
"""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

import slamkit.datasets as ds
from slamkit.evaluation import evaluate
from slamkit.filtering import fastslam as current

ROOT = Path(__file__).resolve().parents[1]


def load_baseline(rev: str) -> types.ModuleType:
    src = subprocess.run(
        ["git", "show", f"{rev}:slamkit/filtering/fastslam.py"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    mod = types.ModuleType("_fastslam_baseline")
    sys.modules[mod.__name__] = mod  # dataclasses look their module up
    exec(compile(src, f"fastslam.py@{rev}", "exec"), mod.__dict__)
    return mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--baseline", default="9b68fbc")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    log = ds.load("sim-pythonrobotics", seed=0)
    impls = {"baseline": load_baseline(args.baseline), "current": current}
    rows = []
    for variant in ("1.0", "2.0"):
        times: dict[str, list[float]] = {k: [] for k in impls}
        ate: dict[str, list[float]] = {k: [] for k in impls}
        for mod in impls.values():  # warm-up
            mod.run_fastslam(log, np.random.default_rng(0),
                             mod.FastSLAMConfig(particles=args.particles, variant=variant))  # fmt: skip
        for seed in range(args.runs):  # interleaved, so both see the same machine load
            for name, mod in impls.items():
                cfg = mod.FastSLAMConfig(particles=args.particles, variant=variant)
                t0 = time.perf_counter()
                est = mod.run_fastslam(log, np.random.default_rng(seed), cfg)
                times[name].append(time.perf_counter() - t0)
                ate[name].append(float(evaluate(est, log).to_dict()["ate_rmse"]))
        b, c = np.array(times["baseline"]), np.array(times["current"])
        rows.append({
            "variant": variant,
            "baseline_s_median": float(np.median(b)), "current_s_median": float(np.median(c)),
            "current_s_min": float(c.min()), "current_s_max": float(c.max()),
            "speedup_median_of_ratios": float(np.median(b / c)),
            "ate_rmse_baseline_mean": float(np.mean(ate["baseline"])),
            "ate_rmse_current_mean": float(np.mean(ate["current"])),
            "times_baseline": b.tolist(), "times_current": c.tolist(),
            "ate_baseline": ate["baseline"], "ate_current": ate["current"],
        })  # fmt: skip
    cmd = "python " + " ".join(sys.argv)
    lines = [
        "# FastSLAM speed on sim-pythonrobotics (issue 5)",
        "",
        f"Command: `{cmd}`  ",
        f"Date: {datetime.datetime.now().isoformat(timespec='seconds')}  ",
        f"{args.particles} particles, {log.num_steps} steps, seeds 0-{args.runs - 1}; baseline = "
        f"fastslam.py at {args.baseline}, run interleaved in the same process (shared 2-core "
        "machine: absolute times vary with load, the ratio less so).",
        "",
        "| variant | baseline s (median) | current s (median) | current min-max s | speed-up "
        "(median of per-seed ratios) | ATE RMSE baseline | ATE RMSE current |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['baseline_s_median']:.3f} | {r['current_s_median']:.3f} | "
            f"{r['current_s_min']:.3f}-{r['current_s_max']:.3f} | "
            f"{r['speedup_median_of_ratios']:.2f}× | {r['ate_rmse_baseline_mean']:.4f} | "
            f"{r['ate_rmse_current_mean']:.4f} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out is not None:
        args.out.with_suffix(".md").write_text(text)
        args.out.with_suffix(".json").write_text(
            json.dumps({"command": cmd, "rows": rows}, indent=1)
        )


if __name__ == "__main__":
    main()

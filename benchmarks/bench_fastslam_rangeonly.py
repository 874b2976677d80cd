"""Range-only data through FastSLAM 1.0 / 2.0 (issue 5): sim-beacons and Plaza1, the shared
beacon start-up of ``fastslam.py`` against an earlier revision of it, with dead reckoning, the
EKF and ro-fastslam on the same logs for reference.

Every variant runs on the same seeds; the table gives the mean and the spread of the aligned
``ate_mean`` and ``map_mean`` and how many beacons entered the map.

Usage::

    python benchmarks/bench_fastslam_rangeonly.py --seeds 3 --baseline 5fc92d7 \\
        --datasets sim-beacons plaza1:3000 plaza1 plaza2 --noise step metre-0.05 metre-0.1 \\
        --out benchmarks/results/fastslam-rangeonly-2026-12-13
    python benchmarks/bench_fastslam_rangeonly.py --seeds 3 --datasets plaza1 plaza2 \\
        --noise metre-0.05 metre-0.1 --calibrated --reference \\
        --out benchmarks/results/fastslam-rangeonly-calibrated-2026-12-13
"""

from __future__ import annotations

import argparse
import datetime
import sys
from pathlib import Path
from typing import Any

import numpy as np

import slamkit.datasets as ds
from slamkit.evaluation import evaluate
from slamkit.experiments.methods import run_method
from slamkit.experiments.runner import head
from slamkit.filtering import fastslam as current

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _revision import module_at_revision, write_result
from bench_filters import CONTROL_GRID, range_model

FASTSLAM = "slamkit/filtering/fastslam.py"

ROOT = Path(__file__).resolve().parents[1]
#: the control-noise grid of benchmarks/bench_filters.py (not chosen on these runs): the loader's
#: per-step σ, or σ per metre travelled plus a floor (odometry logs: Plaza)
NOISE: dict[str, dict[str, Any]] = dict(CONTROL_GRID)
#: the other Plaza run, whose ground truth the range model of a run is fitted on
OTHER_RUN = {"plaza1": "plaza2", "plaza2": "plaza1"}


def calibration(name: str) -> tuple[str, dict[str, float]]:
    """The range model r = a d + b + ε fitted on the *other* Plaza run's ground truth
    (bench_filters.py's ``range_model``; range_sigma: the fit's residual σ)."""
    other = OTHER_RUN[name]
    rm = range_model(ds.load(other))
    return f"cal-{other}", {"range_scale": rm["scale"], "range_bias_mean": rm["offset"],
                            "range_sigma": rm["sd"]}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--baseline", default="5fc92d7", help="git revision of fastslam.py")
    ap.add_argument("--datasets", nargs="+", default=["sim-beacons", "plaza1:3000", "plaza1"],
                    help="name or name:steps (a prefix)")  # fmt: skip
    ap.add_argument("--reference", nargs="*", default=["dead-reckoning", "ekf", "ro-fastslam"])
    ap.add_argument(
        "--noise",
        nargs="+",
        default=["step"],
        choices=sorted(NOISE),
        help="control-noise settings for the current code (bench_filters' grid)",
    )
    ap.add_argument(
        "--calibrated",
        action="store_true",
        help="also run the current code on Plaza with the other run's range model",
    )
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    base = module_at_revision(FASTSLAM, args.baseline)
    rows = []
    for spec in args.datasets:
        name, _, steps = spec.partition(":")
        log = ds.load(name, seed=0)
        if steps:
            log = head(log, int(steps))
        cases: list[tuple[str, object]] = []
        for variant in ("1.0", "2.0"):
            cases.append((f"fastslam{variant[0]} @ {args.baseline}", (base, variant, {})))
            for noise in args.noise:
                if noise != "step" and log.motion.kind != "odometry":
                    continue  # the grid's σ are for the odometry model's (dx, dy, dθ)
                label = f"fastslam{variant[0]} @ current" + (
                    "" if noise == "step" else f", {noise}"
                )
                cases.append((label, (current, variant, NOISE[noise])))
                if args.calibrated and name in OTHER_RUN:
                    tag, cal = calibration(name)
                    cases.append((f"{label}, {tag}", (current, variant, {**NOISE[noise], **cal})))
        cases += [(m, m) for m in args.reference]
        for label, what in cases:
            ate, mp, nb = [], [], []
            for seed in range(args.seeds):
                if isinstance(what, tuple):
                    mod, variant, kw = what
                    cfg = mod.FastSLAMConfig(particles=args.particles, variant=variant, **kw)
                    est = mod.run_fastslam(log, np.random.default_rng(seed), cfg)
                else:
                    est = run_method(str(what), log, seed, {})
                m = evaluate(est, log).to_dict()
                ate.append(float(m["ate_mean"]))
                mp.append(np.nan if m.get("map_mean") is None else float(m["map_mean"]))
                nb.append(len(est.landmarks))
                if label == "dead-reckoning":
                    break  # deterministic
            rows.append({"dataset": spec, "method": label, "ate_mean": ate, "map_mean": mp,
                         "beacons": nb})  # fmt: skip
            print(spec, label, np.mean(ate), np.nanmean(mp) if not np.isnan(mp).all() else "-",
                  np.mean(nb), flush=True)  # fmt: skip
    cmd = "python " + " ".join(sys.argv)
    lines = [
        "# Range-only data through FastSLAM 1.0 / 2.0 (issue 5)",
        "",
        f"Command: `{cmd}`  ",
        f"Date: {datetime.datetime.now().isoformat(timespec='seconds')}  ",
        f"{args.particles} particles, seeds 0-{args.seeds - 1} (dead reckoning: one run); "
        f"`@ {args.baseline}` is fastslam.py at that revision, `@ current` the working tree; "
        "aligned (SE(2)) `ate_mean` and `map_mean` in m, mean [min-max] over the seeds. "
        "`metre-*`: control noise per metre travelled (bench_filters' grid, both points shown, "
        "none selected); `cal-<run>`: the range model r = a d + b + ε fitted on the other run's "
        "ground truth (`range_scale`, `range_bias_mean`, `range_sigma`).",
        "",
        "| dataset | method | ate_mean | map_mean | beacons in map |",
        "|---|---|---|---|---|",
    ]

    def cell(v: list[float]) -> str:
        a = np.asarray(v, float)
        if np.isnan(a).all():
            return "–"
        return f"{np.nanmean(a):.2f} [{np.nanmin(a):.2f}-{np.nanmax(a):.2f}]"

    for r in rows:
        lines.append(f"| {r['dataset']} | {r['method']} | {cell(r['ate_mean'])} | "
                     f"{cell(r['map_mean'])} | {np.mean(r['beacons']):.1f} |")  # fmt: skip
    text = "\n".join(lines) + "\n"
    print(text)
    write_result(args.out, text, {"command": cmd, "rows": rows})


if __name__ == "__main__":
    main()

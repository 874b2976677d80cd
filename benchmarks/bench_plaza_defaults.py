"""How the Plaza runs' control noise and particle counts were chosen: each on the *other* run.

    python benchmarks/bench_plaza_defaults.py [--runs M] [--on RUN...] [--work DIR] [--out FILE]

For each Plaza run C (the *calibration* run) and the run T it calibrates, with the range model
fitted on C (what T is given, from C's truth), every filter (EKF, FastSLAM 1.0 / 2.0,
range-only FastSLAM, 100 path particles) runs ``M`` seeds on C for each candidate of
:data:`slamkit.datasets.plaza_calibration.CONTROL_GRID` (σ per metre travelled). The Log's
control noise for T is the candidate with the lowest mean ATE + map error of the EKF and
range-only FastSLAM on C; each particle filter's own is the candidate with its lowest ATE + map
error (a dataset setting of that method where it differs from the Log's). Then each particle
filter runs at 300 particles at its noise: the count with the lower mean ATE + map error on C
is T's. C's truth only scores; T's is never read.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from slamkit.datasets.plaza_calibration import CALIBRATED_ON, CONTROL_GRID, PLAZA_NOISE
from slamkit.experiments.benchstamp import repository_root, stamp
from slamkit.experiments.compare import CompareConfig, run_compare

ROOT = repository_root()
FILTERS = ("ekf", "fastslam1", "fastslam2", "ro-fastslam")
PARTICLE_FILTERS = ("fastslam1", "fastslam2", "ro-fastslam")


def _scores(folder: Path) -> dict[str, tuple[float, float]]:
    """Mean ATE and map error per method of one compare folder."""
    rows: dict[str, list[tuple[float, float]]] = {}
    with open(folder / "results.csv", newline="") as f:
        for r in csv.DictReader(f):
            if r["status"] == "ok":
                rows.setdefault(r["method"], []).append(
                    (float(r["ate_mean"]), float(r["map_mean"]))
                )
    return {m: tuple(np.mean(v, axis=0)) for m, v in rows.items()}  # type: ignore[misc]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--on", nargs="+", default=["plaza2", "plaza1"], help="calibration runs")
    ap.add_argument("--work", default=str(ROOT / "runs" / "plaza-defaults"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "plaza-defaults.md"))
    args = ap.parse_args(argv)
    lines = [stamp(["python", "benchmarks/bench_plaza_defaults.py", *sys.argv[1:]]).header(), ""]
    lines += ["# Plaza: control noise and particle counts, each chosen on the other run", ""]
    for cal in args.on:
        target = CALIBRATED_ON[cal]  # the run the choice is for
        noise = PLAZA_NOISE[target]
        base = {"range_scale": repr(noise.range_scale), "range_sigma": repr(noise.range_sigma)}
        lines += [f"## Chosen on {cal}, for {target}", ""]
        lines += ["| control σ per metre | " + " | ".join(FILTERS) + " |", "|---|" + "---|" * 4]
        scores = {}
        for sig in CONTROL_GRID:
            opts = {
                **base,
                "control_noise_unit": "metre",
                "control_sigmas": ",".join(map(str, sig)),
                "control_floor_sigmas": ",".join(map(str, noise.control_floor_sigmas or ())),
            }
            cfg = CompareConfig(
                dataset=cal,
                methods=FILTERS,
                runs=args.runs,
                figures=False,
                options={
                    m: {**opts, **({"particles": "100"} if m != "ekf" else {})} for m in FILTERS
                },
            )
            folder = Path(args.work) / f"{cal}-{'-'.join(map(str, sig))}"
            run_compare(cfg, folder)
            scores[sig] = s = _scores(folder)
            lines.append(
                f"| {sig} | " + " | ".join(f"{s[m][0]:.3f} / {s[m][1]:.3f}" for m in FILTERS) + " |"
            )
        log_sig = min(scores, key=lambda g: sum(sum(scores[g][m]) for m in ("ekf", "ro-fastslam")))
        own = {m: min(scores, key=lambda g, m=m: sum(scores[g][m])) for m in PARTICLE_FILTERS}
        lines += [
            "",
            f"The Log's control noise for {target}: {log_sig} per metre; each particle "
            f"filter's own: {own}.",
            "",
        ]
        counts = {100: {m: scores[own[m]][m] for m in PARTICLE_FILTERS}}
        big: dict[str, tuple[float, float]] = {}
        for m in PARTICLE_FILTERS:
            opts = {
                **base,
                "control_noise_unit": "metre",
                "particles": "300",
                "control_sigmas": ",".join(map(str, own[m])),
                "control_floor_sigmas": ",".join(map(str, noise.control_floor_sigmas or ())),
            }
            cfg = CompareConfig(
                dataset=cal, methods=(m,), runs=args.runs, figures=False, options={m: opts}
            )
            folder = Path(args.work) / f"{cal}-{m}-300"
            run_compare(cfg, folder)
            big[m] = _scores(folder)[m]
        counts[300] = big
        lines += [
            "| particles (at each filter's own noise) | " + " | ".join(PARTICLE_FILTERS) + " |",
            "|---|---|---|---|",
        ]
        for n, sc in counts.items():
            lines.append(
                f"| {n} | "
                + " | ".join(f"{sc[m][0]:.3f} / {sc[m][1]:.3f}" for m in PARTICLE_FILTERS)
                + " |"
            )
        chosen = {m: min(counts, key=lambda n, m=m: sum(counts[n][m])) for m in PARTICLE_FILTERS}
        lines += ["", f"Particles for {target}: {chosen}.", ""]
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Victoria Park: do a trunk's residuals differ between passes by more than within a pass?

A gate at the R the noise fit finds cures the simulated Victoria and breaks the real run at its
loop closures (docs/design.md, "An acceptance gate at the fitted R"); neither the residuals'
tails nor their lag-one tell the two apart. One candidate: errors that persist for a whole pass
(a trunk's detected centre moving with the side it is seen from), so that a loop's
re-observations are farther off than the within-pass scatter says.

For each run (the real ``victoria-park`` with the loader's joint laser calibration, and the
simulated Victoria of ``bench_victoria_sim_heading`` with its white errors), batch SAM on the
iSAM2 NN front end's ids (as ``run`` solves it; the simulation also on its true ids) gives the
residual of every associated row. A landmark's rows split into *passes* where consecutive
observations are more than ``--gap`` seconds apart. For every landmark with at least two passes
of at least ``--min-rows`` rows, per component (range, bearing), the ratio

    F = Σ_p n_p (m_p − m̄)² / (P − 1) / s²_within

(``m_p`` the pass means, ``m̄`` their row-weighted mean, ``s²_within`` the pooled within-pass
variance) is the one-way ANOVA statistic: ≈ 1 for independent errors, ≈ (1 + ρ)/(1 − ρ) for an
AR(1) error of lag-one ρ within passes (≈ 2.1 at Victoria's 0.35), and larger when the passes
themselves are offset. Reported: its median and quartiles over the landmarks, and the share of
landmarks above the F distribution's 99 % point. No GPS is read.

Run: ``/work/venv/bin/python benchmarks/bench_victoria_passes.py [--gap 30] [--min-rows 5]
[--seeds 1] [--tag T]``; writes ``benchmarks/results/victoria-passes-<date>[-T].md`` and
``.json`` after each run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import f as f_dist

from slamkit.association import pass_index
from slamkit.geometry import wrap
from slamkit.models.sensors import BearingRangeSensor
from slamkit.smoothing import Isam2Config, isam2, sam
from slamkit.smoothing.frontend import associations, with_associations
from slamkit.types import Estimate, Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _revision import run_record, write_result
from bench_hfslam_victoria import MAP_FILE, victoria_sim
from bench_realworld import CONFIGS, sam_on_ids_config, victoria_log
from bench_victoria_sim_heading import sim_base


def residuals(log: Log, est: Estimate) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of ``log`` whose landmark ``est`` has: their landmark ids, times and residuals
    ``z − h(pose, landmark)`` (range [m], bearing [rad] wrapped) at ``est``."""
    m = log.measurements
    ok = np.isin(m.landmark_id, np.fromiter(est.landmarks, np.int64))
    k = np.searchsorted(est.times, m.time[ok])
    if not np.allclose(est.times[np.minimum(k, len(est.times) - 1)], m.time[ok]):
        raise SystemExit("an associated row has no estimated pose at its time")
    lm = np.array([est.landmarks[int(i)] for i in m.landmark_id[ok]])
    z_hat = BearingRangeSensor(log.sensor_offset).h(est.poses[k], lm)
    nu = np.column_stack([m.range[ok] - z_hat[:, 0], wrap(m.bearing[ok] - z_hat[:, 1])])
    return m.landmark_id[ok], m.time[ok], nu


def pass_statistics(ids: np.ndarray, t: np.ndarray, nu: np.ndarray, gap: float,
                    min_rows: int) -> dict[str, Any]:  # fmt: skip
    """The one-way ANOVA ratio F of the module docstring, per landmark and component."""
    F: list[list[float]] = [[], []]
    above: list[list[bool]] = [[], []]
    n_pass = []
    pass_of, _ = pass_index(ids, t, gap)  # the simulator's split, so both count passes alike
    for lid in np.unique(ids):  # per landmark: a few hundred, each a handful of passes
        sel = np.flatnonzero(ids == lid)
        groups = [sel[pass_of[sel] == p] for p in np.unique(pass_of[sel])]
        groups = [g for g in groups if len(g) >= min_rows]
        if len(groups) < 2:
            continue
        n_pass.append(len(groups))
        n = np.array([len(g) for g in groups], float)
        for c in range(2):
            x = [nu[g, c] for g in groups]
            means = np.array([v.mean() for v in x])
            grand = float((n * means).sum() / n.sum())
            within = sum(float(((v - v.mean()) ** 2).sum()) for v in x) / (n.sum() - len(x))
            between = float((n * (means - grand) ** 2).sum()) / (len(x) - 1)
            ratio = between / within if within > 0 else np.inf
            F[c].append(ratio)
            above[c].append(ratio > f_dist.ppf(0.99, len(x) - 1, n.sum() - len(x)))
    out: dict[str, Any] = {"landmarks": len(n_pass),
                           "passes_median": float(np.median(n_pass)) if n_pass else None}  # fmt: skip
    for c, name in enumerate(("range", "bearing")):
        v = np.asarray(F[c])
        out[name] = {"F_q25": float(np.quantile(v, 0.25)), "F_median": float(np.median(v)),
                     "F_q75": float(np.quantile(v, 0.75)),
                     "share_above_F99": float(np.mean(above[c]))} if len(v) else {}  # fmt: skip
    return out


def markdown(header: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    lines = ["# Victoria Park: trunk residuals between passes against within a pass", "",
             f"Command: `{header['command']}`; run at {header['date']} at code revision "
             f"{header['revision']} on the shared 2-core machine. Passes split at gaps > "
             f"{header['gap']} s, at least {header['min_rows']} rows each; F ≈ 1 for independent "
             "errors, ≈ 2.1 for an AR(1) error of lag-one 0.35 within passes (module docstring).",
             "", "| run | ids | landmarks with ≥ 2 passes | passes (median) | range F q25 / median / "
             "q75 | range share > F₀.₉₉ | bearing F q25 / median / q75 | bearing share > F₀.₉₉ "
             "| CPU s |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        cells = [r["run"], r["ids"], str(r["landmarks"]), f"{r['passes_median']:g}"]
        for c in ("range", "bearing"):
            s = r[c]
            cells += [f"{s['F_q25']:.2f} / {s['F_median']:.2f} / {s['F_q75']:.2f}",
                      f"{100 * s['share_above_F99']:.1f} %"]  # fmt: skip
        cells.append(f"{r['cpu_s']:.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gap", type=float, default=30.0, help="seconds between passes")
    ap.add_argument("--min-rows", type=int, default=5)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1], help="simulated Victoria seeds")
    ap.add_argument("--skip-real", action="store_true", help="only the simulated runs")
    ap.add_argument(
        "--sim-pass-offset",
        type=float,
        default=0.0,
        metavar="SIGMA_M",
        help="the simulation's per-pass tree offsets (victoria_sim)",
    )
    ap.add_argument(
        "--true-ids-only",
        action="store_true",
        help="simulated runs on their true ids only (no iSAM2 front end)",
    )
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    path, header = run_record("victoria-passes", args.tag)
    header |= {"gap": args.gap, "min_rows": args.min_rows,
              "sim_pass_offset": args.sim_pass_offset}  # fmt: skip
    rows: list[dict[str, Any]] = []
    runs: list[tuple[str, Log]] = []
    if not args.skip_real:
        runs.append(("real victoria-park", victoria_log("laser", "laser")))
    if args.seeds:  # as bench_victoria_sim_heading builds it (its default true noise)
        raw = victoria_log("0")
        base = sim_base(raw)
        with np.load(MAP_FILE) as d:
            mp = {k: d[k] for k in d.files}
        for seed in args.seeds:  # the estimators' view: the loader's noise model
            sim = victoria_sim(base, mp, seed, pass_offset_sigma=args.sim_pass_offset)
            runs.append(
                (
                    f"simulated Victoria, seed {seed}",
                    sim.replace(control_cov=raw.control_cov, meas_cov=raw.meas_cov),
                )
            )
    for name, log in runs:
        c0 = time.process_time()  # a row's CPU: its SAM, and for NN ids the iSAM2 run before it
        known = log.truth is not None and bool((log.measurements.landmark_id >= 0).all())
        sets = [("true", log)] if known else []
        if not (known and args.true_ids_only):
            cfg = Isam2Config(**CONFIGS["victoria-park"], factorization="qr")  # type: ignore[arg-type]
            sets.insert(0, ("iSAM2 NN", with_associations(log, associations(isam2(log, cfg)))))
        for label, lg in sets:
            est = sam(lg, sam_on_ids_config("victoria-park"))
            stats = pass_statistics(*residuals(lg, est), args.gap, args.min_rows)
            rows.append({"run": name, "ids": label, **stats, "cpu_s": time.process_time() - c0})
            c0 = time.process_time()
            print(rows[-1], flush=True)
            write_result(path, markdown(header, rows), {**header, "rows": rows})


if __name__ == "__main__":
    main()

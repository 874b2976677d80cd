"""Victoria Park with noise levels the data choose: variance component estimation (issue 7).

The loader's noise (σ_v 0.5 m/s, σ_α 0.05 rad per 25 ms step, σ_r 1 m, σ_b 3°) is a convention.
The EKF's innovations already said R is ~3× too large in σ (NIS per dof 0.08-0.11,
``victoria-innovations-*``). Here the smoother's own residuals choose the scales of Q and R
(:func:`slamkit.smoothing.noise_fit.fit_noise_scales`: Förstner's iteration, no GPS), and the
same iSAM2 is run again with them:

1. iSAM2 with the NN front end and the loader's noise (``bench_realworld.CONFIGS``).
2. The fit on that run's associations (batch, started from its estimate): the scales per iteration,
   each group's χ², rows and redundancy, and the lag-one correlation of the measurement residuals
   (consecutive observations of one landmark; ≈ 0 for the white errors the fit assumes).
3. iSAM2 again, front end included, with the fitted ``control_scale`` and ``meas_scale``.
4. The fit again on the second run's associations (do the scales hold when the front end uses
   them?).
5. iSAM2 with the fitted scales in the factors but the loader's R in the association gates
   (``assoc_meas_scale=1``), and the fit again on its associations.
6. Batch SAM on each run's ids at its noise (``bench_realworld.SAM_EXTRA`` start), and on the
   first run's ids at the fitted noise: the weighting alone, associations held fixed
   (``--robust KERNEL...``: that SAM with each kernel too, right after step 2; ``--first-only``:
   stop after those rows).

``--accept-at-fitted`` replaces steps 3-6 by the converse of step 5: iSAM2 with the loader's noise
in the factors and in the new-landmark gate, and the *acceptance* gate at the fitted R
(``assoc_accept_scale`` = the fitted ``meas_scale``: a measurement pairs only where the residuals'
own scale says a right pairing lands; one between the two gates is rejected, not made a new
landmark); then the fit on its ids and batch SAM on them at the loader's noise.

``--passes GAP`` replaces steps 3-6 by the model the trunks' between-pass ANOVA points to
(``bench_victoria_passes.py``): per-pass landmark variables (``pass_offset_sigma``, passes split
at gaps > GAP s). The fit on the first run's ids gets a third group, the pass offsets' σ; batch SAM
on those ids with the fitted pass model (the weighting alone); iSAM2 again with it, front end
included (a new pass is gated with the offset's covariance added); the fit again on its ids; batch
SAM on them.

Every estimate is scored against the cleaned GPS after SE(2) alignment, after the fact; the GPS
plays no part in any choice.

Run: ``/work/venv/bin/python benchmarks/bench_victoria_noise.py [--steering-offset laser|RAD]
[--laser-yaw laser|RAD] [--quick] [--tag T] [--probes 100]`` (defaults: the loader's joint laser
calibration; ``--quick``: the first 300 s). Writes ``benchmarks/results/victoria-noise-<date>[-T].md``
and ``.json`` after every step.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.experiments.runner import head_seconds
from slamkit.smoothing import Isam2Config, SamConfig, isam2, sam
from slamkit.smoothing.frontend import associations, with_associations
from slamkit.smoothing.noise_fit import NoiseFit, fit_noise_scales
from slamkit.types import Estimate, Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_realworld import (
    CONFIGS,
    OUT,
    SAM_EXTRA,
    md_table,
    revision,
    row,
    steering_note,
    victoria_log,
)


def with_ids(log: Log, est: Estimate) -> Log:
    """The Log with the front end's ids of ``est`` as its landmark ids."""
    return with_associations(log, associations(est))


def fit_rows(label: str, fit: NoiseFit) -> list[str]:
    out = [f"### {label}", "",
           f"Converged: {fit.converged} after {len(fit.steps)} solves; traces "
           f"{'exact' if fit.exact_traces else 'by Hutchinson probes (± one standard error)'}. "
           f"Result: **control_scale {fit.control_scale:.4f}, meas_scale {fit.meas_scale:.4f}** "
           "(σ multipliers of the loader's Q and R).", "",
           "| solve | control_scale | meas_scale | odometry χ² / rows / r | measurement χ² / rows / r "
           "| χ²/r odometry | χ²/r measurement | lag-one ρ, measurements | rows beyond χ²(0.999) |",
           "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    if fit.pass_offset_sigma > 0:
        out[2] += f" Pass offsets: **σ_p {fit.pass_offset_sigma:.4f} m**."
        out[4] = out[4].replace(
            "| χ²/r odometry", "| pass χ² / rows / r | σ_p [m] | χ²/r pass | χ²/r odometry"
        )
        out[5] = "|---|---|---|---|---|---|---|---|---|---|---|---|"
    for i, s in enumerate(fit.steps):
        cells = []
        for g in ("odometry", "measurement", "pass"):
            if g not in s.rows:
                continue
            se = s.redundancy_se[g]
            cells.append(f"{s.chi2[g]:.1f} / {s.rows[g]} / {s.redundancy[g]:.1f}"
                         + (f" ± {se:.1f}" if se else ""))  # fmt: skip
        extra = (f"{cells[2]} | {s.pass_offset_sigma:.4f} | {s.variance_factor('pass'):.3f} | "
                 if "pass" in s.rows else "")  # fmt: skip
        out.append(f"| {i + 1} | {s.control_scale:.4f} | {s.meas_scale:.4f} | {cells[0]} | "
                   f"{cells[1]} | {extra}{s.variance_factor('odometry'):.3f} | "
                   f"{s.variance_factor('measurement'):.3f} | "
                   f"{s.lag_one.get('measurement', float('nan')):.3f} | "
                   f"{100 * s.tail.get('measurement', float('nan')):.2f} % |")  # fmt: skip
    return [*out, ""]


COLS = ["method", "control_scale", "meas_scale", "assoc_meas_scale", "assoc_accept_scale",
        "pass_offset_sigma", "ate_rmse", "ate_mean", "ate_max", "ate_rmse_raw",
        "landmarks", "landmarks_created", "rows_rejected", "wall_s", "cpu_s"]  # fmt: skip


def write(path: Path, header: dict[str, Any], rows: list[dict[str, Any]],
          fits: dict[str, NoiseFit]) -> None:  # fmt: skip
    path.with_suffix(".json").write_text(json.dumps(
        {**header, "rows": rows, "fits": {k: f.to_dict() for k, f in fits.items()}},
        indent=1, default=float) + "\n")  # fmt: skip
    lines = [f"# {header['title']}", "", f"Command: `{header['command']}`  ",
             f"Date: {header['date']}; code revision {header['revision']}; wall times under load "
             "from other sessions on the shared 2-core machine, `cpu_s` the process CPU seconds.",
             "", header["note"], "", "## Estimates against the cleaned GPS (SE(2)-aligned)", "",
             *md_table(COLS, rows)]  # fmt: skip
    lines += ["", "## The fits", ""]
    for label, fit in fits.items():
        lines += fit_rows(label, fit)
    lines += ["Settings (iSAM2; SAM adds `" + json.dumps(SAM_EXTRA) + "`):", "", "```",
              json.dumps(header["settings"], indent=1), "```", ""]  # fmt: skip
    path.with_suffix(".md").write_text("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steering-offset", default="laser")
    ap.add_argument("--laser-yaw", default="laser")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--tag", default="")
    ap.add_argument("--probes", type=int, default=100)
    ap.add_argument(
        "--robust",
        nargs="*",
        default=[],
        metavar="KERNEL",
        help="also SAM on the first run's ids at the fitted noise with each of these "
        "kernels on the measurement factors (huber, cauchy, tukey; default k)",
    )
    ap.add_argument("--first-only", action="store_true",
                    help="only steps 1-2 and the SAM rows on the first run's ids")  # fmt: skip
    ap.add_argument("--accept-at-fitted", action="store_true",
                    help="after step 2: the acceptance gate at the fitted R (module docstring)")  # fmt: skip
    ap.add_argument("--passes", type=float, default=None, metavar="GAP",
                    help="after step 1: the per-pass landmark model, passes split at gaps > GAP "
                    "s (module docstring)")  # fmt: skip
    args = ap.parse_args()
    log = victoria_log(args.steering_offset, args.laser_yaw)
    note = steering_note(log)
    if args.quick:
        log = head_seconds(log, 300.0)
    tag = (f"-{args.tag}" if args.tag else "") + ("-quick" if args.quick else "")
    path = OUT / f"victoria-noise-{_dt.date.today().isoformat()}{tag}"
    settings = CONFIGS["victoria-park"]
    header = {"title": "Victoria Park: iSAM2 with noise scales fitted to its own residuals",
              "command": "/work/venv/bin/python benchmarks/bench_victoria_noise.py "
              + " ".join(sys.argv[1:]), "date": _dt.datetime.now().isoformat(timespec="seconds"),
              "revision": revision(), "note": note, "settings": settings}  # fmt: skip
    rows: list[dict[str, Any]] = []
    fits: dict[str, NoiseFit] = {}
    rng = np.random.default_rng(0)
    graph_opts = {k: v for k, v in settings.items() if k != "association"}

    def emit(r: dict[str, Any]) -> None:
        rows.append(r)
        write(path, header, rows, fits)
        print(r["method"], f"{r.get('ate_rmse', float('nan')):.3f} m", flush=True)

    def timed(fn: Any, *a: Any) -> tuple[Any, float, float]:
        w, c = time.perf_counter(), time.process_time()
        out = fn(*a)
        return out, time.perf_counter() - w, time.process_time() - c

    def score(label: str, est: Estimate, wall: float, cpu: float, scales: dict[str, float]) -> None:
        emit({**row("victoria-park", label, est, log, wall), **scales, "cpu_s": cpu})

    def sam_row(label: str, est: Estimate, scales: dict[str, float], **extra: Any) -> None:
        """Batch SAM on ``est``'s ids at ``scales`` (``extra``: more SamConfig options)."""
        scfg = SamConfig(**graph_opts, **SAM_EXTRA, **scales, **extra)  # type: ignore[arg-type]
        s, w, c = timed(sam, with_ids(log, est), scfg)
        score(label, s, w, c, scales)

    def refit(label: str, est: Estimate, scales: dict[str, float]) -> NoiseFit:
        """The fit on ``est``'s ids, started from its estimate and ``scales``."""
        fit, w, _ = timed(lambda: fit_noise_scales(
            with_ids(log, est), SamConfig(**graph_opts, **scales), rng=rng,
            probes=args.probes, start=est))  # fmt: skip
        fits[f"{label} ({w:.0f} s wall)"] = fit
        write(path, header, rows, fits)
        return fit

    loader = {"control_scale": 1.0, "meas_scale": 1.0}
    cfg0 = Isam2Config(**settings)
    est0, w, c = timed(isam2, log, cfg0)
    score("isam2, loader noise", est0, w, c, loader)
    if args.passes is not None:
        start = {"pass_offset_sigma": 0.1, "pass_gap": args.passes}
        fit = refit("fit with pass offsets on the loader-noise run's ids", est0, start)
        model = {**fit.as_options(), "pass_gap": args.passes}
        sam_row("sam on the loader-noise run's ids, fitted pass model", est0, model)
        est1, w, c = timed(isam2, log, dataclasses.replace(cfg0, **model))
        score("isam2, fitted pass model (factors and gates)", est1, w, c, model)
        refit("fit with pass offsets on the pass-model run's ids", est1, model)
        sam_row("sam on the pass-model run's ids, fitted pass model", est1, model)
        print(path.with_suffix(".md").read_text())
        return
    fitted = refit("fit on the loader-noise run's ids", est0, {}).as_options()
    for kernel in args.robust:
        sam_row(f"sam on the loader-noise run's ids, fitted noise, {kernel}", est0, fitted,
                robust=kernel)  # fmt: skip
    if args.first_only:
        sam_row("sam on the loader-noise run's ids, fitted noise", est0, fitted)
        print(path.with_suffix(".md").read_text())
        return
    if args.accept_at_fitted:
        tight = {**loader, "assoc_accept_scale": fitted["meas_scale"]}
        est3, w, c = timed(isam2, log, dataclasses.replace(cfg0, **tight))
        score("isam2, loader noise, acceptance gate at the fitted R", est3, w, c, tight)
        refit("fit on the ids of the run that accepted at the fitted R", est3, {})
        sam_row("sam on the loader-noise run's ids", est0, loader)
        sam_row("sam on the fitted-R-accepting run's ids", est3, loader)
        print(path.with_suffix(".md").read_text())
        return
    est1, w, c = timed(isam2, log, dataclasses.replace(cfg0, **fitted))
    score("isam2, fitted noise", est1, w, c, fitted)
    refit("fit again on the fitted-noise run's ids, from its scales", est1, fitted)
    gated = {**fitted, "assoc_meas_scale": 1.0}
    est2, w, c = timed(isam2, log, dataclasses.replace(cfg0, **gated))
    score("isam2, fitted noise, gates at the loader's R", est2, w, c, gated)
    refit("fit again on the ids of the run that gated at the loader's R", est2, fitted)
    sam_row("sam on the loader-noise run's ids", est0, loader)
    sam_row("sam on the loader-noise run's ids, fitted noise", est0, fitted)
    sam_row("sam on the fitted-noise run's ids", est1, fitted)
    sam_row("sam on the loader-R-gated run's ids", est2, fitted)
    print(path.with_suffix(".md").read_text())


if __name__ == "__main__":
    main()

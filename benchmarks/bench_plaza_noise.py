"""CMU Plaza with noise scales fitted to the smoother's own residuals (the check beside Victoria).

Plaza's ids are known, so the fit (:func:`slamkit.smoothing.noise_fit.fit_noise_scales`) sees
no association choices. Per run: batch SAM at the Log's noise with the range scale calibrated on
the *other* run (as ``slamkit compare --calibrate-on``), the fit from that configuration, SAM
again at the fitted scales; ATE against the run's truth after SE(2) alignment (the truth plays
no part in the fit).

Run: ``/work/venv/bin/python benchmarks/bench_plaza_noise.py [--probes 100]``; writes
``benchmarks/results/plaza-noise-<date>.md`` and ``.json``.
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

import slamkit.datasets as ds
from slamkit.evaluation import evaluate
from slamkit.smoothing import SamConfig, sam
from slamkit.smoothing.graph import fit_range_model
from slamkit.smoothing.noise_fit import fit_noise_scales

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_realworld import OUT, md_table, revision


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--probes", type=int, default=100)
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    for run, other in (("plaza1", "plaza2"), ("plaza2", "plaza1")):
        log = ds.load(run)
        scale = fit_range_model(ds.load(other)).scale
        cfg = SamConfig(range_scale=scale, covariances="none")
        before = evaluate(sam(log, cfg), log).to_dict()["ate_rmse"]
        t0 = time.perf_counter()
        fit = fit_noise_scales(log, cfg, rng=np.random.default_rng(0), probes=args.probes)
        wall = time.perf_counter() - t0
        after = evaluate(sam(log, dataclasses.replace(cfg, **fit.as_options())), log).to_dict()
        last = fit.steps[-1]
        rows.append({"run": run, "range_scale_from": other, "range_scale": scale,
                     "ate_rmse_log_noise": before, "ate_rmse_fitted": after["ate_rmse"],
                     **fit.as_options(), "converged": fit.converged, "solves": len(fit.steps),
                     "redundancy": last.redundancy, "rows": last.rows,
                     "lag_one_measurement": last.lag_one.get("measurement"),
                     "fit_wall_s": wall, "fit": fit.to_dict()})  # fmt: skip
        print(run, f"{before:.3f} -> {after['ate_rmse']:.3f} m", fit.as_options(), flush=True)
    path = OUT / f"plaza-noise-{_dt.date.today().isoformat()}"
    cmd = "/work/venv/bin/python benchmarks/bench_plaza_noise.py " + " ".join(sys.argv[1:])
    stamp = _dt.datetime.now().isoformat(timespec="seconds")
    path.with_suffix(".json").write_text(
        json.dumps({"command": cmd, "date": stamp, "revision": revision(), "rows": rows},
                   indent=1, default=float) + "\n")  # fmt: skip
    cols = ["run", "range_scale", "ate_rmse_log_noise", "control_scale", "meas_scale",
            "ate_rmse_fitted", "converged", "solves", "lag_one_measurement", "fit_wall_s"]  # fmt: skip
    lines = ["# CMU Plaza: SAM with noise scales fitted to its own residuals", "",
             f"Command: `{cmd}`  ", f"Date: {stamp}; code revision {revision()}; shared 2-core "
             "machine (wall times under load).", "",
             "Range scale calibrated on the other run's truth; `control_scale` / `meas_scale` are "
             "σ multipliers of the Log's Q and R chosen by the fit (no truth); ATE RMSE [m] "
             "against the run's own truth after SE(2) alignment.", "",
             *md_table(cols, rows, digits=4)]  # fmt: skip
    lines += ["", "Redundancy / rows of the last solve: " + "; ".join(
        f"{r['run']}: odometry {r['redundancy']['odometry']:.1f} / {r['rows']['odometry']}, "
        f"measurement {r['redundancy']['measurement']:.1f} / {r['rows']['measurement']}"
        for r in rows), ""]  # fmt: skip
    path.with_suffix(".md").write_text("\n".join(lines))
    print(path.with_suffix(".md").read_text())


if __name__ == "__main__":
    main()

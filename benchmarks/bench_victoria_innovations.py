"""EKF-SLAM on Victoria Park: what the data say about a calibration, and what the GPS says.

Issue 7 left a puzzle: the steering offset calibrated from the laser (+5.5 mrad) improves dead
reckoning (93 → 35 m) and iSAM2 (2.17 → 1.85 m) but makes every filter worse (EKF 2.50 → 5.92 m).
This benchmark asks the EKF's own innovations, which need no GPS, which calibration and noise
setting fit the data better, and sets that beside the GPS error:

- **Own association** (``association="nn"``, as in ``bench_realworld_filters.py``): ATE against
  the cleaned GPS, and the innovation statistics the EKF records
  (:class:`slamkit.filtering.ekf.InnovationStats`: NIS per degree of freedom, mean −log p per
  update, mean and RMS of the range and bearing innovations).
- **Fixed association**: a likelihood compares two models of the *same* data only, and NN's
  pairing changes with the model. So the reference configuration's NN pairing (the first
  configuration given; rows whose landmark was later pruned dropped) is fixed as known ids and
  every configuration is run again with ``association="known"`` on those rows: its total
  −log-likelihood (the prediction-error decomposition) is then comparable across configurations.
- **Heading drift**: the estimate aligned on the GPS over windows of ``--window`` seconds; the
  rotation of each window's alignment minus the whole run's (mrad). A slowly turning map is the
  SLAM mode no innovation sees (the global heading is unobservable), and it is what an ATE over a
  300 m park punishes.

A configuration is ``STEER:YAW:SIGMA_R:SIGMA_B_DEG:SIGMA_V:SIGMA_STEER``: the Victoria loader's
``steering_offset`` (``laser`` or radians), a laser yaw added to every bearing [rad]
(the loader's ``laser_yaw``; ``laser`` with ``STEER`` ``laser``: both calibrated jointly from the
laser), the measurement σ (range
[m], bearing [°]) and the control σ (speed [m/s], steering [rad]); ``-`` keeps the loader's value
(σ_r 1 m, σ_b 3°, σ_v 0.5 m/s, σ_α 0.05 rad). The GPS enters only the ATE and drift columns.

Run: ``/work/venv/bin/python benchmarks/bench_victoria_innovations.py [--config C ...] [--tag T]``;
writes ``benchmarks/results/victoria-innovations-<date>[-T].md/json`` after every configuration.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import sys
import time
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.evaluation.trajectory import match_truth
from slamkit.filtering.ekf import EKFConfig, run_ekf
from slamkit.geometry import align_se2, wrap
from slamkit.types import Estimate, Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _revision import write_result
from bench_realworld import OUT, revision, row, victoria_log

HALF_PLANE = float(np.pi / 2)
DEFAULT_CONFIGS = (
    "0:0:-:-:-:-", "laser:0:-:-:-:-", "-0.002:0:-:-:-:-", "0:-0.02:-:-:-:-",
    "0.004:-0.02:-:-:-:-", "0:0:0.5:1.5:-:-", "laser:0:0.5:1.5:-:-",
)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Setting:
    """One parsed ``--config``: calibration and noise (None = the loader's value)."""

    text: str
    steer: str
    yaw: str
    sigma_r: float | None
    sigma_b: float | None
    sigma_v: float | None
    sigma_steer: float | None

    @classmethod
    def parse(cls, text: str) -> Setting:
        parts = text.split(":")
        if len(parts) != 6:
            raise SystemExit(f"--config {text!r}: expected STEER:YAW:SIGMA_R:SIGMA_B_DEG:SIGMA_V:"
                             "SIGMA_STEER")  # fmt: skip
        f = [None if p == "-" else float(p) for p in parts[2:]]
        return cls(text, parts[0], parts[1], f[0],
                   None if f[1] is None else float(np.deg2rad(f[1])), f[2], f[3])  # fmt: skip

    def ekf(self, log: Log, **kw: Any) -> EKFConfig:
        controls = None
        if self.sigma_v is not None or self.sigma_steer is not None:
            q = np.sqrt(np.diag(log.control_cov if log.control_cov.ndim == 2 else
                                log.control_cov[0]))  # fmt: skip
            controls = (q[0] if self.sigma_v is None else self.sigma_v,
                        q[1] if self.sigma_steer is None else self.sigma_steer)  # fmt: skip
        return EKFConfig(range_sigma=self.sigma_r, bearing_sigma=self.sigma_b,
                         control_sigmas=controls, **kw)  # fmt: skip


def heading_drift(est: Estimate, log: Log, window: float) -> dict[str, Any]:
    """Rotation [mrad] of each window's SE(2) alignment onto the GPS, minus the whole run's."""
    assert log.truth is not None
    m = match_truth(est, log.truth)
    whole = align_se2(m.est[:, :2], m.true[:, :2]).theta
    t0 = float(log.times[0])
    edges = np.arange(0.0, float(log.times[-1]) - t0 + window, window)
    out = []
    for a, b in pairwise(edges):
        sel = (m.times - t0 >= a) & (m.times - t0 < b)
        if sel.sum() < 20:
            out.append(None)
            continue
        out.append(round(1000.0 * float(wrap(align_se2(m.est[sel, :2], m.true[sel, :2]).theta
                                             - whole)), 2))  # fmt: skip
    return {"drift_edges_s": [float(e) for e in edges], "drift_mrad": out}


def fixed_association(log: Log, ids: np.ndarray, keep_ids: set[int]) -> Log:
    """``log`` restricted to the rows paired with a landmark in ``keep_ids``, those ids known."""
    rows = np.array([i in keep_ids for i in ids.tolist()])
    kept = log.replace(truth=None).select_measurements(rows)
    m = dataclasses.replace(kept.measurements, landmark_id=ids[rows].astype(np.int64))
    return kept.replace(measurements=m)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", nargs="+", default=list(DEFAULT_CONFIGS),
                    help="STEER:YAW:SIGMA_R:SIGMA_B_DEG:SIGMA_V:SIGMA_STEER ('-' = loader's); "
                    "the first is the reference whose association is fixed")  # fmt: skip
    ap.add_argument("--window", type=float, default=200.0, help="heading-drift window [s]")
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    settings = [Setting.parse(c) for c in args.config]
    date = _dt.date.today().isoformat()
    path = OUT / f"victoria-innovations-{date}{'-' + args.tag if args.tag else ''}"
    header = {
        "command": "/work/venv/bin/python benchmarks/bench_victoria_innovations.py "
        + " ".join(sys.argv[1:]),
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "revision": revision(),
    }
    logs: dict[tuple[str, str], Log] = {}
    rows: list[dict[str, Any]] = []
    fixed: tuple[np.ndarray, set[int]] | None = None
    for s in settings:
        if (s.steer, s.yaw) not in logs:
            logs[s.steer, s.yaw] = victoria_log(s.steer, s.yaw)
        log = logs[s.steer, s.yaw]
        c0 = time.process_time()
        est = run_ekf(log, np.random.default_rng(0), s.ekf(
            log, association="nn", assoc_max_range=30.0, assoc_fov=HALF_PLANE))  # fmt: skip
        cpu_nn = time.process_time() - c0
        r = row("victoria-park", "ekf-nn", est, log, cpu_nn)
        if fixed is None:  # the reference's pairing, kept for every configuration
            fixed = (np.asarray(est.params["association_ids"]), set(est.landmarks))
        c0 = time.process_time()
        known = run_ekf(fixed_association(log, *fixed), np.random.default_rng(0),
                        s.ekf(log, association="known"))  # fmt: skip
        cpu_known = time.process_time() - c0
        inn, kin = est.params["innovations"], known.params["innovations"]
        rows.append({
            "config": s.text, "steer_rad": log.meta.get("steering_offset_rad"),
            "yaw_rad": log.meta.get("laser_yaw_rad"),
            "ate_rmse": r["ate_rmse"], "ate_max": r["ate_max"], "landmarks": r["landmarks"],
            "created": est.params["landmarks_created"], "nn": inn,
            "known_updates": kin["updates"], "known_nis_per_dof": kin["nis_per_dof"],
            "known_nll_total": kin["nll_per_update"] * kin["updates"],
            "known_bearing_mean_mrad": 1000.0 * kin["bearing_innovation_mean"],
            "cpu_s": cpu_nn + cpu_known, **heading_drift(est, log, args.window),
        })  # fmt: skip
        print(s.text, f"ATE {r['ate_rmse']:.3f} m", f"NIS/dof {inn['nis_per_dof']:.3f}",
              f"known −log L {rows[-1]['known_nll_total']:.0f}", flush=True)  # fmt: skip
        write_result(path, markdown(header, rows, settings[0].text), {**header, "rows": rows})


def markdown(header: dict[str, Any], rows: list[dict[str, Any]], reference: str) -> str:
    nll0 = rows[0]["known_nll_total"]
    lines = [
        "# EKF-SLAM on Victoria Park: innovations (no GPS) against the GPS error", "",
        f"Command: `{header['command']}`; run at {header['date']} at code revision "
        f"{header['revision']} on the shared 2-core machine.", "",
        "Config `STEER:YAW:σ_r:σ_b[°]:σ_v:σ_α` (`-` = loader's: 1 m, 3°, 0.5 m/s, 0.05 rad). "
        "ATE against the cleaned GPS (SE(2)-aligned), NN association as in "
        "`bench_realworld_filters.py`. `NIS/dof`, `−log p/upd`: the EKF's innovations with its own "
        "NN pairing. `Δ −log L (fixed)`: total negative log-likelihood with the pairing of the "
        f"reference `{reference}` fixed as known ids (rows of later-pruned landmarks dropped), "
        "minus the reference's; negative = the data fit better. `drift`: rotation of the "
        "200-s windows' GPS alignment minus the whole run's, min / max [mrad].", "",
        "| config | steer [mrad] | yaw [mrad] | ATE [m] | ATE max | landmarks | NIS/dof | −log p/upd | "
        "ν_b mean [mrad] | ν_b RMS | ν_r RMS [m] | fixed: NIS/dof | Δ −log L (fixed) | "
        "drift min / max | CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in rows:
        nn = r["nn"]
        d = [x for x in r["drift_mrad"] if x is not None]
        lines.append(
            f"| `{r['config']}` | {1000 * (r['steer_rad'] or 0):+.1f} | "
            f"{1000 * (r['yaw_rad'] or 0):+.1f} | {r['ate_rmse']:.3f} | "
            f"{r['ate_max']:.1f} | {r['landmarks']} | {nn['nis_per_dof']:.3f} | "
            f"{nn['nll_per_update']:.3f} | {1000 * nn['bearing_innovation_mean']:+.2f} | "
            f"{1000 * nn['bearing_innovation_rms']:.1f} | {nn['range_innovation_rms']:.3f} | "
            f"{r['known_nis_per_dof']:.3f} | {r['known_nll_total'] - nll0:+.0f} | "
            f"{min(d):+.0f} / {max(d):+.0f} | {r['cpu_s']:.0f} |"
        )
    lines += ["", "Heading drift per window [mrad] (window start [s] in the header):", "",
              "| config | " + " | ".join(f"{e:.0f}" for e in rows[0]["drift_edges_s"][:-1]) + " |",
              "|---|" + "---|" * (len(rows[0]["drift_edges_s"]) - 1)]  # fmt: skip
    for r in rows:
        lines.append(f"| `{r['config']}` | " + " | ".join(
            "–" if x is None else f"{x:+.0f}" for x in r["drift_mrad"]) + " |")  # fmt: skip
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()

"""Victoria Park replayed in simulation: does a filter turn the map when the controls are exact?

On the real run FastSLAM 2.0 scores better with the raw steering than with the laser-calibrated
one (steering +3.5 mrad, laser yaw −20 mrad: 2.1 against 12.2 m, seed 0), while the EKF scores
better calibrated. A filter that *samples* the control noise pushes every draw through the
Ackermann model (seed 000 eqs. 60-61), whose yaw rate ``ω = v tan α / (L (1 − H tan α / L))`` is
convex in α; so with the loaders' σ_α = 0.05 rad per 25 ms step the mean sampled yaw rate exceeds
the noise-free one, a steady left turn no measurement pins down globally. The EKF propagates the
mean to first order and does not see it. This benchmark measures both sides:

- **The closed-form side**: ``E[ω(v + ε_v, α + ε_α)] − ω(v, α)`` over the run's own controls
  (Monte Carlo over the noise, ``--mc`` draws per step), as total heading [rad] and as the
  steering offset that would turn the car as much.
- **The estimators**: a simulated Victoria (``bench_hfslam_victoria.victoria_sim``: the real
  speed/steering as truth, the tree map of a truth-free UFastSLAM run re-anchored on the dead
  reckoning, the real detection times and range histogram) with small true noise
  (``--sim-control-sigmas``, ``--sim-meas-sigmas``), filtered with the loader's noise model as on
  the real run (or ``--filter-control-sigmas``), optionally with the recorded steering shifted
  (``--offsets``), or with it moved so that the mean sampled yaw rate is the noise-free one
  (``--debias``, :func:`debiased`: if the sampling bias turns the map, this removes the turn).
  Scored against the simulation's truth: ATE and the heading error at the end
  and on average (estimate minus truth, unwrapped; positive = the estimate turned more to the
  left).

``--methods`` takes any key of ``METHODS``: the filters, iSAM2 (NN; ``-qr`` with QR elimination)
and, on the simulation's true ids, the EKF and batch SAM (``ekf-known``, ``sam-known``): the
smoother against the filter with association taken out.

``--accept-at-fitted``: after each NN/JCBB method, the noise fit on its own ids (batch SAM on them,
then :func:`~slamkit.smoothing.noise_fit.fit_noise_scales`; no truth read) and the method again
with its acceptance gate at the fitted R (``assoc_accept_scale`` = the fitted ``meas_scale``; the
updates and the new-landmark gate keep the loader's R); batch SAM on each pass's ids is scored
too.

``--passes GAP``: after each iSAM2 method, the same fit with a third group, the σ of per-pass
landmark offsets (``GraphOptions.pass_offset_sigma``, passes split at gaps > GAP s), then the
method again with the fitted pass model in its factors and gates, and batch SAM on its ids with
that model (``passes_at_fitted``).

``--windows W``: per W-second window the heading error at its end, the largest position error and
the accepted rows paired with another landmark than their own (where a run turns).

No GPS is read. Run: ``/work/venv/bin/python benchmarks/bench_victoria_sim_heading.py [--seeds 1 2]
[--methods fastslam2-ml ekf-nn] [--filter-control-sigmas loader 0.5,0.01] [--offsets 0 -0.0035]
[--tag T]``; writes ``benchmarks/results/victoria-sim-heading-<date>[-T].md/json`` after each run.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.association import match_landmark_ids, score_association
from slamkit.datasets.victoria_calibration import with_steering_offset
from slamkit.evaluation import evaluate
from slamkit.models import motion_model
from slamkit.models.motion import AckermannModel
from slamkit.smoothing import sam
from slamkit.smoothing.frontend import with_associations
from slamkit.smoothing.noise_fit import fit_noise_scales
from slamkit.types import Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _revision import run_record, write_result
from bench_hfslam_victoria import MAP_FILE, victoria_sim
from bench_realworld import (
    CONFIGS,
    SAM_EXTRA,
    STEERING_WALK_HELP,
    sam_on_ids_config,
    victoria_log,
)
from bench_realworld_filters import SETTINGS, run_one, window_edges, window_index

#: the filters of ``bench_realworld_filters``; iSAM2 as ``bench_realworld`` runs it (NN front
#: end, or JCBB; ``-qr``: QR elimination); the EKF and batch SAM on the simulation's true ids
METHODS = {**SETTINGS["victoria-park"], "isam2-nn": CONFIGS["victoria-park"],
           "isam2-nn-qr": {**CONFIGS["victoria-park"], "factorization": "qr"},
           "isam2-jcbb-qr": {**CONFIGS["victoria-park"], "factorization": "qr",
                             "association": "jcbb"},
           "ekf-known": {"association": "known"},
           "sam-known": {**CONFIGS["victoria-park"], **SAM_EXTRA, "association": "known"}}  # fmt: skip


#: the simulation's default true noise: control σ (m/s, rad per step), measurement σ (m, °)
SIM_CONTROL_SIGMAS = "0.05,0.005"
SIM_MEAS_SIGMAS = "0.15,0.5"


def sim_base(real: Log, control_sigmas: str = SIM_CONTROL_SIGMAS,
             meas_sigmas: str = SIM_MEAS_SIGMAS) -> Log:  # fmt: skip
    """The recording to replay: ``real`` with the simulation's true noise ("V,A" and "R_M,B_DEG")."""
    sq = [float(x) for x in control_sigmas.split(",")]
    sm = [float(x) for x in meas_sigmas.split(",")]
    return real.replace(control_cov=np.diag(np.square(sq)),
                        meas_cov=np.diag([sm[0] ** 2, np.deg2rad(sm[1]) ** 2]))  # fmt: skip


def yaw_rate(log: Log, v: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """The Ackermann yaw rate of seed 000 eq. 60 with the eq. 61 encoder correction."""
    model = motion_model(log.motion)
    assert isinstance(model, AckermannModel)
    return model.yaw_rate(np.stack([v, alpha], axis=-1))


def sampling_bias(log: Log, draws: int, rng: np.random.Generator) -> dict[str, float]:
    """Mean sampled yaw rate minus the noise-free one, over the run's controls."""
    v, a = log.controls[:, 0], log.controls[:, 1]
    Q = log.control_cov if log.control_cov.ndim == 2 else log.control_cov[0]
    sv, sa = np.sqrt(np.diag(Q))
    acc = np.zeros(len(v))
    for _ in range(draws):  # Monte Carlo draws of the noise, each vectorised over the steps
        acc += yaw_rate(log, v + sv * rng.standard_normal(len(v)),
                        a + sa * rng.standard_normal(len(a)))  # fmt: skip
    bias = acc / draws - yaw_rate(log, v, a)
    moving = v > 0.5
    L = log.motion.params["wheelbase"]
    return {"sigma_v": float(sv), "sigma_alpha": float(sa),
            "heading_rad_over_run": float((bias * log.dt).sum()),
            "yaw_rate_bias_mrad_s": 1000.0 * float((bias * log.dt).sum() / log.dt.sum()),
            "steering_equivalent_mrad": 1000.0 * float(np.mean(bias[moving] * L / v[moving]))}  # fmt: skip


def debiased(log: Log) -> Log:
    """``log`` with each steering reading moved so that the *mean* yaw rate of a draw with the
    log's own control noise equals the noise-free yaw rate (second order:
    ``E[ω(α + ε)] ≈ ω(α) + ½ σ_α² ω''(α)``, so ``α' = α − ½ σ_α² ω''(α) / ω'(α)``; derivatives
    by central differences). A diagnostic: a filter that samples the noise then turns, on
    average, as the recorded controls say."""
    v, a = log.controls[:, 0], log.controls[:, 1]
    Q = log.control_cov if log.control_cov.ndim == 2 else log.control_cov[0]
    sa = float(np.sqrt(Q[1, 1]))
    h = 1e-3
    w_m, w_0, w_p = (yaw_rate(log, v, a + d) for d in (-h, 0.0, h))
    d1 = (w_p - w_m) / (2 * h)
    d2 = (w_p - 2 * w_0 + w_m) / h**2
    shift = np.where(np.abs(d1) > 1e-9, 0.5 * sa**2 * d2 / np.where(d1 == 0, 1.0, d1), 0.0)
    c = np.array(log.controls, dtype=float)
    c[:, 1] = a - shift
    return log.replace(controls=c)


def heading_error_series(est: Any, log: Log) -> np.ndarray:
    """Estimate minus truth heading at the estimate's times (a smoother keeps fewer poses),
    unwrapped, relative to the start."""
    assert log.truth is not None
    true = np.interp(est.times, log.truth.times, np.unwrap(log.truth.poses[:, 2]))
    d = np.unwrap(est.poses[:, 2]) - true
    return d - d[0]


def heading_error(est: Any, log: Log) -> tuple[float, float]:
    """:func:`heading_error_series` at the end and on average."""
    d = heading_error_series(est, log)
    return float(d[-1]), float(d.mean())


def windows(est: Any, log: Log, width: float) -> dict[str, list[float]]:
    """``--windows``: per ``width``-second window of the run, the heading error at its end
    (:func:`heading_error_series`), the largest position error in it (unaligned, against the
    truth at the estimate's times), and the accepted rows in it given a landmark other than their
    true one's match (``match_landmark_ids``, the matching :func:`score_association` scores by)."""
    assert log.truth is not None
    dh = heading_error_series(est, log)
    xy = np.column_stack([np.interp(est.times, log.truth.times, log.truth.poses[:, i])
                          for i in (0, 1)])  # fmt: skip
    pos = np.linalg.norm(est.poses[:, :2] - xy, axis=1)
    t = est.times - est.times[0]
    m = log.measurements
    tm = log.times[m.pose_index] - est.times[0]
    ids = np.asarray(est.params.get("association_ids", m.landmark_id), dtype=np.int64)
    match = match_landmark_ids(ids, m.landmark_id)
    wrong = np.array([e >= 0 and match.get(int(e)) != int(k) for e, k in zip(ids, m.landmark_id,
                                                                           strict=True)])  # fmt: skip
    out: dict[str, list[float]] = {"start_s": [], "heading_end_mrad": [], "pos_err_max_m": [],
                                   "wrong_rows": [], "rows": []}  # fmt: skip
    edges = window_edges(0.0, float(t[-1]), width)
    kp, kr = window_index(edges, t), window_index(edges, tm)
    for i in np.unique(kp):  # the windows with poses
        k, km = kp == i, kr == i
        out["start_s"].append(float(edges[i]))
        out["heading_end_mrad"].append(1000 * float(dh[k][-1]))
        out["pos_err_max_m"].append(float(pos[k].max()))
        out["wrong_rows"].append(int(wrong[km].sum()))
        out["rows"].append(int(km.sum()))
    return out


def association_accuracy(est: Any, log: Log, method: str) -> dict[str, float]:
    """Rows given their true landmark (``score_association``; rejected rows count as wrong) and
    the share of the rows it accepted, for a method that associated them itself."""
    ids = est.params.get("association_ids")
    if ids is None or method.endswith("-known"):
        return {}
    s = score_association(np.asarray(ids), log.measurements.landmark_id)
    return {"assoc_accuracy": s.accuracy, "assoc_accuracy_accepted": s.accuracy_accepted}


def score(est: Any, log: Log, method: str, cpu: float, **extra: Any) -> dict[str, Any]:
    """One result row: ATE and heading against the simulation's truth, association accuracy."""
    end, mean = heading_error(est, log)
    return {**extra, "method": method, "ate_rmse": evaluate(est, log).to_dict()["ate_rmse"],
            "heading_end_mrad": 1000 * end, "heading_mean_mrad": 1000 * mean,
            "landmarks": len(est.landmarks), "failure": est.params.get("failure"),
            **association_accuracy(est, log, method), "cpu_s": cpu}  # fmt: skip


def sam_on_own_ids(log: Log, est: Any, **options: Any) -> tuple[Any, Log]:
    """Batch SAM as ``run`` solves it (with ``options`` on top), on the association ids ``est``
    found (no truth read)."""
    fixed = with_associations(log, np.asarray(est.params["association_ids"]))
    return sam(fixed, dataclasses.replace(sam_on_ids_config("victoria-park"), **options)), fixed


def accept_at_fitted(log: Log, method: str, est: Any, rng: np.random.Generator,
                     **extra: Any) -> list[dict[str, Any]]:  # fmt: skip
    """``--accept-at-fitted`` (module docstring): SAM on ``est``'s ids, the fit on them, the method
    again with its acceptance gate at the fitted R, SAM on the new ids; one row for each solve."""
    c0 = time.process_time()
    s0, fixed = sam_on_own_ids(log, est)
    rows = [score(s0, log, f"sam on {method}'s ids", time.process_time() - c0, **extra)]
    fit = fit_noise_scales(fixed, sam_on_ids_config("victoria-park"), rng=rng, probes=50, start=s0)
    scale = fit.meas_scale
    tail = 100 * fit.steps[-1].tail.get("measurement", float("nan"))
    label = (f"{method}, acceptance at the fitted R (×{scale:.3f}; Q ×{fit.control_scale:.3f}; "
             f"{tail:.2f} % of rows beyond χ²(0.999))")  # fmt: skip
    c0 = time.process_time()
    est2 = run_one(log, method, {**METHODS[method], "assoc_accept_scale": scale}, 0)
    rows.append(score(est2, log, label, time.process_time() - c0, **extra,
                      fitted_meas_scale=scale, fitted_control_scale=fit.control_scale,
                      fitted_tail=fit.steps[-1].tail.get("measurement"),
                      fitted_lag_one=fit.steps[-1].lag_one.get("measurement")))  # fmt: skip
    c0 = time.process_time()
    s2, _ = sam_on_own_ids(log, est2)
    rows.append(score(s2, log, f"sam on the ids of {label}", time.process_time() - c0, **extra))
    return rows


def passes_at_fitted(log: Log, method: str, est: Any, rng: np.random.Generator, gap: float,
                     **extra: Any) -> list[dict[str, Any]]:  # fmt: skip
    """``--passes GAP`` (module docstring): SAM on ``est``'s ids, the fit with the pass group on
    them, the method again with the fitted pass model (factors and gates), SAM on its ids with
    that model; one row for each solve."""
    c0 = time.process_time()
    s0, fixed = sam_on_own_ids(log, est)
    rows = [score(s0, log, f"sam on {method}'s ids", time.process_time() - c0, **extra)]
    start = dataclasses.replace(sam_on_ids_config("victoria-park"), pass_offset_sigma=0.1,
                                pass_gap=gap)  # fmt: skip
    fit = fit_noise_scales(fixed, start, rng=rng, probes=50, start=s0)
    model = {**fit.as_options(), "pass_gap": gap}
    label = (f"{method}, fitted pass model (σ_p {fit.pass_offset_sigma:.3f} m; R ×"
             f"{fit.meas_scale:.3f}; Q ×{fit.control_scale:.3f})")  # fmt: skip
    c0 = time.process_time()
    est2 = run_one(log, method, {**METHODS[method], **model}, 0)
    rows.append(score(est2, log, label, time.process_time() - c0, **extra,
                      fitted_meas_scale=fit.meas_scale, fitted_control_scale=fit.control_scale,
                      fitted_pass_offset_sigma=fit.pass_offset_sigma))  # fmt: skip
    c0 = time.process_time()
    s2, _ = sam_on_own_ids(log, est2, **model)
    rows.append(score(s2, log, f"sam on the ids of {label}", time.process_time() - c0, **extra))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--methods", nargs="+", default=["fastslam2-ml", "ekf-nn"],
                    choices=sorted(METHODS))  # fmt: skip
    ap.add_argument("--sim-control-sigmas", default=SIM_CONTROL_SIGMAS, metavar="V,A")
    ap.add_argument("--sim-meas-sigmas", default=SIM_MEAS_SIGMAS, metavar="R_M,B_DEG")
    ap.add_argument("--sim-outliers", default="0,10", metavar="FRACTION,SCALE",
                    help="heavy-tailed measurement errors: this share of rows has its error "
                    "multiplied by SCALE (simulate_replay's contaminated Gaussian)")  # fmt: skip
    ap.add_argument("--sim-pass-offset", type=float, default=0.0, metavar="SIGMA_M",
                    help="each tree measured, on each pass (30 s gaps), at its position plus "
                    "an offset N(0, SIGMA_M² I) drawn for that pass")  # fmt: skip
    ap.add_argument("--filter-control-sigmas", nargs="+", default=["loader"], metavar="loader|V,A")
    ap.add_argument("--offsets", type=float, nargs="+", default=[0.0], metavar="RAD",
                    help="added to the simulated log's recorded steering")  # fmt: skip
    ap.add_argument("--mc", type=int, default=200, help="noise draws for the closed-form side")
    ap.add_argument("--debias", action="store_true",
                    help="also run each filter on the debiased steering (see debiased())")  # fmt: skip
    ap.add_argument("--accept-at-fitted", action="store_true",
                    help="refit on each NN/JCBB method's ids and rerun with the acceptance gate "
                    "at the fitted R (module docstring)")  # fmt: skip
    ap.add_argument("--passes", type=float, default=None, metavar="GAP",
                    help="after each iSAM2 NN/JCBB method: the fit with per-pass landmark "
                    "offsets (passes split at gaps > GAP s) and the method again with that "
                    "model (module docstring)")  # fmt: skip
    ap.add_argument("--windows", type=float, default=None, metavar="SECONDS",
                    help="also the heading error, position error and wrong rows per window")  # fmt: skip
    ap.add_argument("--steering-walk", default=None, metavar="SPEC",
                    help="the FastSLAM methods with " + STEERING_WALK_HELP)  # fmt: skip
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    walk: dict[str, Any] = {}
    if args.steering_walk:
        from bench_victoria_steering_walk import chosen_walk

        walk |= chosen_walk(args.steering_walk)
    real = victoria_log("0")
    sq = [float(x) for x in args.sim_control_sigmas.split(",")]
    sm = [float(x) for x in args.sim_meas_sigmas.split(",")]
    out_f, out_k = (float(x) for x in args.sim_outliers.split(","))
    base = sim_base(real, args.sim_control_sigmas, args.sim_meas_sigmas)
    with np.load(MAP_FILE) as d:
        mp = {k: d[k] for k in d.files}
    path, header = run_record("victoria-sim-heading", args.tag)
    header |= {"sim_control_sigmas": sq, "sim_meas_sigmas": sm,
              "sim_outliers": [out_f, out_k], "sim_pass_offset": args.sim_pass_offset,
              "bias": {}}  # fmt: skip
    for fq in args.filter_control_sigmas:
        filt = real if fq == "loader" else real.replace(
            control_cov=np.diag(np.square([float(x) for x in fq.split(",")])))  # fmt: skip
        header["bias"][fq] = sampling_bias(filt, args.mc, np.random.default_rng(0))
    rows: list[dict[str, Any]] = []
    for seed in args.seeds:
        sim = victoria_sim(base, mp, seed, out_f, out_k, args.sim_pass_offset)
        for fq in args.filter_control_sigmas:
            Q = real.control_cov if fq == "loader" else np.diag(
                np.square([float(x) for x in fq.split(",")]))  # fmt: skip
            seen = sim.replace(control_cov=Q, meas_cov=real.meas_cov)  # the filter's noise model
            variants = [(off, False) for off in args.offsets] + (
                [(0.0, True)] if args.debias else [])  # fmt: skip
            for off, debias in variants:
                log = with_steering_offset(seen, off) if off else seen
                log = debiased(log) if debias else log
                for method in args.methods:
                    where = {"seed": seed, "filter_q": fq, "offset_mrad": 1000 * off,
                             "debiased": debias}  # fmt: skip
                    c0 = time.process_time()
                    walks = bool(walk) and method.startswith("fastslam")
                    est = run_one(log, method, {**METHODS[method], **(walk if walks else {})}, 0)
                    for key in ("control_bias_sigmas", "control_bias_tau"):
                        where[key] = walk.get(key) if walks else None
                    new = [score(est, log, method, time.process_time() - c0, **where)]
                    if args.windows:
                        new[0]["windows"] = windows(est, log, args.windows)
                    if args.accept_at_fitted and METHODS[method].get("association") in (
                            "nn", "jcbb") and not est.params.get("failure"):  # fmt: skip
                        new += accept_at_fitted(log, method, est, np.random.default_rng(0),
                                                **where)  # fmt: skip
                    if args.passes is not None and method.startswith("isam2") and not (
                            est.params.get("failure")):  # fmt: skip
                        new += passes_at_fitted(log, method, est, np.random.default_rng(0),
                                                args.passes, **where)  # fmt: skip
                    for r in new:
                        rows.append(r)
                        print(r, flush=True)
                        write_result(path, markdown(header, rows), {**header, "rows": rows})


def accuracy(r: dict[str, Any]) -> str:
    if "assoc_accuracy" not in r:
        return "–"
    return f"{100 * r['assoc_accuracy']:.1f} % ({100 * r['assoc_accuracy_accepted']:.1f} %)"


def outliers_note(outliers: list[float]) -> str:
    f, k = outliers
    return f", with {100 * f:g} % of the rows' errors × {k:g} (heavy tails)" if f else ""


def markdown(header: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    lines = ["# Simulated Victoria: heading drift of the filters with exact controls", "",
             f"Command: `{header['command']}`; run at {header['date']} at code revision "
             f"{header['revision']} on the shared 2-core machine.", "",
             f"Simulation: true control noise σ = {header['sim_control_sigmas']} (m/s, rad per "
             f"25 ms step), true measurement noise σ = {header['sim_meas_sigmas']} (m, °)"
             + outliers_note(header.get("sim_outliers", [0.0, 10.0]))
             + (f", trees offset per pass by N(0, {header['sim_pass_offset']:g}² I) m"
                if header.get("sim_pass_offset") else "") + "; the "
             "filters use the loader's noise model (σ_v 0.5 m/s, σ_α 0.05 rad, σ_r 1 m, σ_b 3°) "
             "unless `filter_q` says otherwise. Heading error = estimate − truth, unwrapped, from "
             "the start; positive = turned more to the left.", "",
             "Sampling bias of the yaw rate over the run's controls (closed-form side):", "",
             "| filter_q | σ_v | σ_α | heading over the run [rad] | mean bias [mrad/s] | "
             "steering equivalent [mrad] |", "|---|---|---|---|---|---|"]  # fmt: skip
    for fq, b in header["bias"].items():
        lines.append(f"| {fq} | {b['sigma_v']:g} | {b['sigma_alpha']:g} | "
                     f"{b['heading_rad_over_run']:+.3f} | {b['yaw_rate_bias_mrad_s']:+.3f} | "
                     f"{b['steering_equivalent_mrad']:+.2f} |")  # fmt: skip
    lines += ["", "| seed | filter_q | steering offset [mrad] | debiased | method | ATE [m] | "
              "heading end [mrad] | heading mean [mrad] | landmarks | association (accepted) | "
              "CPU s |", "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['seed']} | {r['filter_q']} | {r['offset_mrad']:+.1f} | "
                     f"{'yes' if r.get('debiased') else 'no'} | {r['method']} "
                     f"| {r['ate_rmse']:.3f}{' (failed)' if r.get('failure') else ''} "
                     f"| {r['heading_end_mrad']:+.1f} | "
                     f"{r['heading_mean_mrad']:+.1f} | {r['landmarks']} | {accuracy(r)} | "
                     f"{r['cpu_s']:.0f} |")  # fmt: skip
    for r in (r for r in rows if r.get("windows")):
        w = r["windows"]
        lines += ["", f"Per window (`--windows`), seed {r['seed']}, {r['method']}"
                  f"{' (debiased)' if r.get('debiased') else ''}:", "",
                  "| window start [s] | heading error at its end [mrad] | position error max [m] "
                  "| wrong accepted rows / rows |", "|---|---|---|---|"]  # fmt: skip
        lines += [f"| {a:.0f} | {h:+.1f} | {p:.2f} | {e} / {n} |" for a, h, p, e, n in
                  zip(w["start_s"], w["heading_end_mrad"], w["pos_err_max_m"], w["wrong_rows"],
                      w["rows"], strict=True)]  # fmt: skip
    failed = [r for r in rows if r.get("failure")]
    if failed:
        lines += ["", "Failed runs (scored on the estimate up to the failure and dead reckoning "
                  "after it, not a result):", ""]  # fmt: skip
        lines += [f"- seed {r['seed']}, {r['method']}: {r['failure']}" for r in failed]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()

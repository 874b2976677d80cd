"""Victoria Park: is the online estimate as uncertain as it claims when it closes a loop? (issue 7)

Session 7 found that on the real run iSAM2's acceptance gate at the fitted R rejects the
loop-closing rows (from ~725 s) that agree with that R at the smoothed solution: the online
prediction there is off by more than ``C + s²R``. The simulated Victoria, with the same residual
statistics, does not fail that way. This benchmark measures the online estimate's consistency
directly, evaluation only: each method runs as in ``bench_victoria_sim_heading`` (``METHODS``),
and its online poses (``Estimate.online_poses``, the estimate at time k from data up to k) are
compared with the truth relative to the covariance the method claimed at the time
(``Estimate.online_pose_covariances``; for iSAM2 the pose marginal its front end gates with).

- **Position NEES** (2 dof): ``eᵀ (P_xy + σ_g² I)⁻¹ e`` at each truth instant, ``e`` the online
  position minus the truth. On the real run the truth is the cleaned GPS, in the Log's frame
  after an SE(2) fit of the online positions on the fixes of the first ``--align-seconds``
  (where the online covariance is small; the Log's own GPS-anchored start has a heading from a
  20 m chord); ``σ_g`` is the GPS's own error, unknown, so each value of ``--gps-sigmas`` is
  reported. On the simulation the truth is exact and in the estimator's frame (no alignment,
  ``σ_g = 0``).
- **At the loop closures**: an *onset* is the time of a row that opens a new pass on a landmark
  (the method's own ids; ``association.pass_index`` with ``--pass-gap``) first seen over
  ``--min-age`` s before, kept when ``--separation`` s after the previous onset. The NEES there is
  the online estimate's just before it (the last truth instant before the onset): the
  prediction a gate sees when the loop closes.
- ``--accept-scales S``: on the real run, each iSAM2 method again with its acceptance gate at
  ``C + S²R`` (session 7's ``assoc_accept_scale``, 0.308 the fitted value there), to see whether
  that run's online estimate claimed too little just before it broke. ``--control-scales Q``:
  each of those with the control noise's σ × Q (``control_scale``), a white stand-in for the
  odometry's correlated error (``bench_victoria_odometry``): does a covariance that claims more
  let the gate at the fitted R close the loops? ``--set KEY=VALUE``: a numeric graph option for
  every iSAM2 run of the real Log (e.g. session 8's fitted pass model).
- Windows of ``--window`` s: median error, median σ (the square root of the largest eigenvalue of
  ``P_xy``) and median NEES.

A consistent estimate has a position NEES of 2 on average (χ²₂; 5.99 is its 95 % point).

Run: ``/work/venv/bin/python benchmarks/bench_victoria_online.py [--runs real sim]
[--methods isam2-nn ekf-nn] [--accept-scales 0.308] [--seeds 1] [--sim-pass-offset 0.33]
[--seconds S] [--tag T]``; writes
``benchmarks/results/victoria-online-<date>[-T].md/.json/.png`` after each run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.association import pass_index
from slamkit.evaluation import evaluate
from slamkit.evaluation.trajectory import match_truth
from slamkit.experiments.runner import head_seconds
from slamkit.geometry import align_se2, rotation
from slamkit.types import Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _revision import run_record, write_result
from bench_hfslam_victoria import MAP_FILE
from bench_realworld import victoria_log
from bench_realworld_filters import run_one
from bench_victoria_sim_heading import METHODS, sim_base, victoria_sim

CHI2_2_95 = 5.991  # χ²₂ 95 % point


def closure_onsets(log: Log, ids: np.ndarray, gap: float, min_age: float,
                   separation: float) -> np.ndarray:  # fmt: skip
    """Onset times of loop closures (module docstring) from per-row ids (``< 0``: rejected)."""
    ok = ids >= 0
    t, lid = log.measurements.time[ok], ids[ok]
    p, n = pass_index(lid, t, gap)
    pass_start = np.full(n, np.inf)
    np.minimum.at(pass_start, p, t)
    first = {int(j): float(t[lid == j].min()) for j in np.unique(lid)}
    first_t = np.array([first[int(j)] for j in lid])
    opens = (t == pass_start[p]) & (t - first_t > min_age)
    onsets: list[float] = []
    for s in np.unique(t[opens]):
        if not onsets or s - onsets[-1] >= separation:
            onsets.append(float(s))
    return np.asarray(onsets)


def position_nees(err: np.ndarray, P: np.ndarray, sigma_g: float) -> np.ndarray:
    """``eᵀ (P + σ_g² I)⁻¹ e`` per row (NaN where ``P`` is missing)."""
    S = P + sigma_g**2 * np.eye(2)
    out = np.full(len(err), np.nan)
    ok = np.isfinite(S).all(axis=(1, 2))
    out[ok] = np.einsum("ki,kij,kj->k", err[ok], np.linalg.inv(S[ok]), err[ok])
    return out


def online_errors(est: Any, log: Log, align_seconds: float | None) -> dict[str, np.ndarray]:
    """Online positions against the truth: times, errors (2,), covariances (2, 2) in the truth's
    frame (after the SE(2) fit on the first ``align_seconds``, or none)."""
    m = match_truth(est, log, poses="online")
    assert m.est_cov is not None, "no online pose covariances"
    est_xy, P = m.est[:, :2], m.est_cov[:, :2, :2]
    theta = 0.0
    if align_seconds is not None:
        first = m.times <= m.times[0] + align_seconds
        T = align_se2(est_xy[first], m.true[first, :2])
        est_xy, theta = T.apply_points(est_xy), T.theta
        Rt = rotation(theta)
        P = Rt @ P @ Rt.T
    return {"times": m.times, "err": est_xy - m.true[:, :2], "P": P,
            "align_theta": np.array(theta)}  # fmt: skip


def stats(nees: np.ndarray) -> dict[str, float]:
    v = nees[np.isfinite(nees)]
    if not len(v):
        return {"n": 0}
    return {"n": len(v), "median": float(np.median(v)), "mean": float(v.mean()),
            "p90": float(np.percentile(v, 90)), "frac_above_95": float(np.mean(v > CHI2_2_95))}  # fmt: skip


def summarise(est: Any, log: Log, label: str, cpu: float, args: argparse.Namespace,
              real: bool) -> tuple[dict[str, Any], dict[str, np.ndarray]]:  # fmt: skip
    """One result row and the series to plot."""
    e = online_errors(est, log, args.align_seconds if real else None)
    t, err, P = e["times"], e["err"], e["P"]
    dist = np.hypot(err[:, 0], err[:, 1])
    sig = np.sqrt(np.linalg.eigvalsh(np.where(np.isfinite(P), P, 0.0))[:, -1])
    ids = np.asarray(est.params.get("association_ids", log.measurements.landmark_id))
    onsets = closure_onsets(log, ids, args.pass_gap, args.min_age, args.separation)
    before = np.searchsorted(t, onsets, side="left") - 1  # last truth instant before each onset
    onsets, before = onsets[before >= 0], before[before >= 0]
    sigmas = args.gps_sigmas if real else [0.0]
    row: dict[str, Any] = {
        "label": label, "cpu_s": cpu, "ate_rmse": evaluate(est, log).to_dict()["ate_rmse"],
        "online_ate_rmse": float(np.sqrt(np.mean(dist**2))), "align_theta": float(e["align_theta"]),
        "landmarks": len(est.landmarks), "onsets": len(onsets), "failure": est.params.get("failure"),
        "nees": {}, "nees_at_onsets": {}, "windows": [], "onsets_detail": [],
    }  # fmt: skip
    nees_by = {s: position_nees(err, P, s) for s in sigmas}
    for s, v in nees_by.items():
        row["nees"][f"{s:g}"] = stats(v)
        row["nees_at_onsets"][f"{s:g}"] = stats(v[before])
    row["windows_sigma_g"] = shown = sigmas[min(1, len(sigmas) - 1)]  # the second, 0.5 m
    show = nees_by[shown]
    for w0 in np.arange(0.0, t[-1], args.window):
        w = (t >= w0) & (t < w0 + args.window)
        if w.sum() < 3:
            continue
        row["windows"].append({"t0": float(w0), "n": int(w.sum()),
                               "err_median": float(np.median(dist[w])),
                               "sigma_median": float(np.median(sig[w])),
                               "nees_median": float(np.nanmedian(show[w])),
                               "onsets": int(((onsets >= w0) & (onsets < w0 + args.window)).sum())})  # fmt: skip
    for b, o in zip(before, onsets, strict=True):
        if args.detail[0] <= o <= args.detail[1]:
            row["onsets_detail"].append({"onset_t": float(o), "t": float(t[b]),
                                         "err": float(dist[b]), "sigma": float(sig[b]),
                                         "nees": float(show[b])})  # fmt: skip
    series = {"t": t, "nees": show, "err": dist, "sigma": sig, "onsets": onsets}
    return row, series


def real_variants(method: str, control_scales: list[float], accept_scales: list[float],
                  sets: dict[str, float]) -> list[tuple[str, dict[str, Any]]]:  # fmt: skip
    """(label, options) of each real-run variant of ``method``: for iSAM2 every control scale
    (multiplying a ``control_scale`` in ``sets``) with the plain gate and with each acceptance
    scale, ``sets`` on top; another method runs once, as configured."""
    if not method.startswith("isam2"):
        return [(method, dict(METHODS[method]))]
    base = method + "".join(f", {k}={v:g}" for k, v in sets.items())
    out = []
    for q in control_scales:
        for a in [1.0, *accept_scales]:
            label = base + (f", Q σ × {q:g}" if q != 1.0 else "") + (
                f", acceptance at R × {a:g}" if a != 1.0 else "")  # fmt: skip
            options = {**METHODS[method], **sets, "assoc_accept_scale": a,
                       "control_scale": sets.get("control_scale", 1.0) * q}  # fmt: skip
            out.append((label, options))
    return out


def markdown(header: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    lines = [f"# {header['title']}", "", f"Command: `{header['command']}`  ",
             f"Date: {header['date']}  ", f"Code revision: {header['revision']}", "",
             header["note"], "",
             "| run | ATE (smoothed) | online ATE (see note) | onsets | σ_g | NEES median | NEES mean | "
             "> χ²₂(0.95) | at onsets: median | mean | > χ²₂(0.95) | CPU s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        for s, a in r["nees"].items():
            b = r["nees_at_onsets"][s]
            lines.append(
                f"| {r['label']} | {r['ate_rmse']:.3f} | {r['online_ate_rmse']:.3f} | "
                f"{r['onsets']} | {s} | {a.get('median', float('nan')):.2f} | "
                f"{a.get('mean', float('nan')):.2f} | {a.get('frac_above_95', float('nan')):.3f} | "
                f"{b.get('median', float('nan')):.2f} | {b.get('mean', float('nan')):.2f} | "
                f"{b.get('frac_above_95', float('nan')):.3f} | {r['cpu_s']:.0f} |"
            )
    for r in rows:
        lines += ["", f"## {r['label']}: windows of {header['window']} s "
                  f"(NEES with σ_g = {r['windows_sigma_g']:g} m)", "",
                  "| t0 [s] | fixes | onsets | error median [m] | σ median [m] | NEES median |",
                  "|---|---|---|---|---|---|"]  # fmt: skip
        for w in r["windows"]:
            lines.append(f"| {w['t0']:.0f} | {w['n']} | {w['onsets']} | {w['err_median']:.2f} | "
                         f"{w['sigma_median']:.2f} | {w['nees_median']:.2f} |")  # fmt: skip
        if r["onsets_detail"]:
            lines += ["", f"Onsets in {header['detail']} s: the online estimate just before each",
                      "", "| onset [s] | at [s] | error [m] | σ [m] | NEES |", "|---|---|---|---|---|"]  # fmt: skip
            for o in r["onsets_detail"]:
                lines.append(f"| {o['onset_t']:.1f} | {o['t']:.1f} | {o['err']:.2f} | "
                             f"{o['sigma']:.2f} | {o['nees']:.2f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def plot(path: Path, series: dict[str, dict[str, np.ndarray]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(series), 1, figsize=(10, 2.8 * len(series)), squeeze=False)
    for ax, (label, s) in zip(axes[:, 0], series.items(), strict=True):
        ax.semilogy(s["t"], np.maximum(s["nees"], 1e-3), lw=0.6, label="online position NEES")
        ax.axhline(CHI2_2_95, color="k", ls="--", lw=0.8, label="χ²₂ 95 %")
        for o in s["onsets"]:
            ax.axvline(o, color="tab:red", alpha=0.25, lw=0.6)
        ax.set_title(f"{label} (red: loop-closure onsets)", fontsize=9)
        ax.set_ylabel("NEES")
        ax.legend(fontsize=7, loc="upper left")
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path.with_suffix(".png"), dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", nargs="+", default=["real", "sim"], choices=["real", "sim"])
    ap.add_argument("--methods", nargs="+", default=["isam2-nn"], choices=sorted(METHODS),
                    help="on the simulation an isam2 method runs with QR (Cholesky fails there)")  # fmt: skip
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--sim-pass-offset", type=float, default=0.0, metavar="SIGMA_M")
    ap.add_argument("--gps-sigmas", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    ap.add_argument("--align-seconds", type=float, default=100.0)
    ap.add_argument("--pass-gap", type=float, default=30.0)
    ap.add_argument("--min-age", type=float, default=60.0)
    ap.add_argument("--separation", type=float, default=10.0)
    ap.add_argument("--window", type=float, default=50.0)
    ap.add_argument("--detail", type=float, nargs=2, default=[650.0, 760.0], metavar=("T0", "T1"))
    ap.add_argument("--accept-scales", type=float, nargs="*", default=[], metavar="S",
                    help="real run: each iSAM2 method again with its acceptance gate at R × S")  # fmt: skip
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="real run: a numeric graph option for every iSAM2 run (repeatable)")  # fmt: skip
    ap.add_argument("--control-scales", type=float, nargs="+", default=[1.0], metavar="Q",
                    help="real run: each iSAM2 method with the control σ × Q (every value), each "
                    "with and without every --accept-scales")  # fmt: skip
    ap.add_argument("--seconds", type=float, default=None,
                    help="only the first SECONDS of each run")  # fmt: skip
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    path, header = run_record("victoria-online", args.tag)
    header |= {
        "title": "Victoria Park: the online estimate's consistency at the loop closures",
        "window": args.window, "detail": args.detail,
        "note": ("Position NEES of the online poses against the covariance each method claimed at "
                 "the time (module docstring). Real: the loader's joint laser calibration and "
                 f"noise, cleaned GPS, SE(2) fit on the first {args.align_seconds:g} s, σ_g the "
                 "GPS error assumed (the online ATE is in that frame). Simulation: the simulated Victoria of "
                 "`bench_victoria_sim_heading` (white noise 0.15 m / 0.5°, 0.05 m/s / 0.005 rad, "
                 f"per-pass tree offsets σ {args.sim_pass_offset:g} m), the methods at the "
                 "loader's noise, exact truth, no alignment (the smoothed ATE is SE(2)-aligned). Onsets: rows opening a new pass (gap "
                 f"> {args.pass_gap:g} s) on a landmark first seen > {args.min_age:g} s before, "
                 f"≥ {args.separation:g} s apart; NEES just before each. χ²₂: median 1.39, "
                 "mean 2, 5 % above 5.99."),
    }  # fmt: skip
    rows: list[dict[str, Any]] = []
    series: dict[str, dict[str, np.ndarray]] = {}

    def emit(row: dict[str, Any], s: dict[str, np.ndarray]) -> None:
        rows.append(row)
        series[row["label"]] = s
        print({k: v for k, v in row.items() if k not in ("windows", "onsets_detail")}, flush=True)
        write_result(path, markdown(header, rows), {**header, "rows": rows})
        plot(path, series)

    sets = {k: float(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    if "real" in args.runs:
        log = head_seconds(victoria_log("laser", "laser"), args.seconds)
        for method in args.methods:
            variants = real_variants(method, args.control_scales, args.accept_scales, sets)
            for label, options in variants:
                c0 = time.process_time()
                est = run_one(log, method, options, 0)
                emit(*summarise(est, log, f"real, {label}", time.process_time() - c0, args, True))
    if "sim" in args.runs:
        raw = victoria_log("0")
        base = sim_base(raw)
        with np.load(MAP_FILE) as d:
            mp = {k: d[k] for k in d.files}
        for seed in args.seeds:
            sim = victoria_sim(base, mp, seed, pass_offset_sigma=args.sim_pass_offset)
            seen = head_seconds(sim.replace(control_cov=raw.control_cov, meas_cov=raw.meas_cov),
                                args.seconds)  # fmt: skip
            for method in args.methods:
                m = f"{method}-qr" if method == "isam2-nn" else method
                c0 = time.process_time()
                est = run_one(seen, m, METHODS[m], 0)
                label = f"sim seed {seed} (pass offsets {args.sim_pass_offset:g} m), {m}"
                emit(*summarise(est, seen, label, time.process_time() - c0, args, False))


if __name__ == "__main__":
    main()

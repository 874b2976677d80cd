"""Victoria Park: does the odometry's error grow as the white 40 Hz noise model says? (issue 7)

Every estimator here models the control noise as white per 25 ms step (the loader's σ_v 0.5 m/s,
σ_α 0.05 rad). ``bench_victoria_online`` found the real online estimates' errors larger than
their covariances claim, where the simulated Victoria's (white noise by construction) are
smaller. This benchmark looks at the odometry alone, evaluation only: dead reckoning against the
truth over windows of ``T`` seconds, compared with what the noise model predicts for the same
windows.

For a window ``[t, t + T]`` two frame-free statistics are formed, from dead reckoning and from
the truth alike:

- **along-track**: the chord length ``|p(t + T) − p(t)|``; the error is dead reckoning's minus
  the truth's (a speed scale error grows it as T, white speed noise as √T);
- **heading change**: the change, over the window, of the direction of the 2 s chord around
  each end (``p(s + 1) − p(s − 1)``); the error again dead reckoning's minus the truth's (a
  steering bias grows it as T, white steering noise as √T).

The **prediction** is a Monte Carlo over the same windows (``--draws``): the window's recorded
controls plus N(0, Q) per step (``Q`` the noise model being tested), integrated from the same
start, against the recorded controls integrated clean; on the real run the truth is the GPS, so
N(0, σ_g² I) is added to the clean positions at the six instants each statistic reads (σ_g from
``--gps-sigma``; the default is the GPS's scatter about 6 s of dead reckoning, 0.11-0.17 m per
axis at the time of writing, measured by :func:`gps_local_scatter`). Each horizon reports the
robust σ (1.4826 × MAD) of the measured and the predicted errors, and their ratio. A ratio
constant in T says the model has the right form (its size can be off); one growing with T says
the real errors are correlated in time beyond what white noise can give. The heading error's
median per metre driven, in each half of the run, says whether a turn is a constant
calibration error (the same in both halves) or one that drifts.

Runs on the real Log (loader's joint laser calibration; truth = cleaned GPS) and on the
simulated Victoria of ``bench_victoria_sim_heading`` (truth exact, its true noise white at
``SIM_CONTROL_SIGMAS``), each with the loader's Q and, for the simulation, its true Q: a check
of the procedure (ratio ≈ 1 at every T).

``--sam-reference``: the real run also against batch SAM's trajectory on the loader-noise
iSAM2-NN's ids (no GPS; dense, so every window counts, where the GPS's gaps leave few long ones).

Run: ``/work/venv/bin/python benchmarks/bench_victoria_odometry.py [--horizons 2 5 10 20 50 100
200] [--draws 30] [--sam-reference] [--tag T]``; writes ``benchmarks/results/victoria-odometry-<date>[-T].md/.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.geometry import rotation, wrap
from slamkit.models import motion_model
from slamkit.types import Log, Truth

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _revision import run_record, write_result
from bench_hfslam_victoria import MAP_FILE
from bench_realworld import victoria_log
from bench_realworld_filters import run_one
from bench_victoria_errors import gps_odometry_residuals
from bench_victoria_sim_heading import (
    METHODS,
    SIM_CONTROL_SIGMAS,
    sam_on_own_ids,
    sim_base,
    victoria_sim,
)

CHORD = 1.0  # half-length [s] of the chords whose direction is the heading
MAX_GAP = 1.0  # a truth position is interpolated only between fixes at most this far apart [s]


def robust_sigma(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if len(x) else float("nan")


def reference_positions(log: Log) -> tuple[np.ndarray, np.ndarray]:
    """The truth's times and positions (fixes with a known position)."""
    assert log.truth is not None
    tr = log.truth
    return tr.times[tr.known], tr.poses[tr.known, :2]


def at_times(t_ref: np.ndarray, xy: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``xy`` interpolated at ``q`` (..., 2); NaN where the bracketing fixes are > MAX_GAP apart."""
    j = np.clip(np.searchsorted(t_ref, q), 1, len(t_ref) - 1)
    ok = (t_ref[j] - t_ref[j - 1] <= MAX_GAP) & (q >= t_ref[0]) & (q <= t_ref[-1])
    out = np.stack([np.interp(q, t_ref, xy[:, 0]), np.interp(q, t_ref, xy[:, 1])], -1)
    out[~ok] = np.nan
    return out


def statistics(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chord length and heading change from positions at the six instants
    ``(t − c, t, t + c, t + T − c, t + T, t + T + c)`` (``(..., 6, 2)``)."""
    length = np.linalg.norm(p[..., 4, :] - p[..., 1, :], axis=-1)
    d0 = p[..., 2, :] - p[..., 0, :]
    d1 = p[..., 5, :] - p[..., 3, :]
    turn = wrap(np.arctan2(d1[..., 1], d1[..., 0]) - np.arctan2(d0[..., 1], d0[..., 0]))
    return length, turn


def gps_local_scatter(log: Log, half: float = 3.0) -> tuple[float, float]:
    """Robust σ per axis of each GPS fix about dead reckoning over ``±half`` s, SE(2)-fitted to
    the other fixes there (``bench_victoria_errors.gps_odometry_residuals``): an upper bound on
    the GPS's white error (it includes 2·half s of dead-reckoning drift)."""
    dr = motion_model(log.motion).integrate_cumulative(log.initial_pose, log.controls, log.dt)
    t, g = reference_positions(log)
    r = gps_odometry_residuals(t, g, log.times, dr[:, :2], half)
    return robust_sigma(r[:, 0]), robust_sigma(r[:, 1])


def smoothed_reference(log: Log) -> Log:
    """``log`` with batch SAM's trajectory on the loader-noise iSAM2's ids as its truth: a
    reference from the laser, not the GPS (dense; its own error is not in the prediction)."""
    est = run_one(log, "isam2-nn", METHODS["isam2-nn"], 0)
    s, _ = sam_on_own_ids(log, est)
    return log.replace(truth=Truth(log.times, s.poses, source="batch SAM on iSAM2-NN's ids"))


def windows(log: Log, T: float, spacing: float) -> np.ndarray:
    """Start times ``t`` of the windows of length ``T``: every ``spacing`` s, where the truth has
    a position at all six instants and both end chords are ≥ 2 m (moving)."""
    t_ref, xy = reference_positions(log)
    starts = np.arange(log.times[0] + CHORD, log.times[-1] - T - CHORD, spacing)
    q = starts[:, None] + np.array([-CHORD, 0, CHORD, T - CHORD, T, T + CHORD])
    p = at_times(t_ref, xy, q)
    ok = np.isfinite(p).all(axis=(1, 2))
    ok &= np.linalg.norm(p[:, 2] - p[:, 0], axis=-1) >= 2.0
    ok &= np.linalg.norm(p[:, 5] - p[:, 3], axis=-1) >= 2.0
    return starts[ok]


def relative_dr(log: Log, controls: np.ndarray, k0: int) -> np.ndarray:
    """Dead reckoning from the identity at pose ``k0`` through ``controls`` (``(..., N, 2)``),
    vectorised over the leading axes: poses ``(..., N + 1, 3)``."""
    model = motion_model(log.motion)
    dt = log.dt[k0 : k0 + controls.shape[-2]]
    delta = model.predict(np.zeros((*controls.shape[:-1], 3)), controls, dt)
    theta = np.concatenate([np.zeros((*delta.shape[:-2], 1)), np.cumsum(delta[..., 2], -1)], -1)
    step = np.einsum("...ij,...j->...i", rotation(theta[..., :-1]), delta[..., :2])
    xy = np.concatenate([np.zeros((*delta.shape[:-2], 1, 2)), np.cumsum(step, -2)], -2)
    return np.concatenate([xy, theta[..., None]], -1)


def positions_at(times: np.ndarray, poses: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Positions of ``poses`` (``(..., N, 3)`` at ``times``) linearly interpolated at ``q``."""
    f = np.interp(q, times, np.arange(len(times), dtype=float))
    i0 = np.minimum(np.floor(f).astype(int), len(times) - 2)
    w = (f - i0)[:, None]
    return (1.0 - w) * poses[..., i0, :2] + w * poses[..., i0 + 1, :2]


def horizon(log: Log, T: float, Q: np.ndarray, sigma_g: float, draws: int, spacing: float,
            rng: np.random.Generator) -> dict[str, Any]:  # fmt: skip
    """Measured and predicted along-track and heading-change errors over windows of ``T`` s."""
    t_ref, xy = reference_positions(log)
    starts = windows(log, T, spacing)
    offs = np.array([-CHORD, 0, CHORD, T - CHORD, T, T + CHORD])
    meas_l, meas_h, pred_l, pred_h, dist = [], [], [], [], []
    sq = np.sqrt(np.diag(Q))
    for s in starts:  # one window at a time, the draws vectorised
        k0 = int(np.searchsorted(log.times, s - CHORD))
        k1 = int(np.searchsorted(log.times, s + T + CHORD)) + 1
        tw = log.times[k0 : k1 + 1]
        u = log.controls[k0:k1]
        clean = relative_dr(log, u, k0)
        noisy = relative_dr(log, u + sq * rng.standard_normal((draws, *u.shape)), k0)
        q = s + offs

        # the data: dead reckoning against the truth, both frame-free
        truth_p = at_times(t_ref, xy, q)
        Ld, Hd = statistics(positions_at(tw, clean, q))
        Lt, Ht = statistics(truth_p)
        meas_l.append(Ld - Lt)
        meas_h.append(wrap(Hd - Ht))
        dist.append(float(np.sum(np.abs(u[:, 0]) * log.dt[k0:k1])))
        # the model: noisy dead reckoning against clean, the truth's own error added
        ref = positions_at(tw, clean, q)[None] + sigma_g * rng.standard_normal((draws, 6, 2))
        Ln, Hn = statistics(positions_at(tw, noisy, q))
        Lr, Hr = statistics(ref)
        pred_l.append(Ln - Lr)
        pred_h.append(wrap(Hn - Hr))
    ml, mh = np.asarray(meas_l), np.asarray(meas_h)
    pl, ph = np.concatenate(pred_l) if pred_l else np.zeros(0), (
        np.concatenate(pred_h) if pred_h else np.zeros(0))  # fmt: skip
    out = {"T": T, "windows": len(starts),
           "along_measured": robust_sigma(ml), "along_predicted": robust_sigma(pl),
           "along_bias": float(np.median(ml)) if len(ml) else float("nan"),
           "heading_measured": robust_sigma(mh), "heading_predicted": robust_sigma(ph),
           "heading_bias": float(np.median(mh)) if len(mh) else float("nan")}  # fmt: skip
    out["along_ratio"] = out["along_measured"] / out["along_predicted"]
    out["heading_ratio"] = out["heading_measured"] / out["heading_predicted"]
    # is the turn a constant calibration? heading error per metre driven, by half of the run
    half = starts < log.times[0] + 0.5 * (log.times[-1] - log.times[0])
    per_m = mh / np.maximum(np.asarray(dist), 1.0)
    for name, sel in (("first", half), ("second", ~half)):
        out[f"turn_mrad_per_m_{name}_half"] = 1e3 * float(np.median(per_m[sel])) if sel.any() else (
            float("nan"))  # fmt: skip
    return out


def markdown(header: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    lines = [f"# {header['title']}", "", f"Command: `{header['command']}`  ",
             f"Date: {header['date']}  ", f"Code revision: {header['revision']}", "",
             header["note"]]  # fmt: skip
    for r in runs:
        lines += ["", f"## {r['label']}", "", r["about"], "",
                  "| T [s] | windows | along: measured σ [m] | predicted σ [m] | ratio | median [m] | "
                  "heading: measured σ [mrad] | predicted σ [mrad] | ratio | median [mrad] | "
                  "turn per metre, 1st / 2nd half [mrad/m] |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for h in r["horizons"]:
            lines.append(
                f"| {h['T']:g} | {h['windows']} | {h['along_measured']:.3f} | "
                f"{h['along_predicted']:.3f} | {h['along_ratio']:.2f} | {h['along_bias']:+.3f} | "
                f"{1e3 * h['heading_measured']:.1f} | {1e3 * h['heading_predicted']:.1f} | "
                f"{h['heading_ratio']:.2f} | {1e3 * h['heading_bias']:+.1f} | "
                f"{h['turn_mrad_per_m_first_half']:+.2f} / {h['turn_mrad_per_m_second_half']:+.2f} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--horizons", type=float, nargs="+", default=[2, 5, 10, 20, 50, 100, 200])
    ap.add_argument("--draws", type=int, default=30)
    ap.add_argument("--gps-sigma", type=float, default=None,
                    help="the GPS's error σ per axis [m] (default: gps_local_scatter's)")  # fmt: skip
    ap.add_argument("--seed", type=int, default=1, help="the simulated Victoria's seed")
    ap.add_argument("--sam-reference", action="store_true",
                    help="also the real run against batch SAM's trajectory (no GPS)")  # fmt: skip
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    path, header = run_record("victoria-odometry", args.tag)
    real = victoria_log("laser", "laser")
    scatter = gps_local_scatter(real)
    sigma_g = float(np.mean(scatter)) if args.gps_sigma is None else args.gps_sigma
    header |= {
        "title": "Victoria Park: dead-reckoning error against the white control-noise model",
        "gps_local_scatter": scatter, "sigma_g": sigma_g,
        "note": (f"Statistics and prediction: module docstring. Windows every max(T/4, 1) s. GPS "
                 f"scatter about ±3 s of dead reckoning (robust σ per axis): {scatter[0]:.3f} / "
                 f"{scatter[1]:.3f} m; the real run's prediction adds σ_g = {sigma_g:.3f} m to "
                 f"each truth position. {args.draws} noise draws per window. σ is 1.4826 × MAD; "
                 "'median' is the measured error's median (a bias)."),
    }  # fmt: skip
    raw = victoria_log("0")
    with np.load(MAP_FILE) as d:
        mp = {k: d[k] for k in d.files}
    sim = victoria_sim(sim_base(raw), mp, args.seed)
    sim_q = np.diag(np.square([float(x) for x in SIM_CONTROL_SIGMAS.split(",")]))
    plan = [
        ("real, loader Q", real, real.control_cov, sigma_g,
         "The real run (loader's joint laser calibration), truth = cleaned GPS."),
        (f"sim seed {args.seed}, its true Q", sim, sim_q, 0.0,
         "The simulated Victoria, truth exact, predicted with its own (true, white) Q: the "
         "procedure's check."),
        (f"sim seed {args.seed}, loader Q", sim, real.control_cov, 0.0,
         "The same simulation predicted with the loader's Q (10× its true σ)."),
    ]  # fmt: skip
    if args.sam_reference:
        plan.insert(1, ("real, loader Q, against SAM", smoothed_reference(real), real.control_cov,
                        0.0, "The real run against batch SAM on the loader-noise iSAM2-NN's ids "
                        "(`sam_on_own_ids`): a reference from the laser, no GPS; SAM's own error "
                        "is not in the prediction."))  # fmt: skip
    runs: list[dict[str, Any]] = []
    for label, log, Q, sg, about in plan:
        rng = np.random.default_rng(0)
        hs = [horizon(log, T, Q, sg, args.draws, max(T / 4, 1.0), rng) for T in args.horizons]
        runs.append({"label": label, "about": about, "Q_diag": np.diag(Q).tolist(),
                     "sigma_g": sg, "horizons": hs})  # fmt: skip
        print(label, [(h["T"], round(h["along_ratio"], 2), round(h["heading_ratio"], 2))
                      for h in hs], flush=True)  # fmt: skip
        write_result(path, markdown(header, runs), {**header, "runs": runs})


if __name__ == "__main__":
    main()

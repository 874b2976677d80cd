"""Where iSAM2's error against the Victoria Park GPS comes from (issue 7).

iSAM2 with the configuration of ``bench_realworld.py`` (NN front end, pruning off) on the whole
run, scored against the cleaned GPS after SE(2) alignment, and then taken apart:

- **Per fix**: the aligned error of every GPS fix; the stretches where it exceeds 5 m (start, end,
  peak, where on the map, their share of the squared error), and how much of the RMSE the worst
  1 % / 5 % of the fixes carry.
- **GPS against odometry, without the estimate**: each fix against the dead-reckoned track of the
  ±10 s around it, that track rigidly fitted (Umeyama, ``slamkit.geometry.align_se2``) to the
  *other* fixes of the window (leave-one-out). Dead reckoning drifts little over 20 s, so a large
  residual marks a fix that disagrees with its neighbours *and* with the wheel odometry — a GPS
  error, whatever the estimate says. Then: do the estimate's large errors sit on such fixes?
- **Evaluation choices**: the time lag between GPS and encoder (speed profiles, data only), and
  the point of the vehicle the GPS is compared with (the pose is the laser's position; an antenna
  elsewhere on the car would put a heading-dependent offset into the error). The offset is fitted
  on the first half of the fixes and scored on the second, so no number below is fitted on the
  fixes it is scored on.

Nothing here changes the estimator; the GPS filters below are *diagnostics*, chosen after seeing
this estimate's errors, and are reported as such (not as the headline score).

Run: ``/work/venv/bin/python benchmarks/bench_victoria_errors.py [--quick] [--cache PATH]
[--steering-offset laser|RAD] [--laser-yaw RAD] [--tag TAG]`` (``--quick``: the first 300 s; ``--cache``: reuse a
pickled estimate of the same configuration if the file exists, else save it there;
``--steering-offset``: the loader's ``steering_offset``, default 0 = raw data; ``--laser-yaw``:
the loader's ``laser_yaw`` (every bearing rotated; ``laser`` with ``--steering-offset laser``: both
calibrated jointly from the laser);
``--set KEY=VALUE``: override one iSAM2 option of that configuration (repeatable);
``--calibrate-only``: the steering / laser-yaw table, no estimator run; ``--render FILE.json``:
write that result's ``.md`` again from its ``.json``). Writes ``benchmarks/results/victoria-errors-<date>.md``,
``.json`` and two figures.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import pickle
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import slamkit.datasets as ds
from slamkit.datasets import victoria_calibration as vc
from slamkit.evaluation import evaluate
from slamkit.experiments.runner import head_seconds
from slamkit.filtering.dead_reckoning import dead_reckoning
from slamkit.geometry import align_se2
from slamkit.plotting import plot_error_over_time, plot_trajectories
from slamkit.smoothing import Isam2Config, isam2
from slamkit.types import Estimate, Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_realworld as br

OUT = br.OUT
DATE = br.DATE
HALF_WINDOW = 10.0  # s, the dead-reckoning window of the GPS self-consistency check
EPISODE_M = 5.0  # m, an "episode" is a run of fixes with aligned error above this


def gps_odometry_residuals(
    t: np.ndarray, xy: np.ndarray, dr_t: np.ndarray, dr_xy: np.ndarray, half: float = HALF_WINDOW
) -> np.ndarray:
    """Leave-one-out residual vector ``(N, 2)`` of each GPS fix against the dead-reckoned track
    around it.

    For fix k: the dead-reckoned positions at the fixes within ``±half`` s (k excluded) are fitted
    rigidly onto those fixes; the residual is fix k minus the fitted track at t_k. NaN where
    fewer than 5 other fixes fall in the window. A loop over fixes (each a 2-D Procrustes on
    ≤ 100 points), not over particles.
    """
    p = np.column_stack([np.interp(t, dr_t, dr_xy[:, 0]), np.interp(t, dr_t, dr_xy[:, 1])])
    lo = np.searchsorted(t, t - half)
    hi = np.searchsorted(t, t + half, side="right")
    out = np.full((len(t), 2), np.nan)
    for k in range(len(t)):
        j = np.r_[lo[k] : k, k + 1 : hi[k]]
        if len(j) < 5:
            continue
        T = align_se2(p[j], xy[j])
        out[k] = xy[k] - T.apply_points(p[k : k + 1])[0]
    return out


def gps_odometry_residual(
    t: np.ndarray, xy: np.ndarray, dr_t: np.ndarray, dr_xy: np.ndarray, half: float = HALF_WINDOW
) -> np.ndarray:
    """The distance of :func:`gps_odometry_residuals` (NaN where it is NaN)."""
    return np.hypot(*gps_odometry_residuals(t, xy, dr_t, dr_xy, half).T)


def gps_lag(t: np.ndarray, xy: np.ndarray, log: Log) -> dict[str, Any]:
    """GPS-vs-encoder time lag from the distance driven over 1 s (data only, no estimate)."""
    u_t = log.times
    speed = np.abs(log.controls[:, 0])
    cs = np.concatenate([[0.0], np.cumsum(speed * np.diff(u_t))])
    i = np.arange(len(t) - 5)
    j = i + 5
    ok = np.abs((t[j] - t[i]) - 1.0) < 0.05
    gd = np.linalg.norm(xy[j[ok]] - xy[i[ok]], axis=1)
    lags = np.round(np.arange(-0.5, 0.501, 0.05), 3)
    rms = []
    for lag in lags:
        ed = np.interp(t[j[ok]] - lag, u_t, cs) - np.interp(t[i[ok]] - lag, u_t, cs)
        rms.append(float(np.sqrt(np.mean((gd - ed) ** 2))))
    best = float(lags[int(np.argmin(rms))])
    ed0 = np.interp(t[j[ok]], u_t, cs) - np.interp(t[i[ok]], u_t, cs)
    return {"lags_s": lags.tolist(), "rms_m": rms, "best_lag_s": best,
            "gps_over_encoder_distance": float(gd.sum() / ed0.sum()), "pairs": int(ok.sum())}  # fmt: skip


def offset_points(poses: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """World position of the body-frame point ``offset`` (forward, left) at each pose."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    return poses[:, :2] + np.column_stack(
        [c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]]
    )


def fit_offset(poses: np.ndarray, gps: np.ndarray) -> np.ndarray:
    """Least-squares body offset ``d`` and SE(2) alignment ``(φ, t)`` of ``poses`` onto ``gps``.

    ``g = R_φ p + t + R_φ R_θ d``; plane rotations commute, so with ``u = R_φ d`` the model is
    linear in ``(t, u)`` for fixed φ: a bounded 1-D search over φ (around the Umeyama angle of
    the bare positions) with the linear least squares inside.
    """
    from scipy.optimize import minimize_scalar

    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    A = np.zeros((2 * len(c), 4))
    A[0::2, 0] = A[1::2, 1] = 1.0
    A[0::2, 2], A[0::2, 3], A[1::2, 2], A[1::2, 3] = c, -s, s, c

    def solve(phi: float) -> tuple[float, np.ndarray]:
        cp, sp = np.cos(phi), np.sin(phi)
        b = (gps - poses[:, :2] @ np.array([[cp, -sp], [sp, cp]]).T).reshape(-1)
        sol = np.linalg.lstsq(A, b, rcond=None)[0]
        return float(np.sum((A @ sol - b) ** 2)), sol

    phi0 = align_se2(poses[:, :2], gps).theta
    phi = float(minimize_scalar(lambda f: solve(f)[0], bounds=(phi0 - 0.5, phi0 + 0.5),
                                method="bounded", options={"xatol": 1e-12}).x)  # fmt: skip
    u = solve(phi)[1][2:]
    cp, sp = np.cos(phi), np.sin(phi)
    return np.array([cp * u[0] + sp * u[1], -sp * u[0] + cp * u[1]])


def aligned_rmse(points: np.ndarray, gps: np.ndarray) -> float:
    T = align_se2(points, gps)
    return float(np.sqrt(np.mean(np.sum((T.apply_points(points) - gps) ** 2, axis=1))))


def episodes(t: np.ndarray, e: np.ndarray, xy: np.ndarray, thr: float) -> list[dict[str, Any]]:
    """Runs of consecutive fixes with error above ``thr`` (a gap > 30 s between fixes ends one)."""
    above = e > thr
    out: list[dict[str, Any]] = []
    sse = float(np.sum(e**2))
    k = 0
    while k < len(e):
        if not above[k]:
            k += 1
            continue
        j = k
        while j + 1 < len(e) and above[j + 1] and t[j + 1] - t[j] < 30.0:
            j += 1
        seg = slice(k, j + 1)
        m = k + int(np.argmax(e[seg]))
        out.append({"t_start": float(t[k]), "t_end": float(t[j]), "fixes": j - k + 1,
                    "peak_m": float(e[m]), "t_peak": float(t[m]),
                    "gps_xy_peak": [float(xy[m, 0]), float(xy[m, 1])],
                    "share_of_sse": float(np.sum(e[seg] ** 2) / sse)})  # fmt: skip
        k = j + 1
    return out


def joint_offsets(
    log: Log, deltas: np.ndarray, yaws: np.ndarray, dt: float = 2.0, gate: float = 1.5
) -> tuple[list[list[float]], int]:
    """Median trunk-placement distance (as
    :func:`slamkit.datasets.victoria_calibration.calibrate_steering`) over a grid of steering
    offsets δ (rows) and laser yaw offsets ε added to every bearing (columns): can a rotated
    laser explain what the steering offset explains? Pairs from the calibrated δ̂ are not used;
    they are formed once at δ = the middle of ``deltas``."""
    m = log.measurements
    mid = float(deltas[len(deltas) // 2])
    a, b = vc.scan_pairs(log, vc.dead_reckon_offsets(log, [mid])[0], dt, gate)
    P = vc.dead_reckon_offsets(log, deltas)
    out = []
    for eps in yaws:
        lg = log.replace(measurements=dataclasses.replace(m, bearing=m.bearing + eps))
        e = np.linalg.norm(vc.world_points(lg, P, a) - vc.world_points(lg, P, b), axis=-1)
        out.append(np.median(e, axis=1))
    return np.array(out).T.tolist(), len(a)


def calibration_only() -> None:
    """``--calibrate-only``: the steering / laser-yaw table, no estimator run."""
    log = ds.load("victoria-park", data_dir=br.DATA)  # raw steering
    deltas = np.round(np.arange(0.0, 0.00801, 0.001), 4)
    yaws = np.round(np.arange(-0.04, 0.01001, 0.01), 3)
    tab, pairs = joint_offsets(log, deltas, yaws)
    i, j = np.unravel_index(int(np.argmin(tab)), (len(deltas), len(yaws)))
    cmd = "/work/venv/bin/python benchmarks/bench_victoria_errors.py " + " ".join(sys.argv[1:])
    lines = [
        "# Victoria Park: steering offset and laser yaw from the laser alone (no GPS)",
        "",
        f"Command: `{cmd}`; run at {_dt.datetime.now().isoformat(timespec='seconds')}.",
        "",
        f"Median distance [m] between the world placements of the same trunk seen 2 s apart "
        f"({pairs} pairs, mutual nearest neighbours within 1.5 m), through dead reckoning with "
        "the steering readings shifted by δ (rows) and every bearing by ε (columns). Smallest: "
        f"δ = {deltas[i]:+.4f} rad, ε = {yaws[j]:+.3f} rad ({tab[i][j]:.4f} m); at (0, 0) "
        f"{tab[0][list(yaws).index(0.0)]:.4f} m.",
        "",
        "| δ \\ ε | " + " | ".join(f"{y:+.3f}" for y in yaws) + " |",
        "|---|" + "---|" * len(yaws),
    ]
    lines += [f"| {d:+.4f} | " + " | ".join(f"{v:.4f}" for v in r) + " |"
              for d, r in zip(deltas, tab, strict=True)]  # fmt: skip
    lines += ["", " ".join((joint_offsets.__doc__ or "").split()), ""]
    (OUT / f"victoria-steering-calibration-{DATE}.md").write_text("\n".join(lines))
    print("\n".join(lines))


def get_estimate(log: Log, cache: Path | None) -> tuple[Estimate, float, str]:
    if cache is not None and cache.exists():
        with cache.open("rb") as f:
            d = pickle.load(f)
        CPU_S.append(float(d.get("cpu", float("nan"))))
        return d["est"], float(d["wall"]), f"cached estimate {cache}"
    cfg = Isam2Config(**config())
    t0, c0 = time.perf_counter(), time.process_time()
    est = isam2(log, cfg)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    CPU_S.append(cpu)
    if cache is not None:
        with cache.open("wb") as f:
            pickle.dump({"est": est, "wall": wall, "cpu": cpu}, f)
    return est, wall, "computed in this run"


CPU_S: list[float] = []  # process CPU seconds of the iSAM2 run (time.process_time)


def config() -> dict[str, Any]:
    """``bench_realworld``'s Victoria configuration with ``--set KEY=VALUE`` overrides (values
    read as Python literals where they parse, else kept as text), e.g. ``--set association=jcbb``."""
    import ast

    out = dict(br.CONFIGS["victoria-park"])
    argv = sys.argv[1:]
    for i, a in enumerate(argv[:-1]):
        if a == "--set":
            key, _, text = argv[i + 1].partition("=")
            try:
                out[key] = ast.literal_eval(text)
            except (ValueError, SyntaxError):
                out[key] = text
    return out


def main() -> None:
    if "--calibrate-only" in sys.argv:
        calibration_only()
        return
    if "--render" in sys.argv:  # write the .md of a result .json again (the same numbers)
        src = Path(sys.argv[sys.argv.index("--render") + 1])
        src.with_suffix(".md").write_text(markdown(json.loads(src.read_text()), src.stem))
        return
    quick = "--quick" in sys.argv
    cache = Path(sys.argv[sys.argv.index("--cache") + 1]) if "--cache" in sys.argv else None
    steer = sys.argv[sys.argv.index("--steering-offset") + 1] if (
        "--steering-offset" in sys.argv) else "0"  # fmt: skip
    yaw = sys.argv[sys.argv.index("--laser-yaw") + 1] if "--laser-yaw" in sys.argv else "0"
    log = br.victoria_log(steer, yaw)
    if quick:
        log = head_seconds(log, 300.0)
    calib: dict[str, Any] = {}
    if log.meta["steering_offset"] != "none":
        calib = {"steering_offset_rad": log.meta["steering_offset_rad"],
                 "source": log.meta["steering_offset"],
                 "calibration": log.meta.get("steering_calibration"),
                 "rule": vc.__doc__}  # fmt: skip
    est, wall, source = get_estimate(log, cache)
    m = evaluate(est, log)
    s = m.series
    assert s is not None and log.truth is not None
    t, e, gps = s.times, s.ate, s.true[:, :2]
    n = len(e)
    order = np.argsort(e)[::-1]
    sse = float(np.sum(e**2))
    res: dict[str, Any] = {
        "ate_rmse": m.ate_rmse, "ate_max": m.ate_max, "t_max": float(t[order[0]]),
        "gps_xy_max": gps[order[0]].tolist(), "fixes": n, "wall_s": wall, "estimate": source,
        "cpu_s": CPU_S[-1],
        "share_sse_worst_1pct": float(np.sum(e[order[: n // 100]] ** 2) / sse),
        "share_sse_worst_5pct": float(np.sum(e[order[: n // 20]] ** 2) / sse),
        "rmse_without_worst_1pct": float(np.sqrt(np.mean(e[order[n // 100 :]] ** 2))),
        "rmse_without_worst_5pct": float(np.sqrt(np.mean(e[order[n // 20 :]] ** 2))),
        "median_m": float(np.median(e)),
    }  # fmt: skip
    res["episodes_over_5m"] = episodes(t, e, gps, EPISODE_M)

    # GPS against odometry (no estimate involved)
    dr = dead_reckoning(log)
    r = gps_odometry_residual(t, gps, dr.times, dr.poses[:, :2])
    res["gps_residual_median_m"] = float(np.nanmedian(r))
    res["gps_residual_p90_m"] = float(np.nanpercentile(r, 90))
    for ep in res["episodes_over_5m"]:
        inside = (t >= ep["t_start"]) & (t <= ep["t_end"])
        ep["gps_residual_median_m"] = float(np.nanmedian(r[inside]))
        ep["gps_residual_at_peak_m"] = float(r[np.argmin(np.abs(t - ep["t_peak"]))])
    big = e > EPISODE_M
    res["gps_residual_median_where_error_over_5m"] = (
        float(np.nanmedian(r[big])) if big.any() else None
    )
    res["gps_residual_median_where_error_under_2m"] = float(np.nanmedian(r[e < 2.0]))
    res["corr_error_vs_gps_residual"] = float(
        np.corrcoef(e[np.isfinite(r)], r[np.isfinite(r)])[0, 1]
    )
    filt = []
    for tau in (1.0, 2.0, 3.0, 5.0):
        keep = np.isfinite(r) & (r <= tau)
        filt.append({"tau_m": tau, "fixes_kept": int(keep.sum()),
                     "rmse_realigned_m": aligned_rmse(s.est[keep, :2], gps[keep]),
                     "max_m": float(e[keep].max())})  # fmt: skip
    res["score_on_gps_consistent_with_odometry"] = filt

    # evaluation choices: time lag, antenna point
    res["gps_lag"] = gps_lag(t, gps, log)
    half = n // 2
    d1 = fit_offset(s.est[:half], gps[:half])
    cand = {"laser (pose, 0, 0)": np.zeros(2), "rear axle centre (-3.78, -0.5)": np.array([-3.78, -0.5]),
            "front axle centre (-0.95, -0.5)": np.array([-0.95, -0.5]),
            f"fitted on first half ({d1[0]:.2f}, {d1[1]:.2f})": d1}  # fmt: skip
    res["antenna_point"] = [
        {"point": k, "rmse_second_half_m": aligned_rmse(offset_points(s.est[half:], d), gps[half:]),
         "rmse_all_m": aligned_rmse(offset_points(s.est, d), gps)}
        for k, d in cand.items()
    ]  # fmt: skip

    res["steering_calibration"] = calib
    res["laser_yaw_rad"] = log.meta["laser_yaw_rad"]
    user_tag = sys.argv[sys.argv.index("--tag") + 1] if "--tag" in sys.argv else ""
    tag = (f"-{user_tag}" if user_tag else "-steer" if calib else "") + ("-quick" if quick else "")
    stem = OUT / f"victoria-errors-{DATE}{tag}"
    plot_error_over_time(m, labels=["isam2 (nn, prune off)"], path=f"{stem}-time.png",
                         title="Victoria Park: iSAM2 error against the cleaned GPS")  # fmt: skip
    plot_trajectories(m, labels=["isam2 (nn, prune off)"], path=f"{stem}-map.png",
                      title="Victoria Park: iSAM2 (aligned) over the cleaned GPS")  # fmt: skip
    np.savez_compressed(f"{stem}-series.npz", t=t, ate=e, gps=gps, est=s.est, gps_residual=r)
    commit = br.revision()
    cmd = "/work/venv/bin/python benchmarks/bench_victoria_errors.py " + " ".join(sys.argv[1:])
    res.update(command=cmd, date=_dt.datetime.now().isoformat(timespec="seconds"), commit=commit,
               config=config())  # fmt: skip
    Path(f"{stem}.json").write_text(json.dumps(res, indent=1))
    Path(f"{stem}.md").write_text(markdown(res, stem.name))
    print(Path(f"{stem}.md").read_text())


def markdown(res: dict[str, Any], stem: str) -> str:
    """The result as a short report (numbers only; the reading goes in docs/design.md)."""
    f = br.fmt
    lines = [
        "# iSAM2 on Victoria Park: where the error against the GPS comes from",
        "",
        f"Command: `{res['command']}`; run at {res['date']} at commit {res['commit']} on the shared "
        f"2-core machine; estimate: {res['estimate']} (iSAM2 wall {res['wall_s']:.0f} s under "
        f"load from other sessions, CPU {res.get('cpu_s', float('nan')):.0f} s)."
        + (
            f" Diagnostic: every bearing {res['laser_yaw_rad']:+.4f} rad (laser yaw)."
            if res.get("laser_yaw_rad")
            else ""
        ),
        "",
        f"iSAM2 (config below) against the cleaned GPS, SE(2)-aligned: ate_rmse {f(res['ate_rmse'])} m, "
        f"median {f(res['median_m'])} m, max {f(res['ate_max'])} m at t = {res['t_max']:.2f} s "
        f"(GPS {res['gps_xy_max'][0]:.1f}, {res['gps_xy_max'][1]:.1f}), {res['fixes']} fixes. "
        f"The worst 1 % of fixes carry {100 * res['share_sse_worst_1pct']:.1f} % of the squared "
        f"error (RMSE without them {f(res['rmse_without_worst_1pct'])} m), the worst 5 % "
        f"{100 * res['share_sse_worst_5pct']:.1f} % (without them {f(res['rmse_without_worst_5pct'])} m).",
        "",
        f"Figures: `{stem}-time.png` (error against time), `{stem}-map.png` (aligned trajectory "
        f"over the GPS); per-fix series in `{stem}-series.npz`.",
        "",
        f"## Episodes with error > {EPISODE_M:g} m",
        "",
        "`gps_res`: the fix's leave-one-out residual against the dead-reckoned track of the "
        f"±{HALF_WINDOW:g} s around it (GPS vs odometry only; the estimate is not involved). "
        f"Over all fixes: median {f(res['gps_residual_median_m'])} m, 90th percentile "
        f"{f(res['gps_residual_p90_m'])} m; median where the estimate's error is > 5 m: "
        f"{f(res['gps_residual_median_where_error_over_5m'])} m, where < 2 m: "
        f"{f(res['gps_residual_median_where_error_under_2m'])} m; correlation of the two per fix "
        f"{f(res['corr_error_vs_gps_residual'])}.",
        "",
        "| t_start | t_end | fixes | peak_m | t_peak | GPS x, y at peak | share of SSE | gps_res median | gps_res at peak |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for ep in res["episodes_over_5m"]:
        lines.append(
            f"| {ep['t_start']:.2f} | {ep['t_end']:.2f} | {ep['fixes']} | {f(ep['peak_m'])} | "
            f"{ep['t_peak']:.2f} | {ep['gps_xy_peak'][0]:.1f}, {ep['gps_xy_peak'][1]:.1f} | "
            f"{100 * ep['share_of_sse']:.2f} % | {f(ep['gps_residual_median_m'])} | "
            f"{f(ep['gps_residual_at_peak_m'])} |"
        )
    lines += [
        "",
        "## Score on the fixes that agree with the odometry (diagnostic, chosen after the fact)",
        "",
        "Fixes with gps_res ≤ τ kept, the estimate re-aligned on them. Not a headline score: "
        "the rule was written after seeing this estimate's errors.",
        "",
        "| τ [m] | fixes kept | ate_rmse | ate_max |",
        "|---|---|---|---|",
    ]
    lines += [f"| {r['tau_m']:g} | {r['fixes_kept']} | {f(r['rmse_realigned_m'])} | {f(r['max_m'])} |"
              for r in res["score_on_gps_consistent_with_odometry"]]  # fmt: skip
    lag = res["gps_lag"]
    lines += [
        "",
        "## Evaluation choices",
        "",
        f"GPS time vs encoder time (distance over 1 s, {lag['pairs']} fix pairs, data only): "
        f"best lag {lag['best_lag_s']:+.2f} s on the grid −0.5..0.5 s (rms "
        f"{min(lag['rms_m']):.3f} m, at 0 s {lag['rms_m'][len(lag['rms_m']) // 2]:.3f} m); "
        f"GPS distance / encoder distance {lag['gps_over_encoder_distance']:.3f}.",
        "",
        "Point of the car compared with the GPS (body frame, forward/left of the laser; the "
        "estimate re-aligned for each); the fitted offset is fitted on the first half of the fixes:",
        "",
        "| point | ate_rmse second half | ate_rmse all |",
        "|---|---|---|",
    ]
    lines += [f"| {a['point']} | {f(a['rmse_second_half_m'])} | {f(a['rmse_all_m'])} |"
              for a in res["antenna_point"]]  # fmt: skip
    cal = res.get("steering_calibration") or {}
    if cal and cal.get("calibration"):
        c = cal["calibration"]
        lines += ["", "## Steering offset from the laser (no GPS)", "",
                  f"Loaded with `steering_offset=\"laser\"`: the Log's steering readings shifted "
                  f"by δ̂ = {cal['steering_offset_rad']:+.4f} rad, chosen on laser and odometry only "
                  f"({c['rule']}; {c['pairs']} pairs in the fine pass):", "",
                  "| δ [rad] | median [m] | rms [m] |", "|---|---|---|"]  # fmt: skip
        if "yaws_rad" in c:  # the joint (steering, laser yaw) calibration: a grid
            lines[-4] = (
                f'Loaded with `steering_offset="laser", laser_yaw="laser"`: steering '
                f"+ δ̂ = {cal['steering_offset_rad']:+.4f} rad and every bearing + ε̂ = "
                f"{res['laser_yaw_rad']:+.4f} rad, chosen on laser and odometry only "
                f"({c['rule']}; {c['pairs']} pairs in the fine pass); median [m]:"
            )
            lines[-2:] = ["| δ \\ ε [rad] | " + " | ".join(f"{e:+.4f}" for e in c["yaws_rad"])
                          + " |", "|---|" + "---|" * len(c["yaws_rad"])]  # fmt: skip
            lines += [f"| {d:+.4f} | " + " | ".join(f"{v:.4f}" for v in row) + " |"
                      for d, row in zip(c["offsets_rad"], c["median_m"], strict=True)]  # fmt: skip
        else:
            lines += [f"| {d:+.4f} | {md:.4f} | {r:.4f} |" for d, md, r in
                      zip(c["offsets_rad"], c["median_m"], c["rms_m"], strict=True)]  # fmt: skip
        lines += ["", " ".join((cal["rule"] or "").split("References")[0].split())]
    elif cal:
        lines += ["", f"Steering offset given: {cal['steering_offset_rad']:+.4f} rad."]
    lines += ["", "Config (bench_realworld.py):", "", "```json",
              json.dumps(res["config"], indent=1), "```", "",
              (__doc__ or "").split("Run:")[0].strip(), ""]  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    main()

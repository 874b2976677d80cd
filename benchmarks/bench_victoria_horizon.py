"""Victoria Park: does the data after iSAM2's worst stretch pull it away from the GPS? (issue 7)

iSAM2 (``bench_realworld.CONFIGS``, NN front end) at the loader's joint laser calibration has its
largest error at the top of the map, t ≈ 1286-1329 s (6.8 m RMSE there), where the EKF, which
has seen only the data up to each instant, is 2.8-3.9 m off. Breaking the stretch's loop closures
moves it by ≤ 1.5 m (``bench_victoria_stretch.py``). The remaining difference between the two
families is what comes *after* the stretch: a filter never revises its estimate of a past pose, a
smoother does. So, with the iSAM2 run's ids held fixed:

1. iSAM2's own online trajectory (the estimate of each pose right after it was added: what a
   filter would report) and its final one;
2. the EKF-NN of ``bench_realworld_filters`` (its own associations);
3. each family on the other's associations: the EKF with the iSAM2 ids as known, batch SAM on
   the EKF's ids (data to the stretch's end, and the whole run);
4. batch SAM on the data up to a horizon T only (``runner.head_seconds``), for T from the
   stretch's end to the end of the run.

Every trajectory is scored over the stretch's GPS fixes two ways: aligned by one SE(2) fit on
the fixes up to the stretch's end (a frame common to every horizon), and aligned on the stretch
alone (its shape, free of the drift that came before). ``vs_final`` is the distance over the
stretch between a trajectory and the full-run SAM solution, in the estimator's frame (no GPS).
If the error grows with T, later data moves the stretch and a filter's answer there is better
because it never sees that data; if it is already there at T = the stretch's end, it is not
the smoothing. A diagnostic: the GPS scores it and chooses nothing in any estimator.

Run: ``/work/venv/bin/python benchmarks/bench_victoria_horizon.py [--start 1286 --end 1329]
[--horizons 1329,1349,...] [--tag T] [--isam2-cache NPZ]``; writes ``benchmarks/results/victoria-horizon-<date>[-T]``
``.md`` and ``.json`` after every solve.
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

from slamkit.evaluation.trajectory import Matched, absolute_errors, align, match_truth
from slamkit.experiments.runner import head_seconds
from slamkit.filtering.ekf import EKFConfig, run_ekf
from slamkit.smoothing import Isam2Config, isam2, sam
from slamkit.smoothing.frontend import associations, with_associations
from slamkit.types import Estimate, Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_realworld import (
    CONFIGS,
    OUT,
    SAM_EXTRA,
    md_table,
    revision,
    sam_on_ids_config,
    steering_note,
    victoria_log,
)
from bench_realworld_filters import SETTINGS

HORIZONS = (1329.0, 1349.0, 1380.0, 1420.0, 1460.0, 1500.0)


def subset(m: Matched, mask: np.ndarray) -> Matched:
    """The matched rows under ``mask``."""
    cov = None if m.est_cov is None else m.est_cov[mask]
    return dataclasses.replace(m, times=m.times[mask], est=m.est[mask], true=m.true[mask],
                               est_cov=cov, est_index=m.est_index[mask])  # fmt: skip


def stretch_scores(
    est: Estimate, log: Log, t0: float, t1: float, final: Estimate | None, online: bool = False
) -> dict[str, float]:
    """Errors over the GPS fixes in [t0, t1] (module docstring): common-frame and local."""
    m = match_truth(est, log, poses="online" if online else "poses")
    upto, inside = m.times <= t1, (m.times >= t0) & (m.times <= t1)
    common = absolute_errors(subset(m, inside), align(subset(m, upto)))
    local = absolute_errors(subset(m, inside), align(subset(m, inside)))
    run = absolute_errors(m, align(m))  # the usual score: aligned on every fix it covers
    out = {"fixes": int(inside.sum()), "run_rmse": float(np.sqrt(np.mean(run**2))),
           "common_rmse": float(np.sqrt(np.mean(common**2))), "common_max": float(common.max()),
           "local_rmse": float(np.sqrt(np.mean(local**2))), "local_max": float(local.max())}  # fmt: skip
    if final is not None:
        poses = est.online_poses if online else est.poses
        assert poses is not None
        t = m.times[inside]
        here = np.column_stack([np.interp(t, est.times, poses[:, i]) for i in (0, 1)])
        ref = np.column_stack([np.interp(t, final.times, final.poses[:, i]) for i in (0, 1)])
        d = np.hypot(*(here - ref).T)
        out |= {"vs_final_rmse": float(np.sqrt(np.mean(d**2))), "vs_final_max": float(d.max())}
    return out


def gps_steps(log: Log, a: float, b: float, n: int = 3) -> list[dict[str, float]]:
    """The ``n`` largest moves between consecutive GPS fixes in [a, b] (facts, no threshold)."""
    assert log.truth is not None
    t, p = log.truth.times, log.truth.poses[:, :2]
    k = np.where((t[:-1] >= a) & (t[1:] <= b))[0]
    d = np.hypot(*(p[k + 1] - p[k]).T)
    return [{"from_s": float(t[k[i]]), "to_s": float(t[k[i] + 1]), "metres": float(d[i])}
            for i in np.argsort(-d)[:n]]  # fmt: skip


def associated(log: Log) -> Log:
    """The rows with a landmark id only (a known-association EKF refuses unassociated rows)."""
    return log.select_measurements(log.measurements.landmark_id >= 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--start", type=float, default=1286.0)
    ap.add_argument("--end", type=float, default=1329.0)
    ap.add_argument("--horizons", default=",".join(f"{h:g}" for h in HORIZONS),
                    help="comma-separated horizons T [s]; the full run is always added")  # fmt: skip
    ap.add_argument("--tag", default="")
    ap.add_argument("--isam2-cache", default=None, metavar="NPZ",
                    help="load the iSAM2 estimate from here if it exists, else save it there")  # fmt: skip
    args = ap.parse_args()
    a, b = args.start, args.end
    horizons = sorted(float(h) for h in args.horizons.split(",") if h)
    log = victoria_log("laser", "laser")
    path = OUT / f"victoria-horizon-{_dt.date.today().isoformat()}" \
        f"{'-' + args.tag if args.tag else ''}"  # fmt: skip
    cmd = "/work/venv/bin/python benchmarks/bench_victoria_horizon.py " + " ".join(sys.argv[1:])
    ekf_opts = SETTINGS["victoria-park"]["ekf-nn"]
    header = {"command": cmd, "date": _dt.datetime.now().isoformat(timespec="seconds"),
              "gps_steps": gps_steps(log, a, b), "revision": revision(), "note": steering_note(log), "stretch_s": [a, b],
              "settings": {"isam2": CONFIGS["victoria-park"], "sam_extra": SAM_EXTRA,
                           "ekf": ekf_opts}}  # fmt: skip
    rows: list[dict[str, Any]] = []

    def write() -> None:
        path.with_suffix(".json").write_text(json.dumps({**header, "rows": rows}, indent=1))
        path.with_suffix(".md").write_text(markdown(header, rows))

    t = time.perf_counter()
    cache = Path(args.isam2_cache) if args.isam2_cache else None
    loaded = cache is not None and cache.exists()
    if loaded:  # a rerun of the cheap rows (the 6-min run once)
        assert cache is not None
        est_i = Estimate.load(cache)
    else:
        est_i = isam2(log, Isam2Config(**CONFIGS["victoria-park"]))
        if cache is not None:
            est_i.save(cache)
    wall_i = time.perf_counter() - t
    ids = associations(est_i)
    fixed = with_associations(log, ids)
    scfg = sam_on_ids_config("victoria-park")
    t = time.perf_counter()
    final = sam(fixed, scfg)
    wall_f = time.perf_counter() - t
    rows.append({"case": "sam, full run (reference)", "horizon_s": float(log.times[-1]),
                 **stretch_scores(final, log, a, b, None), "wall_s": wall_f})  # fmt: skip
    rows.append({"case": "isam2, final" + (" (from --isam2-cache)" if loaded else ""),
                 **stretch_scores(est_i, log, a, b, final),
                 **({} if loaded else {"wall_s": wall_i})})  # fmt: skip
    rows.append({"case": "isam2, online", **stretch_scores(est_i, log, a, b, final, online=True)})
    write()
    t = time.perf_counter()
    est_e = run_ekf(log, np.random.default_rng(0), EKFConfig(**ekf_opts))
    rows.append({"case": "ekf-nn (its own ids)", **stretch_scores(est_e, log, a, b, final),
                 "wall_s": time.perf_counter() - t})  # fmt: skip
    write()
    # which half of the difference is association: each family on the other's ids
    t = time.perf_counter()
    known = EKFConfig(association="known")
    ekf_on_i = run_ekf(associated(fixed), np.random.default_rng(0), known)
    rows.append({"case": "ekf on the iSAM2 ids", **stretch_scores(ekf_on_i, log, a, b, final),
                 "wall_s": time.perf_counter() - t})  # fmt: skip
    ids_e = associations(est_e)  # rows of landmarks the EKF pruned left out: its final map's
    on_e = with_associations(log, np.where(np.isin(ids_e, list(est_e.landmarks)), ids_e, -2))
    for h in (b, float(log.times[-1])):
        t = time.perf_counter()
        est = sam(head_seconds(on_e, h - float(log.times[0])), scfg)
        rows.append({"case": f"sam on the EKF's ids, data to {h:g} s", "horizon_s": h,
                     **stretch_scores(est, log, a, b, final), "wall_s": time.perf_counter() - t})  # fmt: skip
        write()
    figure({"isam2 (final)": (est_i, False), "isam2 (online)": (est_i, True),
            "ekf-nn": (est_e, False), "ekf on the iSAM2 ids": (ekf_on_i, False)},
           log, a, b, path.with_suffix(".png"))  # fmt: skip
    for h in horizons:
        cut = head_seconds(fixed, h - float(log.times[0]))
        t = time.perf_counter()
        est = sam(cut, scfg)
        rows.append(
            {
                "case": f"sam, data to {h:g} s",
                "horizon_s": h,
                **stretch_scores(est, log, a, b, final),
                "wall_s": time.perf_counter() - t,
            }
        )
        print(rows[-1]["case"], f"{rows[-1]['common_rmse']:.2f} m", flush=True)
        write()
    print(path.with_suffix(".md").read_text())


def figure(
    curves: dict[str, tuple[Estimate, bool]],
    log: Log,
    a: float,
    b: float,
    path: Path,
    before: float = 120.0,
    after: float = 40.0,
) -> None:
    """The stretch and the ``before`` / ``after`` seconds around it, each trajectory in the GPS
    frame by its common alignment (fixes up to ``b``); right: its error over time there."""
    from matplotlib.figure import Figure

    from slamkit.plotting import save_figure

    fig = Figure(figsize=(13.0, 5.5))
    ax, ax_e = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.1, 1.0]})
    first = True
    for name, (est, online) in curves.items():
        m = match_truth(est, log, poses="online" if online else "poses")
        T = align(subset(m, m.times <= b))
        win = (m.times >= a - before) & (m.times <= b + after)
        p = T.apply_points(m.est[win, :2])
        if first:  # the GPS once (every curve is matched at the same fixes)
            g = m.true[win, :2]
            inside = (m.times[win] >= a) & (m.times[win] <= b)
            ax.scatter(g[:, 0], g[:, 1], s=6, color="0.6", label="GPS")
            ax.scatter(g[inside, 0], g[inside, 1], s=8, color="black",
                       label=f"GPS {a:g}-{b:g} s")  # fmt: skip
            first = False
        (line,) = ax.plot(p[:, 0], p[:, 1], lw=1.2, label=name)
        ax_e.plot(m.times[win], np.hypot(*(p - m.true[win, :2]).T), lw=1.0,
                  color=line.get_color(), label=name)  # fmt: skip
    ax.set(xlabel="x [m]", ylabel="y [m]", title=f"{log.name}: aligned on every fix up to {b:g} s")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    ax_e.axvspan(a, b, color="0.9")
    ax_e.set(xlabel="time [s]", ylabel="distance to the GPS fix [m]", title="error (same frames)")
    ax_e.grid(True, alpha=0.3)
    ax_e.legend(loc="best", fontsize="small")
    save_figure(fig, path)


def markdown(header: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    cols = ["case", "horizon_s", "fixes", "run_rmse", "common_rmse", "common_max", "local_rmse",
            "local_max", "vs_final_rmse", "vs_final_max", "wall_s"]  # fmt: skip
    a, b = header["stretch_s"]
    lines = ["# Victoria Park: iSAM2's worst stretch against the data horizon", "",
             f"Command: `{header['command']}`  ",
             f"Date: {header['date']}; code revision {header['revision']}; shared 2-core machine.",
             "", header["note"], "",
             f"Stretch {a:g}-{b:g} s. `run_rmse`: the ATE RMSE over every fix the trajectory "
             "covers (SE(2)-aligned on them, as `evaluate`). Errors in m over the stretch's GPS "
             "fixes: `common_*` after one SE(2) "
             f"alignment on every fix up to {b:g} s, `local_*` after aligning on the stretch "
             "alone; `vs_final_*` the distance to the full-run SAM solution over the stretch "
             "(estimator frame, no GPS). SAM rows: batch SAM on the iSAM2 run's ids, data up "
             "to the horizon only.", "",
             *md_table(cols, rows, digits=2), "",
             "Largest steps between consecutive GPS fixes in the stretch: " + "; ".join(
                 f"{g['from_s']:.1f} → {g['to_s']:.1f} s: {g['metres']:.1f} m"
                 for g in header["gps_steps"]) + ".", "",
             "Settings:", "", "```", json.dumps(header["settings"], indent=1), "```", ""]  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    main()

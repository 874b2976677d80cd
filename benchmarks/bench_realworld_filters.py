"""Real-world runs of the filters with unknown data association: Victoria Park and the Car Park.

Methods: EKF-SLAM with nearest neighbour and with JCBB (deterministic on bearing-range data, one
run each), FastSLAM 2.0 with per-particle maximum-likelihood association, 30 particles (seed 000
Table 3's count), several seeds, with the motion noise drawn on the control (``fastslam2-ml``)
and additive in the pose (``-pose``: ``FastSLAMConfig.motion_noise="pose"``). Trajectory error
against GPS after SE(2) alignment (and unaligned); on the Car Park also the map error against
the 15 surveyed beacons (estimated landmarks moved by the trajectory's alignment, matched
one-to-one by the Hungarian algorithm, as in ``bench_realworld.py``). Seed 000 Table 3 (Victoria vs GPS, 30 particles, RMSE): FastSLAM
6.523 m, UFastSLAM 4.418 m, Hf SLAM 2.712 m.

Settings, fixed before the runs and written into the output; nothing fitted to the GPS of the run
evaluated: the loaders' hand-chosen noise (Victoria σ_v 0.5 m/s, σ_α 0.05 rad, σ_r 1 m, σ_b 3°;
Car Park the loader's), the association gates' defaults (χ² 0.999 accept, 0.99999 new). On
Victoria the association range is 30 m, the value ``bench_realworld.py`` uses for iSAM2 (chosen
there on the first 300 s, a choice that looked at that prefix's GPS error — a stated limitation
shared with that benchmark); detections beyond it are rejected. Pruning (Montemerlo's counter,
visible = predicted within 30 m and the laser's front half-plane) is reported both on and off
for the EKF. On the Car Park no sensor range is set, so nothing is pruned there. The Car Park
also has UFastSLAM and Hf SLAM (with and without its IFLS noise adaptation; IFLS parameters as
shipped, trained on sim-floor), ML association, 30 particles, pruning off.

GPS: the Victoria loader drops its one physically impossible fix (``gps_jumps``); ``*_raw``
columns score the same estimate against the raw GPS.

Run: ``/work/venv/bin/python benchmarks/bench_realworld_filters.py [--quick] [--seeds 0 1 2]
[--datasets ...] [--methods ...] [--tag TAG] [--steering-offset laser|RAD]`` (``--quick``: the
first 300 s of Victoria; ``--steering-offset``: the Victoria loader's ``steering_offset``, default
0 = raw data; ``--help`` lists the diagnostics: ``--laser-yaw``, ``--control-sigmas``,
``--meas-scale``, ``--debias-steering``, ``--series``). Writes
``benchmarks/results/realworld-filters-<date>[-TAG][-quick].md/json`` after every row.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

import slamkit.datasets as ds
from slamkit.experiments.methods import get_method, make_config
from slamkit.experiments.runner import head_seconds
from slamkit.filtering.dead_reckoning import dead_reckoning
from slamkit.filtering.ekf import EKFConfig, run_ekf
from slamkit.filtering.fastslam import FastSLAMConfig, run_fastslam
from slamkit.types import Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_realworld import (
    DATA,
    DESCRIPTOR_SIGMA_HELP,
    OUT,
    STEERING_WALK_HELP,
    descriptor_sigma,
    offset_columns,
    revision,
    row,
    steering_note,
    victoria_log,
)

HALF_PLANE = float(np.pi / 2)
SETTINGS: dict[str, dict[str, dict[str, Any]]] = {
    "victoria-park": {
        "ekf-nn": {"association": "nn", "assoc_max_range": 30.0, "assoc_fov": HALF_PLANE},
        "ekf-nn-noprune": {"association": "nn", "assoc_max_range": 30.0, "assoc_prune": False},
        "ekf-jcbb": {"association": "jcbb", "assoc_max_range": 30.0, "assoc_fov": HALF_PLANE},
        "fastslam2-ml": {"association": "ml", "particles": 30, "variant": "2.0",
                         "assoc_max_range": 30.0, "assoc_fov": HALF_PLANE},
        "fastslam2-ml-pose": {"association": "ml", "particles": 30, "variant": "2.0",
                              "assoc_max_range": 30.0, "assoc_fov": HALF_PLANE,
                              "motion_noise": "pose"},
    },
    "carpark": {
        "ekf-nn": {"association": "nn"},
        "ekf-jcbb": {"association": "jcbb"},
        "fastslam2-ml": {"association": "ml", "particles": 30, "variant": "2.0"},
        "fastslam2-ml-pose": {"association": "ml", "particles": 30, "variant": "2.0",
                              "motion_noise": "pose"},
        "ufastslam-ml": {"association": "ml", "particles": 30, "assoc_prune": False},
        "hfslam-ml": {"association": "ml", "particles": 30, "assoc_prune": False},
        "hfslam-noifls-ml": {"association": "ml", "particles": 30, "assoc_prune": False,
                             "ifls": False},
    },
}  # fmt: skip
STOCHASTIC = ("fastslam", "ufastslam", "hfslam")


def run_one(log: Log, method: str, options: dict[str, Any], seed: int) -> Any:
    rng = np.random.default_rng(seed)
    if method.startswith("ekf"):
        return run_ekf(log, rng, EKFConfig(**options))
    if method.startswith("fastslam"):
        return run_fastslam(log, rng, FastSLAMConfig(**options))
    info = get_method(method.split("-")[0])
    return info.run(log, rng, make_config(info, options))


def write(rows: list[dict[str, Any]], path: Path, header: dict[str, Any]) -> None:
    path.with_suffix(".json").write_text(json.dumps({**header, "rows": rows}, indent=1) + "\n")
    cols = ["dataset", "steer_rad", "method", "seed", "ate_rmse", "ate_mean", "ate_max", "ate_abs_rmse",
            "ate_rmse_raw", "ate_max_raw", "map_mean", "map_within_5m", "landmarks", "landmarks_created", "landmarks_pruned",
            "rows_rejected", "offset_final_mrad", "offset_min_mrad", "offset_max_mrad", "wall_s", "cpu_s"]  # fmt: skip
    lines = [f"# {header['title']}", "", f"Command: `{header['command']}`  ", f"Date: {header['date']}",
             "", f"Code revision {header.get('revision', '?')}; wall times under load from other "
             "sessions on the shared 2-core machine, `cpu_s` the process CPU seconds "
             "(time.process_time). " + header.get("steering", ""),
             "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]  # fmt: skip
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c, "")
            prec = 4 if c == "steer_rad" else 3
            cells.append(f"{v:.{prec}f}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    win = [r for r in rows if r.get("window_rmse")]
    if win:
        edges = win[0]["window_edges_s"]
        lines += ["", "ATE RMSE [m] per window of the run (`--series`; the estimate aligned once on "
                  "the whole run, then the aligned error's RMSE over the fixes in each window):", "",
                  "| steer_rad | method | seed | " + " | ".join(
                      f"{a:.0f}-{b:.0f} s" for a, b in pairwise(edges))
                  + " |", "|" + "---|" * (3 + len(edges) - 1)]  # fmt: skip
        for r in win:
            lines.append(f"| {r.get('steer_rad')} | {r['method']} | {r['seed']} | "
                         + " | ".join(f"{v:.2f}" for v in r["window_rmse"]) + " |")  # fmt: skip
    lines += ["", "Settings per method (dataclass options):", "", "```",
              json.dumps(header["settings"], indent=1), "```", ""]  # fmt: skip
    path.with_suffix(".md").write_text("\n".join(lines))


def window_edges(t0: float, t1: float, width: float) -> np.ndarray:
    """Edges of consecutive ``width``-second windows from ``t0`` covering ``t1``."""
    return t0 + width * np.arange(int(np.ceil((t1 - t0) / width)) + 1)


def window_index(edges: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The window of each time (the last window keeps its end, times outside go to the nearest)."""
    return np.clip(np.searchsorted(edges, times, side="right") - 1, 0, len(edges) - 2)


def window_rmse(est: Any, log: Log, width: float) -> dict[str, Any]:
    """RMSE of the (once-aligned) ATE per ``width``-second window: where the error grows."""
    from slamkit.evaluation import evaluate

    s = evaluate(est, log).series
    assert s is not None
    t0 = float(log.times[0])
    edges = window_edges(t0, float(log.times[-1]), width)
    k = window_index(edges, s.times)
    out = [float(np.sqrt(np.mean(s.ate[k == i] ** 2))) if (k == i).any() else float("nan")
           for i in range(len(edges) - 1)]  # fmt: skip
    return {"window_edges_s": [float(e - t0) for e in edges], "window_rmse": out}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--datasets", nargs="+", default=["victoria-park", "carpark"])
    ap.add_argument("--methods", nargs="+", default=None, help="subset of SETTINGS' keys")
    ap.add_argument("--tag", default="")
    ap.add_argument("--laser-yaw", default="0", metavar="laser|RAD",
                    help="Victoria loader's laser_yaw: added to every bearing; 'laser' = "
                    "calibrated jointly with --steering-offset laser")  # fmt: skip
    ap.add_argument("--control-sigmas", default=None, metavar="V,A",
                    help="diagnostic: the Victoria filters' control σ (speed m/s, steering rad) "
                    "instead of the loader's 0.5, 0.05")  # fmt: skip
    ap.add_argument("--debias-steering", action="store_true",
                    help="diagnostic: Victoria's steering moved so the mean sampled yaw rate is "
                    "the noise-free one (bench_victoria_sim_heading.debiased); meant for the "
                    "sampling filters")  # fmt: skip
    ap.add_argument("--steering-walk", default=None, metavar="SPEC",
                    help="Victoria's FastSLAM runs with " + STEERING_WALK_HELP)  # fmt: skip
    ap.add_argument("--descriptor-sigma", default=None, metavar="S|FILE.json",
                    help=DESCRIPTOR_SIGMA_HELP)  # fmt: skip
    ap.add_argument("--series", type=float, default=None, metavar="SECONDS",
                    help="also the ATE RMSE per window of this many seconds")  # fmt: skip
    ap.add_argument("--meas-scale", type=float, default=None, metavar="S",
                    help="Victoria: every measurement σ of the Log × S (e.g. the smoother's "
                    "fitted meas_scale, bench_victoria_noise); gates and updates alike")  # fmt: skip
    ap.add_argument("--steering-offset", nargs="+", default=["0"],
                    help="Victoria loader's steering_offset: laser or radians (default 0 = raw); "
                    "several values: Victoria once per value (column steer_rad)")  # fmt: skip
    args = ap.parse_args()
    date = _dt.date.today().isoformat()
    tag = f"-{args.tag}" if args.tag else ""
    path = OUT / f"realworld-filters-{date}{tag}{'-quick' if args.quick else ''}"
    header = {
        "title": "Filters with unknown data association on real data"
        + (" (quick: Victoria first 300 s)" if args.quick else ""),
        "command": "/work/venv/bin/python benchmarks/bench_realworld_filters.py "
        + " ".join(sys.argv[1:]),
        "date": date,
        "settings": SETTINGS,
        "paper_victoria_rmse_m": {"FastSLAM": 6.523, "UFastSLAM": 4.418, "Hf SLAM": 2.712},
        "revision": revision(),
        "steering": "",
    }
    rows: list[dict[str, Any]] = []
    runs = [(n, s) for n in args.datasets
            for s in (args.steering_offset if n == "victoria-park" else ["0"])]  # fmt: skip
    notes: list[str] = []
    for name, steer in runs:
        log = victoria_log(steer, args.laser_yaw) if name == "victoria-park" else ds.load(
            name, data_dir=DATA)  # fmt: skip
        if name == "victoria-park" and args.debias_steering:
            from bench_victoria_sim_heading import debiased

            log = debiased(log)
            notes.append("Diagnostic: steering debiased for the sampled yaw rate "
                         "(`bench_victoria_sim_heading.debiased`).")  # fmt: skip
        if name == "victoria-park" and args.meas_scale is not None:
            log = log.replace(meas_cov=log.meas_cov * args.meas_scale**2)
            notes.append(f"Measurement σ × {args.meas_scale:g} (R × {args.meas_scale**2:.4g}).")
        if name == "victoria-park":
            notes.append(steering_note(log))
            header["steering"] = " ".join(notes)
        steer_rad = log.meta.get("steering_offset_rad")
        if args.quick and name == "victoria-park":
            log = head_seconds(log, 300.0)
        t0 = time.perf_counter()
        est = dead_reckoning(log)
        rows.append({**row(name, "dead-reckoning", est, log, time.perf_counter() - t0),
                     "seed": "", "steer_rad": steer_rad})  # fmt: skip
        write(rows, path, header)
        for method, options in SETTINGS[name].items():
            if args.methods is not None and method not in args.methods:
                continue
            seeds = args.seeds if method.startswith(STOCHASTIC) else [0]
            extra: dict[str, Any] = {}
            if args.control_sigmas and name == "victoria-park":
                extra["control_sigmas"] = tuple(float(x) for x in args.control_sigmas.split(","))
            if args.steering_walk and name == "victoria-park" and method.startswith("fastslam"):
                from bench_victoria_steering_walk import chosen_walk

                extra |= chosen_walk(args.steering_walk)
            if args.descriptor_sigma and name == "victoria-park" and method.startswith("fastslam"):
                extra["assoc_descriptor_sigma"] = descriptor_sigma(args.descriptor_sigma)
            if extra:
                options = {**options, **extra}
                if header["settings"] is SETTINGS:
                    header["settings"] = json.loads(json.dumps(SETTINGS))
                header["settings"][name][method] = options
            for seed in seeds:
                t0, c0 = time.perf_counter(), time.process_time()
                est = run_one(log, method, options, seed)
                r = row(name, method, est, log, time.perf_counter() - t0)
                r["seed"], r["cpu_s"] = seed, time.process_time() - c0
                r["steer_rad"] = steer_rad
                r |= offset_columns(est.params)
                if args.series:
                    r.update(window_rmse(est, log, args.series))
                rows.append(r)
                print(name, method, seed, f"{r['ate_rmse']:.3f} m", f"{r['wall_s']:.0f} s",
                      flush=True)  # fmt: skip
                write(rows, path, header)


if __name__ == "__main__":
    main()

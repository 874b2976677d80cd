"""Hf SLAM's fuzzy noise adaptation (IFLS) on Victoria Park, trained on a simulated Victoria
(issues 6, 7).

Parts (``--part``):

- ``diagnose``: what the sim-floor IFLS (``slamkit/filtering/data/ifls_sim_floor.npz``) does on
  Victoria's first ``--seconds`` s: R's diagonal over the run and the IFLS inputs ``(M/R, ΔM/R)``
  (seed 000 eqs. 38-40, relative as in :mod:`slamkit.filtering.ifls`), next to the inputs the
  sim-floor training saw; also the inputs on Victoria when nothing is applied (``monitor_only``).
- ``build``: the training run, a seeded *simulated Victoria*
  (:func:`slamkit.datasets.simulator.simulate_replay`): Victoria's own recorded speed and
  steering, integrated noise-free with its Ackermann model, are the true trajectory; a tree map;
  trees observed at the real run's laser times within the real detector's range and field of
  view with the loader's nominal R, the real run's mean detections per scan matched by a
  detection probability; recorded controls = the real ones + N(0, Q) with the loader's Q.
  The tree map comes from a truth-free estimator run on the real Victoria data (Hf SLAM without
  IFLS and without cuckoo search = UFastSLAM's filter with Hf SLAM's code path, ML association,
  seed ``--map-seed``): its landmarks, each re-anchored from the estimated trajectory onto the
  dead-reckoned one at its nearest estimated pose (so the simulated vehicle passes the trees at
  the distances the real one did). This uses the evaluation run's *sensor data and controls*,
  never its GPS: self-calibration from the same run, not an independent training run.
- ``train``: :func:`slamkit.filtering.hfslam.train_hfslam_ifls` on simulated Victoria seeds
  ``--train-seeds`` (defaults 5000, 5001), written to ``slamkit/filtering/data/
  ifls_victoria_sim.npz``.
- ``eval``: Hf SLAM (30 particles, ML association as ``bench_realworld_unscented.py``) on the full
  real run with the trained file, the sim-floor file and no IFLS; ATE against the cleaned GPS.
- ``calibration``: Hf SLAM on the full real run on the raw Log, with the joint laser fit's
  steering offset alone, its laser yaw alone and both (``--calibrations``; ``--runs
  hfslam/sim-floor hfslam/no-ifls``): ATE, map size, R's course and the bearing innovations'
  signed mean, to find what the raw Log costs the IFLS.
- ``--bounds LO HI`` (with ``--tag``, e.g. ``s3-bounded``, so no earlier result file is
  overwritten): ``simcheck`` adds a run with the trained file and
  ``HfSLAMConfig.ifls_bounds = (LO, HI)`` (R's diagonal clipped to ``[LO, HI] × R(0)``), and
  ``eval`` accepts ``--runs hfslam/victoria-sim-bounded``.

Run: ``/work/venv/bin/python benchmarks/bench_hfslam_victoria.py --part diagnose --seconds 300``
(and ``--part build``, ``--part train``, ``--part eval --seeds 0 1 2``). Writes
``benchmarks/results/hfslam-victoria-<part>-s3.md/json``. Wall times are taken on the shared
2-core machine under load from other sessions; CPU seconds (``time.process_time``) are recorded
too.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import slamkit.datasets as ds
from slamkit.datasets.simulator import reanchor_landmarks, simulate_replay
from slamkit.evaluation import evaluate
from slamkit.experiments.methods import get_method, make_config
from slamkit.experiments.runner import head_seconds
from slamkit.filtering.hfslam import (
    DEFAULT_IFLS_FILE,
    HfSLAMConfig,
    HfSLAMTrace,
    collect_ifls_samples,
    run_hfslam_traced,
    train_hfslam_ifls,
)
from slamkit.filtering.ifls import ifls_output, load_ifls, save_ifls
from slamkit.models.motion import motion_model
from slamkit.types import Log

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("SLAMKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
OUT = Path(os.environ.get("SLAMKIT_RESULTS_DIR", ROOT / "benchmarks" / "results"))
TAG = "s3"
VICTORIA_SIM_FILE = ROOT / "slamkit" / "filtering" / "data" / "ifls_victoria_sim.npz"
MAP_FILE = OUT / f"hfslam-victoria-map-{TAG}.npz"
ASSOC: dict[str, Any] = {"association": "ml", "assoc_max_range": 30.0, "assoc_prune": False}
PAPER_HFSLAM = 2.712  # seed 000 Table 3
COMPONENTS = ("range", "bearing")


def f_table(grid: list[float], F: dict[str, list[float]]) -> list[str]:
    """Markdown rows of the systems' output ``F`` per R element along the M/R ``grid``."""
    rows = ["| M/R | " + " | ".join(f"{x:g}" for x in grid) + " |", "|---|" + "---|" * len(grid)]
    return rows + [f"| F ({c}) | " + " | ".join(f"{v:.3g}" for v in F[c]) + " |"
                   for c in COMPONENTS]  # fmt: skip


def _rev() -> str:
    """The code's git revision (``SLAMKIT_CODE_REV`` when run from a ``git archive`` copy)."""
    if os.environ.get("SLAMKIT_CODE_REV"):
        return os.environ["SLAMKIT_CODE_REV"]
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()  # fmt: skip
    dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "slamkit"], cwd=ROOT).returncode
    return head + (" (+ uncommitted changes in slamkit/)" if dirty else "")


def _write(part: str, title: str, lines: list[str], data: dict[str, Any], tag: str = TAG) -> None:
    cmd = "/work/venv/bin/python benchmarks/bench_hfslam_victoria.py " + " ".join(sys.argv[1:])
    now = _dt.datetime.now().isoformat(timespec="seconds")
    head = [f"# {title}", "", f"Command: `{cmd}`  ", f"Date: {now}  ", f"Code: git {_rev()}  ",
            "Machine: shared 2-core, wall times under load from other sessions; CPU seconds by "
            "`time.process_time`.", ""]  # fmt: skip
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"hfslam-victoria-{part}-{tag}.md").write_text("\n".join(head + lines) + "\n")
    payload = {"command": cmd, "date": now, "code": _rev(), **data}
    (OUT / f"hfslam-victoria-{part}-{tag}.json").write_text(json.dumps(payload, indent=1))


def _q(v: np.ndarray, qs: tuple[float, ...] = (0.01, 0.1, 0.5, 0.9, 0.99)) -> list[float]:
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    return [float(x) for x in np.quantile(v, qs)] if len(v) else []


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1e-2 or abs(v) >= 1e4 else f"{v:.3f}"
    if isinstance(v, list):
        return " / ".join(_fmt(x) for x in v)
    return str(v)


def input_table(traces: dict[str, np.ndarray]) -> list[str]:
    """Quantiles (1, 10, 50, 90, 99 %) of the relative IFLS inputs per R diagonal."""
    lines = ["| source | R element | input | samples | q01 / q10 / q50 / q90 / q99 |",
             "|---|---|---|---|---|"]  # fmt: skip
    for name, X in traces.items():
        for i, comp in enumerate(COMPONENTS):
            for j, inp in enumerate(("M/R", "ΔM/R")):
                lines.append(f"| {name} | {comp} | {inp} | {len(X)} | {_fmt(_q(X[:, i, j]))} |")
    return lines


def r_summary(tr: HfSLAMTrace, R0: np.ndarray, floor: float) -> dict[str, Any]:
    """R's diagonal relative to its start: quantiles over the steps, the share of steps at the
    floor, and the value at the end."""
    rel = tr.R_diag / R0
    out: dict[str, Any] = {}
    for i, comp in enumerate(COMPONENTS):
        out[comp] = {
            "R0": float(R0[i]),
            "rel_quantiles": _q(rel[:, i]),
            "at_floor_share": float(np.mean(rel[:, i] <= floor * 1.0001)),
            "rel_final": float(rel[-1, i]),
        }
    return out


# --------------------------------------------------------------------------------------------
# diagnose


def part_diagnose(args: argparse.Namespace) -> None:
    log = head_seconds(ds.load("victoria-park", data_dir=DATA), args.seconds)
    base = HfSLAMConfig(particles=30, **ASSOC)
    rows: dict[str, Any] = {}
    traces: dict[str, np.ndarray] = {}
    # the inputs the sim-floor training saw (bench_unscented.py --train-ifls: seeds 1000-1001,
    # 10 particles, R scaled by 0.25-4)
    floor_logs = [ds.load("sim-floor", seed=s) for s in (1000, 1001)]
    Xf = np.concatenate([collect_ifls_samples(lg, np.random.default_rng(7),
                                              HfSLAMConfig(particles=10),
                                              (0.25, 0.5, 1.0, 2.0, 4.0))[0]
                         for lg in floor_logs])  # fmt: skip
    traces["sim-floor training (R × 0.25-4)"] = Xf
    R0 = np.diag(log.meas_cov)
    for label, kw in (("victoria, monitor only (R fixed)", {"monitor_only": True}),
                      ("victoria, sim-floor IFLS applied", {})):  # fmt: skip
        t0, c0 = time.perf_counter(), time.process_time()
        est, tr = run_hfslam_traced(log, np.random.default_rng(args.seed), base, **kw)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        traces[label] = tr.inputs
        ev = evaluate(est, log).to_dict()
        rows[label] = {"ate_rmse": float(ev["ate_rmse"]), "wall_s": wall, "cpu_s": cpu,
                       "landmarks": len(est.landmarks),
                       "landmarks_created": est.params.get("landmarks_created"),
                       "rows_rejected": est.params.get("rows_rejected"),
                       "adaptations": len(tr.inputs),
                       "R": r_summary(tr, R0, base.ifls_floor)}  # fmt: skip
        if not kw:
            k = np.linspace(0, len(tr.R_diag) - 1, 9).astype(int)
            rows[label]["R_rel_at_times"] = {
                f"{log.times[i + 1] - log.times[0]:.0f} s": [float(v) for v in tr.R_diag[i] / R0]
                for i in k
            }
        print(label, json.dumps(rows[label]), flush=True)
    # the sim-floor systems' output along M/R (ΔM = 0) against the covariance-matching −M/R
    systems = load_ifls(DEFAULT_IFLS_FILE)
    grid = [-100.0, -30.0, -10.0, -3.0, -1.0, -0.5, 0.0, 0.5, 0.9, 1.0, 3.0, 10.0, 30.0]
    F = {c: [float(ifls_output(p, [x, 0.0])) for x in grid]
         for c, p in zip(COMPONENTS, systems, strict=True)}  # fmt: skip
    lines = [f"Victoria Park, first {args.seconds:g} s ({log.num_poses} poses, "
             f"{len(log.measurements)} detections), Hf SLAM 30 particles, ML association "
             f"{json.dumps(ASSOC)}, filter seed {args.seed}; loader's R = diag{list(R0)}; "
             f"R floor {base.ifls_floor} × R(0).", "",
             "## Runs", "",
             "| run | ATE RMSE vs cleaned GPS [m] | landmarks | created | rows rejected | "
             "adaptations | R range / R(0): q01 q10 q50 q90 q99 | at floor | R bearing / R(0): "
             "q01 q10 q50 q90 q99 | at floor | wall s | CPU s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for label, r in rows.items():
        rr, rb = r["R"]["range"], r["R"]["bearing"]
        lines.append(f"| {label} | {r['ate_rmse']:.3f} | {r['landmarks']} | "
                     f"{r['landmarks_created']} | {r['rows_rejected']} | {r['adaptations']} | "
                     f"{_fmt(rr['rel_quantiles'])} | {rr['at_floor_share']:.2f} | "
                     f"{_fmt(rb['rel_quantiles'])} | {rb['at_floor_share']:.2f} | "
                     f"{r['wall_s']:.0f} | {r['cpu_s']:.0f} |")  # fmt: skip
    applied = rows["victoria, sim-floor IFLS applied"]
    lines += ["", "R / R(0) (range, bearing) over the run with the sim-floor IFLS:", "",
              "| time | range | bearing |", "|---|---|---|"]  # fmt: skip
    for t, v in applied["R_rel_at_times"].items():
        lines.append(f"| {t} | {_fmt(v[0])} | {_fmt(v[1])} |")
    lines += ["", "## IFLS inputs", "", *input_table(traces)]
    lines += ["", "## The sim-floor systems along M/R (ΔM/R = 0)", "",
              "ΔR/R = F(x); the training target makes F ≈ −M/R (covariance matching, "
              "R ← R + Ĉ − X); R stays positive only while F > −1.", "",
              *f_table(grid, F)]  # fmt: skip
    _write("diagnose", "Hf SLAM on Victoria: what the sim-floor IFLS does", lines,
           {"seconds": args.seconds, "seed": args.seed, "runs": rows, "F_grid": grid, "F": F,
            "input_quantiles": {k: {c: [_q(v[:, i, 0]), _q(v[:, i, 1])]
                                    for i, c in enumerate(COMPONENTS)}
                                for k, v in traces.items()}})  # fmt: skip


# --------------------------------------------------------------------------------------------
# build: the simulated Victoria


def map_run(log: Log, seed: int) -> dict[str, Any]:
    """The tree map from a truth-free UFastSLAM run (ML association) on the real detections;
    cached in ``MAP_FILE``. Never scored against GPS here."""
    if MAP_FILE.exists():
        with np.load(MAP_FILE, allow_pickle=False) as d:
            if int(d["seed"]) == seed and int(d["poses"]) == log.num_poses:
                return {k: d[k] for k in d.files}
    info = get_method("ufastslam")
    cfg = make_config(info, {"particles": 30, **ASSOC})
    t0, c0 = time.perf_counter(), time.process_time()
    est = info.run(log.replace(truth=None), np.random.default_rng(seed), cfg)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ids = sorted(est.landmarks)
    out = {"seed": np.array(seed), "poses": np.array(log.num_poses),
           "landmarks": np.array([est.landmarks[i] for i in ids]).reshape(-1, 2),
           "est_poses": est.poses[::5], "pose_stride": np.array(5), "code": np.array(_rev()),
           "wall_s": np.array(wall), "cpu_s": np.array(cpu)}  # fmt: skip
    MAP_FILE.parent.mkdir(parents=True, exist_ok=True)
    np.savez(MAP_FILE, **out)  # type: ignore[arg-type]
    return out


def victoria_sim(real: Log, mp: dict[str, Any], seed: int, outlier_fraction: float = 0.0,
                 outlier_scale: float = 10.0, pass_offset_sigma: float = 0.0) -> Log:  # fmt: skip
    """A seeded simulated Victoria (module docstring): the map re-anchored onto the dead
    reckoning, the real laser's range span and 180° field of view, detections matched; optional
    heavy-tailed measurement errors (``simulate_replay``'s contaminated Gaussian) and per-pass
    landmark offsets (its ``pass_offset_sigma``, passes split at 30 s gaps)."""
    dr = motion_model(real.motion).integrate(real.initial_pose, real.controls, real.dt)
    k = int(mp["pose_stride"])  # the map file keeps every k-th estimated pose
    trees = reanchor_landmarks(mp["landmarks"], mp["est_poses"], dr[::k])
    r = real.measurements.range
    return simulate_replay(real, trees, np.random.default_rng(seed),
                           max_range=float(r.max()), min_range=float(r.min()), fov=np.pi / 2,
                           detection_probability="match-range", outlier_fraction=outlier_fraction,
                           outlier_scale=outlier_scale, pass_offset_sigma=pass_offset_sigma,
                           name="victoria-sim", seed=seed)  # fmt: skip


def _sensor_stats(log: Log) -> dict[str, Any]:
    m = log.measurements
    _, per = np.unique(m.pose_index, return_counts=True)
    return {"rows": len(m), "scans_with_rows": len(per), "rows_per_scan_mean": float(per.mean()),
            "range_q": _q(m.range, (0.1, 0.5, 0.9, 0.99)),
            "bearing_q": _q(m.bearing, (0.01, 0.5, 0.99))}  # fmt: skip


def part_build(args: argparse.Namespace) -> None:
    real = ds.load("victoria-park", data_dir=DATA)
    mp = map_run(real, args.map_seed)
    sims = {s: victoria_sim(real, mp, s) for s in args.train_seeds}
    stats = {"real": _sensor_stats(real)} | {f"sim seed {s}": _sensor_stats(lg)
                                            for s, lg in sims.items()}  # fmt: skip
    lines = [f"Tree map: UFastSLAM (30 particles, ML association {json.dumps(ASSOC)}), filter "
             f"seed {args.map_seed}, on the real `victoria-park` detections, GPS not used; "
             f"{len(mp['landmarks'])} landmarks; wall {float(mp['wall_s']):.0f} s, CPU "
             f"{float(mp['cpu_s']):.0f} s. Re-anchored onto the dead reckoning of the real "
             "controls (`reanchor_landmarks`, nearest estimated pose, every 5th pose). Map "
             f"run's code: {mp['code']}.", "",
             "Simulated Victoria (`simulate_replay`): truth = the real speed/steering "
             "integrated noise-free (Ackermann with H, a, b); recorded controls + N(0, Q), "
             f"Q = {np.diag(real.control_cov).tolist()}; measurements at the real run's "
             f"detection times, R = {np.diag(real.meas_cov).tolist()}, range "
             f"[{real.measurements.range.min():.2f}, {real.measurements.range.max():.2f}] m, "
             "|bearing| ≤ 90°, detection probability per 2 m range bin matched to the real rows, no "
             "clutter.", "",
             "| run | rows | scans with rows | rows per scan | range q10 / q50 / q90 / q99 | "
             "bearing q01 / q50 / q99 |", "|---|---|---|---|---|---|"]  # fmt: skip
    for k, v in stats.items():
        lines.append(f"| {k} | {v['rows']} | {v['scans_with_rows']} | "
                     f"{v['rows_per_scan_mean']:.2f} | {_fmt(v['range_q'])} | "
                     f"{_fmt(v['bearing_q'])} |")  # fmt: skip
    for s, lg in sims.items():
        lines.append(f"\nsim seed {s}: detection probability {lg.meta['detection_probability']:.3f},"
                     f" visible pairs {lg.meta['visible_rows']}")  # fmt: skip
    _write("build", "Hf SLAM on Victoria: the simulated Victoria training run", lines,
           {"map_seed": args.map_seed, "map_landmarks": len(mp["landmarks"]), "stats": stats,
            "detection_probability": {s: lg.meta["detection_probability"]
                                      for s, lg in sims.items()}})  # fmt: skip


# --------------------------------------------------------------------------------------------
# train, and check on held-out simulated runs


def _sim_prefix(real: Log, mp: dict[str, Any], seed: int, seconds: float) -> Log:
    return head_seconds(victoria_sim(real, mp, seed), seconds)


def part_train(args: argparse.Namespace) -> None:
    real = ds.load("victoria-park", data_dir=DATA)
    mp = map_run(real, args.map_seed)
    logs = [_sim_prefix(real, mp, s, args.train_seconds) for s in args.train_seeds]
    cfg = HfSLAMConfig(particles=10, **ASSOC)
    t0, c0 = time.perf_counter(), time.process_time()
    systems, costs = train_hfslam_ifls(logs, np.random.default_rng(7), cfg)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = Path(args.ifls_out)
    save_ifls(systems, out)
    X = np.concatenate([collect_ifls_samples(lg, np.random.default_rng(7), cfg,
                                             (0.25, 0.5, 1.0, 2.0, 4.0))[0]
                        for lg in logs[:1]])  # fmt: skip
    grid = [-30.0, -10.0, -3.0, -1.0, -0.5, 0.0, 0.5, 0.9, 1.0, 3.0, 10.0]
    F = {c: [float(ifls_output(p, [x, 0.0])) for x in grid]
         for c, p in zip(COMPONENTS, systems, strict=True)}  # fmt: skip
    lines = [f"Training: `train_hfslam_ifls` (seed 000 eqs. 49-53; R scaled by 0.25-4, 500 "
             f"epochs) on simulated Victoria seeds {args.train_seeds}, first "
             f"{args.train_seconds:g} s each, Hf SLAM 10 particles, ML association "
             f"{json.dumps(ASSOC)}, rng 7; wall {wall:.0f} s, CPU {cpu:.0f} s; written to "
             f"`{out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}`.", "",
             "| R element | cost first epoch | cost last epoch |", "|---|---|---|"]  # fmt: skip
    for c, cost in zip(COMPONENTS, costs, strict=True):
        lines.append(f"| {c} | {cost[0]:.4g} | {cost[-1]:.4g} |")
    lines += ["", f"Inputs on training seed {args.train_seeds[0]} (all five R scales):", "",
              *input_table({"victoria-sim training": X}), "",
              "Trained systems along M/R (ΔM/R = 0), against the covariance-matching −M/R:", "",
              *f_table(grid, F)]  # fmt: skip
    _write("train", "Hf SLAM on Victoria: IFLS trained on the simulated Victoria", lines,
           {"train_seeds": args.train_seeds, "train_seconds": args.train_seconds,
            "cost_first_last": [[float(c[0]), float(c[-1])] for c in costs], "F_grid": grid,
            "F": F, "wall_s": wall, "cpu_s": cpu})  # fmt: skip


def part_simcheck(args: argparse.Namespace) -> None:
    """Hf SLAM on held-out simulated Victoria runs (true R known): does R go to the truth?
    Known vs ML association, R started at 1, 4 and ¼ times the truth."""
    real = ds.load("victoria-park", data_dir=DATA)
    mp = map_run(real, args.map_seed)
    rows = []
    runs: list[tuple[str, dict[str, Any]]] = [
        ("ufastslam (Hf SLAM, no IFLS, no CSO)", {"ifls": False}),
        ("hfslam, victoria-sim IFLS", {"ifls_params": args.ifls_out}),
    ]
    if args.bounds:
        lo, hi = args.bounds
        runs.append((f"hfslam, victoria-sim IFLS, bounds [{lo:g}, {hi:g}] × R(0)",
                     {"ifls_params": args.ifls_out, "ifls_bounds": (lo, hi)}))  # fmt: skip
    for seed in args.sim_seeds:
        log = _sim_prefix(real, mp, seed, args.seconds or 400.0)
        R0 = np.diag(log.meas_cov)
        for assoc in ("known", "ml"):
            for scale in (1.0, 4.0, 0.25):
                for label, kw in runs:
                    opts = ASSOC if assoc == "ml" else {"association": "known"}
                    cfg = HfSLAMConfig(particles=30, cso=False, meas_cov_scale=scale, **opts, **kw)
                    t0, c0 = time.perf_counter(), time.process_time()
                    est, tr = run_hfslam_traced(log, np.random.default_rng(seed), cfg)
                    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                    ev = evaluate(est, log).to_dict()
                    rel = tr.R_diag[-1] / R0 if len(tr.R_diag) else np.array([scale, scale])
                    med = np.median(tr.R_diag[len(tr.R_diag) // 2 :], 0) / R0 if len(
                        tr.R_diag) else rel  # fmt: skip
                    rows.append({"seed": seed, "association": assoc, "R_scale": scale,
                                 "run": label, "ate_rmse": float(ev["ate_rmse"]),
                                 "R_final_over_true": [float(v) for v in rel],
                                 "R_median_2nd_half_over_true": [float(v) for v in med],
                                 "landmarks": len(est.landmarks), "wall_s": wall, "cpu_s": cpu})  # fmt: skip
                    print(json.dumps(rows[-1]), flush=True)
    lines = [f"Held-out simulated Victoria seeds {args.sim_seeds}, first {args.seconds or 400:g} "
             "s, 30 particles, no cuckoo search (the adaptation alone), filter seed = sim seed. "
             "ATE against the simulation's truth; R relative to the true (= the loader's "
             "nominal) R. Bounds (if any) are multiples of R(0) = the start, so with a start "
             "of 4 × true the band is [4 lo, 4 hi] × true.", "",
             "| seed | association | R start / true | run | ATE RMSE [m] | R final / true "
             "(range, bearing) | R median 2nd half / true | landmarks | wall s | CPU s |",
             "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['seed']} | {r['association']} | {r['R_scale']:g} | {r['run']} | "
                     f"{r['ate_rmse']:.3f} | {_fmt(r['R_final_over_true'])} | "
                     f"{_fmt(r['R_median_2nd_half_over_true'])} | {r['landmarks']} | "
                     f"{r['wall_s']:.0f} | {r['cpu_s']:.0f} |")  # fmt: skip
    _write(
        "simcheck",
        "Hf SLAM on the simulated Victoria: does the adaptation find the true R?",
        lines,
        {"rows": rows, "bounds": args.bounds},
        args.tag,
    )


def part_gtsam(args: argparse.Namespace) -> None:
    """Real Victoria detections with *given* associations (gtsam's ``victoria_park.txt``, no
    truth): does R settle when the association loop is removed?"""
    log = ds.load("victoria-park-gtsam")
    R0 = np.diag(np.asarray(log.meas_cov)[0])
    rows = []
    for label, kw in (("monitor only (R fixed)", {"monitor_only": True}),
                      ("victoria-sim IFLS", {}), ("sim-floor IFLS", {"default": True})):  # fmt: skip
        cfg = HfSLAMConfig(particles=30, cso=False, association="known",
                           ifls_params=None if kw.pop("default", False) else args.ifls_out)  # fmt: skip
        t0, c0 = time.perf_counter(), time.process_time()
        est, tr = run_hfslam_traced(log, np.random.default_rng(args.seed), cfg, **kw)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rel = tr.R_diag / R0
        half = rel[len(rel) // 2 :]
        rows.append({"run": label, "R_final_over_R0": [float(v) for v in rel[-1]],
                     "R_2nd_half_q10_q50_q90": [_q(half[:, i], (0.1, 0.5, 0.9)) for i in range(2)],
                     "inputs_M_over_R_q10_q50_q90": [_q(tr.inputs[:, i, 0], (0.1, 0.5, 0.9))
                                                     for i in range(2)],
                     "landmarks": len(est.landmarks), "wall_s": wall, "cpu_s": cpu})  # fmt: skip
        print(json.dumps(rows[-1]), flush=True)
    lines = [f"`victoria-park-gtsam` ({log.num_poses} poses, {len(log.measurements)} "
             f"bearing-range rows with gtsam's associations, odometry; no truth, so no ATE), Hf "
             f"SLAM 30 particles, known association, no cuckoo search, filter seed {args.seed}; "
             f"the file's R = diag{[float(v) for v in R0]}.", "",
             "| run | R final / R0 (range, bearing) | 2nd half R / R0 range q10 / q50 / q90 | "
             "bearing q10 / q50 / q90 | M/R range q10 / q50 / q90 | M/R bearing | landmarks | "
             "wall s | CPU s |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        h, m = r["R_2nd_half_q10_q50_q90"], r["inputs_M_over_R_q10_q50_q90"]
        lines.append(f"| {r['run']} | {_fmt(r['R_final_over_R0'])} | {_fmt(h[0])} | "
                     f"{_fmt(h[1])} | {_fmt(m[0])} | {_fmt(m[1])} | {r['landmarks']} | "
                     f"{r['wall_s']:.0f} | {r['cpu_s']:.0f} |")  # fmt: skip
    _write(
        "gtsam", "Hf SLAM's adaptation on Victoria with given associations", lines, {"rows": rows}
    )


# --------------------------------------------------------------------------------------------
# eval on the real run


EVAL_RUNS: dict[str, dict[str, Any]] = {
    "hfslam/victoria-sim": {"ifls_params": "VICTORIA_SIM"},
    "hfslam/sim-floor": {},
    "hfslam/no-ifls": {"ifls": False},
    "hfslam/victoria-sim-bounded": {"ifls_params": "VICTORIA_SIM", "ifls_bounds": "BOUNDS"},
}


def part_eval(args: argparse.Namespace) -> None:
    path = OUT / f"hfslam-victoria-eval-{args.tag}.json"
    rows: list[dict[str, Any]] = json.loads(path.read_text())["rows"] if path.exists() else []
    for variant in args.variants:
        log = ds.load(variant, data_dir=DATA)
        for seed in args.seeds:
            for run in args.runs:
                kw = dict(EVAL_RUNS[run])
                if kw.get("ifls_params") == "VICTORIA_SIM":
                    kw["ifls_params"] = args.ifls_out
                if kw.get("ifls_bounds") == "BOUNDS":
                    if not args.bounds:
                        raise SystemExit(f"--runs {run} needs --bounds LO HI")
                    kw["ifls_bounds"] = tuple(args.bounds)
                cfg = HfSLAMConfig(particles=30, **ASSOC, **kw)
                t0, c0 = time.perf_counter(), time.process_time()
                est, tr = run_hfslam_traced(log, np.random.default_rng(seed), cfg)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                ev = evaluate(est, log).to_dict()
                R0 = np.diag(log.meas_cov)
                row = {"run": run, "variant": variant,
                       "steering_offset_rad": log.meta.get("steering_offset_rad", 0.0),
                       "seed": seed, "ate_rmse": float(ev["ate_rmse"]),
                       "ate_max": float(ev["ate_max"]), "landmarks": len(est.landmarks),
                       "landmarks_created": est.params.get("landmarks_created"),
                       "R_final_over_R0": ([float(v) for v in tr.R_diag[-1] / R0]
                                           if len(tr.R_diag) else None),
                       "R_median_over_R0": ([float(v) for v in np.median(tr.R_diag, 0) / R0]
                                            if len(tr.R_diag) else None),
                       "wall_s": wall, "cpu_s": cpu, "code": _rev()}  # fmt: skip
                if cfg.ifls_bounds is not None and len(tr.R_diag):
                    rel = tr.R_diag / R0
                    row["ifls_bounds"] = list(cfg.ifls_bounds)
                    row["share_at_lower_bound"] = [
                        float(v) for v in np.mean(rel <= cfg.ifls_bounds[0] * (1 + 1e-9), 0)
                    ]
                    row["share_at_upper_bound"] = [
                        float(v) for v in np.mean(rel >= cfg.ifls_bounds[1] * (1 - 1e-9), 0)
                    ]
                rows = [r for r in rows if (r["run"], r["variant"], r["seed"]) !=
                        (run, variant, seed)] + [row]  # fmt: skip
                print(json.dumps(row), flush=True)
                _write_eval(rows, path, args.tag)


def _write_eval(rows: list[dict[str, Any]], path: Path, tag: str = TAG) -> None:
    lines = ["Hf SLAM (30 particles, cuckoo search on, ML association "
             f"{json.dumps(ASSOC)}) on the full real Victoria run; ATE RMSE against the cleaned "
             f"GPS after SE(2) alignment (seed 000 Table 3: Hf SLAM {PAPER_HFSLAM} m). IFLS file: "
             "`victoria-sim` = `slamkit/filtering/data/ifls_victoria_sim.npz` (trained on the "
             "simulated Victoria), `sim-floor` = the shipped default, `no-ifls` = R fixed, "
             "`victoria-sim-bounded` = the simulated-Victoria file with `ifls_bounds` (R's "
             "diagonal clipped to [lo, hi] × R(0); see each row's bounds in the JSON). "
             "Variant `victoria-park-steer` = the loader's laser-calibrated steering offset (no "
             "GPS). Rows accumulate over invocations (each row's code revision in the JSON).", "",
             "| run | dataset | steering offset [rad] | seed | ATE RMSE [m] | ATE max [m] | "
             "landmarks | created | R final / R0 | R median / R0 | wall s | CPU s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in sorted(rows, key=lambda r: (r["run"], r["variant"], r["seed"])):
        lines.append(f"| {r['run']} | {r['variant']} | {r['steering_offset_rad']:.4g} | "
                     f"{r['seed']} | {r['ate_rmse']:.3f} | {r['ate_max']:.2f} | "
                     f"{r['landmarks']} | {r['landmarks_created']} | "
                     f"{_fmt(r['R_final_over_R0'])} | {_fmt(r['R_median_over_R0'])} | "
                     f"{r['wall_s']:.0f} | {r['cpu_s']:.0f} |")  # fmt: skip
    lines += [
        "",
        "Per run and dataset over the seeds:",
        "",
        "| run | dataset | seeds | ATE RMSE mean | min | max |",
        "|---|---|---|---|---|---|",
    ]
    keys = sorted({(r["run"], r["variant"]) for r in rows})
    for k in keys:
        v = [r["ate_rmse"] for r in rows if (r["run"], r["variant"]) == k]
        lines.append(f"| {k[0]} | {k[1]} | {len(v)} | {np.mean(v):.3f} | {min(v):.3f} | "
                     f"{max(v):.3f} |")  # fmt: skip
    bounded = [r for r in rows if "ifls_bounds" in r]
    if bounded:
        lines += ["", "Share of steps with R at its lower / upper bound (range, bearing):", "",
                  "| run | dataset | seed | bounds | at lower | at upper |",
                  "|---|---|---|---|---|---|"]  # fmt: skip
        for r in sorted(bounded, key=lambda r: (r["run"], r["variant"], r["seed"])):
            lines.append(f"| {r['run']} | {r['variant']} | {r['seed']} | "
                         f"{_fmt(r['ifls_bounds'])} | {_fmt(r['share_at_lower_bound'])} | "
                         f"{_fmt(r['share_at_upper_bound'])} |")  # fmt: skip
    ref = OUT / f"hfslam-victoria-eval-{TAG}.json"
    if tag != TAG and ref.exists():  # the earlier rows, read only, for comparison
        old = json.loads(ref.read_text())["rows"]
        lines += ["", f"For comparison, from `{ref.name}` (same seeds and options, R fixed / "
                  "unbounded adaptation; its own code revision):", "",
                  "| run | dataset | seed | ATE RMSE [m] | landmarks | wall s | CPU s |",
                  "|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in sorted(old, key=lambda r: (r["run"], r["variant"], r["seed"])):
            if r["run"] in ("hfslam/no-ifls", "hfslam/victoria-sim"):
                lines.append(f"| {r['run']} | {r['variant']} | {r['seed']} | "
                             f"{r['ate_rmse']:.3f} | {r['landmarks']} | {r['wall_s']:.0f} | "
                             f"{r['cpu_s']:.0f} |")  # fmt: skip
    _write(
        "eval",
        "Hf SLAM on the real Victoria run, IFLS trained on the simulated Victoria",
        lines,
        {"rows": rows},
        tag,
    )


# --------------------------------------------------------------------------------------------
# calibration: what the raw Log costs Hf SLAM

#: The Victoria Logs of ``--part calibration``: which of the joint laser fit's two offsets
#: (steering δ, laser yaw ε; ``victoria_calibration.calibrate_steering_and_yaw``, no GPS) each
#: carries.
CALIBRATIONS: dict[str, tuple[bool, bool]] = {
    "raw": (False, False), "steer": (True, False), "yaw": (False, True), "both": (True, True),
}  # fmt: skip


def _bias_summary(tr: HfSLAMTrace, R0: np.ndarray) -> dict[str, Any]:
    """The steps' signed mean innovation per R element: its mean and RMS over the adaptations,
    and the median of |mean| / √R (the adapted R of that step) and / √R(0)."""
    out: dict[str, Any] = {}
    if not len(tr.mean_innovation):
        return out
    R_at = tr.R_diag[np.minimum(tr.steps, len(tr.R_diag) - 1)]  # R in force at each adaptation
    for i, comp in enumerate(COMPONENTS):
        b = tr.mean_innovation[:, i]
        out[comp] = {"mean": float(b.mean()), "rms": float(np.sqrt(np.mean(b**2))),
                     "median_abs_over_sqrtR": float(np.median(np.abs(b) / np.sqrt(R_at[:, i]))),
                     "median_abs_over_sqrtR0": float(np.median(np.abs(b) / np.sqrt(R0[i])))}
    return out


def part_calibration(args: argparse.Namespace) -> None:
    """Hf SLAM on the full run on the raw Log, with the steering offset alone, with the laser
    yaw alone and with both (the offsets of the joint laser fit): ATE, map size, R's course and
    the bearing innovations' bias."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_realworld import victoria_log

    fitted = victoria_log("laser", "laser").meta
    delta, eps = float(fitted["steering_offset_rad"]), float(fitted["laser_yaw_rad"])
    print(f"joint laser fit: steering {delta:+.4f} rad, laser yaw {eps:+.4f} rad", flush=True)
    rows: list[dict[str, Any]] = []
    for name in args.calibrations:
        use_d, use_e = CALIBRATIONS[name]
        log = victoria_log(str(delta if use_d else 0.0), str(eps if use_e else 0.0))
        log = head_seconds(log, args.seconds)
        R0 = np.diag(log.meas_cov)
        for seed in args.seeds:
            for run in args.runs:
                cfg = HfSLAMConfig(particles=30, **ASSOC, **EVAL_RUNS[run])
                t0, c0 = time.perf_counter(), time.process_time()
                est, tr = run_hfslam_traced(log, np.random.default_rng(seed), cfg,
                                            monitor_only=not cfg.ifls)  # fmt: skip
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                ev = evaluate(est, log).to_dict()
                k = np.linspace(0, len(tr.R_diag) - 1, 6).astype(int)
                row = {"calibration": name, "steering_offset_rad": delta if use_d else 0.0,
                       "laser_yaw_rad": eps if use_e else 0.0, "run": run, "seed": seed,
                       "ate_rmse": float(ev["ate_rmse"]), "ate_max": float(ev["ate_max"]),
                       "landmarks": len(est.landmarks),
                       "landmarks_created": est.params.get("landmarks_created"),
                       "rows_rejected": est.params.get("rows_rejected"),
                       "R_median_over_R0": [float(v) for v in np.median(tr.R_diag, 0) / R0],
                       "R_over_R0_at": {f"{log.times[i + 1] - log.times[0]:.0f} s":
                                        [float(v) for v in tr.R_diag[i] / R0] for i in k},
                       "bias": _bias_summary(tr, R0), "wall_s": wall, "cpu_s": cpu,
                       "code": _rev()}  # fmt: skip
                rows.append(row)
                print(json.dumps(row), flush=True)
                _write_calibration(rows, delta, eps, args.tag)


def _write_calibration(rows: list[dict[str, Any]], delta: float, eps: float, tag: str) -> None:
    lines = [f"Hf SLAM (30 particles, cuckoo search on, ML association {json.dumps(ASSOC)}) on "
             "the full Victoria run (ATE RMSE against the cleaned GPS after SE(2) alignment; "
             f"seed 000 Table 3: Hf SLAM {PAPER_HFSLAM} m; full run unless the command gives "
             f"--seconds), on Logs that carry none, one or both "
             f"of the joint laser fit's offsets (steering δ = {delta:+.4f} rad, laser yaw "
             f"ε = {eps:+.4f} rad; fitted on the run's own detections, no GPS). Runs: "
             "`hfslam/sim-floor` = the shipped IFLS, `hfslam/no-ifls` = R fixed at the loader's "
             "(the adaptation's inputs still recorded). Bearing bias: each adaptation step's "
             "signed mean bearing innovation (weighted over the particles); abs(bias)/√R is its "
             "median relative to the R in force, /√R0 to the loader's.", "",
             "| calibration | run | seed | ATE RMSE [m] | ATE max [m] | landmarks | created | "
             "rows rejected | R median / R0 (range / bearing) | bearing bias mean [mrad] | "
             "bearing abs(bias)/√R | bearing abs(bias)/√R0 | range abs(bias)/√R | CPU s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        b = r["bias"]
        lines.append(
            f"| {r['calibration']} | {r['run']} | {r['seed']} | {r['ate_rmse']:.3f} | "
            f"{r['ate_max']:.2f} | {r['landmarks']} | {r['landmarks_created']} | "
            f"{r['rows_rejected']} | {_fmt(r['R_median_over_R0'])} | "
            f"{1e3 * b['bearing']['mean']:+.2f} | {b['bearing']['median_abs_over_sqrtR']:.2f} | "
            f"{b['bearing']['median_abs_over_sqrtR0']:.3f} | "
            f"{b['range']['median_abs_over_sqrtR']:.2f} | {r['cpu_s']:.0f} |"
        )
    lines += ["", "R / R0 (range / bearing) over the run:", "",
              "| calibration | run | seed | " + " | ".join(rows[0]["R_over_R0_at"]) + " |",
              "|---|---|---|" + "---|" * len(rows[0]["R_over_R0_at"])]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['calibration']} | {r['run']} | {r['seed']} | "
                     + " | ".join(_fmt(v) for v in r["R_over_R0_at"].values()) + " |")
    _write("calibration", "Hf SLAM on Victoria: what the raw Log costs it", lines,
           {"steering_offset_rad": delta, "laser_yaw_rad": eps, "rows": rows}, tag)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", required=True, choices=["diagnose", "build", "train", "simcheck",
                                                      "gtsam", "eval", "calibration"])
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--map-seed", type=int, default=100)
    ap.add_argument("--train-seeds", type=int, nargs="+", default=[5000, 5001])
    ap.add_argument("--train-seconds", type=float, default=400.0)
    ap.add_argument("--sim-seeds", type=int, nargs="+", default=[5002])
    ap.add_argument("--ifls-out", default=str(VICTORIA_SIM_FILE))
    ap.add_argument("--variants", nargs="+", default=["victoria-park"],
                    choices=["victoria-park", "victoria-park-steer"])  # fmt: skip
    ap.add_argument("--runs", nargs="+", default=["hfslam/victoria-sim"], choices=sorted(EVAL_RUNS))
    ap.add_argument("--bounds", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                    help="HfSLAMConfig.ifls_bounds for simcheck's extra run and eval's "
                    "hfslam/victoria-sim-bounded")  # fmt: skip
    ap.add_argument("--calibrations", nargs="+", default=list(CALIBRATIONS),
                    choices=list(CALIBRATIONS), help="--part calibration's Logs")
    ap.add_argument("--tag", default=TAG, help="result file tag (e.g. s3-bounded)")
    args = ap.parse_args()
    parts = {"diagnose": part_diagnose, "build": part_build, "train": part_train,
             "simcheck": part_simcheck, "gtsam": part_gtsam, "eval": part_eval,
             "calibration": part_calibration}  # fmt: skip
    parts[args.part](args)


if __name__ == "__main__":
    main()

"""Victoria Park vs GPS for the unscented filters with unknown data association (issue 7).

UFastSLAM and Hf SLAM (and, for reference, FastSLAM 2.0) with per-particle maximum-likelihood
association on ``victoria-park`` (the preprocessed tree detections, ids unknown), 30 particles as
in seed 000 Table 3 (RMSE against GPS: FastSLAM 6.523 m, UFastSLAM 4.418 m, Hf SLAM 2.712 m),
a few seeds. Trajectory error against the sparse GPS after SE(2) alignment (``ate_*``) and
unaligned (``ate_abs_rmse``), by :func:`slamkit.evaluation.evaluate`.

Choices fixed before the run (written into the output), nothing fitted to this run's GPS:
- noise: the loader's hand-chosen defaults (σ_v 0.5 m/s, σ_α 0.05 rad, σ_r 1 m, σ_b 3°);
- association: χ² gates 0.999 / 0.99999 (the defaults), rows beyond 30 m not associated (the
  iSAM2 benchmark's range), Montemerlo pruning off — taken over from ``bench_realworld.py``, where
  it was decided on the first 300 s of Victoria with iSAM2 (the tree detector misses trunks in
  range, so "predicted visible, not seen" is no evidence of a spurious landmark); that decision
  looked at the GPS error of that prefix, a limitation stated there and here;
- Hf SLAM's IFLS: the parameters shipped in ``slamkit/filtering/data`` (trained on sim-floor
  runs, not on Victoria), so no part of Victoria is used for training and the whole run is scored;
  ``hfslam-noifls`` is Hf SLAM without that adaptation (R stays the loader's), since the sim-floor
  IFLS drove R to its floor on Victoria.

GPS: the loader drops the one physically impossible fix (``slamkit.datasets.victoria.gps_jumps``,
t = 1223.284 s, 141 m off); ``ate_rmse_raw``/``ate_max_raw`` score the same estimate against the
raw GPS.

Run: ``/work/venv/bin/python benchmarks/bench_realworld_unscented.py [--seconds S] [--seeds 0 1 2]
[--methods ufastslam ufastslam-clip hfslam hfslam-noifls fastslam2] [--tag TAG]
[--steering-offset laser|RAD]`` (the loader's ``steering_offset``, default 0 = raw data)
(``ufastslam-clip``: the sigma-point root UFastSLAM used before commit 66f2c3a). Writes
``benchmarks/results/realworld-unscented-<tag>.md/json`` (tag default: ``full`` or ``<S>s``).

``--baseline REV``: same-seed equivalence against the code at git revision ``REV`` (a clean
``git archive`` in a temporary directory, run in a subprocess that imports only that tree): each
(seed, method) runs at ``REV`` and here on the same prefix with the same ``default_rng(seed)``;
the table gives both ATEs, the largest position difference between the two trajectories and the
first pose where it exceeds 1 mm (a faithful rewrite agrees to rounding until a resampling or
association decision flips on a rounding difference, after which the runs are different draws).
Options the baseline's config does not have are dropped there and listed (e.g. ``sqrt_method``
before 66f2c3a, whose default was ``clip``).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.evaluation import evaluate
from slamkit.experiments.methods import get_method, make_config
from slamkit.experiments.runner import head_seconds
from slamkit.types import Log, Truth

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_realworld import (
    DATA,
    DESCRIPTOR_SIGMA_HELP,
    OUT,
    ROOT,
    STEERING_WALK_HELP,
    descriptor_sigma,
    offset_columns,
    revision,
    steering_note,
    victoria_log,
)

PAPER = {"fastslam2": 6.523, "ufastslam": 4.418, "ufastslam-clip": 4.418, "hfslam": 2.712,
         "hfslam-noifls": 2.712}  # fmt: skip

ASSOC: dict[str, Any] = {"association": "ml", "assoc_max_range": 30.0, "assoc_prune": False}
CONFIGS: dict[str, dict[str, Any]] = {
    "ufastslam": {"particles": 30, **ASSOC},
    "hfslam": {"particles": 30, **ASSOC},
    "hfslam-noifls": {"particles": 30, **ASSOC, "ifls": False},
    # the square root of the sigma points before commit 66f2c3a (eigh, eigenvalues clipped)
    "ufastslam-clip": {"particles": 30, **ASSOC, "sqrt_method": "clip"},
    "fastslam2": {"particles": 30, **ASSOC},
}


def run_one(log: Log, method: str, seed: int, raw: Truth | None,
            options: dict[str, Any] | None = None) -> dict[str, Any]:  # fmt: skip
    """One run of ``method`` with ``options`` (default its ``CONFIGS`` entry), scored."""
    info = get_method(method.split("-")[0])
    cfg = make_config(info, CONFIGS[method] if options is None else options)
    t0, c0 = time.perf_counter(), time.process_time()
    row: dict[str, Any] = {"method": method, "seed": seed}
    try:
        est = info.run(log, np.random.default_rng(seed), cfg)
    except Exception as exc:  # a failed run is a result, recorded
        row.update(failure=f"{type(exc).__name__}: {exc}", wall_s=time.perf_counter() - t0)
        return row
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0
    d = evaluate(est, log).to_dict()
    for k in ("ate_rmse", "ate_mean", "ate_p90", "ate_max", "ate_abs_rmse"):
        v = d.get(k)
        row[k] = None if v is None else float(v)
    if raw is not None:
        keep = raw.times <= log.times[-1]
        r = evaluate(est, Truth(raw.times[keep], raw.poses[keep], raw.landmarks)).to_dict()
        row.update(ate_rmse_raw=float(r["ate_rmse"]), ate_max_raw=float(r["ate_max"]))
    p = est.params
    row.update(landmarks=len(est.landmarks), landmarks_created=p.get("landmarks_created"),
               rows_rejected=p.get("rows_rejected"), resample_count=p.get("resample_count"),
               failure=None)  # fmt: skip
    if "R_final" in p:
        row["R_final"] = p["R_final"]
    row |= offset_columns(p)
    return row


def fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.1e}" if 0.0 < abs(v) < 1e-3 else f"{v:.3f}"
    return str(v)


def write(rows: list[dict[str, Any]], args: argparse.Namespace, log: Log, tag: str,
          configs: dict[str, dict[str, Any]]) -> None:  # fmt: skip
    cols = ["method", "seed", "ate_rmse", "ate_mean", "ate_p90", "ate_max", "ate_abs_rmse",
            "ate_rmse_raw", "ate_max_raw",
            "landmarks", "landmarks_created", "rows_rejected", "resample_count",
            *(["offset_final_mrad", "offset_min_mrad", "offset_max_mrad"]
              if any("offset_final_mrad" in r for r in rows) else []),
            "wall_s", "cpu_s", "failure"]  # fmt: skip
    cmd = "/work/venv/bin/python benchmarks/bench_realworld_unscented.py " + " ".join(sys.argv[1:])
    now = _dt.datetime.now().isoformat(timespec="seconds")
    part = "full run" if args.seconds is None else f"first {args.seconds:g} s"
    span = f"{log.times[-1] - log.times[0]:.0f} s, {log.num_poses} poses, " \
        f"{len(log.measurements)} detections"  # fmt: skip
    lines = [
        f"# Victoria Park vs GPS, unscented filters with unknown association ({tag})", "",
        f"Command: `{cmd}`; run at {now} at code revision {revision()} on the shared 2-core "
        "machine (wall times under load from other sessions; `cpu_s` the process CPU seconds, "
        "time.process_time). " + steering_note(log), "",
        f"Data: `victoria-park` ({part}: {span}). ATE against GPS after SE(2) alignment; "
        "`ate_abs_rmse` unaligned. Seed 000 Table 3 (30 particles, RMSE): FastSLAM 6.523 m, "
        "UFastSLAM 4.418 m, Hf SLAM 2.712 m. Dead reckoning on the full run: 93.1 m "
        "(benchmarks/results/realworld-2026-12-13.md).", "",
        "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols),
    ]  # fmt: skip
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(c)) for c in cols) + " |")
    lines += ["", "Per method over the seeds (runs without failure):", "",
              "| method | runs | ate_rmse mean | ate_rmse min | ate_rmse max | paper |",
              "|---|---|---|---|---|---|"]  # fmt: skip
    for m in args.methods:
        v = [r["ate_rmse"] for r in rows if r["method"] == m and not r.get("failure")]
        if v:
            lines.append(f"| {m} | {len(v)} | {np.mean(v):.3f} | {min(v):.3f} | {max(v):.3f} | "
                         f"{PAPER.get(m, '–')} |")  # fmt: skip
    lines += ["", "Configs:", "", "```json", json.dumps(
        {m: configs[m] for m in args.methods}, indent=1), "```", ""]  # fmt: skip
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"realworld-unscented-{tag}.md").write_text("\n".join(lines))
    payload = {"command": cmd, "date": now, "configs": {m: configs[m] for m in args.methods},
               "seconds": args.seconds, "revision": revision(),
               "steering_offset_rad": log.meta.get("steering_offset_rad"), "rows": rows}  # fmt: skip
    (OUT / f"realworld-unscented-{tag}.json").write_text(json.dumps(payload, indent=1))


#: ``--sign-canonical``: UFastSLAM's pose sampling (eq. 30) with the ``clip`` eigen root's column
#: signs fixed (largest entry of each column positive). The sigma-point updates do not depend on
#: those signs (the set ±γ a_i is the same), but the sample ``x + A n`` does, and LAPACK's ``eigh``
#: flips a column's sign under rounding-level changes of ``P``; with the signs fixed, a rewrite that
#: only changes rounding gives the same draws. A diagnostic for equivalence, not a filter change.
_SIGN_CANONICAL = """
import numpy as _np
import slamkit.filtering.ufastslam as _uf
def _sample(x, P, normal, us):
    A = _uf.matrix_sqrt(P, us.method, "sampling")
    if us.method == "clip":
        idx = _np.abs(A).argmax(-2)[..., None, :]
        A = A * _np.where(_np.take_along_axis(A, idx, -2) < 0.0, -1.0, 1.0)
    out = x + (A @ normal[..., None])[..., 0]
    out[:, 2] = _uf.wrap(out[:, 2])
    return out
_uf.sample_poses = _sample
"""

_BASELINE_RUN = """
import dataclasses, json, sys
import numpy as np
if sys.argv[7] == "1":
    exec(sys.argv[8])
import slamkit.datasets as ds
from slamkit.experiments.methods import get_method, make_config
from slamkit.experiments.runner import head_seconds
from slamkit.types import Truth
data, seconds, method, seed, opts, out = sys.argv[1:7]
log = ds.load("victoria-park", data_dir=data)
if seconds != "None":
    n = int(np.searchsorted(log.times, log.times[0] + float(seconds)))
    if n < log.num_poses:
        m = log.measurements
        log = log.replace(times=log.times[:n], controls=log.controls[: n - 1],
                          measurements=m.select(m.pose_index < n), truth=None)
info = get_method(method)
opts = json.loads(opts)
names = {f.name for f in dataclasses.fields(info.config_type)}
dropped = sorted(k for k in opts if k not in names)
cfg = make_config(info, {k: v for k, v in opts.items() if k in names})
est = info.run(log, np.random.default_rng(int(seed)), cfg)
np.save(out, est.poses)
print(json.dumps({"dropped": dropped, "sqrt_method": getattr(cfg, "sqrt_method", None)}))
"""


def run_baseline(rev: str, log: Log, seconds: float | None, seeds: list[int],
                 methods: list[str], tag: str, cmd_args: list[str],
                 canonical: bool = False) -> None:  # fmt: skip
    """Same-seed runs at git ``rev`` (subprocess on a clean archive) and here; see the module
    docstring."""
    if canonical:
        exec(_SIGN_CANONICAL, {})
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "tree"
        tree.mkdir()
        arch = subprocess.run(["git", "archive", rev], cwd=ROOT, capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(tree)], input=arch.stdout, check=True)
        env = {**os.environ, "PYTHONPATH": str(tree)}
        for seed in seeds:
            for m in methods:
                out = Path(tmp) / f"{m}-{seed}.npy"
                t0 = time.perf_counter()
                res = subprocess.run(
                    [sys.executable, "-c", _BASELINE_RUN, str(DATA), str(seconds),
                     m.split("-")[0], str(seed), json.dumps(CONFIGS[m]), str(out),
                     "1" if canonical else "0", _SIGN_CANONICAL],
                    cwd=tree, env=env, capture_output=True, text=True, check=True,
                )  # fmt: skip
                wall_b = time.perf_counter() - t0
                info_b = json.loads(res.stdout.strip().splitlines()[-1])
                poses_b = np.load(out)
                info = get_method(m.split("-")[0])
                t0 = time.perf_counter()
                est = info.run(log, np.random.default_rng(seed), make_config(info, CONFIGS[m]))
                wall_c = time.perf_counter() - t0
                d = np.hypot(*(est.poses[:, :2] - poses_b[:, :2]).T)
                over = np.nonzero(d > 1e-3)[0]
                base_est = dataclasses.replace(est, poses=poses_b, online_poses=None)
                rows.append({"method": m, "seed": seed,
                             "ate_rmse_baseline": float(evaluate(base_est, log).to_dict()["ate_rmse"]),
                             "ate_rmse_current": float(evaluate(est, log).to_dict()["ate_rmse"]),
                             "max_dpos": float(d.max()),
                             "first_diverge": int(over[0]) if len(over) else None,
                             "poses": len(d), "baseline_dropped": info_b["dropped"],
                             "baseline_sqrt_method": info_b["sqrt_method"],
                             "wall_baseline_s": wall_b, "wall_current_s": wall_c})  # fmt: skip
                print(json.dumps(rows[-1]), flush=True)
                _write_baseline(rows, rev, log, seconds, tag, cmd_args)


def _write_baseline(rows: list[dict[str, Any]], rev: str, log: Log, seconds: float | None,
                    tag: str, cmd_args: list[str]) -> None:  # fmt: skip
    cols = ["method", "seed", "ate_rmse_baseline", "ate_rmse_current", "max_dpos",
            "first_diverge", "poses", "baseline_sqrt_method", "baseline_dropped",
            "wall_baseline_s", "wall_current_s"]  # fmt: skip
    cmd = "/work/venv/bin/python benchmarks/bench_realworld_unscented.py " + " ".join(cmd_args)
    now = _dt.datetime.now().isoformat(timespec="seconds")
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()  # fmt: skip
    part = "full run" if seconds is None else f"first {seconds:g} s"
    lines = [
        f"# Victoria Park, same-seed equivalence: code at {rev} vs current ({tag})", "",
        f"Command: `{cmd}`; run at {now}; current code: git {head} (working tree). "
        f"`victoria-park` {part} ({log.num_poses} poses, {len(log.measurements)} detections). "
        "ATE against the cleaned GPS after SE(2) alignment; `max_dpos` the largest position "
        "difference [m] between the two trajectories, `first_diverge` the first pose index "
        "where it exceeds 1 mm (– never).", "",
        "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols),
    ]  # fmt: skip
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(c)) for c in cols) + " |")
    lines += ["", "Configs:", "", "```json", json.dumps(
        {m: CONFIGS[m] for m in sorted({r["method"] for r in rows})}, indent=1), "```", ""]  # fmt: skip
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"realworld-unscented-{tag}.md").write_text("\n".join(lines))
    (OUT / f"realworld-unscented-{tag}.json").write_text(json.dumps(
        {"command": cmd, "date": now, "baseline": rev, "current": head, "seconds": seconds,
         "rows": rows}, indent=1))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=None, help="prefix length (default: all)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--methods", nargs="+", default=["ufastslam", "hfslam"],
                    choices=sorted(CONFIGS))  # fmt: skip
    ap.add_argument("--tag", default=None)
    ap.add_argument("--steering-offset", default="0",
                    help="the loader's steering_offset: laser or radians (default 0 = raw data)")  # fmt: skip
    ap.add_argument("--laser-yaw", default="0", metavar="laser|RAD",
                    help="the loader's laser_yaw: added to every bearing; 'laser' = calibrated "
                    "jointly with --steering-offset laser")  # fmt: skip
    ap.add_argument("--steering-walk", default=None, metavar="SPEC",
                    help="every method with " + STEERING_WALK_HELP)  # fmt: skip
    ap.add_argument("--descriptor-sigma", default=None, metavar="S|FILE.json",
                    help=DESCRIPTOR_SIGMA_HELP)  # fmt: skip
    ap.add_argument("--baseline", default=None, help="git revision: same-seed equivalence run")
    ap.add_argument("--sign-canonical", action="store_true",
                    help="with --baseline: fix the clip root's column signs in pose sampling")  # fmt: skip
    args = ap.parse_args()
    tag = args.tag or ("full" if args.seconds is None else f"{args.seconds:g}s")
    log = head_seconds(victoria_log(args.steering_offset, args.laser_yaw), args.seconds)
    if args.baseline is not None:
        if log.meta["steering_offset"] != "none":
            raise SystemExit(
                "--baseline compares against raw-steering runs; drop --steering-offset"
            )
        run_baseline(args.baseline, log, args.seconds, args.seeds, args.methods,
                     args.tag or f"equiv-{args.baseline}", sys.argv[1:],
                     args.sign_canonical)  # fmt: skip
        return
    from slamkit.datasets.acfr import VICTORIA_FILES
    from slamkit.datasets.victoria import load_victoria_preprocessed

    raw = load_victoria_preprocessed(*[DATA / f for f in VICTORIA_FILES], gps_outliers="keep")
    extra: dict[str, Any] = {}
    if args.steering_walk:
        from bench_victoria_steering_walk import chosen_walk

        extra |= chosen_walk(args.steering_walk)
    if args.descriptor_sigma:
        extra["assoc_descriptor_sigma"] = descriptor_sigma(args.descriptor_sigma)
    configs = {m: {**CONFIGS[m], **extra} for m in args.methods}
    rows: list[dict[str, Any]] = []
    for seed in args.seeds:
        for m in args.methods:
            rows.append(run_one(log, m, seed, raw.truth, configs[m]))
            write(rows, args, log, tag, configs)  # after every row: a partial table survives a kill
            print(json.dumps(rows[-1]), flush=True)


if __name__ == "__main__":
    main()

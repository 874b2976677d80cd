"""slamkit's iSAM2 against a bare GTSAM iSAM2 loop over exactly its factors and update schedule.

Run: ``.venv/bin/python benchmarks/bench_isam2_gtsam.py [--datasets plaza1,plaza2]
[--parts speed,grid,check,profile] [--repeats N] [--grid-repeats N] [--baseline REV] [--out PATH]``;
writes ``benchmarks/results/isam2-gtsam.md`` and ``.json`` (``--out``), each section with the
command, the date and the git revision that made it: a run of some parts or datasets replaces
their sections and keeps the others.

The bare loop is what a GTSAM user would write: one ``ISAM2.update(factors, values)`` per update
on an ``ISAM2`` with GTSAM's default ``ISAM2Params`` (relinearisation threshold 0.1, check every
10 updates, Cholesky), then one ``calculateEstimate()``. Its factors and values are the very
batches slamkit's :func:`~slamkit.smoothing.isam2.isam2` handed to ``ISAM2.update`` in the same
round (``isam2(record=...)``: slamkit's graph building, its landmark-entry rule, its initial
values), so both run the same graph on the same schedule. slamkit's time is everything
``isam2()`` does (graph building, the online estimate after every update, the final forced
relinearisation rounds, the marginals). The two alternate in the same process, ``--repeats``
rounds; the ratios are of the medians of CPU seconds (``time.process_time``: GTSAM is
single-threaded here, and CPU time is less disturbed by other jobs on a shared machine than the
wall time, which is reported too).

Parts:

- ``speed``: slamkit's defaults against the bare loop (and, with ``--baseline REV``, the
  ``isam2`` of git revision ``REV`` in the same rounds).
- ``grid``: the relinearisation options (``relinearize_threshold`` × ``relinearize_skip``), each
  with its time ratio against the bare loop, the largest position difference of its final
  estimate from batch SAM's (same graph options), the final ATE, and the online ATE (pose ``k``
  as estimated right after the update at ``k``, ``Estimate.online_poses``: what iSAM2 offers a
  user who needs the estimate now).
- ``check``: the defaults against the options of ``--baseline-options`` on the other datasets'
  iSAM2 runs (simulated floor and beacons, Victoria Park's first 1200 poses, the simulated floor
  with unknown association): final estimate against SAM, online ATE.
- ``profile``: where one slamkit run's time goes (cProfile, the functions with the largest own
  time).
"""

from __future__ import annotations

import argparse
import cProfile
import datetime as _dt
import json
import pstats
import subprocess
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import slamkit.datasets as ds
from slamkit.association import hide_associations
from slamkit.datasets.victoria_gtsam import load_victoria_gtsam
from slamkit.evaluation import evaluate
from slamkit.experiments.runner import head
from slamkit.geometry import align_se2, rotation
from slamkit.smoothing import Isam2Config, SamConfig, isam2, sam
from slamkit.smoothing.frontend import associations, with_associations
from slamkit.smoothing.isam2 import Update, replay_bare
from slamkit.types import Estimate, Log

ROOT = Path(__file__).resolve().parents[1]
#: relinearize_threshold × relinearize_skip; (0.1, 10) is GTSAM's default
GRID = [(t, s) for t in (0.1, 0.05, 0.01) for s in (10, 1)]
#: the options the defaults are checked against in part ``check``
BEFORE = {"relinearize_threshold": 0.01, "relinearize_skip": 1}
VICTORIA_PREFIX = 1199

Isam2Fn = Callable[..., Estimate]


def revision() -> str:
    """``git rev-parse --short HEAD`` with ``+dirty`` when slamkit/ or benchmarks/ differ."""
    head_ = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    dirty = subprocess.run(
        ["git", "diff", "--quiet", "HEAD", "--", "slamkit", "benchmarks"], cwd=ROOT
    ).returncode
    return head_ + ("+dirty" if dirty else "")


def isam2_at(rev: str) -> tuple[Isam2Fn, type]:
    """``isam2`` and ``Isam2Config`` of ``slamkit/smoothing/isam2.py`` at git revision ``rev``
    (the rest of the package as it is now), for a before/after in one process."""
    src = subprocess.run(
        ["git", "show", f"{rev}:slamkit/smoothing/isam2.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    mod = types.ModuleType(f"_isam2_at_{rev}")
    sys.modules[mod.__name__] = mod  # dataclasses look their module up
    exec(compile(src, f"isam2.py@{rev}", "exec"), mod.__dict__)
    return mod.isam2, mod.Isam2Config


def load(name: str) -> Log:
    if name == "victoria-park-gtsam-prefix":
        return head(load_victoria_gtsam(), VICTORIA_PREFIX)
    return ds.load(name)


def timed(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[float, float, Any]:
    """CPU and wall seconds of ``fn(*args, **kwargs)``, and its value."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn(*args, **kwargs)
    return time.process_time() - c0, time.perf_counter() - t0, out


def ours(fn: Isam2Fn, log: Log, cfg: Any) -> tuple[float, float, Estimate, list[Update]]:
    updates: list[Update] = []
    cpu, wall, est = timed(fn, log, cfg, record=updates)
    return cpu, wall, est, updates


def _max_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a[:, :2] - b[:, :2], axis=1).max())


def accuracy(est: Estimate, log: Log, refs: tuple[Estimate, Estimate]) -> dict[str, Any]:
    """Final estimate against SAM's at its defaults and against the batch minimum (SAM converged
    further, :func:`sam_reference`), the largest difference after an SE(2) alignment onto SAM's
    too, and the final and online ATE where there is truth."""
    sam_est, minimum = refs
    T = align_se2(est.poses[:, :2], sam_est.poses[:, :2])
    aligned = est.poses[:, :2] @ rotation(T.theta).T + np.asarray(T.t)
    out: dict[str, Any] = {
        "max_position_diff_to_sam_m": _max_diff(est.poses, sam_est.poses),
        "max_position_diff_to_sam_after_se2_alignment_m": _max_diff(aligned, sam_est.poses),
        "max_position_diff_to_batch_minimum_m": _max_diff(est.poses, minimum.poses),
        "final_error": est.params.get("final_error"),
        "sam_final_error": sam_est.params.get("final_error"),
        "batch_minimum_final_error": minimum.params.get("final_error"),
        "final_rounds": est.params.get("final_rounds"),
        "failure": est.params.get("failure"),
    }
    if log.truth is not None:
        out["ate_mean"] = evaluate(est, log).ate_mean
        out["online_ate_mean"] = evaluate(est, log, poses="online").ate_mean
    return out


#: SAM's own options per run: on Victoria Park it starts from growing prefixes (LM from dead
#: reckoning stops in a worse basin)
SAM_OPTIONS: dict[str, dict[str, Any]] = {
    "victoria-park-gtsam": {"initial": "incremental", "initial_chunk": 200},
}


def sam_reference(log: Log, front: Estimate | None = None) -> tuple[Estimate, Estimate]:
    """Batch SAM on ``log`` with the same graph options, at its defaults and converged to a
    relative error change of 1e-10 (the batch minimum: on Plaza the default 1e-7 stops short
    along a nearly free SE(2) motion of the whole solution). With ``front`` (an iSAM2 run with
    unknown association) on the ids that run found, so both solve the same graph."""
    if front is not None:
        log = with_associations(log, associations(front))
    opts = {"covariances": "none", **SAM_OPTIONS.get(log.name, {})}
    return (
        sam(log, SamConfig(**opts)),
        sam(log, SamConfig(**opts, relative_tolerance=1e-10, max_iterations=1000)),
    )


def speed(log: Log, repeats: int, baseline: tuple[str, Isam2Fn, type] | None) -> dict[str, Any]:
    """``repeats`` rounds of slamkit's defaults, the bare loop on their batches and the baseline."""
    cpu: dict[str, list[float]] = {"slamkit": [], "bare": [], "baseline": []}
    wall: dict[str, list[float]] = {k: [] for k in cpu}
    pieces: list[dict[str, float]] = []
    est = base_est = None
    for _ in range(repeats):
        c, w, est, updates = ours(isam2, log, Isam2Config())
        cpu["slamkit"].append(c)
        wall["slamkit"].append(w)
        pieces.append(est.params["seconds"])
        c, w, _ = timed(replay_bare, updates)
        cpu["bare"].append(c)
        wall["bare"].append(w)
        n_updates = len(updates)
        del updates
        if baseline is not None:
            _, fn, cfg_type = baseline
            c, w, base_est, _u = ours(fn, log, cfg_type())
            del _u
            cpu["baseline"].append(c)
            wall["baseline"].append(w)
    assert est is not None
    med = {k: float(np.median(v)) for k, v in cpu.items() if v}
    medw = {k: float(np.median(v)) for k, v in wall.items() if v}
    out: dict[str, Any] = {
        "repeats": repeats,
        "updates": n_updates,
        "factorization_used": est.params.get("factorization_used"),
        "cpu_seconds": cpu,
        "wall_seconds": wall,
        "cpu_ratio": {k: med[k] / med["bare"] for k in med},
        "wall_ratio": {k: medw[k] / medw["bare"] for k in medw},
        "cpu_median": med,
        "wall_median": medw,
        "slamkit_pieces_median": {k: float(np.median([p[k] for p in pieces])) for k in pieces[0]},
    }
    refs = sam_reference(log)
    out["accuracy"] = {"slamkit": accuracy(est, log, refs)}
    if base_est is not None:
        out["accuracy"]["baseline"] = accuracy(base_est, log, refs)
    return out


def grid(log: Log, repeats: int) -> list[dict[str, Any]]:
    """Every cell of :data:`GRID` against the bare loop on its own batches, rounds interleaved."""
    cells = {cell: {"cpu": [], "wall": [], "bare_cpu": [], "bare_wall": []} for cell in GRID}
    ests: dict[tuple[float, int], Estimate] = {}
    for _ in range(repeats):
        for (thr, skip), rec in cells.items():
            cfg = Isam2Config(relinearize_threshold=thr, relinearize_skip=skip)
            c, w, ests[thr, skip], updates = ours(isam2, log, cfg)
            rec["cpu"].append(c)
            rec["wall"].append(w)
            c, w, _ = timed(replay_bare, updates)
            rec["bare_cpu"].append(c)
            rec["bare_wall"].append(w)
            del updates
    refs = sam_reference(log)
    rows = []
    for (thr, skip), rec in cells.items():
        med = {k: float(np.median(v)) for k, v in rec.items()}
        rows.append(
            {
                "relinearize_threshold": thr,
                "relinearize_skip": skip,
                "cpu_ratio": med["cpu"] / med["bare_cpu"],
                "wall_ratio": med["wall"] / med["bare_wall"],
                "cpu_s": med["cpu"],
                "bare_cpu_s": med["bare_cpu"],
                "times": rec,
                "pieces": ests[thr, skip].params["seconds"],
                **accuracy(ests[thr, skip], log, refs),
            }
        )
    return rows


CHECK_RUNS = [
    ("sim-floor", "known"),
    ("sim-beacons", "known"),
    ("victoria-park-gtsam-prefix", "known"),
    ("sim-floor", "nn"),
]


def check(before: dict[str, Any]) -> list[dict[str, Any]]:
    """The defaults and ``before`` on :data:`CHECK_RUNS`: final estimate against SAM's (on the
    same association: for ``nn``, SAM solves on the ids its iSAM2 front end found), online ATE."""
    rows = []
    for name, assoc in CHECK_RUNS:
        log = load(name)
        run_log = hide_associations(log) if assoc != "known" else log
        refs = sam_reference(log) if assoc == "known" else None
        for label, opts in (("defaults", {}), ("before", before)):
            cfg = Isam2Config(covariances="none", association=assoc, **opts)
            cpu, _, est = timed(isam2, run_log, cfg)
            acc = accuracy(est, log, refs or sam_reference(run_log, est))
            rows.append(
                {
                    "run": name,
                    "association": assoc,
                    "options": label,
                    "config": {k: getattr(cfg, k) for k in BEFORE},
                    "cpu_s": cpu,
                    **acc,
                }
            )
    return rows


def profile(log: Log, top: int = 12) -> dict[str, Any]:
    """cProfile of one run at the defaults: total, and the ``top`` functions by own time."""
    prof = cProfile.Profile()
    c0 = time.process_time()
    prof.enable()
    isam2(log, Isam2Config())
    prof.disable()
    total = time.process_time() - c0
    stats = pstats.Stats(prof)
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    return {
        "cpu_s": total,
        "top": [
            {
                "function": f"{Path(f).name}:{line}({fn})" if f != "~" else fn,
                "calls": int(nc),
                "own_s": float(tt),
                "cumulative_s": float(ct),
            }
            for (f, line, fn), (_, nc, tt, ct, _c) in rows
        ],
    }


# ------------------------------------------------------------------------------------ report


def _f(v: Any, fmt: str = ".3f") -> str:
    return "—" if v is None else format(v, fmt)


#: the accuracy columns of every table (:func:`accuracy`)
ACC_HEAD = (
    "max Δ to SAM [m] | same, SE(2)-aligned [m] | max Δ to batch minimum [m] | "
    "error − minimum's | ATE [m] | online ATE [m] | final rounds"
)


def _acc(a: dict[str, Any]) -> str:
    excess = None
    if a["final_error"] is not None and a["batch_minimum_final_error"] is not None:
        excess = a["final_error"] - a["batch_minimum_final_error"]
    return (
        f"{a['max_position_diff_to_sam_m']:.2e} | "
        f"{a['max_position_diff_to_sam_after_se2_alignment_m']:.2e} | "
        f"{a['max_position_diff_to_batch_minimum_m']:.2e} | {_f(excess, '.2e')} | "
        f"{_f(a.get('ate_mean'), '.4f')} | {_f(a.get('online_ate_mean'), '.4f')} | "
        f"{a['final_rounds']}"
    )


def _rule(n: int) -> str:
    return "|" + "---|" * n


def _run_line(run: dict[str, Any]) -> str:
    return f"`{run['command']}` ({run['date']}, revision {run['revision']})"


def report(out: dict[str, Any]) -> str:
    lines = ["# slamkit's iSAM2 against a bare GTSAM iSAM2 loop", ""]
    lines += [
        "Each section comes from the command, date and git revision under its title "
        "(`--parts`: the sections of one file may come from different commands).",
        "",
        "The bare loop: GTSAM's default `ISAM2Params`, one `update` per batch slamkit handed to "
        "`ISAM2.update` in the same round, one `calculateEstimate()`. Ratios: slamkit / bare, "
        "of the medians over the interleaved rounds; CPU seconds are `time.process_time`. "
        "SAM: batch SAM at its defaults; batch minimum: SAM converged to a relative error "
        "change of 1e-10. Online ATE: pose k as estimated right after the update at k.",
        "",
    ]
    n_acc = ACC_HEAD.count("|") + 1
    for name, sp in out.get("speed", {}).items():
        lines += [f"## Speed: {name} ({sp['updates']} updates, {sp['repeats']} rounds)", ""]
        lines += [_run_line(sp["run"]), ""]
        lines += ["| run | CPU s | wall s | CPU ratio | wall ratio |", _rule(5)]
        for k in sp["cpu_median"]:
            lines.append(
                f"| {k} | {sp['cpu_median'][k]:.2f} | {sp['wall_median'][k]:.2f} | "
                f"{sp['cpu_ratio'][k]:.3f} | {sp['wall_ratio'][k]:.3f} |"
            )
        pieces = ", ".join(f"{k} {v:.2f}" for k, v in sp["slamkit_pieces_median"].items())
        lines += ["", f"slamkit's own wall seconds (median): {pieces}.", ""]
        lines += [f"| run | {ACC_HEAD} |", _rule(1 + n_acc)]
        lines += [f"| {k} | {_acc(a)} |" for k, a in sp["accuracy"].items()]
        lines.append("")
    for name, g in out.get("grid", {}).items():
        lines += [f"## Relinearisation grid: {name} ({g['repeats']} rounds)", ""]
        lines += [_run_line(g["run"]), ""]
        lines += [
            f"| threshold | skip | CPU ratio | wall ratio | CPU s | bare CPU s | {ACC_HEAD} |",
            _rule(6 + n_acc),
        ]
        for r in g["rows"]:
            lines.append(
                f"| {r['relinearize_threshold']} | {r['relinearize_skip']} | "
                f"{r['cpu_ratio']:.3f} | {r['wall_ratio']:.3f} | {r['cpu_s']:.2f} | "
                f"{r['bare_cpu_s']:.2f} | {_acc(r)} |"
            )
        lines.append("")
    if out.get("check"):
        lines += ["## Other datasets: the defaults against " + json.dumps(BEFORE), ""]
        lines += [_run_line(out["check"]["run"]), ""]
        lines += [f"| run | association | options | CPU s | {ACC_HEAD} |", _rule(4 + n_acc)]
        for r in out["check"]["rows"]:
            lines.append(
                f"| {r['run']} | {r['association']} | {r['options']} {r['config']} | "
                f"{r['cpu_s']:.2f} | {_acc(r)} |"
            )
        lines.append("")
    for name, pr in out.get("profile", {}).items():
        lines += [f"## Profile: {name}, defaults (cProfile, {pr['cpu_s']:.1f} CPU s)", ""]
        lines += [_run_line(pr["run"]), ""]
        lines += ["| function | calls | own s | cumulative s |", _rule(4)]
        for r in pr["top"]:
            lines.append(
                f"| `{r['function']}` | {r['calls']} | {r['own_s']:.2f} | {r['cumulative_s']:.2f} |"
            )
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", default="plaza1")
    ap.add_argument("--parts", default="speed,grid,check,profile")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--grid-repeats", type=int, default=2)
    ap.add_argument("--baseline", default=None, help="git revision whose isam2 to time too")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "isam2-gtsam"))
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    run = {
        "command": ".venv/bin/python benchmarks/bench_isam2_gtsam.py " + " ".join(sys.argv[1:]),
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "revision": revision(),
    }
    baseline = (args.baseline, *isam2_at(args.baseline)) if args.baseline else None
    path = Path(args.out).with_suffix(".json")
    # the sections of other commands stay; those run now replace theirs
    out: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    for name in args.datasets.split(","):
        log = load(name)
        if "speed" in parts:
            sp = speed(log, args.repeats, baseline)
            out.setdefault("speed", {})[name] = {"run": run, **sp}
            print(name, json.dumps(sp["cpu_ratio"]), flush=True)
        if "grid" in parts:
            rows = grid(log, args.grid_repeats)
            out.setdefault("grid", {})[name] = {
                "run": run,
                "repeats": args.grid_repeats,
                "rows": rows,
            }
        if "profile" in parts:
            out.setdefault("profile", {})[name] = {"run": run, **profile(log)}
    if "check" in parts:
        out["check"] = {"run": run, "before": BEFORE, "rows": check(BEFORE)}
    path.write_text(json.dumps(out, indent=1, default=str))
    path.with_suffix(".md").write_text(report(out))
    print(path.with_suffix(".md").read_text())


if __name__ == "__main__":
    main()

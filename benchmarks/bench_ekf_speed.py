"""Speed of the EKF's measurement update (``slamkit.filtering.ekf.ekf_update``) against an
earlier revision's, in the same process (session 18).

The EKF's cost is the O(n²) covariance update per measurement row. Until session 18 it formed
``P − KHP − (KHP)ᵀ + K S Kᵀ`` and then ``(P + Pᵀ) / 2`` as separate n × n temporaries; now the
same operations run in place, in the same order. Both are the same arithmetic, so the
estimates must be identical, not merely close: the ``identical`` column compares every pose and
every entry of the final covariances of the two runs.

Each case runs ``--repeats`` times with the current function and with the baseline's patched
in, interleaved. Speed is the ratio of the medians of the process CPU time (this machine is
shared: wall time is noisier).

- ``sim-large``: the full simulated Victoria (seed 1), known association: 73 landmarks, a state
  of 149, where the per-row overhead weighs as much as the n² work.
- ``victoria-park``: its first ``--seconds`` (joint laser calibration, as ``bench_realworld``),
  nearest neighbour within 30 m and no pruning (the Log's own settings): a few hundred
  landmarks, so the update dominates.

Run: ``/work/venv/bin/python benchmarks/bench_ekf_speed.py [--baseline REV] [--seconds S]
[--repeats R] [--tag T]``; writes ``benchmarks/results/ekf-speed-<date>[-T].md/.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import slamkit.filtering.ekf as ekf
from slamkit.datasets import load
from slamkit.experiments.runner import head_seconds
from slamkit.types import Estimate, Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_realworld as br
from _revision import interleaved_cpu, module_at_revision, run_record, write_result


def cases(seconds: float) -> dict[str, tuple[Log, ekf.EKFConfig]]:
    return {
        "sim-large (known ids)": (load("sim-large", seed=1), ekf.EKFConfig()),
        f"victoria-park {seconds:g} s (NN, no pruning)": (
            head_seconds(br.victoria_log("laser", "laser"), seconds),
            ekf.EKFConfig(association="nn", assoc_max_range=30.0, assoc_prune=False),
        ),
    }


def timed(log: Log, cfg: ekf.EKFConfig, update: Callable[..., Any]) -> tuple[float, Estimate]:
    """Process CPU seconds of one EKF run with ``update`` as its measurement update."""
    saved = ekf.ekf_update
    ekf.ekf_update = update
    try:
        t0 = time.process_time()
        est = ekf.run_ekf(log, np.random.default_rng(0), cfg)
        return time.process_time() - t0, est
    finally:
        ekf.ekf_update = saved


def same(a: Estimate, b: Estimate) -> bool:
    covs = a.pose_covariances is None or np.array_equal(a.pose_covariances, b.pose_covariances)
    return bool(np.array_equal(a.poses, b.poses) and covs)


def markdown(header: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    lines = [f"# {header['title']}", "", f"Command: `{header['command']}`  ",
             f"Date: {header['date']}  ", f"Revision: {header['revision']}", "",
             header["note"], "",
             "| case | landmarks | current [s] | baseline [s] | baseline / current | identical |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for r in runs:
        lines.append(f"| {r['case']} | {r['landmarks']} | {r['current_s']:.2f} | "
                     f"{r['baseline_s']:.2f} | {r['ratio']:.2f}× | {r['identical']} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="9759a71", help="the revision to compare against")
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    path, header = run_record("ekf-speed", args.tag)
    impls = {
        "current": ekf.ekf_update,
        "baseline": module_at_revision("slamkit/filtering/ekf.py", args.baseline).ekf_update,
    }
    header |= {
        "title": "The EKF's measurement update: speed against an earlier revision",
        "note": (f"Method: module docstring. {args.repeats} interleaved repeats; baseline: "
                 f"ekf_update of slamkit/filtering/ekf.py at {args.baseline}, patched into the "
                 "current package. Shared 2-core machine: median process CPU seconds."),
    }  # fmt: skip
    runs: list[dict[str, Any]] = []
    for case, (log, cfg) in cases(args.seconds).items():
        speed, est = interleaved_cpu(
            impls, lambda f, log=log, cfg=cfg: timed(log, cfg, f), args.repeats
        )
        row = {"case": case, "landmarks": len(est["current"].landmarks), **speed,
               "identical": same(est["current"], est["baseline"])}  # fmt: skip
        runs.append(row)
        print(row, flush=True)
        write_result(path, markdown(header, runs), {**header, "runs": runs})


if __name__ == "__main__":
    main()

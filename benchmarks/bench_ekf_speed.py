"""Speed of the EKF's measurement update (``slamkit.filtering.ekf.ekf_update``) against another
revision's, in the same process (session 18).

The EKF's cost per measurement row is an O(n²) covariance update: ``P − KHP − (KHP)ᵀ + K S Kᵀ``
and then ``(P + Pᵀ) / 2``, each a separate n × n temporary. Session 18 tried running the same
operations in place, in the same order (ec790f4, with ``symmetrize`` halving in place too): the
estimates were bit-identical, but this benchmark measured 0.92× on sim-large and 1.01× on
Victoria's first 600 s (``results/ekf-speed-2026-12-23-s18.md``, run at 3520215, where
"current" was the in-place form), so the change was reverted: at a few hundred landmarks the
per-row overhead of the small arrays, not the n² arithmetic, sets the EKF's time. Run with
``--baseline ec790f4`` to time that form against the current one. Both are the same arithmetic,
so the estimates must be identical, not merely close: the ``identical`` column compares every
pose and every entry of the pose covariances of the two runs.

Each case runs ``--repeats`` times with the current function and with the baseline's patched
in, interleaved. Speed is the ratio of the medians of the process CPU time (this machine is
shared: wall time is noisier).

- ``sim-large``: the full simulated Victoria (seed 1), known association: 73 landmarks, a state
  of 149.
- ``victoria-park``: its first ``--seconds`` (joint laser calibration, as ``bench_realworld``),
  nearest neighbour within 30 m and no pruning (the Log's own settings): 153 landmarks by
  600 s, a state of about 300.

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
    ap.add_argument("--baseline", default="ec790f4", help="the revision to compare against")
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

"""Speed of the association's compatibility test (``slamkit.association.mahalanobis2``) against
an earlier revision's, in the same process, on the Victoria Park filters (session 13).

The test is called once per scan by every ML and NN front end on ``(N, M, L)`` stacks of 2×2
innovation covariances (30 particles × the scan's rows × every mapped landmark). Until session 13
it factored them with ``np.linalg.cholesky``, which spends most of its time per matrix; now the
2×2 factor is written out on the components. Both are the same arithmetic, so the estimates
must be identical, not merely close: the ``identical`` column compares every pose of the two runs.

Each method runs on the first ``--seconds`` of ``victoria-park`` (joint laser calibration, as
``bench_realworld``), seed 0, ``--repeats`` times with the current function and with the
baseline's patched in, interleaved. Speed is the ratio of the medians of the process CPU time
(this machine is shared: wall time is noisier). A micro-benchmark times the function alone on
a 30 × 8 × 300 stack.

Run: ``/work/venv/bin/python benchmarks/bench_association_speed.py [--baseline REV]
[--seconds S] [--repeats R] [--tag T]``; writes
``benchmarks/results/association-speed-<date>[-T].md/.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import slamkit.association as da
from slamkit.experiments.methods import get_method, make_config
from slamkit.experiments.runner import head_seconds

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_realworld as br
from _revision import interleaved_cpu, module_at_revision, run_record, write_result

ASSOC = {"association": "ml", "assoc_max_range": 30.0, "assoc_prune": False}
METHODS: dict[str, dict[str, Any]] = {
    "fastslam2": {"particles": 30, **ASSOC},
    "ufastslam": {"particles": 30, **ASSOC},
    "hfslam": {"particles": 30, **ASSOC},
    "ekf": {"association": "nn", "assoc_max_range": 30.0},
}


def timed_run(method: str, log: Any, impl: Callable[..., Any]) -> tuple[float, np.ndarray]:
    """Process CPU seconds of one run with ``impl`` as the compatibility test, and its poses."""
    info = get_method(method)
    cfg = make_config(info, METHODS[method])
    saved = da.mahalanobis2
    da.mahalanobis2 = impl
    try:
        t0 = time.process_time()
        est = info.run(log, np.random.default_rng(0), cfg)
        return time.process_time() - t0, np.asarray(est.poses)
    finally:
        da.mahalanobis2 = saved


def micro(impls: dict[str, Callable[..., Any]], repeats: int) -> dict[str, float]:
    """Median CPU seconds per call of each implementation on a 30 × 8 × 300 stack."""
    rng = np.random.default_rng(0)
    N, M, L = 30, 8, 300
    z = np.column_stack([rng.uniform(1, 30, M), rng.uniform(0, np.pi, M)])
    z_hat = np.stack([rng.uniform(1, 30, (N, L)), rng.uniform(0, np.pi, (N, L))], -1)
    A = rng.normal(size=(N, 1, L, 2, 2))
    S = A @ np.swapaxes(A, -1, -2) + np.diag([1.0, 0.003])[None, None, None]
    S = np.broadcast_to(S, (N, M, L, 2, 2)).copy()  # per-row, as the filters pass it
    out = {}
    for name, f in impls.items():
        f(z, z_hat, S)  # warm
        times = []
        for _ in range(repeats):
            t0 = time.process_time()
            for _ in range(20):
                f(z, z_hat, S)
            times.append((time.process_time() - t0) / 20)
        out[name] = float(np.median(times))
    return out


def markdown(header: dict[str, Any], res: dict[str, Any]) -> str:
    mi = res["micro"]
    lines = [f"# {header['title']}", "", f"Command: `{header['command']}`  ",
             f"Date: {header['date']}  ", f"Revision: {header['revision']}", "",
             header["note"], "", "## The function alone (30 × 8 × 300 per-row stack)", "",
             f"- current {1e3 * mi['current']:.2f} ms, baseline {res['baseline']} "
             f"{1e3 * mi['baseline']:.2f} ms per call: **{mi['baseline'] / mi['current']:.2f}×**",
             "", "## The filters (median process CPU over the repeats)", "",
             "| method | current [s] | baseline [s] | baseline / current | identical poses |",
             "|---|---|---|---|---|"]  # fmt: skip
    for r in res["runs"]:
        lines.append(f"| {r['method']} | {r['current_s']:.2f} | {r['baseline_s']:.2f} | "
                     f"{r['ratio']:.2f}× | {r['identical']} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="ef0f227", help="the revision to compare against")
    ap.add_argument("--seconds", type=float, default=150.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    path, header = run_record("association-speed", args.tag)
    base = module_at_revision("slamkit/association.py", args.baseline).mahalanobis2
    impls = {"current": da.mahalanobis2, "baseline": base}
    log = head_seconds(br.victoria_log("laser", "laser"), args.seconds)
    header |= {
        "title": "The association's compatibility test: speed against an earlier revision",
        "note": (f"Method: module docstring. The first {args.seconds:g} s of victoria-park "
                 f"(joint laser calibration), seed 0, {args.repeats} interleaved repeats; "
                 "baseline: mahalanobis2 of slamkit/association.py at that revision, patched "
                 "into the current package. Shared 2-core machine: process CPU seconds."),
    }  # fmt: skip
    res: dict[str, Any] = {"baseline": args.baseline, "micro": micro(impls, args.repeats),
                           "runs": []}  # fmt: skip
    print(res["micro"], flush=True)
    for method in args.methods:
        speed, poses = interleaved_cpu(
            impls, lambda f, m=method: timed_run(m, log, f), args.repeats
        )
        row = {"method": method, **speed,
               "identical": bool(np.array_equal(poses["current"], poses["baseline"]))}  # fmt: skip
        res["runs"].append(row)
        print(row, flush=True)
        write_result(path, markdown(header, res), {**header, **res})


if __name__ == "__main__":
    main()

"""Benchmark of the data-association module and the ACFR datasets.

1. Association accuracy and wall time on ``sim-large`` (seed 000's standard noise) with the ids
   hidden, mapping from the **true** poses (``associate_known_poses``), for NN, JCBB and per-particle
   ML, over several seeds; also with the pose prediction inflated by a pose covariance (what an
   estimator would pass) to show JCBB's cost.
2. The real ACFR datasets: counts, time spans, and dead reckoning against GPS
   (``slamkit.evaluation.evaluate``, SE(2) alignment and unaligned).

Run: ``/work/venv/bin/python benchmarks/bench_association.py [--quick]``; writes
``benchmarks/results/association-<date>.md`` with the command and date inside.
"""

from __future__ import annotations

import datetime as _dt
import sys
import time
from pathlib import Path

import numpy as np

import slamkit.datasets as ds
from slamkit.association import (
    AssociationConfig,
    associate_known_poses,
    hide_associations,
    score_association,
)
from slamkit.evaluation import evaluate
from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


def association_rows(seeds: list[int]) -> list[str]:
    rows = ["| seed | method | pose cov in prediction | accuracy | accuracy (accepted) | rejected "
            "| landmarks (true 73) | wall s |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    pose_cov = np.diag([0.3, 0.3, 0.03]) ** 2
    for seed in seeds:
        log = hide_associations(ds.load("sim-large", seed=seed))
        cases = [
            ("nn", None, {}),
            ("jcbb", None, {}),
            ("ml", np.diag([0.05, 0.05, 0.005]) ** 2, {"n_particles": 30}),
            ("nn", pose_cov, {}),
            ("jcbb", pose_cov, {}),
        ]
        for method, cov, kw in cases:
            rng = np.random.default_rng(seed + 1000)
            t0 = time.perf_counter()
            a = associate_known_poses(
                log, log.truth.poses, AssociationConfig(method), pose_cov=cov, rng=rng, **kw
            )
            secs = time.perf_counter() - t0
            s = score_association(a, log.truth.association)
            sig = "none" if cov is None else f"σ = {np.sqrt(np.diag(cov)).round(3).tolist()}"
            if method == "ml":
                sig = f"{kw['n_particles']} particles, each jittered by {sig}"
            rows.append(
                f"| {seed} | {method} | {sig} | {s.accuracy:.4%} | {s.accuracy_accepted:.4%} | "
                f"{s.n_rejected} | {s.n_landmarks_estimated} | {secs:.1f} |"
            )
    return rows


def dataset_rows() -> list[str]:
    rows = ["| dataset | poses | steps | detections | GPS fixes | span s | DR ATE RMSE (SE(2)) m | "
            "DR ATE mean m | DR unaligned RMSE m |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name in ("victoria-park", "carpark"):
        log = ds.load(name, DATA)
        est = dead_reckoning(log, DeadReckoningConfig(covariance=False))
        m = evaluate(est, log, alignment="se2").to_dict()
        assert log.truth is not None
        rows.append(
            f"| {name} | {log.num_poses} | {log.num_steps} | {len(log.measurements)} | "
            f"{len(log.truth.times)} | {log.times[-1] - log.times[0]:.1f} | {m['ate_rmse']:.2f} | "
            f"{m['ate_mean']:.2f} | {m['ate_abs_rmse']:.2f} |"
        )
    return rows


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    seeds = [0] if quick else [0, 1, 2]
    date = _dt.date.today().isoformat()
    cmd = "/work/venv/bin/python benchmarks/bench_association.py" + (" --quick" if quick else "")
    lines = [
        f"# Association and ACFR datasets — {date}",
        "",
        f"Command: `{cmd}` (2-core shared machine; wall times indicative).",
        "",
        "## Association on sim-large from the true poses (ids hidden)",
        "",
        "Default gates: accept χ²₂(0.999), new landmark beyond χ²₂(0.99999); rejected rows count as "
        "errors in 'accuracy'.",
        "",
        *association_rows(seeds),
        "",
        "## ACFR datasets: dead reckoning against GPS",
        "",
        *dataset_rows(),
        "",
    ]
    out = ROOT / "benchmarks" / "results" / f"association-{date}.md"
    out.write_text("\n".join(lines))
    print("\n".join(lines))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

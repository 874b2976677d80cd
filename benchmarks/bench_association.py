"""Benchmark of the data-association module and the ACFR datasets.

1. Association accuracy and wall time on ``sim-large`` (seed 000's standard noise) with the ids
   hidden, mapping from the **true** poses (``associate_known_poses``), for NN, JCBB and per-particle
   ML, over several seeds; also with the pose prediction inflated by a pose covariance (what an
   estimator would pass) to show JCBB's cost.
2. The real ACFR datasets: counts, time spans, and dead reckoning against GPS
   (``slamkit.evaluation.evaluate``, SE(2) alignment and unaligned).

3. ``--fastslam-closure``: FastSLAM 2.0 with per-particle ML association on the full ``sim-large``
   (ids hidden), and why its loop closure (pose ~2360) succeeds or fails: per run the association
   accuracy, and at the first re-observation of a landmark seen at the start, the predicted pose
   error of the best particle against the cloud's spread, each particle's D² of that row to its
   own start landmark (the particle's landmark nearest the true one; truth is read for this
   diagnosis only, never by the filter), the range innovation against ``√S_rr``, and the
   particles' ancestry (steps back to one common ancestor). EKF-NN at the same pose for the
   posterior's own uncertainty.

Run: ``/work/venv/bin/python benchmarks/bench_association.py [--quick]``; writes
``benchmarks/results/association-<date>.md`` with the command and date inside;
``... --fastslam-closure [--quick] [--q-scale S] [--motion-noise pose]`` writes
``association-fastslam-closure-s3-[q<S>-][pose-]<date>.md``.
"""

from __future__ import annotations

import datetime as _dt
import sys
import time
from pathlib import Path

import numpy as np

import slamkit.datasets as ds
from slamkit import association as da
from slamkit.association import (
    AssociationConfig,
    associate_known_poses,
    hide_associations,
    score_association,
)
from slamkit.evaluation import evaluate
from slamkit.experiments.runner import head
from slamkit.filtering.common import filter_noise, symmetrize, weighted_pose_mean_cov
from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning
from slamkit.filtering.ekf import EKFConfig, run_ekf
from slamkit.filtering.fastslam import FastSLAM, FastSLAMConfig, run_fastslam
from slamkit.geometry import wrap
from slamkit.models import BearingRangeSensor, motion_model
from slamkit.types import Log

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


def _first_closure_row(log: Log) -> int:
    """The first measurement row after pose 2000 of a landmark seen in the first five poses."""
    assert log.truth is not None and log.truth.association is not None
    m, tid = log.measurements, log.truth.association
    start = np.unique(tid[m.pose_index <= 5])
    late = np.nonzero((m.pose_index > 2000) & np.isin(tid, start))[0]
    return int(late[0])


def _closure_diagnosis(f: FastSLAM, log: Log, Q: np.ndarray, row: int, early_id: int) -> dict:
    """The particles just before the step into the closure row's pose (module docstring, 3)."""
    assert log.truth is not None and log.truth.association is not None
    m = log.measurements
    kc = int(m.pose_index[row])
    ps = f.particles
    assert ps.ids is not None
    u, dt = log.controls[kc - 1], float(log.dt[kc - 1])
    pose_a = f.motion.predict(ps.poses, u, dt)
    _, G = f.motion.jacobians(ps.poses, u, dt)
    Px = symmetrize(G @ Q[kc - 1] @ np.swapaxes(G, -1, -2))
    _, cov = weighted_pose_mean_cov(pose_a, ps.log_w)
    true_pose = log.truth.poses[kc]
    err = np.linalg.norm(pose_a[:, :2] - true_pose[:2], axis=1)
    # each particle's own landmark for the row's true landmark: nearest among its early ones
    t = int(log.truth.association[row])
    d = np.linalg.norm(ps.mu - log.truth.landmarks[t][None, None], axis=-1)
    d[~(ps.seen & (ps.ids < early_id))] = np.inf
    n = np.arange(len(ps.poses))
    j = d.argmin(1)
    z = np.array([m.range[row], m.bearing[row]])
    R = log.meas_cov[row] if log.meas_cov.ndim == 3 else log.meas_cov
    z_hat, _, _, C = da.predict(f.sensor, pose_a[:, None], ps.mu[n, j][:, None], Px,
                                ps.Sigma[n, j][:, None])  # fmt: skip
    S = C[:, 0] + R[None]
    D2, _ = da.mahalanobis2(z[None], z_hat, S[:, None])
    D2 = D2.reshape(-1)
    b = int(D2.argmin())
    nu_r = float(z[0] - z_hat[b, 0, 0])
    return {
        "pose": kc,
        "true_id": t,
        "range": float(z[0]),
        "best_pose_err": float(err.min()),
        "cloud_sd_xy": float(np.sqrt(cov[0, 0] + cov[1, 1])),
        "cloud_sd_heading": float(np.sqrt(cov[2, 2])),
        "mean_heading_err": float(wrap(np.median(pose_a[:, 2]) - true_pose[2])),
        "d2_min": float(D2.min()),
        "d2_median": float(np.median(D2)),
        "nu_range_best": nu_r,
        "S_range_sd": float(np.sqrt(S[b, 0, 0])),
    }


def _ancestry(parents: list[np.ndarray | None], n: int) -> tuple[int, dict[int, int]]:
    """Steps back from the last step until the particles have one common ancestor, and the
    number of distinct ancestors 10, 50, 200 steps back."""
    idx = np.arange(n)
    tmrca, at = -1, {}
    for back, a in enumerate(reversed(parents), start=1):
        if a is not None:
            idx = a[idx]
        k = len(np.unique(idx))
        if back in (10, 50, 200):
            at[back] = k
        if k == 1 and tmrca < 0:
            tmrca = back
    return tmrca, at


def _closure_config(
    log: Log, particles: int, threshold: float, q_scale: float, motion_noise: str = "control"
) -> FastSLAMConfig:
    """FastSLAM 2.0 with ML association; ``q_scale ≠ 1`` scales the Log's control sigmas;
    ``motion_noise`` as :class:`FastSLAMConfig`'s."""
    sig = None
    if q_scale != 1.0:
        C = log.control_cov if log.control_cov.ndim == 2 else log.control_cov[0]
        sig = tuple(float(q_scale * v) for v in np.sqrt(np.diag(C)))
    return FastSLAMConfig(particles=particles, variant="2.0", association="ml",
                          resample_threshold=threshold, control_sigmas=sig,
                          motion_noise=motion_noise)  # type: ignore[arg-type]  # fmt: skip


def fastslam_closure_run(
    log: Log, particles: int, seed: int, threshold: float, q_scale: float = 1.0,
    motion_noise: str = "control",
) -> dict:  # fmt: skip
    """One FastSLAM 2.0 ML run over the whole hidden-id ``log`` — the same calls as
    ``run_fastslam(association="ml")`` (checked against it by :func:`closure_rows`) — with the
    loop-closure diagnosis taken before the step into the first closure row's pose."""
    cfg = _closure_config(log, particles, threshold, q_scale, motion_noise)
    Q, R = filter_noise(log, cfg.control_sigmas, None, None)
    m = log.measurements
    if m.at_pose(0).stop > 0:
        raise ValueError("fastslam_closure_run: measurements at pose 0 are not handled")
    zall = np.column_stack([m.range, m.bearing])
    f = FastSLAM.create(motion_model(log.motion), BearingRangeSensor(log.sensor_offset),
                        log.initial_pose, cfg, np.random.default_rng(seed), unknown=True)  # fmt: skip
    f.max_range = da.ml_max_range(cfg.assoc_max_range, log)
    f.finish()
    row = _first_closure_row(log)
    kc = int(m.pose_index[row])
    history: list[da.StepAssociation] = []
    parents: list[np.ndarray | None] = []
    diag: dict = {}
    early_id = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(log.num_poses - 1):
        if k + 1 == kc:
            diag = _closure_diagnosis(f, log, Q, row, early_id)
            diag["tmrca"], diag["ancestors"] = _ancestry(parents, particles)
        sl = m.at_pose(k + 1)
        _, _, rows = f.step_unknown(log.controls[k], Q[k], log.dt[k], zall[sl], R[sl])
        parents.append(f.last_resample)
        if sl.stop > sl.start or f.last_resample is not None:
            history.append((sl, rows, f.last_resample))
        if k + 1 == 10:
            early_id = f.next_id
    assert f.last_log_w is not None and log.truth is not None
    parent_w = f.last_log_w if f.last_resample is None else f.last_log_w[f.last_resample]
    assoc = da.trace_associations(history, len(m), int(np.argmax(parent_w)))
    s = score_association(assoc, log.truth.association)
    return {
        "particles": particles, "seed": seed, "threshold": threshold, "accuracy": s.accuracy,
        "landmarks": s.n_landmarks_estimated, "rejected": s.n_rejected,
        "resamples": f.resample_count, "cpu_s": time.process_time() - c0,
        "wall_s": time.perf_counter() - t0, "assoc": assoc, **diag,
    }  # fmt: skip


def closure_rows(
    datasets: list[int], cases: list[tuple[int, float, list[int], list[int]]], q_scale: float = 1.0,
    motion_noise: str = "control",
) -> list[str]:  # fmt: skip
    """Rows per data seed and case ``(particles, N_eff threshold, rng seeds, data seeds)``."""
    header = ("| data seed | particles | N_eff thr | rng seed | accuracy | landmarks (73) | "
            "closure pose | best pose err m | cloud sd xy m | cloud sd θ rad | D² min / median "
            "(new gate 23.0) | ν_r best m | √S_rr m | steps to 1 ancestor | ancestors 10/50/200 "
            "back | resamples | CPU s | wall s |")  # fmt: skip
    rows = [header, "|" + "---|" * 18]
    checked = False
    for d in datasets:
        log = hide_associations(ds.load("sim-large", seed=d))
        assert log.truth is not None and log.truth.association is not None
        for n, thr, seeds, on in cases:
            for seed in seeds if d in on else []:
                r = fastslam_closure_run(log, n, seed, thr, q_scale, motion_noise)
                if not checked:  # the replicated loop is run_fastslam's
                    cfg = _closure_config(log, n, thr, q_scale, motion_noise)
                    est = run_fastslam(log, np.random.default_rng(seed), cfg)
                    if est.params["association_ids"] != r["assoc"].tolist():
                        raise AssertionError("closure run differs from run_fastslam")
                    checked = True
                a = r["ancestors"]
                rows.append(
                    f"| {d} | {n} | {thr} | {seed} | {r['accuracy']:.4%} | {r['landmarks']} | "
                    f"{r['pose']} | {r['best_pose_err']:.2f} | {r['cloud_sd_xy']:.3f} | "
                    f"{r['cloud_sd_heading']:.4f} | {r['d2_min']:.1f} / {r['d2_median']:.1f} | "
                    f"{r['nu_range_best']:+.2f} | {r['S_range_sd']:.3f} | {r['tmrca']} | "
                    f"{a.get(10)}/{a.get(50)}/{a.get(200)} | {r['resamples']} | "
                    f"{r['cpu_s']:.0f} | {r['wall_s']:.0f} |"
                )
                print(rows[-1], flush=True)
        # the posterior's own uncertainty at the closure pose: EKF-NN over the same prefix
        kc = int(log.measurements.pose_index[_first_closure_row(log)])
        est = run_ekf(head(log, kc), np.random.default_rng(0), EKFConfig(association="nn"))
        assert est.pose_covariances is not None
        e = float(np.linalg.norm(est.poses[kc, :2] - log.truth.poses[kc, :2]))
        sd = float(np.sqrt(np.trace(est.pose_covariances[kc, :2, :2])))
        rows.append(f"| {d} | EKF-NN | | | | | {kc} | {e:.2f} (EKF error) | {sd:.3f} (EKF σ) "
                    "| | | | | | | | | |")  # fmt: skip
        print(rows[-1], flush=True)
    return rows


def closure_main(argv: list[str]) -> int:
    quick = "--quick" in argv
    q_scale = float(argv[argv.index("--q-scale") + 1]) if "--q-scale" in argv else 1.0
    datasets = [1] if quick else [1, 2]
    s3, both = [0, 1, 2], [1, 2]
    cases = (
        [(30, 0.5, [0], [1])]
        if quick
        else [(30, 0.5, s3, both), (100, 0.5, s3, both), (300, 0.5, s3, both),
              (100, 0.2, s3, both), (1000, 0.5, [0], [2])]
    )  # fmt: skip
    tag = "quick-" if quick else ""
    if q_scale != 1.0:  # inflated control noise, on data seed 2 only (not the test's)
        datasets, cases, tag = [2], [(30, 0.5, s3, [2]), (100, 0.5, s3, [2])], f"q{q_scale:g}-"
    motion_noise = argv[argv.index("--motion-noise") + 1] if "--motion-noise" in argv else "control"
    if motion_noise != "control":  # the configuration, both data seeds
        cases, tag = [(30, 0.5, s3, both)], f"{tag}{motion_noise}-"
    date = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    cmd = (
        "/work/venv/bin/python benchmarks/bench_association.py --fastslam-closure"
        + (" --quick" if quick else "")
        + (f" --q-scale {q_scale:g}" if q_scale != 1.0 else "")
        + (f" --motion-noise {motion_noise}" if motion_noise != "control" else "")
    )
    rows = closure_rows(datasets, cases, q_scale, motion_noise)
    lines = [
        f"# FastSLAM 2.0 ML association: the sim-large loop closure — {date}",
        "",
        f"Command: `{cmd}`. Wall times taken under load (2 shared cores, other engineers' "
        "runs); CPU seconds from `time.process_time`.",
        "",
        "Full sim-large (2548 poses, standard noise), ids hidden; FastSLAM 2.0, ML association, "
        "default gates (accept χ²₂(0.999) = 13.8, new χ²₂(0.99999) = 23.0). The closure columns "
        "are taken just before the step into the pose of the first re-observation of a landmark "
        "seen in the first five poses: the best particle's predicted position error, the "
        "weighted spread of the predicted cloud, each particle's D² of that row to its own start "
        "landmark (nearest the true one among those it created in the first 10 steps), the best "
        "particle's range innovation against its √S_rr, and the ancestry. Data seed 1 is the "
        "test's."
        + (
            f" Control noise in the filter: σ_u × {q_scale:g} (the Log's Q is the simulator's)."
            if q_scale != 1.0
            else ""
        )
        + (
            f" Motion noise drawn in the {motion_noise} (`FastSLAMConfig.motion_noise`)."
            if motion_noise != "control"
            else ""
        ),
        "",
        *rows,
        "",
    ]
    out = ROOT / "benchmarks" / "results" / f"association-fastslam-closure-s3-{tag}{date[:10]}.md"
    out.write_text("\n".join(lines))
    print(f"wrote {out}")
    return 0


def main(argv: list[str]) -> int:
    if "--fastslam-closure" in argv:
        return closure_main(argv)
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

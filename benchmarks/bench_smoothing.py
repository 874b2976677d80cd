"""Benchmark of the smoothers: accuracy on Plaza1/Plaza2, iSAM2 = SAM, Victoria Park, wall time
against a bare GTSAM loop doing the same updates in the same process, and SAM's consistency.

Run: ``/work/venv/bin/python benchmarks/bench_smoothing.py [--quick] [--repeats N]
[--parts plaza,victoria,anees,nees,speed] [--baseline REV]``;
writes ``benchmarks/results/smoothing-<date>.md`` and ``.json`` (``smoothing-<parts>-<date>`` when
only some parts run) with the command, the date and every configuration inside.

**Plaza: the configuration of each run is calibrated on the other run** (same robot and radios),
never on the truth of the evaluation run (:func:`calibrate`):

1. Range model, by :func:`~slamkit.smoothing.graph.fit_range_model` on the calibration run's
   truth. The CMU ranges are not ``d + 2.8 m``: they read ``s · d`` with ``s`` = 1.0701 (Plaza1)
   and 1.0697 (Plaza2); a fit ``z = a d + c`` gives ``c`` = 0.03 / 0.007 m, and the residual σ
   is 0.54 / 0.56 m against 1.15 / 1.56 m around a constant offset. The "2.8 m bias" of DESIGN
   §5 is this scale at the runs' mean distance (~40 m). So ``range_scale = s`` and
   ``range_sigma`` = the residual σ of the calibration run, and no bias variable.
2. Control noise per metre travelled (``control_noise_unit="metre"``, floor σ (0.001, 0.001,
   0.0001) per step), picked by SAM's ``ate_mean`` on the calibration run (with its own range
   model) from the grid σ_xy ∈ {0.01, 0.03, 0.06} × σ_θ ∈ {0.0025, 0.005, 0.01}; the whole grid
   and its results are in the output (``calibration_grid``).

Also reported per Plaza run: the range residuals at SAM's solution (σ-normalised; whether a robust
kernel has anything to reject), the error of SAM started from the true poses and beacons (is the
solution in the best basin?), the map error of the beacons solved with the poses fixed at the
truth (the floor the range model allows), and the time gap between a range and the pose it is
attached to (the loader attaches to the nearest pose; the fit with the truth interpolated at the
range's own time against the truth at the attached pose). ``revote_rounds=3`` (SAM only; see
:class:`~slamkit.smoothing.SamConfig`). And ``scale_in_graph_*``: the same configuration with no
calibrated scale, the scale estimated in the graph instead (``range_bias="scale"``, a variable
``ε``, ``z = (1 + ε) d``, prior ``N(0, 0.1²)``) — what a run without a calibration run can do.

Measured history (same script): last session's configuration (per-beacon bias variable, prior
mean = the other run's mean range excess 2.79 / 2.93 m, σ 0.3; ranges as recorded) gave SAM
Plaza1 ate 0.936 / map 0.822 m and Plaza2 0.343 / 0.926 m (results/smoothing-2026-12-13.md).

Victoria Park has no truth; SAM starts from growing prefixes (``initial="incremental"``) because
LM from dead reckoning stops in a worse basin.

Wall time (:func:`speed`; part ``speed`` alone times all three datasets without the accuracy
extras): ``sam`` against a bare GTSAM loop replaying every optimiser run SAM made
(``sam(record=...)``: prefix solves, the solve, the re-vote re-solves) from the same start values
on the same graphs, median of ``--repeats`` interleaved rounds (default 5); the extras of our
algorithm (grid-vote initialisation, re-vote) count in our time and are also shown apart, with
the minimal Python graph build (:func:`bare_build`) beside it. ``isam2`` against a bare ISAM2
replaying exactly the ``(factors, values)`` batches isam2 recorded (``isam2(record=...)``) and
the same number of final relinearisation rounds, once.

Consistency: ANEES of SAM over 50 seeded runs of sim-beacons (seeds 1000-1049, true noise
declared) against the χ² bounds, with and without the beacon re-vote, and NEES / CI of SAM on
Plaza1/2. The NEES is unaligned (the estimator's frame, anchored by the prior at the true first
pose) and in world-frame ``(Δx, Δy, Δθ)`` covariances. Part ``nees`` (:func:`nees_diagnostics`)
splits SAM's Plaza NEES into the global SE(2) offset of the solution and the rest, and repeats it
with a heading-rate (gyro) bias chosen by SAM's profile likelihood over ``HEADING_BIAS_GRID``
(``SamConfig.heading_bias_grid``; no truth read): Plaza2's odometry heading drifts.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import itertools
import json
import sys
import time
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

import slamkit.datasets as ds
from slamkit.datasets.victoria_gtsam import load_victoria_gtsam
from slamkit.datasets.worlds import DEFAULT_BEACONS, beacon_field
from slamkit.evaluation import chi2_bounds, evaluate
from slamkit.geometry import compose
from slamkit.smoothing import Isam2Config, SamConfig, isam2, sam
from slamkit.smoothing.graph import GraphProblem, build_graph, build_problem, fit_range_model
from slamkit.smoothing.init import gauss_newton_range
from slamkit.smoothing.isam2 import Update, isam2_params
from slamkit.smoothing.sam import Solve, solve_batch
from slamkit.types import Estimate, Log

CALIBRATION_RUN = {"plaza1": "plaza2", "plaza2": "plaza1"}
CONTROL_GRID = list(itertools.product((0.01, 0.03, 0.06), (0.0025, 0.005, 0.01)))
PLAZA_FIXED: dict[str, Any] = dict(
    control_noise_unit="metre", control_floor_sigmas=(0.001, 0.001, 0.0001), range_bias="none",
    landmark_init="grid",
)  # fmt: skip
#: candidate heading-rate biases [rad/s] for SAM's profile likelihood (part ``nees``)
HEADING_BIAS_GRID = tuple(float(b) for b in np.round(np.linspace(-0.01, 0.01, 11), 6))
SAM_ONLY = ("initial", "initial_chunk", "revote_rounds", "revote_min_gain")
CONFIGS: dict[str, dict[str, Any]] = {
    # no truth: nothing to tune on; the incremental start because LM from dead reckoning stops in
    # a worse basin (total error ~1.0e5 against 2.3e3)
    "victoria-park-gtsam": dict(initial="incremental", initial_chunk=200),
}


def range_model_options(cal: Log) -> tuple[dict[str, Any], dict[str, Any]]:
    """``range_scale`` and ``range_sigma`` from the calibration run, and the fit itself."""
    fit = fit_range_model(cal)
    opts = {"range_scale": fit.scale_only, "range_sigma": fit.sigma_scale_only}
    return opts, dict(vars(fit))


def calibrate(cal: Log, quick: bool) -> tuple[dict[str, Any], dict[str, Any]]:
    """The configuration for the *other* run, chosen on ``cal`` (see the module docstring)."""
    own, fit = range_model_options(cal)
    grid = CONTROL_GRID[::4] if quick else CONTROL_GRID
    results = []
    for sxy, sth in grid:
        cfg = SamConfig(covariances="none", control_sigmas=(sxy, sxy, sth), revote_rounds=3,
                        **PLAZA_FIXED, **own)  # fmt: skip
        m = evaluate(sam(cal, cfg), cal, alignment="se2")
        results.append({"control_sigmas": [sxy, sxy, sth], "ate_mean": m.ate_mean,
                        "map_mean": m.map_mean})  # fmt: skip
    best = min(results, key=lambda r: r["ate_mean"])
    config = dict(PLAZA_FIXED, control_sigmas=tuple(best["control_sigmas"]), **own,
                  revote_rounds=3)  # fmt: skip
    return config, {"calibration_run": cal.name, "range_fit": fit, "calibration_grid": results}


def range_diagnostics(log: Log, est: Estimate, scale: float, sigma: float) -> dict[str, Any]:
    """Residuals ``z/s − ‖m̂ − ŝ‖`` at the solution (σ-normalised), and the time-gap facts."""
    meas = log.measurements
    sensor = compose(est.poses[meas.pose_index], log.sensor_offset)
    m = np.array([est.landmarks[int(i)] for i in meas.landmark_id])
    r = (meas.range / scale - np.hypot(*(m - sensor[:, :2]).T)) / (sigma / scale)
    gap = np.abs(meas.time - log.times[meas.pose_index])
    assert log.truth is not None
    tp = log.truth.poses
    b = np.array([log.truth.landmarks[int(i)] for i in meas.landmark_id])
    d_pose = np.hypot(*(b - compose(tp[meas.pose_index], log.sensor_offset)[:, :2]).T)
    fit = fit_range_model(log)
    return {
        "range_residual_std_sigmas": float(r.std()),
        "range_residual_abs_p99_sigmas": float(np.percentile(np.abs(r), 99)),
        "range_residual_frac_beyond_3sigma": float((np.abs(r) > 3).mean()),
        "range_pose_gap_mean_s": float(gap.mean()),
        "range_pose_gap_max_s": float(gap.max()),
        "range_fit_sigma_truth_at_range_time": fit.sigma_scale_only,
        "range_fit_sigma_truth_at_attached_pose": float(
            np.std(meas.range - fit.scale_only * d_pose, ddof=1)
        ),
    }


def floors(log: Log, config: dict[str, Any]) -> dict[str, Any]:
    """SAM from the true poses and beacons; beacons alone on the true sensor positions."""
    cfg = SamConfig(covariances="none", **{k: v for k, v in config.items() if k not in SAM_ONLY})
    problem = build_problem(log, cfg)
    graph, _ = build_graph(problem)
    assert log.truth is not None
    start = gtsam.Values()
    for k in problem.kept:
        start.insert(X(int(k)), gtsam.Pose2(*map(float, log.truth.poses[k])))
    for lid in problem.landmark_ids:
        start.insert(L(lid), gtsam.Point2(*map(float, log.truth.landmarks[lid])))
    res, _ = solve_batch(graph, start, cfg, "truth start")
    poses = np.array([[res.atPose2(X(int(k))).x(), res.atPose2(X(int(k))).y(),
                       res.atPose2(X(int(k))).theta()] for k in problem.kept])  # fmt: skip
    est = Estimate(times=log.times, poses=poses, method="sam-truth-start",
                   landmarks={lid: np.asarray(res.atPoint2(L(lid))) for lid in problem.landmark_ids})  # fmt: skip
    m = evaluate(est, log, alignment="se2")
    meas = log.measurements
    sensor = compose(log.truth.poses[meas.pose_index], log.sensor_offset)[:, :2]
    z = meas.range / cfg.range_scale
    errs = []
    for lid in np.unique(meas.landmark_id):
        sel = meas.landmark_id == lid
        truth_m = np.asarray(log.truth.landmarks[int(lid)])
        mb = gauss_newton_range(truth_m, sensor[sel], z[sel])
        errs.append(float(np.linalg.norm(mb - truth_m)))
    return {
        "truth_start_final_error": float(graph.error(res)),
        "truth_start_ate_mean": m.ate_mean,
        "truth_start_map_mean": m.map_mean,
        "map_floor_poses_at_truth": float(np.mean(errs)),
    }


def scale_in_graph(log: Log, config: dict[str, Any]) -> dict[str, Any]:
    """The same configuration with the range scale estimated in the graph instead of calibrated:
    ``range_scale=1``, ``range_bias="scale"`` with prior ``ε ~ N(0, 0.1²)`` (SAM only; a Python
    ``CustomFactor``, hence the time)."""
    cfg = SamConfig(**{**config, "covariances": "none", "range_scale": 1.0,
                       "range_bias": "scale", "bias_prior_mean": 0.0, "bias_prior_sigma": 0.1})  # fmt: skip
    t0 = time.perf_counter()
    est = sam(log, cfg)
    seconds = time.perf_counter() - t0
    m = evaluate(est, log, alignment="se2")
    return {
        "scale_in_graph_sam_ate_mean": m.ate_mean,
        "scale_in_graph_sam_map_mean": m.map_mean,
        "scale_in_graph_estimate_1_plus_eps": 1.0 + est.params["range_bias_estimate"]["s0"],
        "scale_in_graph_sam_seconds": seconds,
    }


def nees_diagnostics(log: Log, config: dict[str, Any]) -> dict[str, Any]:
    """Where SAM's Plaza NEES comes from: the SE(2) alignment between estimate and truth against
    the marginal heading σ, and the NEES before and after applying that alignment to the
    estimate and its covariances (every 10th pose). Evaluation-only (the estimate is unchanged)."""
    from slamkit.geometry import align_se2, pose_residual, rotation

    cfg = SamConfig(covariances="poses", covariance_stride=10, **config)
    est = sam(log, cfg)
    assert log.truth is not None and est.pose_covariances is not None
    ok = np.isfinite(est.pose_covariances[:, 0, 0])
    P, x, t = est.pose_covariances[ok], est.poses[ok], log.truth.poses[ok]
    T = align_se2(est.poses[:, :2], log.truth.poses[:, :2])
    R = rotation(T.theta)
    xa = x.copy()
    xa[:, :2] = x[:, :2] @ R.T + np.asarray(T.t)
    xa[:, 2] = x[:, 2] + T.theta
    J = np.eye(3)
    J[:2, :2] = R

    def nees(e: Any, P: Any) -> Any:
        r = pose_residual(e, t)
        return np.einsum("ki,kij,kj->k", r, np.linalg.inv(P), r)

    n0, n1 = nees(x, P), nees(xa, J @ P @ J.T)
    return {
        "alignment_theta_rad": float(T.theta),
        "alignment_translation_m": float(np.hypot(*T.t)),
        "marginal_heading_sigma_median_rad": float(np.median(np.sqrt(P[:, 2, 2]))),
        "nees_unaligned_mean": float(n0.mean()),
        "nees_unaligned_median": float(np.median(n0)),
        "nees_after_se2_alignment_mean": float(n1.mean()),
        "nees_after_se2_alignment_median": float(np.median(n1)),
    }


def bare_sam(solves: list[Solve], cfg: SamConfig, cpu: list[float] | None = None) -> float:
    """Seconds of GTSAM alone: every optimiser run :func:`sam` made (recorded by it: an incremental
    start's prefix solves, the solve, the re-vote re-solves), replayed from the same start values
    on the same graphs by a bare ``LevenbergMarquardtOptimizer`` (or Gauss-Newton) with the same
    parameters. The graphs exist already (built outside the clock; :func:`bare_build` times a
    minimal Python loop building the same factors)."""
    runs = []
    for graph, values, n in solves:  # a prefix solve saw the graph's first n factors
        if n < graph.size():
            prefix = gtsam.NonlinearFactorGraph()
            for i in range(n):
                prefix.add(graph.at(i))
            graph = prefix
        runs.append((graph, values))
    c0 = time.process_time()
    t0 = time.perf_counter()
    for graph, values in runs:
        if cfg.optimizer == "lm":
            params: Any = gtsam.LevenbergMarquardtParams()
        else:
            params = gtsam.GaussNewtonParams()
        params.setOrderingType("COLAMD")
        params.setMaxIterations(cfg.max_iterations)
        params.setRelativeErrorTol(cfg.relative_tolerance)
        params.setAbsoluteErrorTol(0.0)
        if cfg.optimizer == "lm":
            gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
        else:
            gtsam.GaussNewtonOptimizer(graph, values, params).optimize()
    if cpu is not None:
        cpu.append(time.process_time() - c0)
    return time.perf_counter() - t0


def bare_build(problem: GraphProblem) -> float | None:
    """Seconds of a minimal Python loop building the same graph and start values with GTSAM's own
    factors (prior, ``BetweenFactorPose2`` with each step's covariance, ``RangeFactor2D`` /
    ``BearingRangeFactor2D`` with one shared noise model per distinct σ) from the problem's
    arrays: the floor of the binding cost any Python user of GTSAM pays. ``None`` for what it does
    not cover (sensor offset, bias variables, robust kernels, incremental start)."""
    log, opt = problem.log, problem.options
    if np.any(log.sensor_offset) or opt.range_bias != "none" or opt.robust != "none":
        return None
    meas = log.measurements
    t0 = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    x0 = log.initial_pose
    J = np.eye(3)
    J[:2, :2] = [[np.cos(x0[2]), np.sin(x0[2])], [-np.sin(x0[2]), np.cos(x0[2])]]
    graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*x0.tolist()),
                                     gtsam.noiseModel.Gaussian.Covariance(J @ log.initial_cov @ J.T)))  # fmt: skip
    keys = [X(int(k)) for k in problem.kept]
    o = problem.odometry
    for i, d in enumerate(o.delta.tolist()):
        graph.add(gtsam.BetweenFactorPose2(keys[i], keys[i + 1], gtsam.Pose2(*d),
                                           gtsam.noiseModel.Gaussian.Covariance(o.cov[i])))  # fmt: skip
    noise: dict[Any, Any] = {}
    s = opt.range_scale
    for j, row in enumerate(problem.rows.tolist()):
        xk, lk = X(int(problem.row_pose[j])), L(int(meas.landmark_id[row]))
        if problem.range_only[j]:
            sig = float(np.sqrt(problem.R[j, 0, 0])) / s
            if sig not in noise:
                noise[sig] = gtsam.noiseModel.Isotropic.Sigma(1, sig)
            graph.add(gtsam.RangeFactor2D(xk, lk, float(meas.range[row]) / s, noise[sig]))
        else:
            Rbr = np.ascontiguousarray(problem.R[j][::-1, ::-1])
            key = Rbr.tobytes()
            if key not in noise:
                noise[key] = gtsam.noiseModel.Gaussian.Covariance(Rbr)
            graph.add(gtsam.BearingRangeFactor2D(xk, lk, gtsam.Rot2(float(meas.bearing[row])),
                                                 float(meas.range[row]), noise[key]))  # fmt: skip
    values = gtsam.Values()
    for key, pose in zip(keys, problem.dead_reckoning[problem.kept].tolist(), strict=True):
        values.insert(key, pose2=gtsam.Pose2(*pose))  # the fast overload (see insert_pose)
    for lid, m in problem.landmark_init.items():
        values.insert(L(lid), gtsam.Point2(float(m[0]), float(m[1])))
    return time.perf_counter() - t0


def bare_isam2(
    updates: list[Update], cfg: Isam2Config, final_rounds: int, cpu: list[float] | None = None
) -> float:
    """Seconds of GTSAM alone: the exact ``(factors, values)`` batches that :func:`isam2` handed to
    ``ISAM2.update`` (recorded by it), replayed on a fresh ISAM2 with the same parameters, with the
    same newest-pose read after each update, and the same ``final_rounds`` final relinearisation
    rounds as :func:`~slamkit.smoothing.isam2.finish` ran (forced when
    ``final_force_relinearize``), each followed by ``calculateBestEstimate``. Not replayed: the
    total error that ``finish`` evaluates to decide when to stop (ours)."""
    isam = gtsam.ISAM2(isam2_params(cfg))
    c0 = time.process_time()
    t0 = time.perf_counter()
    for g, v, k in updates:
        isam.update(g, v)
        isam.calculateEstimatePose2(X(k))
    isam.calculateBestEstimate()
    for _ in range(final_rounds):
        if cfg.final_force_relinearize:
            up = gtsam.ISAM2UpdateParams()
            up.force_relinearize = True
            up.forceFullSolve = True
            isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), up)
        else:
            isam.update()
        isam.calculateBestEstimate()
    if cpu is not None:
        cpu.append(time.process_time() - c0)
    return time.perf_counter() - t0


#: run in a subprocess on an older tree (``--baseline REV``): the seconds of that tree's ``sam``
_BASELINE_SNIPPET = """
import json, sys, time
import slamkit
import slamkit.datasets as ds
from slamkit.datasets.victoria_gtsam import load_victoria_gtsam
from slamkit.smoothing import SamConfig, sam
name, cfg = sys.argv[1], json.loads(sys.argv[2])
log = load_victoria_gtsam() if name.startswith("victoria") else ds.load(name)
cfg = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()}
c0, t0 = time.process_time(), time.perf_counter()
sam(log, SamConfig(**cfg))
print(json.dumps([time.perf_counter() - t0, slamkit.__file__, time.process_time() - c0]))
"""


def baseline_tree(rev: str) -> Path:
    """``slamkit/`` of git revision ``rev`` unpacked into a temporary folder (``git archive``)."""
    import subprocess
    import tempfile

    root = Path(__file__).resolve().parents[1]
    d = Path(tempfile.mkdtemp(prefix=f"slamkit-{rev[:8]}-"))
    tar = subprocess.run(["git", "-C", str(root), "archive", rev, "slamkit"], check=True,
                         capture_output=True).stdout  # fmt: skip
    subprocess.run(["tar", "-x", "-C", str(d)], input=tar, check=True)
    return d


def baseline_sam_seconds(tree: Path, name: str, cfg: dict[str, Any]) -> tuple[float, float]:
    """Wall and CPU seconds of one ``sam`` run of the code in ``tree`` (a subprocess with it first
    on the path)."""
    import os
    import subprocess

    env = dict(os.environ, PYTHONPATH=str(tree))
    # cwd = the tree: ``python -c`` puts the working directory first on sys.path
    res = subprocess.run([sys.executable, "-c", _BASELINE_SNIPPET, name, json.dumps(cfg)],
                         env=env, cwd=tree, check=True, capture_output=True, text=True)  # fmt: skip
    seconds, where, cpu = json.loads(res.stdout.strip().splitlines()[-1])
    if not Path(where).resolve().is_relative_to(tree.resolve()):
        raise SystemExit(f"baseline imported slamkit from {where}, not from {tree}")
    return float(seconds), float(cpu)


def speed(
    log: Log,
    scfg: SamConfig,
    icfg: Isam2Config,
    repeats: int,
    baseline: tuple[Path, str, dict[str, Any]] | None = None,
) -> tuple[dict[str, Any], Estimate]:
    """Wall time of ``sam`` and ``isam2`` against bare GTSAM replays of the same work, in the same
    process, interleaved: ``repeats`` rounds of (sam, its bare replay, the bare graph build), then
    one round of (isam2, its bare replay) (an iSAM2 run on Plaza takes a minute). Ratios are of
    medians; the minima are given too (the machine is shared: the minimum is the least loaded
    run). SAM's own time is split into its pieces (``sam_pieces_median``, from
    ``params['seconds']``): the extras of our algorithm (``landmark_init``: the beacons' grid
    votes; ``revote``: the re-vote's grid votes) are in our time, never in the bare one, and
    ``sam_ratio_vs_bare_without_init_revote`` takes them out to show the wrapper's own cost.
    ``baseline = (tree, name, config)``: each round also times the ``sam`` of an older tree
    (:func:`baseline_sam_seconds`), for the before/after ratio in the same command."""
    ours, bare, build, pieces, base = [], [], [], [], []
    ours_cpu: list[float] = []
    bare_cpu: list[float] = []
    base_cpu: list[float] = []
    n_solves = 0
    for _ in range(repeats):
        solves: list[Solve] = []
        c0 = time.process_time()
        t0 = time.perf_counter()
        est = sam(log, scfg, record=solves)
        ours.append(time.perf_counter() - t0)
        ours_cpu.append(time.process_time() - c0)
        pieces.append(est.params["seconds"])
        bare.append(bare_sam(solves, scfg, bare_cpu))
        n_solves = len(solves)
        del solves
        if scfg.initial == "dead_reckoning" and scfg.heading_bias_grid is None:
            b = bare_build(build_problem(log, scfg))
            if b is not None:
                build.append(b)
        if baseline is not None:
            wall, cpu = baseline_sam_seconds(*baseline)
            base.append(wall)
            base_cpu.append(cpu)
    med = {k: float(np.median([p[k] for p in pieces])) for k in pieces[0]}
    extras = med["landmark_init"] + med["revote"]
    out: dict[str, Any] = {
        "repeats": repeats,
        "sam_seconds": float(np.median(ours)),
        "sam_seconds_min": float(np.min(ours)),
        "bare_gtsam_lm_seconds": float(np.median(bare)),
        "bare_gtsam_lm_seconds_min": float(np.min(bare)),
        "sam_solves_replayed": n_solves,
        "sam_ratio_vs_bare": float(np.median(ours) / np.median(bare)),
        "sam_ratio_vs_bare_of_minima": float(np.min(ours) / np.min(bare)),
        "sam_ratio_vs_bare_without_init_revote": float(
            (np.median(ours) - extras) / np.median(bare)
        ),
        "sam_pieces_median": med,
        # CPU seconds of the process (GTSAM runs single-threaded here): insensitive to the
        # other jobs on the shared machine, unlike the wall time
        "sam_cpu_seconds": float(np.median(ours_cpu)),
        "bare_gtsam_lm_cpu_seconds": float(np.median(bare_cpu)),
        "sam_cpu_ratio_vs_bare": float(np.median(ours_cpu) / np.median(bare_cpu)),
    }
    if base:
        out["baseline_sam_seconds"] = float(np.median(base))
        out["baseline_sam_ratio_vs_bare"] = float(np.median(base) / np.median(bare))
        out["baseline_sam_cpu_seconds"] = float(np.median(base_cpu))
        out["baseline_sam_cpu_ratio_vs_bare"] = float(np.median(base_cpu) / np.median(bare_cpu))
    if build:
        out["bare_graph_build_seconds"] = float(np.median(build))
        out["sam_ratio_vs_bare_build_plus_lm"] = float(
            np.median(ours) / (np.median(build) + np.median(bare))
        )
    updates: list[Update] = []
    c0 = time.process_time()
    t0 = time.perf_counter()
    i = isam2(log, icfg, record=updates)
    t_isam = time.perf_counter() - t0
    c_isam = time.process_time() - c0
    b_cpu: list[float] = []
    used = dataclasses.replace(icfg, factorization=i.params["factorization_used"])  # not "auto"
    b_isam = bare_isam2(updates, used, int(i.params.get("final_rounds", 0)), b_cpu)
    del updates
    out.update(
        {
            "isam2_update_every": icfg.update_every,
            "isam2_seconds": t_isam,
            "bare_gtsam_isam2_seconds": b_isam,
            "isam2_ratio_vs_bare": t_isam / b_isam,
            "isam2_cpu_seconds": c_isam,
            "bare_gtsam_isam2_cpu_seconds": b_cpu[0],
            "isam2_cpu_ratio_vs_bare": c_isam / b_cpu[0],
            "isam2_final_rounds": i.params.get("final_rounds"),
            "isam2_pieces": i.params.get("seconds"),
        }
    )
    return out, i


def _online(est: Estimate) -> Estimate:
    assert est.online_poses is not None
    return Estimate(times=est.times, poses=est.online_poses, method="isam2-online")


def run(
    quick: bool, parts: set[str], repeats: int = 5, baseline: str | None = None
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    tree = baseline_tree(baseline) if baseline else None
    if "speed" in parts:  # timing only, every dataset (the accuracy parts time it too)
        for name in ("plaza2", "plaza1", "victoria-park-gtsam"):
            log = load_victoria_gtsam() if name.startswith("victoria") else ds.load(name)
            if name in CALIBRATION_RUN:
                opts, _ = calibrate(ds.load(CALIBRATION_RUN[name]), quick)
            else:
                opts = dict(CONFIGS[name])
            sam_only = {k: opts.pop(k) for k in SAM_ONLY if k in opts}
            every = 1 if name == "plaza2" and not quick else 10
            config = {k: list(v) if isinstance(v, tuple) else v
                      for k, v in {**opts, **sam_only, "covariances": "none"}.items()}  # fmt: skip
            rec, _ = speed(
                log,
                SamConfig(covariances="none", **opts, **sam_only),
                Isam2Config(covariances="none", update_every=every, **opts),
                repeats,
                (tree, name, config) if tree is not None else None,
            )
            rec = {"config": config, "baseline_revision": baseline, **rec}
            out[f"{name}-speed"] = rec
            print(f"{name}-speed", json.dumps(rec, default=float), flush=True)
    if tree is not None:
        import shutil

        shutil.rmtree(tree, ignore_errors=True)
    names = [n for n in ("plaza2", "plaza1") if "plaza" in parts]
    if "victoria" in parts:
        names.append("victoria-park-gtsam")
    for name in names:
        log = load_victoria_gtsam() if name.startswith("victoria") else ds.load(name)
        rec: dict[str, Any] = {}
        if name in CALIBRATION_RUN:
            opts, cal = calibrate(ds.load(CALIBRATION_RUN[name]), quick)
            rec.update(cal)
        else:
            opts = dict(CONFIGS[name])
        sam_only = {k: opts.pop(k) for k in SAM_ONLY if k in opts}
        every = 1 if name == "plaza2" and not quick else 10
        scfg = SamConfig(covariances="all" if log.truth is not None else "none", **opts, **sam_only)
        icfg = Isam2Config(covariances="none", update_every=every, **opts)
        t0 = time.perf_counter()
        s = sam(log, scfg)
        t_sam = time.perf_counter() - t0
        scfg_nocov = SamConfig(covariances="none", **opts, **sam_only)
        timing, i = speed(log, scfg_nocov, icfg, 1 if quick else repeats)
        d = np.linalg.norm(s.poses[:, :2] - i.poses[:, :2], axis=1)
        rec = {
            "config": {
                k: list(v) if isinstance(v, tuple) else v for k, v in {**opts, **sam_only}.items()
            },
            **rec,
            "sam_seconds_with_marginals": t_sam,
            **timing,
            "isam2_vs_sam_max_pose_diff_m": float(d.max()),
            "sam_final_error": s.params["final_error"],
            "isam2_final_error": i.params.get("final_error"),
            "isam2_failure": i.params.get("failure"),
            "sam_revotes": s.params.get("revotes"),
            "range_bias_estimate": s.params["range_bias_estimate"],
            "weak_landmarks": len(s.params["observability"]["weak"]),
        }
        if i.params.get("final_error") is not None:
            rec["final_error_rel_diff"] = (
                abs(i.params["final_error"] - s.params["final_error"]) / (s.params["final_error"])
            )
        if log.truth is not None:
            ms = evaluate(s, log, alignment="se2")
            mi = evaluate(i, log, alignment="se2")
            mo = evaluate(_online(i), log, alignment="se2")
            rec.update(
                {
                    "sam_ate_mean": ms.ate_mean,
                    "sam_ate_rmse": ms.ate_rmse,
                    "sam_map_mean": ms.map_mean,
                    "sam_nees_mean": getattr(ms, "nees_mean", None),
                    "sam_ci_mean": getattr(ms, "ci_mean", None),
                    "isam2_ate_mean": mi.ate_mean,
                    "isam2_map_mean": mi.map_mean,
                    "isam2_online_ate_mean": mo.ate_mean,
                    **floors(log, {**opts, **sam_only}),
                    **scale_in_graph(log, {**opts, **sam_only}),
                    **range_diagnostics(log, s, scfg.range_scale, float(scfg.range_sigma or 0)),
                }
            )
        out[name] = rec
        print(name, json.dumps(rec, default=float), flush=True)
    if "nees" in parts:
        for name in ("plaza2", "plaza1"):
            opts, cal = calibrate(ds.load(CALIBRATION_RUN[name]), quick)
            rec = {"config": {k: list(v) if isinstance(v, tuple) else v for k, v in opts.items()},
                   "calibration_run": cal["calibration_run"]}  # fmt: skip
            log = ds.load(name)
            rec.update(nees_diagnostics(log, opts))
            out[f"{name}-nees"] = rec
            print(f"{name}-nees", json.dumps(rec, default=float), flush=True)
            # the same with a heading-rate bias picked by SAM's profile likelihood (no truth)
            hb = dict(opts, heading_bias_grid=HEADING_BIAS_GRID)
            est = sam(log, SamConfig(covariances="none", **hb))
            m = evaluate(est, log, alignment="se2")
            rec = {
                "heading_bias_grid": list(HEADING_BIAS_GRID),
                "heading_rate_bias_chosen": est.params["heading_rate_bias"],
                "heading_bias_profile": est.params["heading_bias_profile"],
                "sam_ate_mean": m.ate_mean,
                "sam_ate_abs_mean": m.ate_abs_mean,
                "sam_map_mean": m.map_mean,
                **nees_diagnostics(
                    log, dict(opts, heading_rate_bias=est.params["heading_rate_bias"])
                ),
            }
            out[f"{name}-nees-heading-bias"] = rec
            print(f"{name}-nees-heading-bias", json.dumps(rec, default=float), flush=True)
    if "anees" in parts:
        runs = 10 if quick else 50
        for rounds in (0, 3):
            key = f"anees-sim-beacons-revote{rounds}"
            out[key] = anees_report(runs, rounds)
            print(key, json.dumps(out[key], default=float), flush=True)
    return out


def anees_report(runs: int, revote_rounds: int) -> dict[str, Any]:
    """ANEES of SAM's pose marginals over ``runs`` seeded runs of sim-beacons (range-only, 16
    beacons, true noise declared), against the two-sided χ² bounds (DESIGN §3), every 20th pose.

    Seed 003 Fig. 8 claims SAM stays consistent where filters do not; this measures it. Also
    counted: runs whose final total error exceeds that of SAM started from the truth by > 1 %
    (a wrong basin, which no covariance can cover).
    """
    world = beacon_field(DEFAULT_BEACONS)
    traj = ds.drive(world)
    cfg = SamConfig(covariances="poses", covariance_stride=20, revote_rounds=revote_rounds)
    per_run, wrong_basin = [], 0
    for r in range(runs):
        log = ds.simulate(world, np.random.default_rng(1000 + r), seed=1000 + r, trajectory=traj)
        est = sam(log, cfg)
        per_run.append(evaluate(est, log, alignment="se2"))
        fl = floors(log, {})
        wrong_basin += int(est.params["final_error"] > 1.01 * fl["truth_start_final_error"])
    nees = np.stack([np.asarray(m.series.nees) for m in per_run])
    valid = np.isfinite(nees).all(0)
    an = nees[:, valid].mean(0)
    lo, hi = chi2_bounds(runs, 3)
    return {
        "world": world.name,
        "runs": runs,
        "seeds": [1000, 1000 + runs - 1],
        "revote_rounds": revote_rounds,
        "runs_in_wrong_basin": wrong_basin,
        "poses_checked": int(valid.sum()),
        "anees_mean": float(an.mean()),
        "anees_median": float(np.median(an)),
        "chi2_bounds": [lo, hi],
        "frac_inside": float(((an >= lo) & (an <= hi)).mean()),
        "frac_above": float((an > hi).mean()),
        "frac_below": float((an < lo).mean()),
        "ate_mean": float(np.mean([m.ate_mean for m in per_run])),
        "map_mean": float(np.mean([m.map_mean for m in per_run])),
        "map_median_of_runs": float(np.median([m.map_mean for m in per_run])),
        "ci_mean": float(np.mean([m.ci_mean for m in per_run])),
    }


def main() -> None:
    quick = "--quick" in sys.argv
    repeats = int(sys.argv[sys.argv.index("--repeats") + 1]) if "--repeats" in sys.argv else 5
    all_parts = {"plaza", "victoria", "anees", "nees", "speed"}
    parts = all_parts - {"speed"}  # the accuracy parts time sam and isam2 as well
    if "--parts" in sys.argv:
        parts = set(sys.argv[sys.argv.index("--parts") + 1].split(","))
        if not parts <= all_parts:
            raise SystemExit(f"--parts: choose from {sorted(all_parts)}, got {sorted(parts)}")
    started = _dt.datetime.now().isoformat(timespec="seconds")
    baseline = sys.argv[sys.argv.index("--baseline") + 1] if "--baseline" in sys.argv else None
    res = run(quick, parts, repeats, baseline)
    cmd = "/work/venv/bin/python benchmarks/bench_smoothing.py" + " ".join(["", *sys.argv[1:]])
    doc = {"command": cmd, "date": started, "results": res}
    outdir = Path(__file__).parent / "results"
    outdir.mkdir(exist_ok=True)
    tag = "" if parts == all_parts - {"speed"} else "-" + "-".join(sorted(parts))
    stem = outdir / f"smoothing{tag}{'-quick' if quick else ''}-{started[:10]}"
    stem.with_suffix(".json").write_text(json.dumps(doc, indent=2, default=float))
    lines = [f"# smoothing benchmark\n\ncommand: `{cmd}`  \ndate: {started}\n"]
    lines.append("| dataset | key | value |\n|---|---|---|")
    for name, rec in res.items():
        for k, v in rec.items():
            lines.append(
                f"| {name} | {k} | {v:.4g} |" if isinstance(v, float) else f"| {name} | {k} | {v} |"
            )
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

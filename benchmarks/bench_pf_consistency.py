"""Particle-filter consistency: how much of FastSLAM's NEES is the method and how much the
covariance it reports.

    python benchmarks/bench_pf_consistency.py [--parts linear,sim,exact,diag,plaza] [--quick]
    python benchmarks/bench_pf_consistency.py --report-only

Every particle filter in slamkit reports, per step, the weighted mean and the weighted sample
covariance of its pose particles *before* resampling (weights normalised, heading about the
circular mean), and the evaluator takes the NEES unaligned, in the estimator's frame anchored at
the true initial pose where every particle starts. Bailey, Nieto & Nebot (2006) show FastSLAM is
always inconsistent over time: resampling depletes the path history, the particles come to share
one map, and their spread stops covering the map's error; more particles only delay it. The
parts separate that from the covariance read-out and from model error:

- ``linear``: a linear-Gaussian SLAM world (position-only robot, landmarks seen as relative
  positions, heading fixed), where FastSLAM's weights and landmark filters are exact and the
  Kalman filter of the joint state is the true posterior: the particles' covariance against the
  Kalman covariance over time, and the NEES of both against the truth.
- ``sim``: ``sim-pythonrobotics`` with the Log's (true) noise, M simulated runs per particle count.
- ``exact``: the same world without its unmodelled yaw-rate offset, so the filter's model is the
  simulator's.
- ``diag``: on the exact world, the same filter run step by step (``FastSLAM.step``, checked
  bit-identical to ``run_method``): the NEES with the covariance before and after resampling,
  ``N_eff``, and how many distinct ancestors the final particles have at earlier times.
- ``plaza``: ``plaza1``, FastSLAM 1.0 / 2.0 and range-only FastSLAM, with the loader's noise and
  with the range model fitted on ``plaza2``; the world is fixed, so the runs differ by the
  method's seed only.

Results are cached per part under ``runs/pf-consistency/`` and written to
``benchmarks/results/pf-consistency.md`` and ``.png``. Run under ``nice -n 10``: the full set
takes about 20 minutes of CPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from slamkit.datasets import load
from slamkit.datasets.linear_world import (
    LinearWorld,
    fastslam_linear,
    kalman_posterior,
    one_ancestor_variance,
)
from slamkit.datasets.simulator import SimConfig, simulate
from slamkit.datasets.worlds import pythonrobotics_world
from slamkit.evaluation import align, chi2_bounds, match_truth, nees
from slamkit.experiments.benchstamp import repository_root, stamp
from slamkit.experiments.calibration import range_calibration
from slamkit.experiments.methods import run_method
from slamkit.filtering.common import filter_noise, weighted_pose_mean_cov
from slamkit.filtering.fastslam import FastSLAM, FastSLAMConfig
from slamkit.filtering.resampling import effective_sample_size
from slamkit.geometry import circular_mean, pose_residual
from slamkit.models import BearingRangeSensor, RangeSensor, motion_model
from slamkit.plotting import save_figure
from slamkit.types import Estimate, Log

FloatArray = NDArray[np.float64]

ROOT = repository_root()
RESULTS = ROOT / "benchmarks" / "results"
CACHE = ROOT / "runs" / "pf-consistency"
PARTS = ("linear", "sim", "exact", "diag", "plaza")
COUNTS = (100, 1000, 10000)
WINDOWS = 10  # time windows of the ANEES-over-time tables
FS = {"fastslam1": "1.0", "fastslam2": "2.0"}


# ----------------------------------------------------------------------------- NEES of runs


def run_nees(est: Estimate, log: Log) -> dict[str, FloatArray]:
    """Per-step NEES of one run against the Log's truth: pose (3 dof) and position (2 dof),
    unaligned (the evaluator's NEES), and the pose NEES after the SE(2) fit of the positions (the
    frame the aligned ATE uses, for contrast); the unaligned position error."""
    m = match_truth(est, log)
    assert m.est_cov is not None
    e = pose_residual(m.est, m.true)
    T = align(m, "se2")
    e_al = pose_residual(T.apply_poses(m.est), m.true)
    return {
        "t": m.times - m.times[0],
        "nees3": nees(e, m.est_cov).values,
        "nees2": nees(e[:, :2], m.est_cov[:, :2, :2]).values,
        "nees3_aligned": nees(e_al, T.apply_covariances(m.est_cov)).values,
        "err": np.hypot(e[:, 0], e[:, 1]),
        "est": m.est,
        "cov": m.est_cov,
    }


def windows(t: FloatArray, n: int = WINDOWS) -> list[slice]:
    edges = np.searchsorted(t, np.linspace(t[0], t[-1], n + 1)[1:-1])
    bounds = [0, *edges.tolist(), len(t)]
    return [slice(a, b) for a, b in itertools.pairwise(bounds)]


def summarise(runs: Sequence[dict[str, FloatArray]], seed_spread: bool = False) -> dict[str, Any]:
    """ANEES over the runs (steps valid in every run), per time window, position-only, aligned;
    per-run medians; with ``seed_spread`` the truth-free spread of the runs' means about their
    average in units of each run's own covariance (runs on the same data)."""
    t = runs[0]["t"]
    out: dict[str, Any] = {"runs": len(runs)}
    stack = {k: np.stack([r[k] for r in runs]) for k in ("nees3", "nees2", "nees3_aligned")}
    ok = np.isfinite(stack["nees3"]).all(0) & np.isfinite(stack["nees2"]).all(0)
    for k, v in stack.items():
        out[f"anees_{k[4:]}"] = float(v[:, ok].mean())
    a = stack["nees3"][:, ok].mean(0)
    lo, hi = chi2_bounds(len(runs), 3)
    out["inside"] = float(np.mean((a >= lo) & (a <= hi)))
    out["median_nees3"] = float(np.median([np.nanmedian(r["nees3"]) for r in runs]))
    out["ate_abs_rmse"] = float(np.mean([np.sqrt(np.mean(r["err"] ** 2)) for r in runs]))
    per_step = np.where(ok, stack["nees3"].mean(0), np.nan)
    out["window_t"] = [float(t[w][len(t[w]) // 2]) for w in windows(t)]
    out["window_anees"] = [float(np.nanmean(per_step[w])) for w in windows(t)]
    out["t_end"] = float(t[-1])
    if seed_spread and len(runs) > 1:
        est = np.stack([r["est"] for r in runs])
        centre = est.mean(0)
        centre[:, 2] = circular_mean(est[..., 2], axis=0)
        d = pose_residual(est, centre[None])
        M = len(runs)
        sp = np.stack([nees(d[m], runs[m]["cov"]).values for m in range(M)]) * M / (M - 1)
        out["seed_spread"] = float(np.nanmean(sp[:, ok]))
    return out


def sweep(
    make_log: Callable[[int], Log],
    methods: Sequence[str],
    counts: Sequence[int],
    runs_for: Callable[[str, int], int],
    options: Callable[[str], dict[str, str]] = lambda m: {},
    seed_spread: bool = False,
) -> dict[str, Any]:
    """``methods`` × ``counts``, ``runs_for(method, N)`` runs each; run ``m`` uses the Log
    ``make_log(m)`` and the method seed ``m``."""
    res: dict[str, Any] = {}
    for meth in methods:
        for N in counts:
            M = runs_for(meth, N)
            if M == 0:
                continue
            t0 = time.process_time()
            rs = []
            for m in range(M):
                log = make_log(m)
                est = run_method(meth, log, seed=m, options={"particles": N, **options(meth)})
                rs.append(run_nees(est, log))
            s = summarise(rs, seed_spread)
            s["cpu_per_run"] = (time.process_time() - t0) / M
            res[f"{meth}/{N}"] = s
            print(
                f"  {meth} N={N} M={M}: ANEES {s['anees_3']:.3g} (position {s['anees_2']:.3g}) "
                f"cpu/run {s['cpu_per_run']:.1f} s",
                flush=True,
            )
    return res


# ----------------------------------------------------------------------------- sim worlds


def sim_log(seed: int) -> Log:
    return load("sim-pythonrobotics", seed=seed)


def exact_log(seed: int) -> Log:
    """``sim-pythonrobotics`` without the yaw-rate offset on the recorded controls: the filter's
    model is then the simulator's."""
    world = dataclasses.replace(pythonrobotics_world(), control_bias=(0.0, 0.0))
    return simulate(world, np.random.default_rng(seed), SimConfig(), seed=seed)


def part_sim(args: argparse.Namespace, exact: bool) -> dict[str, Any]:
    counts = COUNTS[:2] if args.quick else COUNTS

    def runs_for(meth: str, N: int) -> int:
        if args.quick:
            return 5
        return args.runs if N < 10000 else (args.runs_large if not exact else args.runs_large // 2)

    return sweep(exact_log if exact else sim_log, list(FS), counts, runs_for)


# ----------------------------------------------------------------------------- step by step


def diag_run(
    log: Log, N: int, variant: str, seed: int, options: dict[str, str] | None = None
) -> dict[str, Any]:
    """FastSLAM with known ids, step by step as ``run_fastslam`` runs it (Logs without
    measurements at pose 0); per step the reported (pre-resampling) and the post-resampling
    covariance, ``N_eff`` and the resampling ancestry. ``options``: ``range_scale`` and
    ``range_sigma`` (a range model, as ``run_method`` takes them)."""
    opts = {k: float(v) for k, v in (options or {}).items()}
    cfg = FastSLAMConfig(particles=N, variant=variant, **opts)  # type: ignore[arg-type]
    Q, R = filter_noise(log, None, cfg.range_sigma, None)
    meas = log.measurements
    if meas.at_pose(0).stop > 0:
        raise SystemExit(f"diag_run: {log.name} has measurements at pose 0")
    sensor: BearingRangeSensor | RangeSensor
    if log.range_only:  # the geometric range (r / a, σ_r / a) of a known range scale a
        sensor = RangeSensor(log.sensor_offset)
        a = cfg.range_scale if cfg.range_scale is not None else log.range_scale
        z, R = meas.range[:, None] / a, R[:, :1, :1] / a**2
    else:
        sensor = BearingRangeSensor(log.sensor_offset)
        z = np.column_stack([meas.range, meas.bearing])
    rng = np.random.default_rng(seed)
    f = FastSLAM.create(
        motion_model(log.motion), sensor, log.initial_pose, cfg, rng, list(meas.landmark_ids)
    )
    n = log.num_poses
    mean, pre, post = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3, 3))
    neff = np.full(n, float(N))
    parent = np.tile(np.arange(N), (n, 1))
    mean[0], pre[0] = f.readout(f.finish())
    for k in range(n - 1):
        sl = meas.at_pose(k + 1)
        mean[k + 1], pre[k + 1] = f.step(
            log.controls[k], Q[k], log.dt[k], meas.landmark_id[sl], z[sl], R[sl]
        )
        assert f.last_log_w is not None
        neff[k + 1] = effective_sample_size(f.last_log_w)
        if f.last_resample is not None:
            parent[k + 1] = f.last_resample
        post[k + 1] = weighted_pose_mean_cov(f.particles.poses, f.particles.log_w)[1]
    # distinct ancestors of the final particles at every step (their paths' common history)
    distinct = np.empty(n, dtype=np.int64)
    lineage = np.arange(N)
    for k in range(n - 1, -1, -1):
        distinct[k] = len(np.unique(lineage))
        lineage = parent[k][lineage]
    return {
        "mean": mean,
        "pre": pre,
        "post": post,
        "neff": neff,
        "distinct": distinct,
        "resampled": (parent != np.arange(N)).any(1),
    }


def diag_summary(
    runs: Sequence[tuple[Log, dict[str, Any]]], N: int, marks: Sequence[float]
) -> dict[str, Any]:
    """NEES before and after resampling (pose and position), ``N_eff``, the share of the NEES
    from steps where ``N_eff < 5``, and the final particles' distinct ancestors at ``marks`` [s]."""
    rows: dict[str, list[Any]] = {k: [] for k in ("pre", "post", "pre2", "post2")}
    neff, distinct, resampled, post_bad = [], [], [], 0
    for log, d in runs:
        e = pose_residual(d["mean"], log.truth.poses)[1:]  # type: ignore[union-attr]
        for key, P in (("pre", d["pre"][1:]), ("post", d["post"][1:])):
            r3 = nees(e, P)
            rows[key].append(r3.values)
            rows[key + "2"].append(nees(e[:, :2], P[:, :2, :2]).values)
            post_bad += r3.n_singular if key == "post" else 0
        neff.append(d["neff"][1:])
        distinct.append(d["distinct"])
        resampled.append(d["resampled"][1:].mean())
    t = runs[0][0].times - runs[0][0].times[0]
    st = {k: np.stack(v) for k, v in rows.items()}
    ne = np.stack(neff)
    ok = np.isfinite(st["pre"]).all(0) & np.isfinite(st["post"]).all(0)
    low = ne[:, ok] < 5
    pre = st["pre"][:, ok]
    dist = np.stack(distinct)
    at = [int(np.searchsorted(t, s)) for s in marks]
    return {
        "runs": len(runs),
        "anees_pre": float(pre.mean()),
        "anees_post": float(st["post"][:, ok].mean()),
        "anees_pre2": float(st["pre2"][:, ok].mean()),
        "anees_post2": float(st["post2"][:, ok].mean()),
        "median_ratio_post_pre": float(np.median(st["post"][:, ok] / pre)),
        "post_singular": int(post_bad),
        "neff_frac_median": float(np.median(ne) / N),
        "neff_frac_p10": float(np.percentile(ne, 10) / N),
        "low_neff_steps": float(low.mean()),
        "low_neff_share": float(pre[low].sum() / pre.sum()),
        "anees_pre_neff_ok": float(pre[~low].mean()),
        "resampled_frac": float(np.mean(resampled)),
        "distinct_at": {f"{t[k]:.0f}": float(np.median(dist[:, k])) for k in at},
        "coalesced_until": float(
            np.median([t[np.flatnonzero(r == 1)[-1]] if (r == 1).any() else 0.0 for r in dist])
        ),
    }


def part_diag(args: argparse.Namespace) -> dict[str, Any]:
    res: dict[str, Any] = {"sim": {}, "plaza": {}}
    plan = [(100, args.runs_diag), (1000, args.runs_diag)]
    if args.quick:
        plan = [(100, 3), (1000, 3)]
    for meth, variant in FS.items():
        for N, M in plan:
            runs = []
            for m in range(M):
                log = exact_log(m)
                d = diag_run(log, N, variant, m)
                if m == 0:  # the loop is the library's run, bit for bit
                    est = run_method(meth, log, seed=m, options={"particles": N})
                    assert np.array_equal(est.poses, d["mean"])
                    assert np.array_equal(np.asarray(est.pose_covariances), d["pre"])
                runs.append((log, d))
            r = res["sim"][f"{meth}/{N}"] = diag_summary(runs, N, (10.0, 25.0, 40.0, 49.0))
            print(f"  diag sim {meth} N={N}: {r}", flush=True)
    log = load("plaza1")
    cal = range_calibration(load("plaza2"), log).options()
    marks = [float(f * (log.times[-1] - log.times[0])) for f in (0.25, 0.5, 0.75, 0.99)]
    for noise, opts in (("loader", {}), ("calibrated", cal)):
        for meth, variant in FS.items():
            for N, M in ((100, 2), (1000, 1)) if not args.quick else ((100, 1),):
                runs = []
                for m in range(M):
                    d = diag_run(log, N, variant, m, opts)
                    if m == 0:
                        est = run_method(meth, log, seed=m, options={"particles": N, **opts})
                        assert np.array_equal(est.poses, d["mean"])
                        assert np.array_equal(np.asarray(est.pose_covariances), d["pre"])
                    runs.append((log, d))
                r = res["plaza"][f"{noise}/{meth}/{N}"] = diag_summary(runs, N, marks)
                print(f"  diag plaza {noise} {meth} N={N}: {r}", flush=True)
    return res


# ----------------------------------------------------------------------------- linear world


def part_linear(args: argparse.Namespace) -> dict[str, Any]:
    world = LinearWorld()
    plan = [(100, args.runs), (1000, args.runs), (10000, 5)]
    if args.quick:
        plan = [(100, 5), (1000, 5)]
    t = np.arange(1, world.steps + 1, dtype=float)
    res: dict[str, Any] = {}
    for meth, variant in FS.items():
        for N, M in plan:
            t0 = time.process_time()
            pf3, kf3, ratio, gap, limit = [], [], [], [], []
            for m in range(M):
                truth, u, obs = world.draw(np.random.default_rng(m))
                km, kc = kalman_posterior(world, u, obs)
                pm, pc = fastslam_linear(world, u, obs, N, variant, m)
                pf3.append(nees(pm - truth[1:], pc).values)
                kf3.append(nees(km - truth[1:], kc).values)
                ratio.append(np.trace(pc, axis1=1, axis2=2) / np.trace(kc, axis1=1, axis2=2))
                limit.append(
                    2.0 * one_ancestor_variance(world, obs) / np.trace(kc, axis1=1, axis2=2)
                )
                gap.append(nees(pm - km, kc).values)  # the particles' mean against the exact one
            pf, kf, rt, gp, lim = (np.stack(v) for v in (pf3, kf3, ratio, gap, limit))
            w = windows(t)
            lo, hi = chi2_bounds(M, 2)
            a = pf.mean(0)
            res[f"{meth}/{N}"] = {
                "runs": M,
                "anees_2": float(pf.mean()),
                "anees_kalman": float(kf.mean()),
                "inside": float(np.mean((a >= lo) & (a <= hi))),
                "window_t": [float(t[s][len(t[s]) // 2]) for s in w],
                "window_anees": [float(a[s].mean()) for s in w],
                "window_anees_kalman": [float(kf.mean(0)[s].mean()) for s in w],
                "window_trace_ratio": [float(np.median(rt[:, s])) for s in w],
                "window_mean_gap": [float(gp[:, s].mean()) for s in w],
                "window_limit_ratio": [float(np.median(lim[:, s])) for s in w],
                "t_end": float(t[-1]),
                "cpu_per_run": (time.process_time() - t0) / M,
            }
            r = res[f"{meth}/{N}"]
            print(
                f"  linear {meth} N={N}: ANEES {r['anees_2']:.3g} (Kalman "
                f"{r['anees_kalman']:.3g}), trace ratio by window "
                f"{[round(v, 2) for v in r['window_trace_ratio']]}",
                flush=True,
            )
    return res


# ----------------------------------------------------------------------------- plaza


def part_plaza(args: argparse.Namespace) -> dict[str, Any]:
    log = load("plaza1")
    cal = range_calibration(load("plaza2"), log)
    methods = ["fastslam1", "fastslam2", "ro-fastslam"]
    counts = COUNTS[:2] if args.quick else COUNTS

    def runs_for(meth: str, N: int) -> int:
        if args.quick:
            return 2 if N == 100 else 1
        if meth == "ro-fastslam":
            return {100: 10, 1000: 2}.get(N, 0)
        return {100: 10, 1000: 5, 10000: 1}[N]

    def runs_cal(meth: str, N: int) -> int:
        return min(runs_for(meth, N), 3) if N == 1000 else runs_for(meth, N) * (N < 10000)

    out: dict[str, Any] = {"calibration": cal.describe()}
    print("  plaza1, the loader's noise", flush=True)
    out["loader"] = sweep(lambda m: log, methods, counts, runs_for, seed_spread=True)
    print(f"  plaza1, {cal.describe()}", flush=True)
    out["calibrated"] = sweep(
        lambda m: log,
        methods,
        counts,
        runs_cal,
        options=lambda meth: cal.options(),
        seed_spread=True,
    )
    return out


# ----------------------------------------------------------------------------- report


def _g(v: float) -> str:
    return f"{v:.3g}" if abs(v) < 1e5 else f"{v:.2e}"


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return [
        "| " + " | ".join(head) + " |",
        "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|",
        *("| " + " | ".join(r) + " |" for r in rows),
    ]


def _window_rows(res: dict[str, Any], key: str = "window_anees") -> list[list[str]]:
    return [
        [k.replace("/", " N="), str(v["runs"]), *(_g(x) for x in v[key])] for k, v in res.items()
    ]


def _window_head(res: dict[str, Any]) -> list[str]:
    first = next(iter(res.values()))
    return ["method", "M", *(f"{t:.0f}" for t in first["window_t"])]


def report(parts: dict[str, Any]) -> str:
    lines = [
        stamp(sys.argv).header(),
        "",
        "# Particle-filter consistency: the method or the reported covariance",
        "",
    ]
    lines += [
        "Made by `benchmarks/bench_pf_consistency.py` (its docstring says what each part "
        "does); each part's own command, date and revision:",
        "",
    ]
    for name in PARTS:
        if name in parts:
            lines.append(f"- `{name}`: {parts[name]['stamp']}")
    lines.append("")
    if "linear" in parts:
        r = parts["linear"]["results"]
        lines += [
            "## Linear-Gaussian SLAM world (`linear`)",
            "",
            "400 steps, 4 loops, 12 landmarks; the Kalman filter of the joint state is the "
            "exact posterior. Position NEES (2 dof) over M runs (each its own world draw); "
            "`trace ratio` is the median over runs of tr(P_particles) / tr(P_Kalman).",
            "",
        ]
        lines += _table(
            ["method", "M", "ANEES", "Kalman ANEES", "inside band", "CPU/run [s]"],
            [
                [
                    k.replace("/", " N="),
                    str(v["runs"]),
                    _g(v["anees_2"]),
                    _g(v["anees_kalman"]),
                    f"{v['inside']:.2f}",
                    f"{v['cpu_per_run']:.2f}",
                ]
                for k, v in r.items()
            ],
        )
        lines += ["", "ANEES per time window (window centre, step):", ""]
        lines += _table(_window_head(r), _window_rows(r))
        lines += [
            "",
            "tr(P_particles) / tr(P_Kalman) per time window; the last row is the ratio a filter "
            "reaches once all its particles descend from one ancestor (`one_ancestor_variance`: its "
            "landmarks act as fixed points with their variance given the path, r²/n_j):",
            "",
        ]
        rows = _window_rows(r, "window_trace_ratio")
        first = next(iter(r.values()))
        if "window_limit_ratio" in first:
            rows.append(["one ancestor", str(first["runs"]), *map(_g, first["window_limit_ratio"])])
        lines += _table(_window_head(r), rows)
        lines.append("")
    for name, title in (
        ("sim", "`sim-pythonrobotics` as registered (`sim`)"),
        ("exact", "`sim-pythonrobotics` without the yaw-rate offset (`exact`)"),
    ):
        if name in parts:
            r = parts[name]["results"]
            M0 = next(iter(r.values()))["runs"]
            lo, hi = chi2_bounds(M0, 3)
            lines += [
                f"## {title}",
                "",
                "Pose NEES (3 dof) unless said; ANEES = mean over the 500 steps of the "
                f"per-step mean over M simulated runs (95 % band for M = {M0}: "
                f"{lo:.2f}-{hi:.2f}).",
                "",
            ]
            lines += _table(
                [
                    "method",
                    "M",
                    "ANEES",
                    "position ANEES",
                    "ANEES if SE(2)-aligned",
                    "median NEES",
                    "steps inside band",
                    "ATE unaligned [m]",
                    "CPU/run [s]",
                ],
                [
                    [
                        k.replace("/", " N="),
                        str(v["runs"]),
                        _g(v["anees_3"]),
                        _g(v["anees_2"]),
                        _g(v["anees_3_aligned"]),
                        _g(v["median_nees3"]),
                        f"{v['inside']:.2f}",
                        f"{v['ate_abs_rmse']:.3f}",
                        f"{v['cpu_per_run']:.1f}",
                    ]
                    for k, v in r.items()
                ],
            )
            lines += ["", "ANEES per 5 s window (window centre [s]):", ""]
            lines += _table(_window_head(r), _window_rows(r))
            lines.append("")
    if "diag" in parts:
        d = parts["diag"]["results"]
        lines += [
            "## Step by step (`diag`)",
            "",
            "The filter run step by step (`FastSLAM.step`; its poses and covariances are "
            "`run_method`'s bit for bit). `pre`: the reported covariance (before "
            "resampling); `post`: the weighted covariance of the particles after "
            "resampling. `N_eff < 5`: the share of steps with fewer than 5 effective "
            "particles and the share of the NEES sum they carry; `ANEES, N_eff ≥ 5`: the "
            "ANEES of the other steps. `distinct ancestors`: median over runs of how many "
            "different particles at that time [s] the final particles descend from; "
            "`coalesced until`: the last time at which they all descend from one.",
            "",
        ]
        head = [
            "run",
            "M",
            "ANEES pre",
            "ANEES post",
            "position pre",
            "position post",
            "median post/pre",
            "N_eff/N median (p10)",
            "N_eff < 5: steps, NEES share",
            "ANEES, N_eff ≥ 5",
            "steps resampled",
            "distinct ancestors",
            "coalesced until [s]",
        ]
        rows = []
        for where, title in (("sim", "exact world"), ("plaza", "plaza1")):
            for k, v in d[where].items():
                rows.append(
                    [
                        f"{title} {k.replace('/', ' ')}",
                        str(v["runs"]),
                        _g(v["anees_pre"]),
                        _g(v["anees_post"]),
                        _g(v["anees_pre2"]),
                        _g(v["anees_post2"]),
                        f"{v['median_ratio_post_pre']:.3f}",
                        f"{v['neff_frac_median']:.2f} ({v['neff_frac_p10']:.2f})",
                        f"{v['low_neff_steps']:.3f}, {v['low_neff_share']:.3f}",
                        _g(v["anees_pre_neff_ok"]),
                        f"{v['resampled_frac']:.2f}",
                        ", ".join(f"{a} s: {b:.0f}" for a, b in v["distinct_at"].items()),
                        f"{v['coalesced_until']:.0f}",
                    ]
                )
        lines += _table(head, rows)
        lines.append("")
    if "plaza" in parts:
        p = parts["plaza"]["results"]
        lo, hi = chi2_bounds(1, 3)
        lines += [
            "## `plaza1` (`plaza`)",
            "",
            "One fixed run of data: the M runs differ by the method's seed only, so their "
            "ANEES is one run's NEES averaged over the filter's own randomness, to be read "
            f"against the single-run band {lo:.2f}-{hi:.2f}, not an M-run band. "
            "`seed spread`: the mean over runs and steps of (x̂_m − x̄)ᵀ P_m⁻¹ (x̂_m − x̄) "
            "· M/(M−1), the runs' scatter about their average in units of their own "
            "covariance (no truth involved; a filter whose covariance covered its own "
            "Monte Carlo error would have it well below 3).",
            "",
        ]
        for key, title in (
            ("loader", "the loader's noise (σ_r 1.5 m, ranges as read)"),
            ("calibrated", p["calibration"]),
        ):
            lines += [f"**{title}**", ""]
            lines += _table(
                [
                    "method",
                    "M",
                    "ANEES",
                    "position ANEES",
                    "median NEES",
                    "seed spread",
                    "ATE unaligned [m]",
                    "CPU/run [s]",
                ],
                [
                    [
                        k.replace("/", " N="),
                        str(v["runs"]),
                        _g(v["anees_3"]),
                        _g(v["anees_2"]),
                        _g(v["median_nees3"]),
                        _g(v.get("seed_spread", float("nan"))),
                        f"{v['ate_abs_rmse']:.2f}",
                        f"{v['cpu_per_run']:.1f}",
                    ]
                    for k, v in p[key].items()
                ],
            )
            lines += ["", "ANEES per tenth of the run (window centre [s]):", ""]
            lines += _table(_window_head(p[key]), _window_rows(p[key]))
            lines.append("")
    return "\n".join(lines) + "\n"


def figure(parts: dict[str, Any]) -> Figure:
    """ANEES against time per particle count, one panel per world and method."""
    panels: list[tuple[str, dict[str, Any], int, str]] = []
    for name, label, dof in (
        ("linear", "linear-Gaussian world", 2),
        ("exact", "sim-pythonrobotics, exact model", 3),
        ("sim", "sim-pythonrobotics", 3),
    ):
        if name in parts:
            r = parts[name]["results"]
            for meth in FS:
                panels.append(
                    (
                        f"{label}: {meth}",
                        {k: v for k, v in r.items() if k.startswith(meth + "/")},
                        dof,
                        "runs",
                    )
                )
    if "plaza" in parts:
        r = parts["plaza"]["results"]["loader"]
        for meth in ("fastslam1", "fastslam2", "ro-fastslam"):
            panels.append(
                (
                    f"plaza1: {meth}",
                    {k: v for k, v in r.items() if k.startswith(meth + "/")},
                    3,
                    "one run",
                )
            )
    ncol = 2 if len(panels) <= 8 else 3
    nrow = -(-len(panels) // ncol)
    fig = Figure(figsize=(5.0 * ncol, 3.0 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    for ax, (title, res, dof, band) in zip(axes, panels, strict=False):
        for k, v in res.items():
            ax.plot(
                v["window_t"],
                v["window_anees"],
                marker="o",
                ms=3,
                label=f"N={k.split('/')[1]} (M={v['runs']})",
            )
        M = max(v["runs"] for v in res.values()) if band == "runs" else 1
        lo, hi = chi2_bounds(M, dof)
        t_end = max(v["t_end"] for v in res.values())
        ax.axhspan(
            lo,
            hi,
            color="0.8",
            alpha=0.6,
            label=f"95 % χ² band, {'M=' + str(M) if band == 'runs' else 'one run'}",
        )
        ax.set_yscale("log")
        ax.set_xlim(0, t_end)
        ax.set_title(title, fontsize="medium")
        ax.set_xlabel("step" if "linear" in title else "time [s]")
        ax.set_ylabel(f"ANEES ({dof} dof)")
        ax.grid(True, alpha=0.3, which="both")
        ax.legend(fontsize="x-small", loc="upper left")
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------- main


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated, of {PARTS}")
    ap.add_argument("--runs", type=int, default=30, help="runs at 100 and 1000 particles")
    ap.add_argument("--runs-large", type=int, default=10, help="runs at 10000 particles (sim)")
    ap.add_argument("--runs-diag", type=int, default=10, help="runs of the diag part")
    ap.add_argument("--quick", action="store_true", help="a few runs of each, for a check")
    ap.add_argument("--report-only", action="store_true", help="write the results from the cache")
    args = ap.parse_args(argv)
    CACHE.mkdir(parents=True, exist_ok=True)
    makers: dict[str, Callable[[argparse.Namespace], dict[str, Any]]] = {
        "linear": part_linear,
        "sim": lambda a: part_sim(a, False),
        "exact": lambda a: part_sim(a, True),
        "diag": part_diag,
        "plaza": part_plaza,
    }
    if not args.report_only:
        for name in args.parts.split(","):
            if name not in makers:
                raise SystemExit(f"unknown part {name!r}; parts: {', '.join(PARTS)}")
            print(f"part {name}", flush=True)
            header = stamp(sys.argv).header().removeprefix("> ")
            results = makers[name](args)
            (CACHE / f"{name}{'-quick' if args.quick else ''}.json").write_text(
                json.dumps({"stamp": header, "results": _jsonable(results)}, indent=1)
            )
    suffix = "-quick" if args.quick else ""
    parts = {
        n: json.loads((CACHE / f"{n}{suffix}.json").read_text())
        for n in PARTS
        if (CACHE / f"{n}{suffix}.json").exists()
    }
    out = RESULTS if not args.quick else CACHE
    (out / f"pf-consistency{suffix}.md").write_text(report(parts))
    save_figure(figure(parts), out / f"pf-consistency{suffix}.png")
    print(f"wrote {out / f'pf-consistency{suffix}.md'} and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

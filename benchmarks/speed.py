"""Speed: a filter step's cost against particles and landmarks, what data association adds, and
the vectorised filters against baselines run in the same process.

Run (the table goes to ``benchmarks/results/speed.md``; ``--small``: every case at a smoke
size, in a minute or so; arguments after ``--`` go to pytest, e.g. ``-- -k association``)::

    python benchmarks/speed.py [--small] [--out benchmarks/results/speed.md] [-- PYTEST_ARGS]

which runs this file under pytest-benchmark (``pip install -e ".[bench]"``)::

    python -m pytest benchmarks/speed.py --benchmark-only --benchmark-timer=time.process_time

The normal test suite does not collect it (``testpaths`` is ``tests/``). Each case is a whole
run of ``slamkit.experiments.methods.run_method`` (or of a baseline) timed in process CPU
seconds, a few rounds each; the table gives the median and, per group, either the log-log
slope of the cost against the size scanned or each case's speed-up over the group's baseline.
The machine is shared, so only ratios measured in this one process mean anything; absolute
seconds do not.

Groups:

- ``ekf/landmarks``, ``fastslam2/landmarks``: cost against the map's size, as Herranz et al.
  2016 (Fig. 7) compare them: the EKF's update touches the whole ``n × n`` covariance, O(n²) a
  step, FastSLAM ``N`` copies of the map, O(N n) in this vectorised form;
- ``fastslam1/particles``, ``fastslam2/particles``, ``ufastslam/particles``,
  ``hfslam/particles``: cost against the particle count;
- ``association/ekf``, ``association/fastslam2``: the same world with its ids, and hidden
  (``slamkit.association.hide_associations``) so that nearest neighbour, JCBB or per-particle
  maximum likelihood must find them;
- ``baseline/fastslam1``: the vectorised FastSLAM 1.0 against :func:`per_particle_fastslam1`,
  the same algorithm (Montemerlo et al. 2002) with the same models written as a Python loop
  over particles, as PythonRobotics writes it, on ``sim-pythonrobotics``; the ATE of both is in
  the table, to show they do the same job;
- ``baseline/ufastslam``: UFastSLAM's compiled per-particle kernels (``backend="numba"``, the
  default) against its numpy reference path (``backend="numpy"``), on ``sim-floor``.

The worlds (:func:`cost_world`): a unicycle on a circle (1 m/s, 0.1 s steps) among ``n``
landmarks drawn uniformly in a 40 m square (seeded); every landmark is observed at pose 0, so
the whole map is in the state from the first step, and then the 4 nearest at every step.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from slamkit.association import hide_associations
from slamkit.datasets import load
from slamkit.evaluation import evaluate
from slamkit.experiments.methods import run_method
from slamkit.experiments.runner import head
from slamkit.models import BearingRangeSensor, UnicycleModel, motion_model
from slamkit.types import Estimate, Log, Measurements, MotionSpec, Truth

SMALL = os.environ.get("SLAMKIT_BENCH_SIZE") == "small"
ROUNDS = 1 if SMALL else 3
STEPS = 20 if SMALL else 100
LANDMARKS = [5, 10] if SMALL else [10, 50, 200]
PARTICLES = [5, 10] if SMALL else [10, 100, 1000]
UNSCENTED_PARTICLES = [5, 10] if SMALL else [10, 30, 100]
SCAN_LANDMARKS = 10 if SMALL else 50
SCAN_PARTICLES = 10 if SMALL else 100
BASELINE_PARTICLES = 10 if SMALL else 100
BASELINE_STEPS = 30 if SMALL else 500
UNSCENTED_STEPS = 40 if SMALL else 399


# ------------------------------------------------------------------------------------------
# worlds and the per-particle baseline


def cost_world(n_landmarks: int, steps: int, rng: np.random.Generator, k_obs: int = 4) -> Log:
    """The world of the module docstring (``k_obs`` nearest landmarks per step)."""
    lm = rng.uniform(-20.0, 20.0, (n_landmarks, 2))
    model, sensor, dt = UnicycleModel(), BearingRangeSensor(), 0.1
    sig_v, sig_w, sig_r, sig_b = 0.05, 0.02, 0.1, 0.02
    u_true = np.tile([1.0, 0.1], (steps, 1))
    u_meas = u_true + rng.standard_normal((steps, 2)) * [sig_v, sig_w]
    x0 = np.array([0.0, -10.0, 0.0])
    truth = model.integrate(x0, u_true, dt)
    d = np.linalg.norm(truth[1:, None, :2] - lm[None], axis=-1)  # (steps, n)
    near = np.argsort(d, axis=1)[:, : min(k_obs, n_landmarks)]
    k = np.concatenate(
        [np.zeros(n_landmarks, np.int64), np.repeat(np.arange(1, steps + 1), near.shape[1])]
    )
    ids = np.concatenate([np.arange(n_landmarks), near.ravel()])
    z = sensor.h(truth[k], lm[ids]) + rng.standard_normal((len(k), 2)) * [sig_r, sig_b]
    times = (np.arange(steps + 1) * dt).astype(np.float64)
    return Log(
        name=f"cost-{n_landmarks}",
        times=times,
        controls=u_meas,
        motion=MotionSpec("velocity"),
        control_cov=np.diag([sig_v**2, sig_w**2]),
        measurements=Measurements(k, ids, z[:, 0], z[:, 1], times[k]),
        meas_cov=np.diag([sig_r**2, sig_b**2]),
        initial_pose=x0,
        initial_cov=np.eye(3) * 1e-12,
        truth=Truth(times, truth, {i: lm[i] for i in range(n_landmarks)}),
    )


def per_particle_fastslam1(log: Log, particles: int, rng: np.random.Generator) -> Estimate:
    """FastSLAM 1.0 with known ids (Montemerlo et al. 2002) as a loop over particles: each
    particle draws its control noise and moves, updates the EKF of every landmark it observes
    (initialising a new one from the inverse sensor model) and multiplies its weight by the
    innovation's likelihood; the set is resampled (systematic) when the effective sample size
    falls below half. The estimate is the weighted mean pose. A baseline to time the vectorised
    filter against, not a method of slamkit: a Python loop per particle is what slamkit's
    filters are written to avoid."""
    model = motion_model(log.motion)
    sensor = BearingRangeSensor(log.sensor_offset)
    meas, R = log.measurements, log.R()
    starts = np.searchsorted(meas.pose_index, np.arange(1, log.num_steps + 1))
    rows_at = np.split(np.arange(len(meas)), starts)  # rows_at[k]: the rows seen from pose k
    poses = [np.array(log.initial_pose, dtype=float) for _ in range(particles)]
    maps: list[dict[int, tuple[np.ndarray, np.ndarray]]] = [{} for _ in range(particles)]
    weights = np.full(particles, 1.0 / particles)

    def observe(i: int, rows: np.ndarray) -> None:
        """Particle ``i``'s landmark EKFs and weight on the rows ``rows``."""
        for r in rows:
            z = np.array([meas.range[r], meas.bearing[r]])
            j = int(meas.landmark_id[r])
            if j not in maps[i]:
                _, Jz = sensor.inverse_jacobians(poses[i], z)
                maps[i][j] = (sensor.inverse(poses[i], z), Jz @ R @ Jz.T)
                continue
            mu, sig = maps[i][j]
            z_hat, _, Hm = sensor.h_and_jacobians(poses[i], mu)
            S = Hm @ sig @ Hm.T + R
            K = sig @ Hm.T @ np.linalg.inv(S)
            nu = sensor.residual(z, z_hat)
            maps[i][j] = (mu + K @ nu, (np.eye(2) - K @ Hm) @ sig)
            d2 = nu @ np.linalg.solve(S, nu)
            weights[i] *= np.exp(-0.5 * d2) / (2 * np.pi * np.sqrt(np.linalg.det(S)))

    for i in range(particles):
        observe(i, rows_at[0])
    out = np.empty((log.num_steps + 1, 3))
    out[0] = log.initial_pose
    for k in range(log.num_steps):
        chol = np.linalg.cholesky(log.Q(k))
        for i in range(particles):  # the loop over particles this baseline is about
            u = log.controls[k] + chol @ rng.standard_normal(chol.shape[0])
            poses[i] = model.predict(poses[i], u, log.dt[k])
            observe(i, rows_at[k + 1])
        total = weights.sum()
        weights[:] = weights / total if total > 0 else 1.0 / particles
        p = np.array(poses)
        out[k + 1, :2] = weights @ p[:, :2]
        out[k + 1, 2] = np.arctan2(weights @ np.sin(p[:, 2]), weights @ np.cos(p[:, 2]))
        if 1.0 / np.sum(weights**2) < particles / 2:
            picks = (rng.uniform() + np.arange(particles)) / particles
            idx = np.minimum(np.searchsorted(np.cumsum(weights), picks), particles - 1)
            poses = [poses[m].copy() for m in idx]
            maps = [dict(maps[m]) for m in idx]
            weights[:] = 1.0 / particles
    return Estimate(times=log.times, poses=out, method="fastslam1-per-particle-loop")


# ------------------------------------------------------------------------------------------
# the cases


def _time(
    benchmark: Any, run: Callable[[], Estimate], log: Log, warmup: int = 1, **info: Any
) -> None:
    """Time ``run`` (a whole run on ``log``, after ``warmup`` untimed runs: imports, compiled
    kernels and caches are warm) and record what the table needs."""
    est = benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=warmup)
    benchmark.extra_info.update(info, steps=int(log.num_steps))
    if log.truth is not None:
        ate = evaluate(est, log).values.get("ate_rmse")
        benchmark.extra_info["ate_rmse"] = None if ate is None else float(ate)


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread() -> Any:
    """One BLAS thread: the EKF's large products would otherwise take both shared cores."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    with threadpoolctl.threadpool_limits(1):
        yield


@pytest.mark.parametrize("n", LANDMARKS)
@pytest.mark.parametrize("method", ["ekf", "fastslam2"])
def test_cost_against_landmarks(benchmark: Any, method: str, n: int) -> None:
    benchmark.group = f"{method}/landmarks"
    log = cost_world(n, STEPS, np.random.default_rng(n))
    opts = {} if method == "ekf" else {"particles": SCAN_PARTICLES}
    _time(benchmark, lambda: run_method(method, log, 0, opts), log, size=n)


@pytest.mark.parametrize("particles", PARTICLES)
@pytest.mark.parametrize("method", ["fastslam1", "fastslam2"])
def test_cost_against_particles(benchmark: Any, method: str, particles: int) -> None:
    benchmark.group = f"{method}/particles"
    log = cost_world(SCAN_LANDMARKS, STEPS, np.random.default_rng(SCAN_LANDMARKS))
    _time(
        benchmark, lambda: run_method(method, log, 0, {"particles": particles}), log, size=particles
    )


@pytest.mark.parametrize("particles", UNSCENTED_PARTICLES)
@pytest.mark.parametrize("method", ["ufastslam", "hfslam"])
def test_unscented_cost_against_particles(benchmark: Any, method: str, particles: int) -> None:
    benchmark.group = f"{method}/particles"
    log = head(load("sim-floor", seed=0), UNSCENTED_STEPS)
    _time(
        benchmark,
        lambda: run_method(method, log, 0, {"particles": particles}),
        log,
        size=particles,
    )


ASSOCIATION_CASES = [
    ("ekf", "known", {}),
    ("ekf", "nn", {"association": "nn"}),
    ("ekf", "jcbb", {"association": "jcbb"}),
    ("fastslam2", "known", {"particles": 30}),
    ("fastslam2", "ml", {"particles": 30, "association": "ml"}),
]


@pytest.mark.parametrize(
    ("method", "association", "opts"),
    ASSOCIATION_CASES,
    ids=[f"{m}-{a}" for m, a, _ in ASSOCIATION_CASES],
)
def test_association_cost(benchmark: Any, method: str, association: str, opts: dict) -> None:
    benchmark.group = f"association/{method}"
    log = cost_world(SCAN_LANDMARKS, STEPS, np.random.default_rng(SCAN_LANDMARKS))
    if association != "known":
        log = hide_associations(log)
    _time(benchmark, lambda: run_method(method, log, 0, opts), log, baseline=association == "known")


@pytest.mark.parametrize("impl", ["vectorised", "per-particle loop"])
def test_fastslam1_against_a_per_particle_loop(benchmark: Any, impl: str) -> None:
    benchmark.group = "baseline/fastslam1"
    log = head(load("sim-pythonrobotics", seed=0), BASELINE_STEPS)
    if impl == "vectorised":
        run = lambda: run_method("fastslam1", log, 0, {"particles": BASELINE_PARTICLES})  # noqa: E731
    else:
        run = lambda: per_particle_fastslam1(log, BASELINE_PARTICLES, np.random.default_rng(0))  # noqa: E731
    loop = impl != "vectorised"
    _time(benchmark, run, log, warmup=0 if loop else 1, baseline=loop, particles=BASELINE_PARTICLES)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_ufastslam_kernels_against_numpy(benchmark: Any, backend: str) -> None:
    benchmark.group = "baseline/ufastslam"
    log = head(load("sim-floor", seed=0), UNSCENTED_STEPS)
    opts = {"particles": 30 if not SMALL else 5, "backend": backend}
    _time(
        benchmark,
        lambda: run_method("ufastslam", log, 0, opts),
        log,
        baseline=backend == "numpy",
        particles=opts["particles"],
    )


# ------------------------------------------------------------------------------------------
# the table


def slope(sizes: list[float], seconds: list[float]) -> float:
    """Least-squares slope of log t against log size over the upper half of the sizes (2:
    quadratic, 1: linear); NaN with fewer than two sizes."""
    if len(sizes) < 2:
        return float("nan")
    h = min(len(sizes) // 2, len(sizes) - 2)
    return float(np.polyfit(np.log(sizes[h:]), np.log(seconds[h:]), 1)[0])


GROUP_ORDER = (
    "ekf/",
    "fastslam1/",
    "fastslam2/",
    "ufastslam/",
    "hfslam/",
    "association/",
    "baseline/",
)


def markdown(data: dict[str, Any], header: str) -> str:
    """The table of a pytest-benchmark JSON report ``data`` under the stamp line ``header``."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for b in data["benchmarks"]:
        groups.setdefault(b["group"] or "", []).append(b)

    def order(name: str) -> tuple[int, str]:
        return next((i for i, g in enumerate(GROUP_ORDER) if name.startswith(g)), 99), name

    lines = [
        header,
        "",
        "# Speed: cost against size, association, and baselines in one process",
        "",
        "Process CPU seconds per whole run (median over the rounds) and per step; for a scan "
        "the log-log slope of the cost over its larger sizes (2 quadratic, 1 linear); for an "
        "association or baseline group each case's time as a multiple of the group's "
        "reference (known ids, or the baseline). Method: `benchmarks/speed.py`'s docstring.",
        "",
    ]
    for name in sorted(groups, key=order):
        rows = sorted(groups[name], key=lambda b: b["extra_info"].get("size", 0))
        base = [b for b in rows if b["extra_info"].get("baseline")]
        lines += [f"## {name}", ""]
        lines += ["| case | CPU s / run | ms / step | rounds | × reference | ATE RMSE [m] |"]
        lines += ["|---|---|---|---|---|---|"]
        for b in rows:
            info, med = b["extra_info"], b["stats"]["median"]
            times = f"{med / base[0]['stats']['median']:.2f}" if base else "–"
            ate = "–" if info.get("ate_rmse") is None else f"{info['ate_rmse']:.3f}"
            lines.append(
                f"| {b['param'] or b['name']} | {med:.3f} | {1e3 * med / info['steps']:.2f} "
                f"| {b['stats']['rounds']} | {times} | {ate} |"
            )
        if base and name.startswith("baseline/"):
            for b in rows:
                if b is not base[0]:
                    up = base[0]["stats"]["median"] / b["stats"]["median"]
                    lines += ["", f"{b['param']} is {up:.2f}× faster than {base[0]['param']}."]
        elif not base and all("size" in b["extra_info"] for b in rows):
            s = slope([b["extra_info"]["size"] for b in rows], [b["stats"]["median"] for b in rows])
            lines += ["", f"log-log slope: {s:.2f}"]
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from slamkit.experiments.benchstamp import stamp

    argv = sys.argv[1:] if argv is None else argv
    own, extra = (
        (argv[: argv.index("--")], argv[argv.index("--") + 1 :]) if "--" in argv else (argv, [])
    )
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--small", action="store_true", help="every case at a smoke size")
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "speed.md")
    args = p.parse_args(own)
    shown = stamp(["python", "benchmarks/speed.py", *argv])
    if args.small:
        os.environ["SLAMKIT_BENCH_SIZE"] = "small"
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "speed.json"
        status = pytest.main(
            [
                __file__,
                "--benchmark-only",
                "--benchmark-timer=time.process_time",
                f"--benchmark-json={report}",
                "--import-mode=importlib",
                "-p",
                "no:cacheprovider",
                "-q",
                *extra,
            ]
        )
        if status != 0:
            return int(status)
        text = markdown(json.loads(report.read_text()), shown.header())
    args.out.write_text(text)
    print(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What FastSLAM's reported pose covariance is, and what its consistency can and cannot be.

The estimate's covariance is the weighted sample covariance of the pose particles before
resampling. On a linear-Gaussian SLAM world (a position-only robot whose heading stays 0,
landmarks seen as relative positions) FastSLAM's landmark filters and weights are exact, the
Kalman filter of the joint state is the true posterior, and the particles' covariance must tend to
the Kalman covariance as the particles grow. Over a long run it cannot: resampling depletes the
path history until every particle descends from one ancestor (Bailey, Nieto & Nebot 2006), and
the covariance falls to that of localisation against the one map they share. No test here claims
FastSLAM is consistent over a long run.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from slamkit.datasets.linear_world import (
    LinearWorld,
    fastslam_linear,
    kalman_posterior,
    one_ancestor_variance,
)
from slamkit.datasets.simulator import OpenLoop, SimConfig, simulate
from slamkit.datasets.worlds import pythonrobotics_world
from slamkit.evaluation import chi2_bounds, evaluate, nees
from slamkit.experiments.methods import run_method
from slamkit.geometry import FloatArray
from slamkit.types import Log

Q_STEP, R_SIGMA, N_LANDMARKS = 0.05, 0.2, 12  # [m] per step and axis, [m] per axis


WORLD = LinearWorld(q=Q_STEP, r=R_SIGMA, n_landmarks=N_LANDMARKS)


def linear_world(
    rng: np.random.Generator, steps: int
) -> tuple[FloatArray, FloatArray, list[tuple[np.ndarray, FloatArray]]]:
    """The linear world over ``steps`` steps, 100 a loop: true positions, recorded increments,
    observations per step."""
    return dataclasses.replace(WORLD, steps=steps, loops=steps / 100).draw(rng)


def run_anees(method: str, log: Log, seed: int, particles: int) -> float:
    value = evaluate(
        run_method(method, log, seed=seed, options={"particles": particles}), log
    ).anees
    assert isinstance(value, float)
    return value


def test_the_linear_world_kalman_filter_is_consistent() -> None:
    # The reference is the exact posterior: the NEES of its last position over 100 independent
    # worlds is inside the two-sided 99 % χ²_{200} band (a false alarm 1 % of seed sets).
    last = []
    for seed in range(100):
        truth, u, obs = linear_world(np.random.default_rng(seed), 30)
        m, P = kalman_posterior(WORLD, u, obs)
        last.append(nees((m - truth[1:])[-1:], P[-1:]).values[0])
    lo, hi = chi2_bounds(100, 2, alpha=0.01)
    assert lo <= np.mean(last) <= hi


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_fastslam_covariance_on_a_linear_gaussian_world_tends_to_the_kalman_covariance(
    variant: str,
) -> None:
    # 30 steps (under a third of a loop): the Frobenius error of the particles' 2×2 covariance
    # relative to the Kalman one, averaged over the steps. Measured over 40 seeds: 0.33 / 0.29
    # (1.0 / 2.0) at 100 particles, 0.072 / 0.060 at 4000 (worst seed 0.14 / 0.12), and smaller
    # at 4000 in all 40. The particles' mean is within a small fraction of the Kalman σ.
    errs: dict[int, list[float]] = {100: [], 4000: []}
    for seed in range(3):
        _, u, obs = linear_world(np.random.default_rng(seed), 30)
        km, kc = kalman_posterior(WORLD, u, obs)
        for N, out in errs.items():
            pm, pc = fastslam_linear(WORLD, u, obs, N, variant, 100 + seed)
            out.append(
                np.mean(np.linalg.norm(pc - kc, axis=(1, 2)) / np.linalg.norm(kc, axis=(1, 2)))
            )
            if N == 4000:
                assert nees(pm - km, kc).values.mean() < 0.05
    assert all(a < b for a, b in zip(errs[4000], errs[100], strict=True))
    assert np.mean(errs[4000]) < 0.15


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_fastslam_covariance_falls_to_the_one_ancestor_limit_over_a_long_run(variant: str) -> None:
    # What FastSLAM cannot promise: four loops at 100 particles. Early on the particles cover the
    # posterior (median trace ratio to the Kalman covariance over the first 40 steps: 0.69-1.25
    # over 20 seeds); over the last 100 steps they hold 0.36-0.40 of it, the ratio of
    # localisation against one shared map (0.38), whatever the seed.
    for seed in range(2):
        _, u, obs = linear_world(np.random.default_rng(seed), 400)
        _, kc = kalman_posterior(WORLD, u, obs)
        _, pc = fastslam_linear(WORLD, u, obs, 100, variant, 100 + seed)
        ratio = np.trace(pc, axis1=1, axis2=2) / np.trace(kc, axis1=1, axis2=2)
        limit = 2.0 * one_ancestor_variance(WORLD, obs) / np.trace(kc, axis1=1, axis2=2)
        assert np.median(ratio[:40]) > 0.6
        assert np.median(ratio[-100:]) < 0.5
        assert np.median(ratio[-100:]) == pytest.approx(np.median(limit[-100:]), rel=0.15)


@pytest.mark.parametrize("method", ["fastslam1", "fastslam2"])
def test_anees_on_a_short_run_falls_as_the_particles_grow(method: str) -> None:
    # The PythonRobotics world without its yaw-rate offset (the filter's model is the
    # simulator's), 15 s. Paired over 10 seeds, the run's ANEES at 500 particles below that at
    # 50 in at least 8: if the particle count made no difference this would pass 5.5 % of the
    # time (sign test); measured over 40 seeds it held in 97.5 % / 95 % (1.0 / 2.0) of them, so
    # a seed set fails it about 0.1 % / 1.2 % of the time.
    world = pythonrobotics_world()
    assert isinstance(world.controller, OpenLoop)
    world = dataclasses.replace(
        world, control_bias=(0.0, 0.0), controller=OpenLoop(world.controller.segments, 150)
    )
    wins = 0
    for seed in range(10):
        log = simulate(world, np.random.default_rng(seed), SimConfig(), seed=seed)
        few, many = (run_anees(method, log, seed, N) for N in (50, 500))
        wins += many < few
    assert wins >= 8

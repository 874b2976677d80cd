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
from typing import Any

import numpy as np
import pytest

from slamkit.datasets.simulator import OpenLoop, SimConfig, simulate
from slamkit.datasets.worlds import pythonrobotics_world
from slamkit.evaluation import chi2_bounds, evaluate, nees
from slamkit.experiments.methods import run_method
from slamkit.filtering.fastslam import FastSLAM, FastSLAMConfig
from slamkit.geometry import FloatArray
from slamkit.models import BearingRangeSensor, OdometryModel
from slamkit.types import Log

Q_STEP, R_SIGMA, N_LANDMARKS = 0.05, 0.2, 12  # [m] per step and axis, [m] per axis


class RelativePositionSensor(BearingRangeSensor):
    """``z = m − p`` (world frame; the heading stays 0): ``H_x = [−I 0]``, ``H_m = I``. A
    bearing-range subclass only so that FastSLAM starts landmarks from it (``m = p + z``)."""

    def h(self, pose: Any, landmark: Any) -> FloatArray:
        return np.asarray(landmark, dtype=float) - np.asarray(pose, dtype=float)[..., :2]

    def jacobians(self, pose: Any, landmark: Any) -> tuple[FloatArray, FloatArray]:
        lead = np.broadcast_shapes(np.shape(pose)[:-1], np.shape(landmark)[:-1])
        Hx = np.zeros((*lead, 2, 3))
        Hx[..., 0, 0] = Hx[..., 1, 1] = -1.0
        return Hx, np.broadcast_to(np.eye(2), (*lead, 2, 2)).copy()

    def h_and_jacobians(
        self, pose: Any, landmark: Any
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        return (self.h(pose, landmark), *self.jacobians(pose, landmark))

    def residual(self, z: Any, z_hat: Any) -> FloatArray:
        return np.asarray(z, dtype=float) - np.asarray(z_hat, dtype=float)

    def inverse(self, pose: Any, z: Any) -> FloatArray:
        return np.asarray(pose, dtype=float)[..., :2] + np.asarray(z, dtype=float)

    def inverse_jacobians(self, pose: Any, z: Any) -> tuple[FloatArray, FloatArray]:
        Hx, Hm = self.jacobians(pose, z)
        return -Hx, Hm


def linear_world(
    rng: np.random.Generator, steps: int
) -> tuple[FloatArray, FloatArray, list[tuple[np.ndarray, FloatArray]]]:
    """A circle of radius 10 m from the origin in 100 steps a loop, 12 landmarks 8 or 12 m from
    its centre seen within 7 m: true positions, recorded increments, observations per step."""
    a = np.linspace(0.0, 2 * np.pi * steps / 100, steps + 1)
    truth = 10.0 * np.column_stack([np.cos(a) - 1.0, np.sin(a)])
    b = np.linspace(0.0, 2 * np.pi, N_LANDMARKS, endpoint=False)
    rad = 10.0 + 2.0 * (-1.0) ** np.arange(N_LANDMARKS)
    lms = np.column_stack([rad * np.cos(b) - 10.0, rad * np.sin(b)])
    u = np.diff(truth, axis=0) + Q_STEP * rng.standard_normal((steps, 2))
    obs = []
    for k in range(1, steps + 1):
        ids = np.flatnonzero(np.hypot(*(lms - truth[k]).T) < 7.0)
        obs.append((ids, lms[ids] - truth[k] + R_SIGMA * rng.standard_normal((len(ids), 2))))
    return truth, u, obs


def kalman(u: FloatArray, obs: list[tuple[np.ndarray, FloatArray]]) -> tuple[FloatArray, ...]:
    """The exact posterior of the position per step: the Kalman filter of ``[p; m_1 … m_L]``
    (a landmark enters at its first sighting as ``m = p + z``, the diffuse-prior limit)."""
    n = 2 + 2 * N_LANDMARKS
    x, P, seen = np.zeros(n), np.zeros((n, n)), np.zeros(N_LANDMARKS, dtype=bool)
    means, covs = [], []
    for k in range(len(u)):
        x[:2] += u[k]
        P[:2, :2] += Q_STEP**2 * np.eye(2)
        for j, zj in zip(*obs[k], strict=True):
            s = slice(2 + 2 * j, 4 + 2 * j)
            if not seen[j]:
                x[s] = x[:2] + zj
                P[s, :], P[:, s] = P[:2, :], P[:, :2]
                P[s, s] = P[:2, :2] + R_SIGMA**2 * np.eye(2)
                seen[j] = True
                continue
            H = np.zeros((2, n))
            H[:, :2], H[:, s] = -np.eye(2), np.eye(2)
            S = H @ P @ H.T + R_SIGMA**2 * np.eye(2)
            K = np.linalg.solve(S, H @ P).T
            x, P = x + K @ (zj - H @ x), P - K @ S @ K.T
            P = 0.5 * (P + P.T)
        means.append(x[:2].copy())
        covs.append(P[:2, :2].copy())
    return np.array(means), np.array(covs)


def one_ancestor_variance(obs: list[tuple[np.ndarray, FloatArray]]) -> FloatArray:
    """Position variance per step (each axis) of localisation against landmark estimates held
    independent of the pose, landmark ``j`` seen ``n_j`` times before being a point of variance
    ``r²/n_j`` (its variance given the path): FastSLAM once all particles share one ancestor."""
    P, n, out = 0.0, np.zeros(N_LANDMARKS), []
    for ids, _ in obs:
        info = 1.0 / (P + Q_STEP**2)
        seen = n[ids] > 0
        info += (1.0 / (R_SIGMA**2 * (1.0 + 1.0 / n[ids][seen]))).sum()
        n[ids] += 1
        P = 1.0 / info
        out.append(P)
    return np.array(out)


def fastslam(
    u: FloatArray, obs: list[tuple[np.ndarray, FloatArray]], N: int, variant: str, seed: int
) -> tuple[FloatArray, FloatArray]:
    """FastSLAM's reported position mean and covariance per step on the linear world."""
    cfg = FastSLAMConfig(particles=N, variant=variant)  # type: ignore[arg-type]
    f = FastSLAM.create(
        OdometryModel(),
        RelativePositionSensor(),
        np.zeros(3),
        cfg,
        np.random.default_rng(seed),
        list(range(N_LANDMARKS)),
    )
    Q = np.diag([Q_STEP**2, Q_STEP**2, 0.0])  # no heading noise: the motion is linear
    means, covs = [], []
    for k in range(len(u)):
        ids, z = obs[k]
        R = np.broadcast_to(R_SIGMA**2 * np.eye(2), (len(ids), 2, 2))
        m, P = f.step(np.array([u[k, 0], u[k, 1], 0.0]), Q, 1.0, ids, z, R)
        means.append(m[:2])
        covs.append(P[:2, :2])
    return np.array(means), np.array(covs)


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
        m, P = kalman(u, obs)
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
        km, kc = kalman(u, obs)
        for N, out in errs.items():
            pm, pc = fastslam(u, obs, N, variant, 100 + seed)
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
        _, kc = kalman(u, obs)
        _, pc = fastslam(u, obs, 100, variant, 100 + seed)
        ratio = np.trace(pc, axis1=1, axis2=2) / np.trace(kc, axis1=1, axis2=2)
        limit = 2.0 * one_ancestor_variance(obs) / np.trace(kc, axis1=1, axis2=2)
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

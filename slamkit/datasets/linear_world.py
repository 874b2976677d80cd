"""A linear-Gaussian SLAM world, the reference for a particle filter's consistency: a robot whose
heading stays 0 driven round a circle by noisy world-frame position increments, landmarks seen as
relative positions (:class:`RelativePositionSensor`). FastSLAM's landmark filters and weights are
exact on it, and the Kalman filter of the joint state (:func:`kalman_posterior`) is the true
posterior; :func:`one_ancestor_variance` is what FastSLAM's covariance falls to once every
particle descends from one ancestor (Bailey, Nieto & Nebot 2006); :func:`fastslam_linear` runs
FastSLAM on it step by step."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from slamkit.filtering.fastslam import FastSLAM, FastSLAMConfig
from slamkit.geometry import FloatArray
from slamkit.models import BearingRangeSensor, OdometryModel

__all__ = [
    "LinearWorld",
    "RelativePositionSensor",
    "fastslam_linear",
    "kalman_posterior",
    "one_ancestor_variance",
]


class RelativePositionSensor(BearingRangeSensor):
    """``z = m − p``: the landmark's position relative to the robot's, in the world frame (the
    robot's heading stays 0), with ``H_x = [−I 0]``, ``H_m = I``. A subclass of the bearing-range
    sensor only so that FastSLAM starts landmarks from it (inverse model ``m = p + z``)."""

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


@dataclasses.dataclass(frozen=True)
class LinearWorld:
    """A robot driven round a circle by world-frame position increments with white noise ``q``
    [m per step, each axis], landmarks on both sides of it seen within ``r_max`` as relative
    positions with noise ``r`` [m, each axis]."""

    steps: int = 400
    loops: int = 4
    radius: float = 10.0
    n_landmarks: int = 12
    r_max: float = 7.0
    q: float = 0.05
    r: float = 0.2

    def draw(self, rng: np.random.Generator) -> tuple[FloatArray, FloatArray, list[Any]]:
        """True positions ``(K+1, 2)`` from the origin, recorded increments ``(K, 2)``, observations per step."""
        a = np.linspace(0.0, 2 * np.pi * self.loops, self.steps + 1)
        centre = np.array([-self.radius, 0.0])  # the robot starts at the origin
        truth = centre + self.radius * np.column_stack([np.cos(a), np.sin(a)])
        b = np.linspace(0.0, 2 * np.pi, self.n_landmarks, endpoint=False)
        rad = self.radius + 2.0 * (-1.0) ** np.arange(self.n_landmarks)
        lms = centre + np.column_stack([rad * np.cos(b), rad * np.sin(b)])
        u = np.diff(truth, axis=0) + self.q * rng.standard_normal((self.steps, 2))
        obs = []
        for k in range(1, self.steps + 1):
            ids = np.flatnonzero(np.hypot(*(lms - truth[k]).T) < self.r_max)
            obs.append((ids, lms[ids] - truth[k] + self.r * rng.standard_normal((len(ids), 2))))
        return truth, u, obs


def kalman_posterior(
    world: LinearWorld, u: FloatArray, obs: list[Any]
) -> tuple[FloatArray, FloatArray]:
    """The exact posterior of the position per step: the Kalman filter of ``[p; m_1 … m_L]`` (a
    landmark enters at its first sighting as ``m = p + z``, the diffuse-prior limit)."""
    L = world.n_landmarks
    x, P = np.zeros(2 + 2 * L), np.zeros((2 + 2 * L, 2 + 2 * L))
    seen = np.zeros(L, dtype=bool)
    means, covs = [], []
    for k in range(len(u)):
        x[:2] += u[k]
        P[:2, :2] += world.q**2 * np.eye(2)
        for j, zj in zip(*obs[k], strict=True):
            s = slice(2 + 2 * j, 4 + 2 * j)
            if not seen[j]:
                x[s] = x[:2] + zj
                P[s, :], P[:, s] = P[:2, :], P[:, :2]
                P[s, s] = P[:2, :2] + world.r**2 * np.eye(2)
                seen[j] = True
                continue
            H = np.zeros((2, len(x)))
            H[:, :2], H[:, s] = -np.eye(2), np.eye(2)
            S = H @ P @ H.T + world.r**2 * np.eye(2)
            K = np.linalg.solve(S, H @ P).T
            x, P = x + K @ (zj - H @ x), P - K @ S @ K.T
            P = 0.5 * (P + P.T)
        means.append(x[:2].copy())
        covs.append(P[:2, :2].copy())
    return np.array(means), np.array(covs)


def one_ancestor_variance(world: LinearWorld, obs: list[Any]) -> FloatArray:
    """The position variance per step [m², each axis] of a filter that treats its landmark
    estimates as independent of its pose: landmark ``j`` seen ``n_j`` times before is a fixed
    point with variance ``r²/n_j`` (its variance given the path), so a sighting weighs as
    noise ``r² (1 + 1/n_j)``. This is FastSLAM once every particle descends from one ancestor
    (all share one path and so one map, and no particle's pose moves its map)."""
    P, n, out = 0.0, np.zeros(world.n_landmarks), []
    for ids, _ in obs:
        info = 1.0 / (P + world.q**2)
        seen = n[ids] > 0
        info += (1.0 / (world.r**2 * (1.0 + 1.0 / n[ids][seen]))).sum()
        n[ids] += 1
        P = 1.0 / info
        out.append(P)
    return np.array(out)


def fastslam_linear(
    world: LinearWorld, u: FloatArray, obs: list[Any], N: int, variant: str, seed: int
) -> tuple[FloatArray, FloatArray]:
    """FastSLAM's position mean and covariance per step on the linear world."""
    cfg = FastSLAMConfig(particles=N, variant=variant)  # type: ignore[arg-type]
    f = FastSLAM.create(
        OdometryModel(),
        RelativePositionSensor(),
        np.zeros(3),
        cfg,
        np.random.default_rng(seed),
        list(range(world.n_landmarks)),
    )
    Q = np.diag([world.q**2, world.q**2, 0.0])  # the heading stays 0: the motion is linear
    means, covs = [], []
    for k in range(len(u)):
        ids, z = obs[k]
        R = np.broadcast_to(world.r**2 * np.eye(2), (len(ids), 2, 2))
        m, P = f.step(np.array([u[k, 0], u[k, 1], 0.0]), Q, 1.0, ids, z, R)
        means.append(m[:2])
        covs.append(P[:2, :2])
    return np.array(means), np.array(covs)

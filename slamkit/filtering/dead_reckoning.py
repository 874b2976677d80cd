"""Dead reckoning: integrate the controls from the initial pose (the prediction step of every
filter, and nothing else). The baseline every estimator must beat."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from slamkit.models import motion_model
from slamkit.types import Estimate, Log

__all__ = ["DeadReckoningConfig", "dead_reckoning"]


@dataclass(frozen=True)
class DeadReckoningConfig:
    """Options of :func:`dead_reckoning`.

    covariance : bool
        Propagate ``P_{k+1} = F P_k Fᵀ + G Q_k Gᵀ`` from the prior (for NEES).
    """

    covariance: bool = True


def dead_reckoning(log: Log, config: DeadReckoningConfig | None = None) -> Estimate:
    """Poses from the controls alone, with the first-order propagated covariance."""
    config = config or DeadReckoningConfig()
    model = motion_model(log.motion)
    n = log.num_poses
    poses = np.empty((n, 3))
    covs = np.empty((n, 3, 3)) if config.covariance else None
    secs = np.empty(n - 1)
    poses[0] = log.initial_pose
    if covs is not None:
        covs[0] = log.initial_cov
    dt = log.dt
    for k in range(n - 1):  # recursion in time
        t0 = time.perf_counter()
        poses[k + 1] = model.predict(poses[k], log.controls[k], dt[k])
        if covs is not None:
            F, G = model.jacobians(poses[k], log.controls[k], dt[k])
            P = F @ covs[k] @ F.T + G @ log.Q(k) @ G.T
            covs[k + 1] = 0.5 * (P + P.T)
        secs[k] = time.perf_counter() - t0
    return Estimate(
        times=log.times,
        poses=poses,
        method="dead-reckoning",
        pose_covariances=covs,
        online_poses=poses,
        online_pose_covariances=covs,
        step_seconds=secs,
        params={"covariance": config.covariance},
    )

"""Dead reckoning: the integral of the controls, with a first-order covariance that matches the
spread of Monte Carlo runs with noisy controls."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from slamkit.experiments.methods import run_method
from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning
from slamkit.geometry import pose_residual
from slamkit.models import UnicycleModel
from slamkit.types import Log, Measurements, MotionSpec


def circle_log(k: int = 200, q_sigmas=(0.05, 0.02)) -> Log:
    return Log(
        name="circle",
        times=np.arange(k + 1) * 0.1,
        controls=np.tile([1.0, 0.2], (k, 1)),
        motion=MotionSpec("velocity"),
        control_cov=np.diag(np.square(q_sigmas)),
        measurements=Measurements.empty(),
        meas_cov=np.eye(2),
        initial_pose=np.array([1.0, -2.0, 0.3]),
        initial_cov=np.diag([0.01, 0.01, 0.001]),
    )


def test_constant_controls_follow_the_closed_form():
    """Unicycle Euler steps with constant (v, ω): θ_k = θ0 + kωdt, x_k = x0 + Σ v dt cos θ_j."""
    log = circle_log()
    est = dead_reckoning(log)
    th = 0.3 + 0.02 * np.arange(201)
    x = 1.0 + np.concatenate([[0], np.cumsum(0.1 * np.cos(th[:-1]))])
    y = -2.0 + np.concatenate([[0], np.cumsum(0.1 * np.sin(th[:-1]))])
    np.testing.assert_allclose(est.poses[:, 0], x, atol=1e-12)
    np.testing.assert_allclose(est.poses[:, 1], y, atol=1e-12)
    np.testing.assert_allclose(np.cos(est.poses[:, 2]), np.cos(th), atol=1e-12)
    assert est.online_poses is not None and np.array_equal(est.online_poses, est.poses)


def test_covariance_matches_monte_carlo(rng):
    """Over 4000 noisy runs (initial pose and controls drawn from the log's P0 and Q) the final
    pose's sample covariance equals the propagated one within sampling error, checked through the
    NEES of the runs: its mean must lie in the two-sided 99.9% χ² interval for 4000·3 dof."""
    log = circle_log(k=60)
    est = dead_reckoning(log)
    model = UnicycleModel()
    runs = 4000
    x = rng.multivariate_normal(log.initial_pose, log.initial_cov, size=runs)
    for k in range(log.num_steps):  # vectorised over the runs
        u = log.controls[k] + rng.multivariate_normal(np.zeros(2), log.Q(k), size=runs)
        x = model.predict(x, u, log.dt[k])
    e = pose_residual(x, est.poses[-1])
    P = est.pose_covariances[-1]
    nees = np.einsum("ni,ij,nj->n", e, np.linalg.inv(P), e)
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], 3 * runs) / runs
    assert lo < nees.mean() < hi


def test_registered_method_and_option():
    log = circle_log(k=10)
    est = run_method("dead-reckoning", log, seed=3, options={"covariance": "false"})
    assert est.pose_covariances is None and est.seed == 3 and est.method == "dead-reckoning"
    assert est.step_seconds is not None and est.step_seconds.shape == (10,)
    with pytest.raises(Exception, match="cannot read 'maybe' as bool"):
        run_method("dead-reckoning", log, options={"covariance": "maybe"})
    assert DeadReckoningConfig().covariance

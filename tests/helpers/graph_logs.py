"""Helpers of the graph-format tests: a small Log with every kind of row, and equality of two
Logs to the writers' print precision."""

from __future__ import annotations

import numpy as np

from slamkit.geometry import wrap
from slamkit.models.motion import cumulative_compose
from slamkit.types import Log, Measurements, MotionSpec, Truth


def small_log(rng: np.random.Generator, *, k: int = 12, truth: bool = True) -> Log:
    """An odometry Log with range-bearing and range-only rows, per-step Q and per-row R, a truth."""
    u = np.column_stack([rng.uniform(0.5, 1.5, k), rng.normal(0, 0.1, k), rng.normal(0, 0.2, k)])
    A = rng.normal(size=(k, 3, 3)) * [0.05, 0.05, 0.01]
    Q = A @ np.swapaxes(A, 1, 2) + 1e-4 * np.eye(3)
    times = np.cumsum(rng.uniform(0.5, 1.0, k + 1))
    true = cumulative_compose([1.0, -2.0, 0.3], u + rng.normal(0, 0.05, (k, 3)))
    lms = {3: np.array([5.0, 4.0]), 7: np.array([-3.0, 6.0]), 11: np.array([8.0, -2.0])}
    rows = [(j, lid) for j in range(k + 1) for lid in lms if rng.random() < 0.6]
    pose = np.array([r[0] for r in rows])
    lid = np.array([r[1] for r in rows])
    d = np.array([lms[i] for i in lid]) - true[pose, :2]
    rng_m = np.hypot(d[:, 0], d[:, 1]) + rng.normal(0, 0.1, len(rows))
    brg = wrap(np.arctan2(d[:, 1], d[:, 0]) - true[pose, 2])
    brg[rng.random(len(rows)) < 0.4] = np.nan
    B = rng.normal(size=(len(rows), 2, 2)) * [0.2, 0.02]
    R = B @ np.swapaxes(B, 1, 2) + np.diag([1e-3, 1e-5])
    return Log(
        name="small",
        times=times,
        controls=u,
        motion=MotionSpec("odometry"),
        control_cov=Q,
        measurements=Measurements(pose, lid, rng_m, brg, times[pose]),
        meas_cov=R,
        initial_pose=true[0],
        initial_cov=np.diag([0.01, 0.02, 0.003]),
        truth=Truth(times, true, lms) if truth else None,
    )


def _rows_in_order(log: Log) -> Log:
    """The rows sorted by pose, then range (the order of a pose's rows carries nothing)."""
    m = log.measurements
    return log.select_measurements(np.lexsort((m.range, m.pose_index)))


def assert_same_log(a: Log, b: Log, *, times: bool = True) -> None:
    """Equal to the writer's print precision (12 significant digits), up to the order of the
    rows of one pose."""
    close = {"rtol": 1e-9, "atol": 1e-9}
    a, b = _rows_in_order(a), _rows_in_order(b)
    if times:
        np.testing.assert_allclose(b.times, a.times, **close)
        np.testing.assert_allclose(b.measurements.time, a.measurements.time, **close)
    np.testing.assert_allclose(b.controls, a.controls, **close)
    K, M = a.num_steps, len(a.measurements)
    np.testing.assert_allclose(
        np.broadcast_to(b.control_cov, (K, 3, 3)),
        np.broadcast_to(a.control_cov, (K, 3, 3)),
        **close,
    )
    np.testing.assert_allclose(b.initial_pose, a.initial_pose, **close)
    np.testing.assert_allclose(b.initial_cov, a.initial_cov, **close)
    ma, mb = a.measurements, b.measurements
    np.testing.assert_array_equal(mb.pose_index, ma.pose_index)
    np.testing.assert_array_equal(mb.landmark_id, ma.landmark_id)
    np.testing.assert_allclose(mb.range, ma.range, **close)
    np.testing.assert_array_equal(np.isnan(mb.bearing), np.isnan(ma.bearing))
    np.testing.assert_allclose(wrap(mb.bearing - ma.bearing)[~ma.range_only], 0, atol=1e-9)
    Ra, Rb = np.broadcast_to(a.meas_cov, (M, 2, 2)), np.broadcast_to(b.meas_cov, (M, 2, 2))
    np.testing.assert_allclose(Rb[:, 0, 0], Ra[:, 0, 0], **close)
    np.testing.assert_allclose(Rb[~ma.range_only], Ra[~ma.range_only], **close)
    assert (a.truth is None) == (b.truth is None)
    if a.truth is not None and b.truth is not None:
        np.testing.assert_allclose(b.truth.poses[:, :2], a.truth.poses[:, :2], **close)
        dth = wrap(b.truth.poses[:, 2] - a.truth.poses[:, 2])
        np.testing.assert_array_equal(np.isnan(dth), np.isnan(a.truth.poses[:, 2]))
        np.testing.assert_allclose(dth[np.isfinite(dth)], 0, atol=1e-9)
        assert set(b.truth.landmarks) == set(a.truth.landmarks)
        for i, p in a.truth.landmarks.items():
            np.testing.assert_allclose(b.truth.landmarks[i], p, **close)

"""Small simulated worlds several test modules run their filters and smoothers on."""

from __future__ import annotations

import numpy as np

from slamkit.association import pass_index
from slamkit.geometry import FloatArray
from slamkit.models import BearingRangeSensor, UnicycleModel
from slamkit.types import Log, Measurements, MotionSpec, Truth


def small_world(
    rng: np.random.Generator,
    steps: int = 150,
    range_only: bool = False,
    landmarks: FloatArray | None = None,
    sigma_v: float = 0.05,
    sigma_w: float = 0.02,
    sigma_r: float = 0.1,
    sigma_b: float = 0.02,
) -> Log:
    """A unicycle on a circle (v = 1 m/s, ω = 0.25 rad/s, dt 0.1 s) observing every landmark at
    every step; controls and measurements corrupted by the stated noise through the models."""
    lm = (
        np.array([[3.5, 0.5], [0.5, 5.0], [-2.0, 3.5], [4.0, 6.0], [1.0, 2.5]])
        if landmarks is None
        else landmarks
    )
    model = UnicycleModel()
    sensor = BearingRangeSensor()
    dt = 0.1
    u_true = np.tile([1.0, 0.25], (steps, 1))
    Q = np.diag([sigma_v**2, sigma_w**2])
    u_meas = u_true + rng.standard_normal((steps, 2)) * [sigma_v, sigma_w]
    x0 = np.array([0.0, 0.0, 0.0])
    truth = model.integrate(x0, u_true, dt)
    k = np.repeat(np.arange(1, steps + 1), len(lm))
    ids = np.tile(np.arange(len(lm)), steps)
    z = sensor.h(truth[k], lm[ids]) + rng.standard_normal((len(k), 2)) * [sigma_r, sigma_b]
    bearing = np.full(len(k), np.nan) if range_only else z[:, 1]
    times = np.arange(steps + 1) * dt
    return Log(
        name="small-world",
        times=times,
        controls=u_meas,
        motion=MotionSpec("velocity"),
        control_cov=Q,
        measurements=Measurements(k, ids, z[:, 0], bearing, times[k]),
        meas_cov=np.diag([sigma_r**2, sigma_b**2]),
        initial_pose=x0,
        initial_cov=np.eye(3) * 1e-12,
        truth=Truth(times, truth, {i: lm[i] for i in range(len(lm))}),
    )


# ------------------------------------------------------------------ a world seen in passes

LAP = 251  # small_world: ω = 0.25 rad/s, dt 0.1 s → one lap in 25.1 s
GAP = 3.0  # seconds between passes: a landmark leaves the field of view for most of a lap
FOV = 0.8  # rad
#: six landmarks on a ring of 9 m round the circle's centre (0, 4): each comes into the field of
#: view once a lap
_A = np.deg2rad(np.arange(0, 360, 60) + 15)
RING = np.column_stack([9 * np.cos(_A), 4 + 9 * np.sin(_A)])


def pass_world(rng: np.random.Generator, laps: int = 4, sigma_p: float = 0.0) -> Log:
    """``small_world`` with the ``RING`` landmarks, driven for ``laps`` laps, each landmark seen
    within ``FOV`` of the heading only, so once per lap (one *pass*), and measured, on each pass, at its position plus an
    offset ``N(0, sigma_p² I)`` drawn for that pass (then the white noise, as ``small_world``)."""
    log = small_world(rng, steps=LAP * laps, landmarks=RING)
    m, truth = log.measurements, log.truth
    sensor = BearingRangeSensor()
    lm = np.array([truth.landmarks[i] for i in sorted(truth.landmarks)])
    seen = np.abs(sensor.h(truth.poses[m.pose_index], lm[m.landmark_id])[:, 1]) <= FOV
    k, ids, t = m.pose_index[seen], m.landmark_id[seen], m.time[seen]
    passes, n = pass_index(ids, t, GAP)
    offset = rng.standard_normal((n, 2)) * sigma_p
    sr, sb = np.sqrt(np.diag(log.meas_cov))
    z = sensor.h(truth.poses[k], lm[ids] + offset[passes])
    z += rng.standard_normal(z.shape) * [sr, sb]
    return log.replace(name="pass-world", measurements=Measurements(k, ids, z[:, 0], z[:, 1], t))

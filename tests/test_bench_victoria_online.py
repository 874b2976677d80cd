"""The helpers of ``benchmarks/bench_victoria_online.py`` and ``bench_victoria_odometry.py``:
closed forms, the vectorised dead reckoning against the model's own, and the white-noise
prediction against its closed form on a straight run."""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType, SimpleNamespace

import numpy as np
import pytest

from slamkit.models import motion_model
from slamkit.types import Log, Measurements, MotionSpec, Truth

Loader = Callable[[str], ModuleType]


def _straight_log(steps: int = 4000, v: float = 3.0, alpha: float = 0.0) -> Log:
    """An Ackermann run at constant speed and steering, 25 ms steps, its clean dead reckoning as
    the dense truth."""
    motion = MotionSpec("ackermann", {"wheelbase": 2.83, "H": 0.76, "a": 3.78, "b": 0.5})
    times = np.arange(steps + 1) * 0.025
    u = np.tile([v, alpha], (steps, 1))
    poses = motion_model(motion).integrate(np.zeros(3), u, np.full(steps, 0.025))
    return Log(
        name="straight", times=times, controls=u, motion=motion,
        control_cov=np.diag([0.5**2, 0.05**2]), measurements=Measurements.empty(),
        meas_cov=np.eye(2), initial_pose=np.zeros(3), initial_cov=np.eye(3) * 1e-9,
        truth=Truth(times, poses),
    )  # fmt: skip


def test_statistics_on_a_circle_are_its_chord_and_arc_angle(bench_module: Loader) -> None:
    """On a circle of radius r travelled at speed v, the chord over T is 2r sin(vT / 2r) and the
    direction of the chord around each end turns by the arc angle vT / r."""
    b = bench_module("bench_victoria_odometry")
    r, v, T, c = 20.0, 3.0, 7.0, b.CHORD
    s = np.array([-c, 0.0, c, T - c, T, T + c]) + 1.3
    p = r * np.stack([np.cos(v * s / r), np.sin(v * s / r)], -1)
    length, turn = b.statistics(p)
    assert abs(length - 2 * r * np.sin(v * T / (2 * r))) < 1e-12
    assert abs(turn - v * T / r) < 1e-12


def test_relative_dead_reckoning_equals_the_model_integration(
    bench_module: Loader, rng: np.random.Generator
) -> None:
    """The draws' vectorised dead reckoning is the motion model's own, draw by draw."""
    b = bench_module("bench_victoria_odometry")
    log = _straight_log(200, alpha=0.05)
    u = log.controls[50:150] + rng.normal(0, [0.2, 0.02], (3, 100, 2))
    out = b.relative_dr(log, u, 50)
    model = motion_model(log.motion)
    for d in range(3):
        ref = model.integrate(np.zeros(3), u[d], log.dt[50:150])
        np.testing.assert_allclose(out[d], ref, atol=1e-9)


def test_white_noise_prediction_on_a_straight_run_is_the_closed_form(bench_module: Loader) -> None:
    """Driving straight, the chord's error is the sum of the speed errors times dt to first
    order: σ = σ_v dt √N (N = T / dt steps); the heading change's, the steering errors' yaw
    rates summed: σ = (v / L) σ_α dt √N (H's speed correction is second order at α = 0). The
    dead reckoning is the truth here, so the measured error is 0. 400 draws: the robust σ is
    within 15 % (its standard error is ~6 %)."""
    b = bench_module("bench_victoria_odometry")
    log = _straight_log()
    T, dt, v = 20.0, 0.025, 3.0
    h = b.horizon(log, T, log.control_cov, 0.0, 400, 200.0, np.random.default_rng(1))
    assert h["windows"] >= 1 and h["along_measured"] == 0.0 and h["heading_measured"] == 0.0
    n = T / dt
    assert h["along_predicted"] == pytest.approx(0.5 * dt * np.sqrt(n), rel=0.15)
    # the chords' directions span [s - c, s + c]: the turn between them sums the yaw rates
    # of (T - 2c) / dt steps in full and of the 2c / dt steps at each end at a linear weight
    c = b.CHORD
    eff = (T - 2 * c) / dt + 2 * (2 * c / dt) / 3
    assert h["heading_predicted"] == pytest.approx(v / 2.83 * 0.05 * dt * np.sqrt(eff), rel=0.15)


def test_closure_onsets_are_new_passes_on_old_landmarks(bench_module: Loader) -> None:
    """Landmark 0 seen at 0-10 s and again from 100 s: an onset at 100. Landmark 1 re-seen 20 s
    after it was first seen: too young. Landmark 2 re-seen at 103 s: within 10 s of the onset at
    100, merged. Landmark 3 re-seen at 200 s: an onset. Rejected rows (−2) are ignored."""
    b = bench_module("bench_victoria_online")
    rows = [(0, t) for t in range(0, 11)] + [(0, t) for t in range(100, 106)]
    rows += [(1, 50), (1, 51), (1, 70), (2, 0), (2, 103), (3, 0), (3, 200), (-2, 300)]
    ids = np.array([r[0] for r in rows])
    log = SimpleNamespace(measurements=SimpleNamespace(time=np.array([r[1] for r in rows], float)))
    onsets = b.closure_onsets(log, ids, gap=30.0, min_age=60.0, separation=10.0)
    np.testing.assert_array_equal(onsets, [100.0, 200.0])


def test_position_nees_adds_the_truth_error(bench_module: Loader) -> None:
    b = bench_module("bench_victoria_online")
    err = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    P = np.stack([np.eye(2), np.diag([1.0, 3.0]), np.full((2, 2), np.nan)])
    np.testing.assert_allclose(b.position_nees(err, P, 0.0)[:2], [1.0, 4.0 / 3.0])
    np.testing.assert_allclose(b.position_nees(err, P, 1.0)[:2], [0.5, 1.0])
    assert np.isnan(b.position_nees(err, P, 1.0)[2])

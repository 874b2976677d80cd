"""The simulator and the built-in worlds.

Tiers: closed forms (a noise-free run integrates to its truth bit for bit, measurements are
``h(truth)``); equivalences (the vectorised visibility = a per-pair reference loop; the waypoint
controller = Bailey's rule restated as a scalar loop); seeded Monte Carlo with χ² bounds on the
control and measurement residuals. Every statistical bound is two-sided at α = 1e-3 per check, so
a correct simulator fails a given check with probability 0.1 % over seeds (the seeds here are
fixed, so the outcome is deterministic).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from slamkit.datasets import get, load
from slamkit.datasets.simulator import (
    SensorSpec,
    SimConfig,
    Vehicle,
    WaypointFollower,
    World,
    drive,
    simulate,
)
from slamkit.datasets.worlds import (
    PYTHONROBOTICS_LANDMARKS,
    beacon_field,
    floor_world,
    large_world,
    pythonrobotics_world,
    read_bailey_map,
    webmap_world,
    write_bailey_map,
)
from slamkit.errors import DataNotFoundError, DatasetError
from slamkit.geometry import compose, wrap
from slamkit.models import BearingRangeSensor, motion_model
from slamkit.types import Log

ALPHA = 1e-3
DEG = math.pi / 180


def chi2_bounds(dof: int, alpha: float = ALPHA) -> tuple[float, float]:
    return float(stats.chi2.ppf(alpha / 2, dof)), float(stats.chi2.ppf(1 - alpha / 2, dof))


def assert_white(e: np.ndarray, sigma: np.ndarray, what: str) -> None:
    """Rows of ``e`` (n, d) are N(0, diag σ²): per component a χ²_n bound on Σ(e/σ)², a normal
    bound on the mean and, for d = 2, a bound on the sample correlation (|r|√n ~ N(0, 1))."""
    n, d = e.shape
    w = e / sigma
    lo, hi = chi2_bounds(n)
    z = stats.norm.ppf(1 - ALPHA / 2)
    for j in range(d):
        s = float((w[:, j] ** 2).sum())
        assert lo < s < hi, f"{what}: component {j}: Σ(e/σ)² = {s:.1f} outside [{lo:.1f}, {hi:.1f}]"
        m = float(w[:, j].mean()) * math.sqrt(n)
        assert abs(m) < z, f"{what}: component {j}: mean is {m:.2f} standard errors from 0"
    if d == 2:
        r = float(np.corrcoef(w.T)[0, 1]) * math.sqrt(n)
        assert abs(r) < z, f"{what}: correlation is {r:.2f} standard errors from 0"


def small_beacons() -> World:
    return beacon_field(6, spacing=12.0, max_range=20.0)


# a world that exercises the sensor offset, a narrow field of view and observe_every
def offset_fov_world() -> World:
    w = floor_world()
    sensor = SensorSpec(
        "bearing-range",
        6.0,
        0.1,
        1 * DEG,
        fov=50 * DEG,
        min_range=0.5,
        observe_every=3,
        offset=(0.4, -0.2, 0.3),
    )
    return dataclasses.replace(w, name="floor-offset-fov", sensor=sensor)


def assert_logs_equal(a: Log, b: Log) -> None:
    for name in (
        "times",
        "controls",
        "control_cov",
        "meas_cov",
        "initial_pose",
        "initial_cov",
        "sensor_offset",
    ):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("pose_index", "landmark_id", "range", "bearing", "time"):
        np.testing.assert_array_equal(
            getattr(a.measurements, name), getattr(b.measurements, name), err_msg=name
        )
    assert a.truth is not None and b.truth is not None
    np.testing.assert_array_equal(a.truth.times, b.truth.times)
    np.testing.assert_array_equal(a.truth.poses, b.truth.poses)
    assert a.truth.landmarks.keys() == b.truth.landmarks.keys()
    for k in a.truth.landmarks:
        np.testing.assert_array_equal(a.truth.landmarks[k], b.truth.landmarks[k])
    assert a.motion == b.motion
    assert a.meta == b.meta


# ------------------------------------------------------------------------------------------
# reproducibility


@pytest.mark.parametrize("name", ["sim-floor", "sim-pythonrobotics", "sim-beacons"])
def test_same_seed_is_bit_identical_and_other_seeds_differ(name):
    a, b = load(name, seed=7), load(name, seed=7)
    assert_logs_equal(a, b)
    assert_logs_equal(load(name), load(name, seed=0))  # seed None means 0
    c = load(name, seed=8)
    assert a.meta["seed"] == 7 and c.meta["seed"] == 8
    assert not np.array_equal(a.controls, c.controls)
    common = min(len(a.measurements), len(c.measurements))
    assert not np.array_equal(a.measurements.range[:common], c.measurements.range[:common])
    # the truth is driven by the commanded controls: the same for every seed
    np.testing.assert_array_equal(a.truth.poses, c.truth.poses)


# ------------------------------------------------------------------------------------------
# closed forms: the noise-free run


@pytest.mark.parametrize(
    "make", [floor_world, pythonrobotics_world, small_beacons, offset_fov_world]
)
def test_noise_free_run_integrates_to_the_truth_exactly(make):
    world = make()
    log = simulate(world, np.random.default_rng(0), SimConfig(False, False))
    model = motion_model(log.motion)
    poses = model.integrate(log.initial_pose, log.controls, log.dt)
    np.testing.assert_array_equal(poses, log.truth.poses)
    np.testing.assert_array_equal(log.initial_pose, log.truth.poses[0])
    m = log.measurements
    lm = np.array([log.truth.landmarks[int(i)] for i in m.landmark_id])
    z = BearingRangeSensor(log.sensor_offset).h(log.truth.poses[m.pose_index], lm)
    np.testing.assert_allclose(m.range, z[:, 0], rtol=0, atol=1e-12)
    if world.sensor.kind == "range":
        assert np.isnan(m.bearing).all()
    else:
        np.testing.assert_allclose(wrap(m.bearing - z[:, 1]), 0.0, atol=1e-12)
    np.testing.assert_array_equal(m.time, log.times[m.pose_index])


def test_truth_follows_the_filters_motion_model_with_the_log_spec():
    log = load("sim-floor")
    assert log.motion.kind == "ackermann" and log.motion.params["wheelbase"] == 1.0
    assert load("sim-pythonrobotics").motion.kind == "velocity"
    assert load("sim-beacons").motion.kind == "velocity"


# ------------------------------------------------------------------------------------------
# statistics of the noise


@pytest.mark.parametrize("make", [large_world, pythonrobotics_world, small_beacons])
def test_control_residuals_have_the_configured_covariance(make):
    world = make()
    traj = drive(world)
    log = simulate(world, np.random.default_rng(11), trajectory=traj)
    e = log.controls - traj.commanded - np.asarray(world.control_bias)
    Q = log.control_cov
    assert log.meta["control_cov_is"] == "true"
    np.testing.assert_array_equal(Q, np.diag(np.square(world.control_sigmas)))
    assert_white(e, np.sqrt(np.diag(Q)), f"{world.name} controls")


def test_pythonrobotics_yaw_rate_bias_is_in_the_recorded_controls():
    """Over 20 runs (10 000 steps) the mean ω error is the 0.01 rad/s offset (SE ≈ 0.0017)."""
    world = pythonrobotics_world()
    traj = drive(world)
    errs = [
        simulate(world, np.random.default_rng(s), trajectory=traj).controls - traj.commanded
        for s in range(20)
    ]
    e = np.concatenate(errs)
    se = world.control_sigmas[1] / math.sqrt(len(e))
    z = stats.norm.ppf(1 - ALPHA / 2)
    assert abs(e[:, 1].mean() - 0.01) < z * se
    assert abs(e[:, 1].mean()) > z * se  # the offset is detectable, so the first check has teeth
    assert abs(e[:, 0].mean()) < z * world.control_sigmas[0] / math.sqrt(len(e))


@pytest.mark.parametrize("make", [floor_world, large_world, small_beacons, offset_fov_world])
def test_measurement_residuals_have_the_configured_covariance(make):
    world = make()
    log = simulate(world, np.random.default_rng(5))
    m = log.measurements
    lm = np.array([log.truth.landmarks[int(i)] for i in m.landmark_id])
    z = BearingRangeSensor(log.sensor_offset).h(log.truth.poses[m.pose_index], lm)
    R = log.meas_cov
    if world.sensor.kind == "range":
        e = (m.range - z[:, 0])[:, None]
        sigma = np.sqrt(R[:1, :1].diagonal())
    else:
        e = np.column_stack([m.range - z[:, 0], wrap(m.bearing - z[:, 1])])
        sigma = np.sqrt(R.diagonal())
    assert len(e) > 200
    assert_white(e, sigma, f"{world.name} measurements")


def test_pythonrobotics_declares_true_or_filter_noise():
    world = pythonrobotics_world()
    true = simulate(world, np.random.default_rng(0))
    filt = simulate(world, np.random.default_rng(0), SimConfig(declared_noise="filter"))
    np.testing.assert_allclose(true.control_cov, np.diag([0.5**2, (10 * DEG) ** 2]))
    np.testing.assert_allclose(true.meas_cov, np.diag([0.3**2, (2 * DEG) ** 2]))
    np.testing.assert_allclose(filt.control_cov, np.diag([1.0**2, (20 * DEG) ** 2]))
    np.testing.assert_allclose(filt.meas_cov, np.diag([3.0**2, (10 * DEG) ** 2]))
    assert filt.meta["control_cov_is"] == "filter" and true.meta["meas_cov_is"] == "true"
    np.testing.assert_array_equal(true.controls, filt.controls)  # only the declaration differs
    assert true.meta["control_sigmas_true"] == filt.meta["control_sigmas_true"]


# ------------------------------------------------------------------------------------------
# the sensor: range limit, field of view, offset (vectorised = reference loop)


def reference_visible(world: World, poses: np.ndarray) -> set[tuple[int, int]]:
    """(pose index, landmark id) pairs the sensor sees, one pair at a time with scalar maths."""
    s = world.sensor
    out = set()
    for k in range(s.observe_every, len(poses), s.observe_every):
        x, y, th = poses[k]
        ox, oy, oth = s.offset
        sx = x + math.cos(th) * ox - math.sin(th) * oy
        sy = y + math.sin(th) * ox + math.cos(th) * oy
        for i, (lx, ly) in enumerate(world.landmarks):
            r = math.hypot(lx - sx, ly - sy)
            b = math.remainder(math.atan2(ly - sy, lx - sx) - th - oth, 2 * math.pi)
            if s.min_range <= r <= s.max_range and abs(b) <= s.fov:
                out.add((k, i))
    return out


@pytest.mark.parametrize("make", [offset_fov_world, floor_world, small_beacons])
def test_measurements_are_exactly_the_visible_landmarks(make):
    world = make()
    log = simulate(world, np.random.default_rng(2), SimConfig(sensor_noise=False))
    m = log.measurements
    got = set(zip(m.pose_index.tolist(), m.landmark_id.tolist(), strict=True))
    assert len(got) == len(m)  # one row per (pose, landmark)
    assert got == reference_visible(world, log.truth.poses)
    assert (m.pose_index % world.sensor.observe_every == 0).all() and (m.pose_index > 0).all()
    # the rows are sorted by pose, then by landmark
    key = m.pose_index * (len(world.landmarks) + 1) + m.landmark_id
    assert (np.diff(key) > 0).all()


def test_range_limit_and_fov_hold_for_every_noisy_measurement():
    world = offset_fov_world()
    log = simulate(world, np.random.default_rng(9))
    m = log.measurements
    sp = compose(log.truth.poses[m.pose_index], world.sensor.offset)
    lm = world.landmarks[m.landmark_id]
    d = lm - sp[:, :2]
    r = np.hypot(d[:, 0], d[:, 1])
    b = wrap(np.arctan2(d[:, 1], d[:, 0]) - sp[:, 2])
    assert (r <= 6.0).all() and (r >= 0.5).all() and (np.abs(b) <= 50 * DEG).all()
    assert np.abs(b).max() > 40 * DEG  # the limit is reached, so the check is not vacuous
    assert len(np.unique(m.landmark_id)) > 5


def test_range_only_field_has_nan_bearings_and_sees_every_beacon():
    for n in (1, 7, 40):
        log = simulate(beacon_field(n), np.random.default_rng(n))
        assert log.range_only and np.isnan(log.measurements.bearing).all()
        assert len(log.truth.landmarks) == n
        assert set(log.measurements.landmark_ids) == set(range(n))


# ------------------------------------------------------------------------------------------
# the waypoint controller


def bailey_reference(world: World, poses: np.ndarray) -> np.ndarray:
    """Bailey's compute_steering restated as a plain loop over the *given* true poses: the
    steering commanded at each step from the pose reached."""
    v = world.vehicle
    steer, iwp, out = 0.0, 0, []
    for k in range(len(poses) - 1):
        x, y, th = poses[k]
        if math.hypot(world.waypoints[iwp][0] - x, world.waypoints[iwp][1] - y) < 1.0:
            iwp = (iwp + 1) % len(world.waypoints)
        wx, wy = world.waypoints[iwp]
        err = math.remainder(math.atan2(wy - y, wx - x) - th, 2 * math.pi)
        delta = float(
            np.clip(
                v.steer_gain * err - steer,
                -v.max_steer_rate * world.dt,
                v.max_steer_rate * world.dt,
            )
        )
        steer = float(np.clip(steer + delta, -v.max_steer, v.max_steer))
        out.append(steer)
    return np.array(out)


def check_waypoint_run(world: World, n_loops: int) -> None:
    traj = drive(world, n_loops)
    M = len(world.waypoints)
    np.testing.assert_array_equal(traj.waypoint_order, np.tile(np.arange(M), n_loops))
    assert (np.diff(traj.waypoint_hits) > 0).all()
    d = np.hypot(*(traj.poses[traj.waypoint_hits, :2] - world.waypoints[traj.waypoint_order]).T)
    assert (d < world.controller.at_waypoint).all()
    assert traj.waypoint_hits[-1] == len(traj.commanded)  # stops at the last waypoint
    v = world.vehicle
    steer = traj.commanded[:, 1]
    assert (traj.commanded[:, 0] == v.speed).all()
    assert np.abs(steer).max() <= v.max_steer + 1e-12
    rate = np.abs(np.diff(np.concatenate([[0.0], steer]))) / world.dt
    assert rate.max() <= v.max_steer_rate * (1 + 1e-9)
    assert rate.max() >= 0.99 * v.max_steer_rate  # the rate limit is active somewhere
    np.testing.assert_array_equal(steer, bailey_reference(world, traj.poses))


@pytest.mark.parametrize(
    ("make", "loops"), [(floor_world, 1), (floor_world, 2), (large_world, 1), (small_beacons, 1)]
)
def test_waypoint_controller_visits_every_waypoint_in_order_within_limits(make, loops):
    check_waypoint_run(make(), loops)


def test_waypoint_controller_on_bailey_webmap(shared_data):
    world = webmap_world(shared_data)
    check_waypoint_run(world, 2)
    traj = drive(world)
    assert np.abs(traj.commanded[:, 1]).max() == pytest.approx(30 * DEG)  # Bailey's MAXG reached


def test_unreachable_waypoint_raises_a_clear_error():
    # a waypoint inside the turning circle (radius L / tan 30° ≈ 6.9 m) is orbited for ever
    world = World(
        name="orbit",
        landmarks=np.zeros((0, 2)),
        waypoints=np.array([[0.0, 3.0]]),
        vehicle=Vehicle("ackermann", 3.0, 30 * DEG, 20 * DEG, wheelbase=4.0),
        controller=WaypointFollower(max_steps=3000),
        sensor=SensorSpec("bearing-range", 30.0, 0.1, DEG),
        control_sigmas=(0.3, 3 * DEG),
        dt=0.025,
    )
    with pytest.raises(DatasetError, match=r"orbit.*did not reach waypoint 0"):
        drive(world)


# ------------------------------------------------------------------------------------------
# the built-in worlds


def _inside(points: np.ndarray, w: float, h: float) -> bool:
    return bool((points >= 0).all() and (points[:, 0] <= w).all() and (points[:, 1] <= h).all())


def test_sim_floor_matches_seed_000_table_1():
    log = load("sim-floor")
    world = floor_world()
    assert len(log.truth.landmarks) == 17 and len(world.waypoints) == 18
    assert log.meta["num_waypoints"] == 18 and log.meta["max_range"] == 15.0
    lms = np.array(list(log.truth.landmarks.values()))
    assert _inside(lms, 16, 17) and _inside(log.truth.poses[:, :2], 16, 17)
    assert _inside(world.waypoints, 16, 17)
    np.testing.assert_allclose(log.control_cov, np.diag([0.2**2, (3 * DEG) ** 2]))
    np.testing.assert_allclose(log.meas_cov, np.diag([0.1**2, (1 * DEG) ** 2]))
    assert world.vehicle.max_steer == pytest.approx(25 * DEG)
    assert world.vehicle.max_steer_rate == pytest.approx(15 * DEG)
    # the tour closes: the run ends where it started
    assert np.hypot(*(log.truth.poses[-1, :2] - log.truth.poses[0, :2])) < 1.0
    per_pose = np.bincount(log.measurements.pose_index, minlength=log.num_poses)[1:]
    assert per_pose.min() >= 3  # several features in view at every step


def test_sim_large_matches_seed_000_table_1():
    log = load("sim-large")
    world = large_world()
    assert len(log.truth.landmarks) == 73 and len(world.waypoints) == 79
    assert log.meta["max_range"] == 30.0
    lms = np.array(list(log.truth.landmarks.values()))
    assert _inside(lms, 250, 300) and _inside(log.truth.poses[:, :2], 250, 300)
    span = np.ptp(np.vstack([lms, world.waypoints]), axis=0)
    assert span[0] > 0.9 * 250 and span[1] > 0.9 * 300  # it fills the stated area
    per_pose = np.bincount(log.measurements.pose_index, minlength=log.num_poses)[1:]
    assert per_pose.min() >= 2


def test_sim_pythonrobotics_matches_params():
    log = load("sim-pythonrobotics")
    assert log.num_steps == 500
    np.testing.assert_allclose(log.dt, 0.1)
    lms = np.array(list(log.truth.landmarks.values()))
    np.testing.assert_array_equal(lms, np.array(PYTHONROBOTICS_LANDMARKS))
    traj = drive(pythonrobotics_world())
    moving = traj.commanded[:, 0] > 0
    # (0, 0) while t ≤ 3 s, evaluated at the end of each step; then (1 m/s, 0.1 rad/s)
    t_end = log.times[1:]
    np.testing.assert_array_equal(moving, t_end > 3.0)
    np.testing.assert_array_equal(traj.commanded[moving], [[1.0, 0.1]] * int(moving.sum()))
    m = log.measurements
    assert set(np.unique(m.pose_index)) <= set(range(1, 501))
    assert log.meta["max_range"] == 20.0


def test_sim_webmap_reads_bailey_map(shared_data):
    log = load("sim-webmap", data_dir=shared_data)
    assert len(log.truth.landmarks) == 35 and log.meta["num_waypoints"] == 17
    assert log.meta["fov_half_angle"] == pytest.approx(math.pi / 2)
    assert (log.measurements.pose_index % 8 == 0).all()
    np.testing.assert_allclose(log.dt, 0.025)
    assert log.motion.params["wheelbase"] == 4.0
    np.testing.assert_array_equal(log.initial_pose, [0.0, 0.0, 0.0])


def test_sim_webmap_without_data_raises_data_not_found(tmp_path, monkeypatch):
    monkeypatch.delenv("SLAMKIT_DATA", raising=False)
    with pytest.raises(DataNotFoundError, match=r"example_webmap\.mat"):
        load("sim-webmap", data_dir=tmp_path)
    assert not get("sim-webmap").available(tmp_path)
    assert get("sim-floor").available(tmp_path)


def test_every_simulated_dataset_is_registered_as_simulated():
    for name in ("sim-floor", "sim-large", "sim-pythonrobotics", "sim-webmap", "sim-beacons"):
        assert get(name).kind == "simulated"


# ------------------------------------------------------------------------------------------
# Bailey's map files


def test_bailey_map_round_trip(tmp_path, rng):
    lm, wp = rng.normal(0, 50, (23, 2)), rng.normal(0, 50, (9, 2))
    path = write_bailey_map(tmp_path / "m.mat", lm, wp)
    lm2, wp2 = read_bailey_map(path)
    np.testing.assert_array_equal(lm2, lm)
    np.testing.assert_array_equal(wp2, wp)


def test_bailey_map_reads_the_real_file(shared_data):
    lm, wp = read_bailey_map(shared_data / "bailey_example_webmap" / "example_webmap.mat")
    assert lm.shape == (35, 2) and wp.shape == (17, 2)
    np.testing.assert_array_equal(lm[0], [2.9922, -25.7009])  # the file's first row
    for other in ("example_loop1.mat", "example_loop2.mat", "example_loop902.mat"):
        a, b = read_bailey_map(shared_data / "bailey_example_webmap" / other)
        assert a.ndim == 2 and len(a) > 0 and len(b) > 0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("#type columns rows\nlm 2 2\n1 2\n3 4\n", r"no 'wp' block"),
        ("lm 2 3\n1 2\n3 4\n", r"promises 3 rows"),
        ("lm 2 2\n1 2\n3\nwp 2 1\n0 0\n", r":3: block 'lm' row 1 has 1 values"),
        ("lm 2 1\n1 x\nwp 2 1\n0 0\n", r":2: block 'lm' row 0 is not numeric"),
        ("lm two 1\n1 2\n", r":1: expected a block header"),
        ("lm 2 1\n1 2\nlm 2 1\n1 2\n", r"block 'lm' appears twice"),
        ("lm 3 1\n1 2 3\nwp 2 1\n0 0\n", r"'lm' has 3 columns"),
        ("lm 2 1\n1 nan\nwp 2 1\n0 0\n", r"not finite"),
    ],
)
def test_malformed_bailey_map_gives_dataset_error(tmp_path, text, match):
    path = tmp_path / "bad.mat"
    path.write_text(text)
    with pytest.raises(DatasetError, match=match) as info:
        read_bailey_map(path)
    assert "bad.mat" in str(info.value)


def test_missing_bailey_map_gives_data_not_found(tmp_path):
    with pytest.raises(DataNotFoundError, match="no such"):
        read_bailey_map(tmp_path / "absent.mat")

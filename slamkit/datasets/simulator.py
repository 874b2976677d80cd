"""A seeded, reproducible SLAM simulator: worlds, waypoint following, noisy controls and sensors.

The design follows Tim Bailey's SLAM simulator (the ``frame`` of his EKF-SLAM and FastSLAM
packages, with the configuration values of his example web map):

1. **Truth.** The vehicle follows its waypoints with the *commanded*, noise-free controls: at each
   step the steering is turned towards the current waypoint by at most ``max_steer_rate · dt`` and
   clipped at ``max_steer``; the waypoint switches when the vehicle is within ``at_waypoint`` of it
   (Bailey's ``compute_steering``). The true pose is integrated with the very model the filters use
   (:class:`~slamkit.models.AckermannModel` or :class:`~slamkit.models.UnicycleModel`), so the
   truth obeys the filters' motion model exactly. The true trajectory therefore depends on the world
   only, not on the seed (:func:`drive`).
2. **Recorded controls** are the commanded ones plus zero-mean Gaussian noise ``N(0, Q)`` (Bailey's
   ``add_control_noise``; what odometry reports), plus a constant ``control_bias`` where a world
   has one (PythonRobotics' yaw-rate offset). So ``Log.control_cov`` is exactly the covariance of
   the recorded controls' error, and a filter's model ``x_{k+1} = f(x_k, u_k − w_k)``,
   ``w_k ~ N(0, Q)``, is the truth.
3. **Measurements** are taken every ``observe_every`` steps at the pose reached (Bailey observes
   every 8th control step, PythonRobotics every step), from the sensor at ``pose ⊕ offset``, of
   every landmark whose *true* range is within ``[min_range, max_range]`` and whose true bearing is
   within the field of view ``|b| ≤ fov`` (a half-angle; ``π`` = all round, Bailey's semicircle is
   ``π/2``). Range and bearing get ``N(0, R)`` noise; bearing-range rows carry the true landmark id
   (known association); range-only rows have NaN bearing. A noisy range below zero (true range
   within a few σ of zero) is dropped and counted in ``meta["dropped_negative_ranges"]``.

Randomness comes only from the ``rng`` passed in: first the control noise ``(K, 2)``, then the
measurement noise, so a seed gives bit-identical logs.

The built-in worlds are in :mod:`slamkit.datasets.worlds`; a recorded run's controls replayed
through a landmark map, in :mod:`slamkit.datasets.replay`.

References
----------
T. Bailey, SLAM simulator (``frame.m``, ``compute_steering.m``, ``get_observations.m``), ACFR,
University of Sydney; configuration as redistributed in bushuhui/fastslam ``data/example_webmap.ini``.
A. Sakai et al., PythonRobotics, ``SLAM/FastSLAM1/fast_slam1.py`` (the unicycle set-up).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray, wrap
from slamkit.models import AckermannModel, BearingRangeSensor, UnicycleModel
from slamkit.models.motion import MotionModel
from slamkit.types import IntArray, Log, Measurements, MotionSpec, Truth

__all__ = [
    "OpenLoop",
    "SensorSpec",
    "SimConfig",
    "Trajectory",
    "Vehicle",
    "WaypointFollower",
    "World",
    "drive",
    "simulate",
]

VehicleKind = Literal["ackermann", "unicycle"]
SensorKind = Literal["bearing-range", "range"]
DeclaredNoise = Literal["true", "filter"]


def _fail(world: str, what: str) -> DatasetError:
    return DatasetError(f"world {world!r}: {what}")


@dataclass(frozen=True)
class Vehicle:
    """The simulated vehicle and the limits of its steering.

    Parameters
    ----------
    kind : {"ackermann", "unicycle"}
        ``ackermann``: controls ``(v, α)`` (speed, steering angle), :class:`AckermannModel` with
        ``wheelbase``; ``unicycle``: controls ``(v, ω)``, :class:`UnicycleModel`.
    speed : float
        Commanded speed while following waypoints [m/s] (Bailey's ``V``).
    max_steer : float
        Largest steering angle [rad] (Ackermann, Bailey's ``MAXG``) or yaw rate [rad/s] (unicycle).
    max_steer_rate : float
        Largest change of the steering per second [rad/s] (Bailey's ``RATEG``) or of the yaw rate
        [rad/s²] (unicycle).
    wheelbase : float
        Ackermann wheelbase L [m] (ignored by the unicycle).
    steer_gain : float
        The steering aims at ``steer_gain ×`` the heading error to the waypoint. Bailey aims the
        steering angle at the heading error itself (gain 1, dimensionless); for the unicycle it is a
        yaw-rate gain [1/s].
    """

    kind: VehicleKind
    speed: float
    max_steer: float
    max_steer_rate: float
    wheelbase: float = 4.0
    steer_gain: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("ackermann", "unicycle"):
            raise DatasetError(
                f"vehicle: unknown kind {self.kind!r}; use 'ackermann' or 'unicycle'"
            )
        for name in ("speed", "max_steer", "max_steer_rate", "wheelbase", "steer_gain"):
            if not getattr(self, name) > 0:
                raise DatasetError(f"vehicle: {name} must be positive, got {getattr(self, name)!r}")

    def model(self) -> MotionModel:
        """The motion model the truth is integrated with (and the filters read)."""
        if self.kind == "ackermann":
            return AckermannModel(self.wheelbase)
        return UnicycleModel()

    def motion_spec(self) -> MotionSpec:
        if self.kind == "ackermann":
            return MotionSpec("ackermann", {"wheelbase": self.wheelbase})
        return MotionSpec("velocity")


@dataclass(frozen=True)
class WaypointFollower:
    """Bailey's waypoint controller: steer towards the current waypoint, switch within
    ``at_waypoint`` [m], go round the list ``n_loops`` times, then stop.

    ``max_steps`` guards against a vehicle that can never reach a waypoint (inside its turning
    circle); exceeding it raises :class:`~slamkit.DatasetError`.
    """

    at_waypoint: float = 1.0
    n_loops: int = 1
    max_steps: int = 1_000_000

    def __post_init__(self) -> None:
        if not self.at_waypoint > 0 or self.n_loops < 1 or self.max_steps < 1:
            raise DatasetError(
                "waypoint follower: need at_waypoint > 0, n_loops ≥ 1 and max_steps ≥ 1, got "
                f"{self.at_waypoint!r}, {self.n_loops!r}, {self.max_steps!r}"
            )


@dataclass(frozen=True)
class OpenLoop:
    """A fixed control schedule for ``n_steps`` steps (PythonRobotics' ``calc_input``).

    ``segments`` holds ``(t_start, u_0, u_1)`` in increasing ``t_start``; the control of step k
    (over ``[t_k, t_{k+1}]``) is the segment with the largest ``t_start < t_{k+1}``, i.e. it is
    evaluated at the end of the step, as PythonRobotics evaluates ``calc_input(time)`` after
    ``time += DT``. Before the first segment the control is zero.
    """

    segments: tuple[tuple[float, float, float], ...]
    n_steps: int

    def __post_init__(self) -> None:
        starts = [s[0] for s in self.segments]
        if self.n_steps < 1 or any(len(s) != 3 for s in self.segments):
            raise DatasetError("open loop: need n_steps ≥ 1 and segments of (t_start, u0, u1)")
        if any(b <= a for a, b in itertools.pairwise(starts)):
            raise DatasetError(f"open loop: segment start times must increase, got {starts}")


@dataclass(frozen=True)
class SensorSpec:
    """The landmark sensor.

    Parameters
    ----------
    kind : {"bearing-range", "range"}
    max_range : float
        Landmarks farther than this (true range from the sensor) are not seen [m].
    sigma_range : float
        σ of the range noise [m].
    sigma_bearing : float
        σ of the bearing noise [rad] (unused by a range-only sensor).
    fov : float
        Half-angle of the field of view [rad] about the sensor's heading; ``π`` sees all round.
    min_range : float
        Landmarks nearer than this are not seen [m].
    observe_every : int
        Measure at poses ``observe_every, 2·observe_every, …`` (Bailey: ``DT_OBSERVE/DT_CONTROLS``
        = 8).
    offset : (x, y, θ)
        The sensor's pose in the body frame (``Log.sensor_offset``).
    """

    kind: SensorKind
    max_range: float
    sigma_range: float
    sigma_bearing: float = 0.0
    fov: float = math.pi
    min_range: float = 0.0
    observe_every: int = 1
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.kind not in ("bearing-range", "range"):
            raise DatasetError(
                f"sensor: unknown kind {self.kind!r}; use 'bearing-range' or 'range'"
            )
        if not (self.max_range > self.min_range >= 0):
            raise DatasetError(
                f"sensor: need max_range > min_range ≥ 0, got {self.max_range!r}, {self.min_range!r}"
            )
        if not (0 < self.fov <= math.pi):
            raise DatasetError(f"sensor: fov is a half-angle in (0, π], got {self.fov!r}")
        if self.sigma_range <= 0 or (self.kind == "bearing-range" and self.sigma_bearing <= 0):
            raise DatasetError("sensor: the noise σ of every measured component must be positive")
        if self.observe_every < 1:
            raise DatasetError(f"sensor: observe_every must be ≥ 1, got {self.observe_every!r}")
        object.__setattr__(self, "offset", tuple(float(v) for v in self.offset))

    @property
    def meas_cov(self) -> FloatArray:
        """R of ``(range, bearing)``; a range-only sensor puts 1 in the unused bearing slot."""
        sb = self.sigma_bearing if self.kind == "bearing-range" else 1.0
        return np.diag([self.sigma_range**2, sb**2])


@dataclass(frozen=True, eq=False)
class World:
    """A simulated environment: landmarks, a route, a vehicle, a sensor and the noise.

    Parameters
    ----------
    name : str
        Used as the Log's name (``"sim-floor"``).
    landmarks : (L, 2) array
        Landmark positions [m]; landmark ``i`` has id ``i``.
    waypoints : (M, 2) array
        The route for a :class:`WaypointFollower` (may be empty with :class:`OpenLoop`).
    vehicle, controller, sensor
        See :class:`Vehicle`, :class:`WaypointFollower` / :class:`OpenLoop`, :class:`SensorSpec`.
    control_sigmas : (σ_0, σ_1)
        σ of the noise of the recorded controls (σ_v [m/s], σ_steer [rad] or σ_ω [rad/s]).
    dt : float
        Control period [s].
    initial_pose : (x, y, θ)
        The true start (and the Log's prior mean).
    initial_sigmas : (σ_x, σ_y, σ_θ)
        The Log's prior σ (the prior's mean is the true start).
    control_bias : (b_0, b_1)
        A constant added to every recorded control (PythonRobotics' yaw-rate offset); not in Q.
    filter_control_sigmas, filter_meas_sigmas : optional
        Noise a world's reference filter assumes when it differs from the truth (PythonRobotics
        inflates both); put in ``control_cov``/``meas_cov`` with ``SimConfig(declared_noise=
        "filter")``, always recorded in ``meta``.
    source : str
        Where the layout and values come from.
    """

    name: str
    landmarks: FloatArray
    waypoints: FloatArray
    vehicle: Vehicle
    controller: WaypointFollower | OpenLoop
    sensor: SensorSpec
    control_sigmas: tuple[float, float]
    dt: float
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_sigmas: tuple[float, float, float] = (1e-3, 1e-3, 1e-3)
    control_bias: tuple[float, float] = (0.0, 0.0)
    filter_control_sigmas: tuple[float, float] | None = None
    filter_meas_sigmas: tuple[float, float] | None = None
    source: str = ""

    def __post_init__(self) -> None:
        lm = np.array(self.landmarks, dtype=float).reshape(-1, 2)
        wp = np.array(self.waypoints, dtype=float).reshape(-1, 2)
        for label, arr in (("landmarks", lm), ("waypoints", wp)):
            if not np.isfinite(arr).all():
                raise _fail(self.name, f"{label} must be finite")
            arr.flags.writeable = False
        if isinstance(self.controller, WaypointFollower) and len(wp) == 0:
            raise _fail(self.name, "a waypoint follower needs at least one waypoint")
        if not self.dt > 0:
            raise _fail(self.name, f"dt must be positive, got {self.dt!r}")
        if any(s < 0 for s in self.control_sigmas) or len(self.control_sigmas) != 2:
            raise _fail(self.name, f"control_sigmas must be two σ ≥ 0, got {self.control_sigmas}")
        object.__setattr__(self, "landmarks", lm)
        object.__setattr__(self, "waypoints", wp)
        object.__setattr__(self, "initial_pose", tuple(float(v) for v in self.initial_pose))

    @property
    def control_cov(self) -> FloatArray:
        """Q of the recorded controls (true noise)."""
        return np.diag(np.square(self.control_sigmas))


@dataclass(frozen=True)
class SimConfig:
    """Options of one simulated run.

    control_noise, sensor_noise : bool
        Add the noise (Bailey's ``SWITCH_CONTROL_NOISE``/``SWITCH_SENSOR_NOISE``; the control
        noise includes a world's ``control_bias``). With both off the recorded controls integrate
        to the truth and the measurements are ``h(truth)`` exactly.
    declared_noise : {"true", "filter"}
        What ``control_cov``/``meas_cov`` hold: the true noise (default) or the world's
        ``filter_*_sigmas`` where it has them.
    n_loops : int, optional
        Override the world's number of loops round the waypoints.
    """

    control_noise: bool = True
    sensor_noise: bool = True
    declared_noise: DeclaredNoise = "true"
    n_loops: int | None = None


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The deterministic, noise-free part of a run (:func:`drive`).

    ``poses`` (K+1, 3) are the true poses at ``times`` (K+1,); ``commanded`` (K, 2) the controls
    that drove them; ``waypoint_hits`` (H,) the pose index at which each waypoint switch happened
    and ``waypoint_order`` (H,) which waypoint it was (empty for an open loop).
    """

    times: FloatArray
    poses: FloatArray
    commanded: FloatArray
    waypoint_hits: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    waypoint_order: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))


# --------------------------------------------------------------------------------------------
# the vehicle


def _drive_waypoints(world: World, n_loops: int) -> Trajectory:
    veh = world.vehicle
    ctl = world.controller
    assert isinstance(ctl, WaypointFollower)
    model = veh.model()
    wp = world.waypoints
    dt = world.dt
    max_delta = veh.max_steer_rate * dt
    at2 = ctl.at_waypoint**2
    poses = [np.asarray(world.initial_pose, dtype=float)]
    commanded: list[tuple[float, float]] = []
    hits: list[int] = []
    order: list[int] = []
    iwp, loops_left, steer = 0, n_loops, 0.0
    k = 0
    while True:  # a recursion in time (the controller reads the true pose)
        x, y, th = (float(v) for v in poses[-1])
        wx, wy = wp[iwp]
        if (wx - x) ** 2 + (wy - y) ** 2 < at2:  # Bailey compute_steering: switch waypoint
            hits.append(k)
            order.append(iwp)
            iwp += 1
            if iwp == len(wp):
                loops_left -= 1
                if loops_left == 0:
                    break
                iwp = 0
            wx, wy = wp[iwp]
        if k >= ctl.max_steps:
            raise _fail(
                world.name,
                f"the vehicle did not reach waypoint {iwp} ({wx:.6g}, {wy:.6g}) within "
                f"{ctl.max_steps} steps (inside its turning circle? lower the speed or raise "
                "max_steer)",
            )
        # turn the steering towards the waypoint, rate-limited then clipped (Bailey)
        err = math.remainder(math.atan2(wy - y, wx - x) - th, 2 * math.pi)
        delta = min(max(veh.steer_gain * err - steer, -max_delta), max_delta)
        steer = min(max(steer + delta, -veh.max_steer), veh.max_steer)
        u = (veh.speed, steer)
        commanded.append(u)
        step = (k + 1) * dt - k * dt  # = np.diff(times)[k], the dt the filters read from the Log
        poses.append(model.predict(poses[-1], u, step))
        k += 1
    return Trajectory(
        times=np.arange(len(poses), dtype=np.float64) * dt,
        poses=np.array(poses),
        commanded=np.array(commanded, dtype=float).reshape(-1, 2),
        waypoint_hits=np.array(hits, dtype=np.int64),
        waypoint_order=np.array(order, dtype=np.int64),
    )


def _drive_open_loop(world: World) -> Trajectory:
    ctl = world.controller
    assert isinstance(ctl, OpenLoop)
    dt = world.dt
    t_end = np.arange(1, ctl.n_steps + 1) * dt  # evaluated at t_{k+1}, as PythonRobotics
    starts = np.array([s[0] for s in ctl.segments])
    values = np.array([[0.0, 0.0]] + [[s[1], s[2]] for s in ctl.segments])
    commanded = values[np.searchsorted(starts, t_end, side="left")]
    times = np.arange(ctl.n_steps + 1, dtype=np.float64) * dt
    poses = world.vehicle.model().integrate(world.initial_pose, commanded, np.diff(times))
    return Trajectory(times=times, poses=poses, commanded=commanded)


def drive(world: World, n_loops: int | None = None) -> Trajectory:
    """The true trajectory of ``world``: deterministic, independent of any seed.

    The commanded controls are integrated with the vehicle's motion model one step at a time
    (``model.predict``) over the step durations ``np.diff(times)`` (``times = k · dt``), exactly
    as :meth:`MotionModel.integrate` does with ``Log.dt``, so integrating the commanded controls
    reproduces ``poses`` bit for bit.
    """
    if isinstance(world.controller, OpenLoop):
        return _drive_open_loop(world)
    return _drive_waypoints(world, n_loops or world.controller.n_loops)


# --------------------------------------------------------------------------------------------
# the sensor


def _observe(
    world: World, traj: Trajectory, rng: np.random.Generator | None
) -> tuple[Measurements, int]:
    """Measurements of every visible landmark at every observation pose, vectorised over
    (poses × landmarks); noise from ``rng`` (None: noise-free)."""
    spec = world.sensor
    K = len(traj.poses) - 1
    idx = np.arange(spec.observe_every, K + 1, spec.observe_every, dtype=np.int64)
    lm = world.landmarks
    if len(idx) == 0 or len(lm) == 0:
        return Measurements.empty(), 0
    sensor = BearingRangeSensor(spec.offset)  # its range is RangeSensor's h
    chunk = max(1, 1_000_000 // len(lm))  # bound the (T, L) arrays for large beacon fields
    parts = []
    for lo in range(0, len(idx), chunk):
        z = sensor.h(traj.poses[idx[lo : lo + chunk]][:, None, :], lm[None, :, :])  # (T, L, 2)
        r_true, b_true = z[..., 0], z[..., 1]
        visible = (r_true <= spec.max_range) & (r_true >= spec.min_range)
        visible &= np.abs(b_true) <= spec.fov
        t_c, l_c = np.nonzero(visible)  # row-major: sorted by pose, then landmark id
        parts.append((t_c + lo, l_c, r_true[t_c, l_c], b_true[t_c, l_c]))
    t_i, l_i, r, b_true = (np.concatenate(a) for a in zip(*parts, strict=True))
    if spec.kind == "range":
        b = np.full(len(r), np.nan)
        if rng is not None:
            r = r + spec.sigma_range * rng.standard_normal(len(r))
    else:
        b = b_true
        if rng is not None:
            noise = rng.standard_normal((len(r), 2))
            r = r + spec.sigma_range * noise[:, 0]
            b = wrap(b + spec.sigma_bearing * noise[:, 1])
    keep = r >= 0
    pose_index = idx[t_i][keep]
    meas = Measurements(
        pose_index=pose_index,
        landmark_id=l_i[keep].astype(np.int64),
        range=r[keep],
        bearing=b[keep],
        time=traj.times[pose_index],
        source=world.name,
    )
    return meas, int((~keep).sum())


# --------------------------------------------------------------------------------------------
# the run


def simulate(
    world: World,
    rng: np.random.Generator,
    config: SimConfig | None = None,
    *,
    seed: int | None = None,
    trajectory: Trajectory | None = None,
) -> Log:
    """One simulated run of ``world`` as a :class:`~slamkit.types.Log` with full truth.

    Parameters
    ----------
    world : World
    rng : numpy.random.Generator
        The only source of randomness: control noise ``(K, 2)`` is drawn first, then the
        measurement noise.
    config : SimConfig, optional
    seed : int, optional
        Recorded in ``meta["seed"]`` (the registry passes the seed it built ``rng`` from).
    trajectory : Trajectory, optional
        The result of ``drive(world)``, to skip re-driving in Monte Carlo loops (the truth does
        not depend on the seed).

    Returns
    -------
    Log
        ``controls`` = commanded + ``N(0, Q)`` + ``control_bias``; ``control_cov`` = Q and
        ``meas_cov`` = R, the true noise unless ``config.declared_noise == "filter"``;
        ``truth`` = the true poses at every pose time and the landmarks by id; ``meta`` lists the
        world, the seed, the true and the declared noise, and the waypoint switches.
    """
    config = config or SimConfig()
    traj = trajectory if trajectory is not None else drive(world, config.n_loops)
    K = len(traj.commanded)
    sig = np.asarray(world.control_sigmas, dtype=float)
    controls = traj.commanded
    if config.control_noise:  # Bailey add_control_noise (PythonRobotics adds its bias there too)
        noise = sig * rng.standard_normal((K, 2))
        controls = controls + np.asarray(world.control_bias, dtype=float) + noise
    meas, dropped = _observe(world, traj, rng if config.sensor_noise else None)

    Q_true = world.control_cov
    R_true = world.sensor.meas_cov
    Q, R = Q_true, R_true
    if config.declared_noise == "filter":
        if world.filter_control_sigmas is not None:
            Q = np.diag(np.square(world.filter_control_sigmas))
        if world.filter_meas_sigmas is not None:
            R = np.diag(np.square(world.filter_meas_sigmas))
    elif config.declared_noise != "true":
        raise DatasetError(
            f"simulate: declared_noise must be 'true' or 'filter', got {config.declared_noise!r}"
        )
    spec = world.sensor
    meta: dict[str, Any] = {
        "source": f"simulated: {world.source or world.name}",
        "world": world.name,
        "seed": seed,
        "dt": world.dt,
        "controls": "commanded + N(0, Q_true) + control_bias; the truth follows the commanded "
        "controls (Bailey's simulator)",
        "control_noise": config.control_noise,
        "sensor_noise": config.sensor_noise,
        "control_sigmas_true": list(world.control_sigmas),
        "control_bias": list(world.control_bias),
        "range_sigma_true": spec.sigma_range,
        "bearing_sigma_true": spec.sigma_bearing if spec.kind == "bearing-range" else None,
        "declared_noise": config.declared_noise,
        "control_cov_is": "true" if Q is Q_true else "filter",
        "meas_cov_is": "true" if R is R_true else "filter",
        "filter_control_sigmas": (
            None if world.filter_control_sigmas is None else list(world.filter_control_sigmas)
        ),
        "filter_meas_sigmas": (
            None if world.filter_meas_sigmas is None else list(world.filter_meas_sigmas)
        ),
        "sensor": spec.kind,
        "max_range": spec.max_range,
        "min_range": spec.min_range,
        "fov_half_angle": spec.fov,
        "observe_every": spec.observe_every,
        "vehicle": world.vehicle.kind,
        "speed": world.vehicle.speed,
        "max_steer": world.vehicle.max_steer,
        "max_steer_rate": world.vehicle.max_steer_rate,
        "num_landmarks": len(world.landmarks),
        "num_waypoints": len(world.waypoints),
        "n_loops": (
            None
            if isinstance(world.controller, OpenLoop)
            else config.n_loops or world.controller.n_loops
        ),
        "waypoint_hits": traj.waypoint_hits.tolist(),
        "dropped_negative_ranges": dropped,
    }
    return Log(
        name=world.name,
        times=traj.times,
        controls=controls,
        motion=world.vehicle.motion_spec(),
        control_cov=Q,
        measurements=meas,
        meas_cov=R,
        initial_pose=np.asarray(world.initial_pose),
        initial_cov=np.diag(np.square(world.initial_sigmas)),
        sensor_offset=np.asarray(spec.offset),
        truth=Truth(
            traj.times,
            traj.poses,
            {i: p for i, p in enumerate(world.landmarks)},
            source=world.name,
        ),
        meta=meta,
    )

"""Building a :class:`~slamkit.types.Log` from an ACFR car's recordings: speed and steering on one
clock, laser detections on another, GPS fixes on a third (Victoria Park, Sydney Car Park).

What every ACFR loader shares, and why:

- **Motion**: ``MotionSpec("ackermann", {wheelbase: L, H, a, b})`` (the Hf SLAM paper, eqs. 60-61,
  see :class:`~slamkit.models.motion.AckermannModel`). The pose tracked is the **laser's** position
  (``a`` forward of the rear axle, ``b`` to its left) with the vehicle's heading, as in the
  Hf SLAM paper §4.2 ("the laser range finder and GPS are installed at the front of the vehicle"),
  so the sensor offset is zero and the pose is directly comparable with the GPS.
- **Clocks**: the speed/steering samples are held constant until the next sample (zero-order
  hold). With ``laser_times="insert"`` (default) every scan time becomes a pose, so each
  detection is taken exactly at its pose (no time mismatch); ``"nearest"`` keeps only the input
  times as poses and attaches each detection to the nearest one (``meta['meas_pose_dt_max']``).
  Detections before the first or after the last input sample are dropped (counted in meta).
- **Bearings**: the laser reports bearings in its own frame, ``0..π`` from the vehicle's right to
  its left; the Log holds body-frame bearings ``φ − π/2`` (0 straight ahead, counter-clockwise).
- **Truth**: GPS positions as ``Truth(times, (x, y, NaN))`` (heading unknown); fixes that are not
  finite are dropped, a repeated time stamp keeps the first fix (both counted in meta).
- **Initial pose**: ``frame="gps"`` (default) places the prior in the GPS frame — the position
  is the first GPS fix, the heading the angle that turns the dead-reckoned chord of the first
  ``heading_distance`` metres onto the GPS chord over the same time. ``frame="origin"`` starts at
  the origin, heading 0 (the estimators' own frame; evaluation aligns anyway). The prior's
  covariance is ``initial_sigmas``.
- **Noise**: nothing in the files. ``control_sigmas`` (speed [m/s], steering [rad]) and
  ``meas_sigmas`` (range [m], bearing [rad]) are hand-chosen defaults, not fitted to the GPS;
  each loader exposes them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.datasets.matfile import check_time
from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray, wrap
from slamkit.models.motion import AckermannModel
from slamkit.types import Log, Measurements, MotionSpec, Truth
from slamkit.validation import check_value

__all__ = [
    "SMOOTHER_DEFAULTS",
    "Frame",
    "LaserTimes",
    "VehicleGeometry",
    "build_vehicle_log",
    "check_column",
]

LaserTimes = Literal["insert", "nearest"]
Frame = Literal["gps", "origin"]

#: The smoothers on the ACFR car's runs (Victoria Park, the Car Park), ``benchmarks/
#: bench_realworld.py``'s choices (fixed there before its runs): a pose variable where a scan
#: arrives and at every 40th control step (of 25 ms) between, and a 1 mm / 1 mrad floor on every
#: odometry factor's σ. Their Logs carry them in ``meta["method_defaults"]`` (see
#: :func:`slamkit.experiments.methods.unknown_association_options`). SAM's start is its own
#: default, the estimate of the front end that found the ids (``SamConfig.initial``); the
#: benchmark's growing prefixes reach the same minimum on both runs, later
#: (``benchmarks/results/sam-start.md``).
SMOOTHER_DEFAULTS: dict[str, Any] = {
    "decimation": "measurements",
    "decimate_every": 40,
    "odometry_floor_sigma": 1e-3,
}


@dataclass(frozen=True)
class VehicleGeometry:
    """The ACFR utility car (the Hf SLAM paper, Fig. 7b): wheelbase ``L``, encoder offset ``H`` from
    the centre line, and the laser at ``a`` forward of the rear axle and ``b`` to its left [m]."""

    L: float
    H: float
    a: float
    b: float

    def motion(self) -> MotionSpec:
        return MotionSpec("ackermann", {"wheelbase": self.L, "H": self.H, "a": self.a, "b": self.b})


def check_column(
    source: str, name: str, values: ArrayLike, *, allow_nan: bool = False
) -> FloatArray:
    """A 1-D float column, finite (unless ``allow_nan``); DatasetError naming file, field, row."""
    try:
        arr = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise DatasetError(f"{source}: field '{name}' is not numeric") from None
    if len(arr) == 0:
        raise DatasetError(f"{source}: field '{name}' is empty")
    bad = np.isinf(arr) if allow_nan else ~np.isfinite(arr)
    if bad.any():
        row = int(np.argmax(bad))
        raise DatasetError(
            f"{source}: field '{name}' has a non-finite value in row {row}: {arr[row]}"
        )
    return arr


def _same_length(source: str, **cols: FloatArray) -> None:
    lengths = {k: len(v) for k, v in cols.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"'{k}' {n}" for k, n in lengths.items())
        raise DatasetError(f"{source}: fields must have one row per sample; lengths are {desc}")


def build_vehicle_log(
    *,
    name: str,
    source: str,
    geometry: VehicleGeometry,
    input_time: ArrayLike,
    speed: ArrayLike,
    steering: ArrayLike,
    det_time: ArrayLike,
    det_range: ArrayLike,
    det_bearing_laser: ArrayLike,
    gps_time: ArrayLike | None,
    gps_xy: ArrayLike | None,
    landmarks: dict[int, FloatArray] | None = None,
    control_sigmas: tuple[float, float] = (0.5, 0.05),
    meas_sigmas: tuple[float, float] = (1.0, np.deg2rad(3.0)),
    laser_times: LaserTimes = "insert",
    frame: Frame = "gps",
    heading_distance: float = 10.0,
    initial_sigmas: tuple[float, float, float] = (0.1, 0.1, 0.05),
    meta: dict[str, Any] | None = None,
    sources: dict[str, str] | None = None,
    det_descriptor: ArrayLike | None = None,
) -> Log:
    """The Log of one ACFR run (see the module docstring).

    ``sources`` names the file each field came from (``{"input": ..., "laser": ..., "gps": ...}``)
    for error messages; by default every message names ``source``. ``det_descriptor``, one value
    per detection (Victoria: the trunk's diameter [m]), becomes ``Measurements.descriptor``.
    """
    if frame not in ("gps", "origin"):
        raise DatasetError(f"{source}: frame must be 'gps' or 'origin', got {frame!r}")
    noise = {
        "control_sigmas": control_sigmas,
        "meas_sigmas": meas_sigmas,
        "initial_sigmas": initial_sigmas,
    }
    for what, sigmas in noise.items():
        why = check_value(tuple(sigmas), "sigma")
        if why is not None:
            raise DatasetError(f"{source}: {what} {why}, got {tuple(sigmas)}")
    src = {"input": source, "laser": source, "gps": source, **(sources or {})}
    t_in = check_column(src["input"], "input time", input_time)
    v = check_column(src["input"], "speed", speed)
    alpha = check_column(src["input"], "steering", steering)
    _same_length(src["input"], time=t_in, speed=v, steering=alpha)
    check_time(src["input"], "input time", t_in, strict=True)
    if len(t_in) < 2:
        raise DatasetError(f"{src['input']}: needs at least two speed/steering samples")
    if (np.abs(alpha) >= np.pi / 2).any():
        row = int(np.argmax(np.abs(alpha) >= np.pi / 2))
        raise DatasetError(
            f"{src['input']}: field 'steering' row {row} is {alpha[row]!r} rad, "
            "outside (-π/2, π/2): not radians?"
        )

    if np.size(det_time):
        t_d = check_column(src["laser"], "detection time", det_time)
        r_d = check_column(src["laser"], "range", det_range)
        b_d = check_column(src["laser"], "bearing", det_bearing_laser)
        _same_length(src["laser"], time=t_d, range=r_d, bearing=b_d)
        if det_descriptor is not None:
            d_d = check_column(src["laser"], "descriptor", det_descriptor)
            _same_length(src["laser"], time=t_d, descriptor=d_d)
        check_time(src["laser"], "detection time", t_d, strict=False)
        if (r_d < 0).any():
            row = int(np.argmax(r_d < 0))
            raise DatasetError(f"{src['laser']}: field 'range' row {row} is negative: {r_d[row]}")
    else:
        t_d = r_d = b_d = d_d = np.zeros(0)
    inside = (t_d >= t_in[0]) & (t_d <= t_in[-1])
    dropped = int((~inside).sum())
    t_d, r_d, b_d = t_d[inside], r_d[inside], b_d[inside]
    descriptor = None if det_descriptor is None else d_d[inside]

    out_meta: dict[str, Any] = {
        "source": source,
        "units": "m, rad, s",
        "motion": "ackermann (Hf SLAM paper, eqs. 60-61); pose = laser position, vehicle heading",
        "vehicle": {"L": geometry.L, "H": geometry.H, "a": geometry.a, "b": geometry.b},
        "bearings": "body frame (laser bearing - pi/2)",
        "laser_times": laser_times,
        "detections_outside_inputs": dropped,
        "control_sigmas": list(control_sigmas),
        "meas_sigmas": list(meas_sigmas),
        "noise": "hand-chosen defaults, not fitted",
    }
    if laser_times == "insert":
        times = np.union1d(t_in, np.unique(t_d))
        held = np.searchsorted(t_in, times[:-1], side="right") - 1  # zero-order hold
        controls = np.column_stack([v[held], alpha[held]])
        pose_index = np.searchsorted(times, t_d)
        out_meta["meas_pose_dt_max"] = 0.0
    elif laser_times == "nearest":
        times = t_in
        controls = np.column_stack([v[:-1], alpha[:-1]])
        after = np.clip(np.searchsorted(times, t_d), 1, len(times) - 1)
        before = (t_d - times[after - 1]) <= (times[after] - t_d)
        pose_index = np.where(before, after - 1, after)
        gap = np.abs(t_d - times[pose_index])
        out_meta["meas_pose_dt_max"] = float(gap.max()) if len(gap) else 0.0
    else:
        raise DatasetError(
            f"{source}: laser_times must be 'insert' or 'nearest', got {laser_times!r}"
        )
    order = np.argsort(pose_index, kind="stable")
    meas = Measurements(
        pose_index[order].astype(np.int64),
        np.full(len(t_d), -1, np.int64),
        r_d[order],
        wrap(b_d[order] - np.pi / 2),
        t_d[order],
        source=src["laser"],
        descriptor=None if descriptor is None else descriptor[order],
    )

    truth = None
    motion = geometry.motion()
    x0 = np.zeros(3)
    if gps_time is not None and gps_xy is not None:
        t_g = check_column(src["gps"], "gps time", gps_time)
        xy = np.asarray(gps_xy, dtype=float).reshape(-1, 2)
        gx = check_column(src["gps"], "gps x", xy[:, 0], allow_nan=True)
        gy = check_column(src["gps"], "gps y", xy[:, 1], allow_nan=True)
        _same_length(src["gps"], time=t_g, x=gx, y=gy)
        check_time(src["gps"], "gps time", t_g, strict=False)
        finite = np.isfinite(gx) & np.isfinite(gy)
        first = np.ones(len(t_g), dtype=bool)
        first[1:] = np.diff(t_g) > 0
        keep = finite & first
        out_meta["gps_fixes"] = int(keep.sum())
        out_meta["gps_dropped_nonfinite"] = int((~finite).sum())
        out_meta["gps_dropped_repeated_time"] = int((finite & ~first).sum())
        t_g, gx, gy = t_g[keep], gx[keep], gy[keep]
        if len(t_g) == 0:
            raise DatasetError(f"{src['gps']}: no usable GPS fix")
        gaps = np.diff(t_g)
        out_meta["gps_gaps_over_2s"] = int((gaps > 2.0).sum())
        out_meta["gps_longest_gap_s"] = float(gaps.max()) if len(gaps) else 0.0
        poses = np.column_stack([gx, gy, np.full(len(t_g), np.nan)])
        truth = Truth(t_g, poses, landmarks or {}, source=src["gps"])
        if frame == "gps":
            x0 = _gps_initial_pose(times, controls, motion, t_g, gx, gy, heading_distance)
            out_meta["initial_pose"] = "gps: first fix; heading from the chord of the first "
            out_meta["initial_pose"] += f"{heading_distance} m (dead reckoning vs GPS)"
    elif landmarks:
        truth = Truth(np.zeros(0), np.zeros((0, 3)), landmarks, source=source)
    if frame == "origin" or truth is None or not truth.known.any():
        out_meta["initial_pose"] = "origin"
    out_meta.update(meta or {})
    return Log(
        name=name,
        times=times,
        controls=controls,
        motion=motion,
        control_cov=np.diag(np.square(control_sigmas)),
        measurements=meas,
        meas_cov=np.diag(np.square(meas_sigmas)),
        initial_pose=x0,
        initial_cov=np.diag(np.square(initial_sigmas)),
        truth=truth,
        meta=out_meta,
    )


def _gps_initial_pose(
    times: FloatArray,
    controls: FloatArray,
    motion: MotionSpec,
    t_g: FloatArray,
    gx: FloatArray,
    gy: FloatArray,
    distance: float,
) -> FloatArray:
    """First GPS position; heading that rotates the dead-reckoned chord onto the GPS chord at the
    first GPS fix ``distance`` metres from the start."""
    p0 = np.array([np.interp(times[0], t_g, gx), np.interp(times[0], t_g, gy)])
    far = np.hypot(gx - p0[0], gy - p0[1]) >= distance
    far &= t_g > times[0]
    if not far.any():
        return np.array([p0[0], p0[1], 0.0])
    j = int(np.argmax(far))
    k = int(np.clip(np.searchsorted(times, t_g[j]), 1, len(times) - 1))
    model = AckermannModel(
        motion.params["wheelbase"],
        motion.params.get("H", 0.0),
        motion.params.get("a", 0.0),
        motion.params.get("b", 0.0),
    )
    dr = model.integrate(np.zeros(3), controls[:k], np.diff(times[: k + 1]))
    chord_dr = np.arctan2(dr[-1, 1], dr[-1, 0])
    chord_gps = np.arctan2(gy[j] - p0[1], gx[j] - p0[0])
    return np.array([p0[0], p0[1], float(wrap(chord_gps - chord_dr))])

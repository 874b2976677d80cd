"""Victoria Park (ACFR, Guivant & Nebot): the preprocessed tree detections and the ACFR originals.

Two sources (docs/datasets.md; ``shared/data/victoria_park_acfr``):

- **Preprocessed** (``rfs_slam_preprocessed/``, from kykleung/RFS-SLAM): ``inputs.dat``
  (t [s], speed [m/s], steering [rad]), ``measurements.dat`` (t [s], range [m], bearing [rad] in
  the laser frame ``0..π``, trunk diameter [m]), ``gps.dat`` (t [s], x, y [m], shifted and rotated
  by that converter). One clock: ``t = (ms − 20967) / 1000`` of the ACFR files (checked: the
  inputs are ``aa3_dr.mat`` sample for sample, to 5e-4 m/s and 5e-5 rad).
  :func:`load_victoria_preprocessed`; registered as ``victoria-park``.
- **ACFR originals**: ``aa3_dr.mat`` (``speed`` m/s, ``steering`` rad, ``time`` ms; 25 ms steps),
  ``aa3_gpsx.mat`` (``Lo_m``, ``La_m`` metres east/north, ``timeGps`` ms; the GPS unit failed at
  times: gaps and jumps), the raw laser ``aa3_lsr2.mat`` (``LASER`` N×361 uint16 cm, 0.5° steps,
  > 8000 = no return; ``TLsr`` ms) from which trunks are found by
  :func:`slamkit.datasets.scans.detect_trees`. :func:`load_victoria_acfr` (time in seconds,
  ``ms / 1000``); the laser file is optional (not available here: without it the Log has no
  measurements).

Vehicle (``info.txt``): L = 2.83, H = 0.76, a = 0.95, b = 0.5 m. The laser is at
``a_forward = L + a = 3.78`` m ahead of the rear axle and ``b = 0.5`` m to its left: ``info.txt``'s
``a`` is measured from the *front* axle (the Car Park's drawing of the same car gives a = 3.78).
Decided from the data, without ground truth, by :func:`slamkit.datasets.scans.detection_spread`:
trees placed in the world through a few seconds of rear-axle dead reckoning agree best with the
laser forward of the axle by 3.5-4 m — median spread at 0.5/1/2 s lags 0.15/0.30/0.61 m at
(3.78, 0.5), against 0.21/0.50/1.21 m at (0.95, 0.5), 0.22/0.54/1.34 m at (0.5, 0.95),
0.16/0.34/0.69 m at (3.78, −0.5) and 0.23/0.60/1.51 m at (0, 0); (3.5, 0.5) and (4.0, 0.5) score
within 3 cm of (3.78, 0.5), so the data fix the side and the order of magnitude, the drawing the
value. On the Car Park the same check gives 0.03/0.07/0.19 m at (3.78, 0.5) against
0.17/0.52/1.30 m at (0.95, 0.5) and 0.07/0.21/0.53 m at (3.78, −0.5).
``tests/datasets/test_acfr.py`` re-runs that
comparison. The rear-axle speed correction of the Hf SLAM paper, eq. 61 uses H (the encoder is on
the left rear wheel), done by the motion model.

**GPS jumps** (:func:`gps_jumps`, ``gps_outliers="drop"``, the default of both loaders). The GPS
(4466 fixes, 5 Hz when it has a fix) contains one fix that no vehicle could have produced: at
t = 1223.284 s (``gps.dat``; ``timeGps`` 1244251 ms in ``aa3_gpsx.mat``), 141 m from the fix 2.2 s
before it and 125 m from the fix 4.4 s after it (implied 64 and 28 m/s; the encoder never reads
more than 6.63 m/s), between two gaps of the receiver. Every estimator's error against GPS peaked
at ~137 m there, and that one point alone raised the EKF's RMSE from 2.50 to 3.23 m
(``benchmarks/results/realworld-filters-2026-12-13-gpsclean.md``). The rule is data-only and
decided before looking at any estimate: a fix is dropped when it is farther from *both* of its
neighbours than the vehicle could have driven in the time between at the top speed of its own
encoder (max |speed| in the inputs), plus a tolerance for the GPS's own error (5 m). On this run it
drops exactly that fix for any tolerance from 3 to 96 m (1 m: 4 fixes; 2 m: 2); ``"keep"`` gives the
raw fixes, and the Log's meta records what was found and dropped (``gps_jumps_found``,
``gps_jump_times``, ``gps_dropped_jumps``).

**Steering offset** (``steering_offset``, :mod:`slamkit.datasets.victoria_calibration`). ``0.0``
(the default) keeps the raw steering readings; a float adds that many radians to every reading;
``"laser"`` calibrates the offset from the run's own laser detections and odometry (no GPS: the
same trunk seen 2 s apart must land at the same world place through dead reckoning). On the full
run it gives +5.5 mrad. The idea came from iSAM2's error against the GPS (docs/findings.md); the
value is laser-only. The Log's meta records what was applied (``steering_offset``: ``"none"``,
``"given"`` or ``"laser"``; ``steering_offset_rad``; for ``"laser"`` the calibration table in
``steering_calibration``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np

from slamkit.datasets.matfile import read_mat
from slamkit.datasets.scans import LASER_DELTA, detect_trees
from slamkit.datasets.vehicle_log import (
    SMOOTHER_DEFAULTS,
    Frame,
    LaserTimes,
    VehicleGeometry,
    build_vehicle_log,
    check_column,
)
from slamkit.datasets.victoria_calibration import calibrate_steering, calibrate_steering_and_yaw
from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray
from slamkit.types import Log

__all__ = [
    "GPS_JUMP_TOLERANCE",
    "MAX_STEERING_OFFSET",
    "VICTORIA_VEHICLE",
    "GpsOutliers",
    "SteeringOffset",
    "check_steering_offset",
    "gps_jumps",
    "load_victoria_acfr",
    "load_victoria_preprocessed",
    "read_mat",
    "read_table",
    "read_victoria_laser",
]

#: The laser at L + 0.95 = 3.78 m ahead of the rear axle, 0.5 m left (module docstring).
VICTORIA_VEHICLE = VehicleGeometry(L=2.83, H=0.76, a=2.83 + 0.95, b=0.5)

#: ``"drop"``: remove the GPS fixes :func:`gps_jumps` finds impossible; ``"keep"``: the raw fixes.
GpsOutliers = Literal["drop", "keep"]

#: Allowance for the GPS's own position error in :func:`gps_jumps` [m] (module docstring).
GPS_JUMP_TOLERANCE = 5.0

#: ``0.0``: raw steering; a float: that offset [rad] added to every reading; ``"laser"``:
#: calibrated from the run's laser detections (:func:`~slamkit.datasets.victoria_calibration.
#: calibrate_steering`).
SteeringOffset = float | Literal["laser"]

#: Largest steering offset accepted [rad] (0.1 rad ≈ 5.7°; Victoria's calibration gives 0.0055).
MAX_STEERING_OFFSET = 0.1


#: Largest laser yaw accepted [rad] (0.2 rad ≈ 11°; Victoria's joint calibration gives −0.02).
MAX_LASER_YAW = 0.2


#: Association settings for Victoria's trunk detector: the sensor span the Hf SLAM paper gives for
#: Victoria Park (§4: "limited ... to 30 m for large areas"); the laser's half plane (bearings
#: 0..π in its frame); and no pruning counter: the detector misses trunks in range, so
#: "predicted visible, not seen" is not evidence of a spurious landmark (Montemerlo's counter
#: pruned 447 of 478 iSAM2 landmarks on the first 300 s, ``benchmarks/bench_realworld.py``; with
#: iSAM2's defaults on the full run, 4829 of 4843, and 93 m of error,
#: ``benchmarks/results/victoria-cli-defaults.md``).
ASSOCIATION_DEFAULTS: dict[str, Any] = {
    "assoc_max_range": 30.0,
    "assoc_fov": float(np.pi / 2),
    "assoc_prune": False,
}

#: What Victoria's Logs carry in ``meta["method_defaults"]``: ``slamkit run`` / ``compare`` give
#: each setting to every method that has the option when they choose its association
#: (:func:`slamkit.experiments.methods.unknown_association_options`; ``--set`` overrides). The
#: benchmarks set them themselves. The smoothers' part is
#: :data:`~slamkit.datasets.vehicle_log.SMOOTHER_DEFAULTS`: with a pose per control step (68 889)
#: and no floor, ``run isam2`` took 56 min (its Cholesky stopped at pose 7107 and the run was
#: redone by QR) for 2.081 m, with these 7 min for 2.168 m (with the laser calibration, a pose
#: per step 2.367 m in 54 min, these 2.050 m); SAM from dead reckoning stopped at 73.2 m
#: (``benchmarks/results/victoria-cli-defaults.md``), so it starts from its front
#: end's estimate (``SamConfig.initial``'s default with unknown association).
METHOD_DEFAULTS: dict[str, Any] = {**ASSOCIATION_DEFAULTS, **SMOOTHER_DEFAULTS}


def _check_offset(value: object, where: str, name: str, limit: float) -> float | Literal["laser"]:
    if value == "laser" and isinstance(value, str):
        return "laser"
    if isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(
        value, (bool, np.bool_)
    ):
        x = float(value)
        if np.isfinite(x) and abs(x) <= limit:
            return x
    raise DatasetError(
        f"{where}: {name} must be 'laser' or a finite offset in radians with "
        f"|offset| ≤ {limit:g}, got {value!r}"
    )


def check_steering_offset(value: object, where: str) -> float | Literal["laser"]:
    """``value`` as a :data:`SteeringOffset`; DatasetError saying what is accepted otherwise."""
    return _check_offset(value, where, "steering_offset", MAX_STEERING_OFFSET)


def check_laser_yaw(
    value: object, steer: float | Literal["laser"], where: str
) -> float | Literal["laser"]:
    """``value`` as a laser yaw (``"laser"`` only together with ``steering_offset="laser"``)."""
    yaw = _check_offset(value, where, "laser_yaw", MAX_LASER_YAW)
    if yaw == "laser" and steer != "laser":
        raise DatasetError(
            f"{where}: laser_yaw='laser' is calibrated jointly with the steering "
            "offset; pass steering_offset='laser' too"
        )
    return yaw


def gps_jumps(
    t: FloatArray, xy: FloatArray, v_max: float, tolerance: float = GPS_JUMP_TOLERANCE
) -> np.ndarray:
    """Which GPS fixes are physically impossible: farther from both neighbours than the vehicle
    could have driven.

    Fix ``i`` is flagged when ``|p_i − p_{i−1}| > v_max (t_i − t_{i−1}) + tolerance`` and
    ``|p_{i+1} − p_i| > v_max (t_{i+1} − t_i) + tolerance``, the neighbours being the nearest
    *finite* fixes before and after it. A jump followed by a return is one bad fix; a lasting
    offset (a step in the GPS) fails only one side and is kept. The first and last fix have one
    neighbour, which cannot tell which of the two is wrong, and are never flagged. Non-finite
    fixes are not flagged (the log builder drops them anyway).

    Parameters
    ----------
    t : (M,) array
        Fix times [s], non-decreasing.
    xy : (M, 2) array
        Fix positions [m] (NaN allowed).
    v_max : float
        The vehicle's top speed [m/s]; the loaders use the largest |speed| its encoder recorded.
    tolerance : float
        Allowance for the GPS's own position error [m] (≥ 0).

    Returns
    -------
    (M,) bool array
        True for the fixes to drop.
    """
    t = np.asarray(t, dtype=float)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(t) != len(xy):
        raise DatasetError(f"gps_jumps: {len(t)} times but {len(xy)} positions")
    if not (np.isfinite(v_max) and v_max >= 0 and np.isfinite(tolerance) and tolerance >= 0):
        raise DatasetError(f"gps_jumps: v_max={v_max!r} and tolerance={tolerance!r} must be ≥ 0")
    out = np.zeros(len(t), dtype=bool)
    ok = np.flatnonzero(np.isfinite(xy).all(axis=1) & np.isfinite(t))
    if len(ok) < 2:
        return out
    step = np.linalg.norm(np.diff(xy[ok], axis=0), axis=1)
    bad = step > v_max * np.diff(t[ok]) + tolerance  # segment k joins fixes ok[k], ok[k+1]
    out[ok[1:-1]] = bad[:-1] & bad[1:]  # both sides of an interior fix fail
    return out


def _clean_gps(
    t: FloatArray | None,
    xy: FloatArray | None,
    speed: FloatArray,
    mode: GpsOutliers,
    tolerance: float,
    where: str,
) -> tuple[FloatArray | None, FloatArray | None, dict[str, Any]]:
    """Apply :func:`gps_jumps` with the encoder's top speed; the meta entries that record it."""
    if mode not in ("drop", "keep"):
        raise DatasetError(f"{where}: gps_outliers must be 'drop' or 'keep', got {mode!r}")
    if t is None or xy is None:
        return t, xy, {}
    s = np.abs(np.asarray(speed, dtype=float))
    v_max = float(s[np.isfinite(s)].max()) if np.isfinite(s).any() else 0.0
    jump = gps_jumps(t, xy, v_max, tolerance)
    meta: dict[str, Any] = {
        "gps_outliers": mode,
        "gps_jump_rule": f"farther from both neighbours than {v_max:.2f} m/s (encoder max) × dt "
        f"+ {tolerance:g} m",
        "gps_jumps_found": int(jump.sum()),
        "gps_jump_times": [float(x) for x in np.asarray(t, dtype=float)[jump]],
        "gps_dropped_jumps": int(jump.sum()) if mode == "drop" else 0,
    }
    if mode == "drop":
        t, xy = np.asarray(t, dtype=float)[~jump], np.asarray(xy, dtype=float)[~jump]
    return t, xy, meta


def read_table(path: str | Path, columns: int, what: str = "") -> FloatArray:
    """A whitespace-separated numeric table with exactly ``columns`` numbers per line.

    Raises
    ------
    DatasetError
        Naming the file and the line that is short, long or not numeric.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({exc})") from None
    rows = [ln.split() for ln in text.splitlines()]
    rows = [r for r in rows if r]
    if not rows:
        raise DatasetError(f"{path}: empty file (expected {what or f'{columns} columns'})")
    counts = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
    if (counts != columns).any():
        row = int(np.argmax(counts != columns))
        raise DatasetError(
            f"{path}: row {row} has {counts[row]} numbers, expected {columns}"
            + (f" ({what})" if what else "")
        )
    try:
        return np.array(rows, dtype=float)
    except ValueError:
        for i, r in enumerate(rows):
            try:
                [float(x) for x in r]
            except ValueError:
                raise DatasetError(f"{path}: row {i} is not numeric: {' '.join(r)!r}") from None
        raise


def _noise(kwargs: dict[str, Any]) -> dict[str, Any]:
    allowed = {
        "control_sigmas",
        "meas_sigmas",
        "laser_times",
        "frame",
        "heading_distance",
        "initial_sigmas",
    }
    extra = set(kwargs) - allowed
    if extra:
        raise DatasetError(f"victoria: unknown option(s) {sorted(extra)}; known: {sorted(allowed)}")
    return kwargs


def load_victoria_preprocessed(
    measurements: str | Path,
    inputs: str | Path,
    gps: str | Path | None = None,
    *,
    name: str = "victoria-park",
    min_diameter: float = 0.0,
    laser_times: LaserTimes = "insert",
    frame: Frame = "gps",
    gps_outliers: GpsOutliers = "drop",
    gps_jump_tolerance: float = GPS_JUMP_TOLERANCE,
    steering_offset: SteeringOffset = 0.0,
    laser_yaw: SteeringOffset = 0.0,
    **options: Any,
) -> Log:
    """The preprocessed Victoria Park run (``measurements.dat``, ``inputs.dat``, ``gps.dat``).

    Parameters
    ----------
    min_diameter : float
        Drop detections of trunks thinner than this [m] (0: keep all).
    gps_outliers, gps_jump_tolerance
        ``"drop"`` (default) removes the fixes :func:`gps_jumps` finds impossible (one on this
        run, module docstring), ``"keep"`` gives the raw GPS; the tolerance is in metres.
    steering_offset : float or "laser"
        Added to every steering reading [rad]: ``0.0`` (default) the raw data, a float that
        offset, ``"laser"`` the offset calibrated from this run's detections without the GPS
        (module docstring); recorded in ``meta['steering_offset_rad']``.
    laser_yaw : float or "laser"
        Added to every bearing [rad] (a laser mounted rotated): ``0.0`` (default) none, a float
        that angle, ``"laser"`` calibrated jointly with the steering offset (needs
        ``steering_offset="laser"``; :func:`~slamkit.datasets.victoria_calibration.
        calibrate_steering_and_yaw`); recorded in ``meta['laser_yaw_rad']``.
    laser_times, frame, options
        See :func:`slamkit.datasets.vehicle_log.build_vehicle_log` (``control_sigmas``,
        ``meas_sigmas``, ``heading_distance``, ``initial_sigmas``).

    Raises
    ------
    DatasetError
        For a short, long or non-numeric line (file and row named), a non-finite value, time going
        backwards, a negative range, a steering angle outside (−π/2, π/2), a
        ``steering_offset`` that is neither ``"laser"`` nor a float with |δ| ≤ 0.1 rad, or a
        ``laser_yaw`` that is neither (|ε| ≤ 0.2 rad) or is ``"laser"`` alone.
    """
    steer = check_steering_offset(steering_offset, str(inputs))
    yaw = check_laser_yaw(laser_yaw, steer, str(measurements))
    m = read_table(measurements, 4, "t, range, bearing, diameter")
    u = read_table(inputs, 3, "t, speed, steering")
    g = read_table(gps, 3, "t, x, y") if gps is not None else None
    g_t, g_xy, gps_meta = _clean_gps(
        None if g is None else g[:, 0],
        None if g is None else g[:, 1:3],
        u[:, 1],
        gps_outliers,
        gps_jump_tolerance,
        str(gps),
    )
    ms = str(measurements)
    diam = check_column(ms, "diameter", m[:, 3])
    b = check_column(ms, "bearing", m[:, 2])
    if ((b < -1e-6) | (b > np.pi + 1e-6)).any():
        row = int(np.argmax((b < -1e-6) | (b > np.pi + 1e-6)))
        raise DatasetError(
            f"{ms}: field 'bearing' row {row} is {b[row]!r}, outside the laser's 0..π"
        )
    keep = diam >= min_diameter
    meta = {
        "layout": "rfs-slam preprocessed (measurements.dat, inputs.dat, gps.dat)",
        "clock": "s since ACFR timeGps[0] (ms - 20967) / 1000",
        "min_diameter": min_diameter,
        "detections": int(keep.sum()),
        "detections_thinner_dropped": int((~keep).sum()),
        "diameter_median": float(np.median(diam[keep])) if keep.any() else None,
        "descriptor": "trunk diameter [m]",
        "method_defaults": dict(METHOD_DEFAULTS),
        "files": [str(measurements), str(inputs), str(gps)],
        **gps_meta,
    }
    opts = _noise(options)

    def build(offset: float, eps: float, with_gps: bool, extra: dict[str, Any]) -> Log:
        return build_vehicle_log(
            name=name,
            source=str(Path(measurements).parent),
            geometry=VICTORIA_VEHICLE,
            input_time=u[:, 0],
            speed=u[:, 1],
            steering=u[:, 2] + offset,
            det_time=m[keep, 0],
            det_range=m[keep, 1],
            det_bearing_laser=m[keep, 2] + eps,
            det_descriptor=diam[keep],
            gps_time=g_t if with_gps else None,
            gps_xy=g_xy if with_gps else None,
            laser_times=laser_times,
            frame=frame,
            meta={**meta, **extra},
            sources={"input": str(inputs), "laser": ms, "gps": str(gps)},
            **opts,
        )

    return _steered(steer, yaw, build)


Build = Callable[[float, float, bool, dict[str, Any]], Log]


def _steered(steer: float | Literal["laser"], yaw: float | Literal["laser"], build: Build) -> Log:
    """``build(steering offset, laser yaw, with_gps, extra_meta)`` at the offsets asked for:
    given, or (``"laser"``) calibrated on a GPS-free build of the same run (module docstring)."""
    if steer == "laser" and yaw == "laser":
        joint = calibrate_steering_and_yaw(build(0.0, 0.0, False, {}))  # no GPS passed
        offset, eps = joint.offset, joint.yaw
        extra = {
            "steering_offset": "laser",
            "laser_yaw": "laser",
            "steering_calibration": joint.to_meta(),
        }
    else:
        eps = float(yaw)  # "laser" alone was refused by check_laser_yaw
        extra = {"laser_yaw": "given" if eps != 0.0 else "none"}
        if steer == "laser":
            cal = calibrate_steering(build(0.0, eps, False, {}))  # the GPS is not passed to it
            offset = cal.offset
            extra |= {"steering_offset": "laser", "steering_calibration": cal.to_meta()}
        else:
            offset = steer
            extra["steering_offset"] = "given" if steer != 0.0 else "none"
    return build(offset, eps, True, {**extra, "steering_offset_rad": offset, "laser_yaw_rad": eps})


def read_victoria_laser(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """``aa3_lsr2.mat``: scan times [s] (``TLsr`` ms / 1000) and ranges [m] (``LASER`` cm / 100).

    Raises
    ------
    DatasetError
        For missing fields, a LASER that is not N×361, times that do not match it or go back.
    """
    mat = read_mat(path, ("LASER", "TLsr"))
    laser = np.asarray(mat["LASER"], dtype=float)
    t = check_column(str(path), "TLsr", mat["TLsr"]) / 1000.0
    if laser.ndim != 2 or laser.shape[1] != 361:
        raise DatasetError(f"{path}: field 'LASER' has shape {laser.shape}, expected (N, 361)")
    if len(t) != len(laser):
        raise DatasetError(f"{path}: field 'TLsr' has {len(t)} rows but 'LASER' has {len(laser)}")
    if (np.diff(t) <= 0).any():
        row = int(np.argmax(np.diff(t) <= 0)) + 1
        raise DatasetError(f"{path}: field 'TLsr' time goes backwards at row {row}")
    return t, laser / 100.0


def load_victoria_acfr(
    dr: str | Path,
    gps: str | Path | None = None,
    laser: str | Path | None = None,
    *,
    name: str = "victoria-park-acfr",
    tree_options: dict[str, float] | None = None,
    laser_times: LaserTimes = "insert",
    frame: Frame = "gps",
    gps_outliers: GpsOutliers = "drop",
    gps_jump_tolerance: float = GPS_JUMP_TOLERANCE,
    steering_offset: SteeringOffset = 0.0,
    laser_yaw: SteeringOffset = 0.0,
    **options: Any,
) -> Log:
    """The ACFR originals: ``aa3_dr.mat``, ``aa3_gpsx.mat`` and, if given, ``aa3_lsr2.mat``.

    Trunks are detected in every scan by :func:`~slamkit.datasets.scans.detect_trees` (options in
    ``tree_options``; default ``max_range`` 80 m, the file's no-return level).
    Times are ``ms / 1000`` [s]. GPS: x = ``Lo_m`` (east), y = ``La_m`` (north); impossible
    jumps dropped as in :func:`load_victoria_preprocessed` (``gps_outliers``).
    ``steering_offset`` and ``laser_yaw`` as in :func:`load_victoria_preprocessed`; ``"laser"``
    needs ``laser``.
    """
    steer = check_steering_offset(steering_offset, str(dr))
    yaw = check_laser_yaw(laser_yaw, steer, str(dr))
    if steer == "laser" and laser is None:
        raise DatasetError(
            f"{dr}: steering_offset='laser' calibrates from the laser's trunks; "
            "pass the laser file (aa3_lsr2.mat)"
        )
    d = read_mat(dr, ("speed", "steering", "time"))
    t_in = check_column(str(dr), "time", d["time"]) / 1000.0
    det_t = det_r = det_b = np.zeros(0)
    det_d: FloatArray | None = None
    meta: dict[str, Any] = {
        "layout": "ACFR originals (aa3_dr, aa3_gpsx, aa3_lsr2)",
        "clock": "ms / 1000",
        "laser": "none" if laser is None else str(laser),
    }
    if laser is not None:
        t_scan, ranges = read_victoria_laser(laser)
        opts = {"max_range": 80.0, **(tree_options or {})}
        f = detect_trees(ranges, delta=LASER_DELTA, **opts)
        det_t, det_r, det_b, det_d = t_scan[f.scan], f.range, f.bearing, f.diameter
        meta.update(
            scans=len(t_scan),
            detections=len(f),
            tree_options=opts,
            descriptor="trunk diameter [m]",
            method_defaults=dict(METHOD_DEFAULTS),
        )
    g_t = g_xy = None
    if gps is not None:
        g = read_mat(gps, ("timeGps", "La_m", "Lo_m"))
        g_t = check_column(str(gps), "timeGps", g["timeGps"]) / 1000.0
        g_xy = np.column_stack(
            [
                check_column(str(gps), "Lo_m", g["Lo_m"], allow_nan=True),
                check_column(str(gps), "La_m", g["La_m"], allow_nan=True),
            ]
        )
        if len(g_xy) != len(g_t):
            raise DatasetError(f"{gps}: 'timeGps' has {len(g_t)} rows but 'Lo_m' has {len(g_xy)}")
        g_t, g_xy, gps_meta = _clean_gps(
            g_t,
            g_xy,
            np.asarray(d["speed"], dtype=float).ravel(),
            gps_outliers,
            gps_jump_tolerance,
            str(gps),
        )
        meta.update(gps_meta)
    noise = _noise(options)
    steering = check_column(str(dr), "steering", d["steering"])

    def build(offset: float, eps: float, with_gps: bool, extra: dict[str, Any]) -> Log:
        return build_vehicle_log(
            name=name,
            source=str(dr),
            geometry=VICTORIA_VEHICLE,
            input_time=t_in,
            speed=d["speed"],
            steering=steering + offset,
            det_time=det_t,
            det_range=det_r,
            det_bearing_laser=det_b + eps,
            det_descriptor=det_d,
            gps_time=g_t if with_gps else None,
            gps_xy=g_xy if with_gps else None,
            laser_times=laser_times,
            frame=frame,
            meta={**meta, **extra},
            sources={"input": str(dr), "laser": str(laser), "gps": str(gps)},
            **noise,
        )

    return _steered(steer, yaw, build)

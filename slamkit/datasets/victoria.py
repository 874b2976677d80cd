"""Victoria Park (ACFR, Guivant & Nebot): the preprocessed tree detections and the ACFR originals.

Two sources (DESIGN §5; ``shared/data/victoria_park_acfr``):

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
``tests/test_acfr.py`` re-runs that
comparison. The rear-axle speed correction of seed 000 eq. 61 uses H (the encoder is on the left
rear wheel), done by the motion model.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from slamkit.datasets.matfile import read_mat
from slamkit.datasets.scans import LASER_DELTA, detect_trees
from slamkit.datasets.vehicle_log import (
    Frame,
    LaserTimes,
    VehicleGeometry,
    build_vehicle_log,
    check_column,
)
from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray
from slamkit.types import Log

__all__ = [
    "VICTORIA_VEHICLE",
    "load_victoria_acfr",
    "load_victoria_preprocessed",
    "read_mat",
    "read_table",
    "read_victoria_laser",
]

#: The laser at L + 0.95 = 3.78 m ahead of the rear axle, 0.5 m left (module docstring).
VICTORIA_VEHICLE = VehicleGeometry(L=2.83, H=0.76, a=2.83 + 0.95, b=0.5)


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
    allowed = {"control_sigmas", "meas_sigmas", "laser_times", "frame", "heading_distance",
               "initial_sigmas"}  # fmt: skip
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
    **options: Any,
) -> Log:
    """The preprocessed Victoria Park run (``measurements.dat``, ``inputs.dat``, ``gps.dat``).

    Parameters
    ----------
    min_diameter : float
        Drop detections of trunks thinner than this [m] (0: keep all).
    laser_times, frame, options
        See :func:`slamkit.datasets.vehicle_log.build_vehicle_log` (``control_sigmas``,
        ``meas_sigmas``, ``heading_distance``, ``initial_sigmas``).

    Raises
    ------
    DatasetError
        For a short, long or non-numeric line (file and row named), a non-finite value, time going
        backwards, a negative range or a steering angle outside (−π/2, π/2).
    """
    m = read_table(measurements, 4, "t, range, bearing, diameter")
    u = read_table(inputs, 3, "t, speed, steering")
    g = read_table(gps, 3, "t, x, y") if gps is not None else None
    ms = str(measurements)
    diam = check_column(ms, "diameter", m[:, 3])
    b = check_column(ms, "bearing", m[:, 2])
    if ((b < -1e-6) | (b > np.pi + 1e-6)).any():
        row = int(np.argmax((b < -1e-6) | (b > np.pi + 1e-6)))
        raise DatasetError(f"{ms}: field 'bearing' row {row} is {b[row]!r}, outside the laser's "
                           "0..π")  # fmt: skip
    keep = diam >= min_diameter
    meta = {
        "layout": "rfs-slam preprocessed (measurements.dat, inputs.dat, gps.dat)",
        "clock": "s since ACFR timeGps[0] (ms - 20967) / 1000",
        "min_diameter": min_diameter,
        "detections": int(keep.sum()),
        "detections_thinner_dropped": int((~keep).sum()),
        "diameter_median": float(np.median(diam[keep])) if keep.any() else None,
        "files": [str(measurements), str(inputs), str(gps)],
    }
    return build_vehicle_log(
        name=name,
        source=str(Path(measurements).parent),
        geometry=VICTORIA_VEHICLE,
        input_time=u[:, 0], speed=u[:, 1], steering=u[:, 2],
        det_time=m[keep, 0], det_range=m[keep, 1], det_bearing_laser=m[keep, 2],
        gps_time=None if g is None else g[:, 0],
        gps_xy=None if g is None else g[:, 1:3],
        laser_times=laser_times, frame=frame, meta=meta,
        sources={"input": str(inputs), "laser": ms, "gps": str(gps)},
        **_noise(options),
    )  # fmt: skip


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
    **options: Any,
) -> Log:
    """The ACFR originals: ``aa3_dr.mat``, ``aa3_gpsx.mat`` and, if given, ``aa3_lsr2.mat``.

    Trunks are detected in every scan by :func:`~slamkit.datasets.scans.detect_trees` (options in
    ``tree_options``; default ``max_range`` 80 m, the file's no-return level).
    Times are ``ms / 1000`` [s]. GPS: x = ``Lo_m`` (east), y = ``La_m`` (north).
    """
    d = read_mat(dr, ("speed", "steering", "time"))
    t_in = check_column(str(dr), "time", d["time"]) / 1000.0
    det_t = det_r = det_b = np.zeros(0)
    meta: dict[str, Any] = {"layout": "ACFR originals (aa3_dr, aa3_gpsx, aa3_lsr2)",
                            "clock": "ms / 1000", "laser": "none" if laser is None else str(laser)}  # fmt: skip
    if laser is not None:
        t_scan, ranges = read_victoria_laser(laser)
        opts = {"max_range": 80.0, **(tree_options or {})}
        f = detect_trees(ranges, delta=LASER_DELTA, **opts)
        det_t, det_r, det_b = t_scan[f.scan], f.range, f.bearing
        meta.update(scans=len(t_scan), detections=len(f), tree_options=opts)
    g_t = g_xy = None
    if gps is not None:
        g = read_mat(gps, ("timeGps", "La_m", "Lo_m"))
        g_t = check_column(str(gps), "timeGps", g["timeGps"]) / 1000.0
        g_xy = np.column_stack([
            check_column(str(gps), "Lo_m", g["Lo_m"], allow_nan=True),
            check_column(str(gps), "La_m", g["La_m"], allow_nan=True),
        ])  # fmt: skip
        if len(g_xy) != len(g_t):
            raise DatasetError(f"{gps}: 'timeGps' has {len(g_t)} rows but 'Lo_m' has {len(g_xy)}")
    return build_vehicle_log(
        name=name,
        source=str(dr),
        geometry=VICTORIA_VEHICLE,
        input_time=t_in, speed=d["speed"], steering=d["steering"],
        det_time=det_t, det_range=det_r, det_bearing_laser=det_b,
        gps_time=g_t, gps_xy=g_xy, laser_times=laser_times, frame=frame, meta=meta,
        sources={"input": str(dr), "laser": str(laser), "gps": str(gps)},
        **_noise(options),
    )  # fmt: skip

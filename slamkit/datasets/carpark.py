"""The ACFR Sydney Car Park run (Nebot; the utility car with a SICK laser, reflective beacons, GPS).

Files (``shared/data/sydney_carpark``, docs/datasets.md):

- ``data_set.mat``: ``Velocity``, ``Steering`` [m/s, rad] at ``Time_VS`` (40 Hz, s); ``Laser``
  (586 × 361, m; 81.91 = no return) and ``Intensity`` (non-zero on the reflective beacons) at
  ``TimeLaser``; ``GPSLat``, ``GPSLon`` [m, local north/east] at ``TimeGPS``; ``Sensor``/``Index``
  (the event order: 1 GPS, 2 speed/steering, 3 laser — not needed once every stream has times).
- ``beac_juan3.mat``: ``estbeac`` (15 × 2), the beacons surveyed with kinematic GPS (~2 cm), in the
  GPS frame (x = east = ``GPSLon``, y = north = ``GPSLat``; the GPS track and the beacons cover the
  same area only with this pairing).

Beacons are found in every scan by :func:`slamkit.datasets.scans.detect_beacons` (runs of beams
with non-zero intensity); their ids are unknown (−1) and the surveyed positions are the truth's
landmarks (ids 0..14 in file order), so a method's map can be scored after matching.

Vehicle: L = 2.83, H = 0.76, a = 3.78, b = 0.5 m: the laser 3.78 m ahead of the rear axle, 0.5 m to
the left — the same car as Victoria Park (whose ``info.txt`` measures a = 0.95 from the front
axle; 2.83 + 0.95 = 3.78). The data agree: :func:`~slamkit.datasets.scans.detection_spread` is
smallest near (3.78, 0.5) here too (``tests/datasets/test_acfr.py``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from slamkit.datasets.matfile import read_mat
from slamkit.datasets.scans import LASER_DELTA, detect_beacons
from slamkit.datasets.vehicle_log import (
    SMOOTHER_DEFAULTS,
    Frame,
    LaserTimes,
    VehicleGeometry,
    build_vehicle_log,
)
from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray
from slamkit.types import Log

__all__ = ["CARPARK_VEHICLE", "METHOD_DEFAULTS", "load_carpark", "read_carpark_beacons"]

CARPARK_VEHICLE = VehicleGeometry(L=2.83, H=0.76, a=3.78, b=0.5)

#: What the Car Park's Log carries in ``meta["method_defaults"]`` (``slamkit run`` / ``compare``
#: give each to every method that has the option when they choose its association; ``--set``
#: overrides): ``benchmarks/bench_realworld.py``'s settings for its smoothers, which
#: ``bench_realworld_filters.py`` also gives the unscented filters: no pruning counter, and the
#: smoothers' graph (:data:`~slamkit.datasets.vehicle_log.SMOOTHER_DEFAULTS`). With
#: the counter, iSAM2 pruned 63 of the 70 landmarks it started on the 15 surveyed beacons and
#: rejected 515 of the 961 rows (``benchmarks/results/realworld-2026-12-13-gpsclean.md``): the
#: detector misses beacons in range, so "predicted visible, not seen" removes real ones. The
#: EKF and FastSLAM get no counter either; there the benchmark kept it (and the EKF pruned none).
METHOD_DEFAULTS: dict[str, Any] = {"assoc_prune": False, **SMOOTHER_DEFAULTS}

_FIELDS = (
    "Velocity",
    "Steering",
    "Time_VS",
    "Laser",
    "Intensity",
    "TimeLaser",
    "GPSLat",
    "GPSLon",
    "TimeGPS",
)


def read_carpark_beacons(path: str | Path) -> dict[int, FloatArray]:
    """``beac_juan3.mat``: the surveyed beacons ``{id: (x, y)}``, ids 0.. in file order."""
    b = np.asarray(read_mat(path, ("estbeac",))["estbeac"], dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or len(b) == 0:
        raise DatasetError(f"{path}: field 'estbeac' has shape {b.shape}, expected (N, 2)")
    if not np.isfinite(b).all():
        row = int(np.argwhere(~np.isfinite(b))[0][0])
        raise DatasetError(f"{path}: field 'estbeac' has a non-finite value in row {row}")
    return {i: b[i] for i in range(len(b))}


def load_carpark(
    data_set: str | Path,
    beacons: str | Path | None = None,
    *,
    name: str = "carpark",
    beacon_options: dict[str, float] | None = None,
    laser_times: LaserTimes = "insert",
    frame: Frame = "gps",
    **options: Any,
) -> Log:
    """The Car Park run as a bearing-range :class:`Log` with unknown associations.

    ``beacon_options`` go to :func:`~slamkit.datasets.scans.detect_beacons`; the remaining
    options to :func:`~slamkit.datasets.vehicle_log.build_vehicle_log` (``control_sigmas``,
    ``meas_sigmas``, ``heading_distance``, ``initial_sigmas``).

    Raises
    ------
    DatasetError
        For a missing field (the file's fields listed), Laser/Intensity/TimeLaser that disagree in
        size, non-finite values or times going backwards (file, field and row named).
    """
    d = read_mat(data_set, _FIELDS)
    src = str(data_set)
    laser = np.asarray(d["Laser"], dtype=float)
    inten = np.asarray(d["Intensity"])
    t_scan = np.asarray(d["TimeLaser"], dtype=float).ravel()
    if laser.ndim != 2 or laser.shape[1] != 361:
        raise DatasetError(f"{src}: field 'Laser' has shape {laser.shape}, expected (N, 361)")
    if inten.shape != laser.shape:
        raise DatasetError(
            f"{src}: field 'Intensity' has shape {inten.shape}, 'Laser' {laser.shape}"
        )
    if len(t_scan) != len(laser):
        raise DatasetError(f"{src}: field 'TimeLaser' has {len(t_scan)} rows, 'Laser' {len(laser)}")
    if np.isnan(laser).any():
        row = int(np.argwhere(np.isnan(laser))[0][0])
        raise DatasetError(f"{src}: field 'Laser' has a NaN in row {row}")
    opts = {"max_range": 81.0, **(beacon_options or {})}
    f = detect_beacons(laser, inten, delta=LASER_DELTA, **opts)
    landmarks = read_carpark_beacons(beacons) if beacons is not None else None
    meta = {
        "layout": "ACFR car park (data_set.mat, beac_juan3.mat)",
        "scans": len(laser),
        "scans_with_beacons": len(np.unique(f.scan)),
        "detections": len(f),
        "beacon_options": opts,
        "surveyed_beacons": 0 if landmarks is None else len(landmarks),
        "files": [src, str(beacons)],
        "method_defaults": dict(METHOD_DEFAULTS),
    }
    return build_vehicle_log(
        name=name,
        source=src,
        geometry=CARPARK_VEHICLE,
        input_time=np.asarray(d["Time_VS"], dtype=float).ravel(),
        speed=d["Velocity"],
        steering=d["Steering"],
        det_time=t_scan[f.scan] if len(f) else np.zeros(0),
        det_range=f.range,
        det_bearing_laser=f.bearing,
        gps_time=np.asarray(d["TimeGPS"], dtype=float).ravel(),
        gps_xy=np.column_stack(
            [np.asarray(d["GPSLon"], float).ravel(), np.asarray(d["GPSLat"], float).ravel()]
        )
        if np.size(d["GPSLon"]) == np.size(d["GPSLat"])
        else _mismatch(src),
        landmarks=landmarks,
        laser_times=laser_times,
        frame=frame,
        meta=meta,
        **options,
    )


def _mismatch(src: str) -> FloatArray:
    raise DatasetError(f"{src}: fields 'GPSLon' and 'GPSLat' differ in length")

"""ACFR recorded datasets: registration of ``victoria-park`` (the preprocessed tree detections with
GPS, :mod:`slamkit.datasets.victoria`) and ``carpark`` (the Sydney Car Park with beacon detections
from the laser intensity, :mod:`slamkit.datasets.carpark`). Both read from the shared data folder
(``--data-dir`` or ``$SLAMKIT_DATA``); ``victoria-park-gtsam`` is registered in
:mod:`slamkit.datasets.builtin`."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from slamkit.datasets.registry import DatasetInfo, find_data_file, register
from slamkit.errors import DatasetError
from slamkit.types import Log
from slamkit.validation import bound_text, check_value

__all__ = [
    "CARPARK_FILES",
    "CARPARK_OPTIONS",
    "NOISE_OPTIONS",
    "VICTORIA_FILES",
    "VICTORIA_OPTIONS",
    "noise_options",
    "victoria_options",
]

VICTORIA_FILES = (
    "victoria_park_acfr/rfs_slam_preprocessed/measurements.dat",
    "victoria_park_acfr/rfs_slam_preprocessed/inputs.dat",
    "victoria_park_acfr/rfs_slam_preprocessed/gps.dat",
)
CARPARK_FILES = ("sydney_carpark/data_set.mat", "sydney_carpark/beac_juan3.mat")

_VICTORIA_HOW = (
    "The preprocessed Victoria Park files (measurements.dat, inputs.dat, gps.dat) are in "
    "github.com/kykleung/RFS-SLAM under data/VictoriaPark/; put them in "
    "victoria_park_acfr/rfs_slam_preprocessed/."
)
_CARPARK_HOW = (
    "The ACFR Car Park files data_set.mat and beac_juan3.mat (Nebot's Sydney car park run) go in "
    "sydney_carpark/."
)


#: The noise every ACFR vehicle Log states (:func:`~slamkit.datasets.vehicle_log.build_vehicle_log`;
#: the files carry none, the loaders' defaults are hand-chosen), e.g. the σ a truth-free
#: ``slamkit noise-fit`` finds.
NOISE_OPTIONS = {
    "control_sigmas": "σ of speed [m/s] and steering [rad], as 'S,A' (default the loader's, "
    "meta['control_sigmas'])",
    "meas_sigmas": "σ of range [m] and bearing [rad], as 'R,B' (default the loader's, "
    "meta['meas_sigmas'])",
}

#: ``victoria-park``'s loader options (``--dataset-option KEY=VALUE``), passed to
#: :func:`~slamkit.datasets.victoria.load_victoria_preprocessed`.
VICTORIA_OPTIONS = {
    **NOISE_OPTIONS,
    "steering_offset": "added to every steering reading: 'laser' (calibrated from the run's own "
    "detections, no GPS) or radians (default 0: the raw data)",
    "laser_yaw": "added to every bearing [rad] (a rotated laser), or 'laser': calibrated jointly "
    "with steering_offset=laser from the run's own detections, no GPS (default 0)",
    "min_diameter": "drop detections of trunks thinner than this [m] (default 0: keep all)",
    "gps_outliers": "'drop' (default) the impossible GPS fixes, or 'keep' the raw GPS",
}


def _float_option(dataset: str, key: str, value: str) -> float:
    try:
        out = float(value)
    except ValueError:
        raise DatasetError(f"dataset {dataset!r}: option {key}={value!r} is not a number") from None
    if not math.isfinite(out):
        raise DatasetError(f"dataset {dataset!r}: option {key}={value!r} is not finite")
    return out


#: ``carpark``'s loader options.
CARPARK_OPTIONS = dict(NOISE_OPTIONS)


def noise_options(dataset: str, options: dict[str, str]) -> dict[str, Any]:
    """The string ``options`` of :data:`NOISE_OPTIONS` as the loader's keyword arguments: two
    σ each, within the ``sigma`` bound (:func:`~slamkit.validation.check_value`: squared into
    the Log's covariances, they must stay finite)."""
    out: dict[str, Any] = {}
    for key in NOISE_OPTIONS:
        if key not in options:
            continue
        parts = options[key].split(",")
        values = tuple(_float_option(dataset, key, v.strip()) for v in parts)
        why = check_value(values, "sigma")
        if len(values) != 2 or why is not None:
            raise DatasetError(
                f"dataset {dataset!r}: option {key} takes two σ as 'A,B', each "
                f"{bound_text('sigma')}, got {options[key]!r}"
            )
        out[key] = values
    return out


def victoria_options(dataset: str, options: dict[str, str]) -> dict[str, Any]:
    """The string ``options`` of :data:`VICTORIA_OPTIONS` as the loader's keyword arguments."""
    out: dict[str, Any] = noise_options(dataset, options)
    if "steering_offset" in options:
        v = options["steering_offset"]
        out["steering_offset"] = v if v == "laser" else _float_option(dataset, "steering_offset", v)
    if "laser_yaw" in options:
        v = options["laser_yaw"]
        out["laser_yaw"] = v if v == "laser" else _float_option(dataset, "laser_yaw", v)
    if "min_diameter" in options:
        out["min_diameter"] = _float_option(dataset, "min_diameter", options["min_diameter"])
        if out["min_diameter"] < 0:
            raise DatasetError(
                f"dataset {dataset!r}: option min_diameter must be ≥ 0 [m], got "
                f"{options['min_diameter']!r}"
            )
    if "gps_outliers" in options:
        if options["gps_outliers"] not in ("drop", "keep"):
            raise DatasetError(
                f"dataset {dataset!r}: option gps_outliers must be 'drop' or "
                f"'keep', got {options['gps_outliers']!r}"
            )
        out["gps_outliers"] = options["gps_outliers"]
    return out


def _victoria_files(dataset: str, data_dir: Path | None) -> list[Path]:
    return [
        find_data_file(f, data_dir, dataset=dataset, how_to_get=_VICTORIA_HOW)
        for f in VICTORIA_FILES
    ]


def _victoria(data_dir: Path | None, seed: int | None, **options: str) -> Log:
    from slamkit.datasets.victoria import load_victoria_preprocessed

    kw = victoria_options("victoria-park", options)
    return load_victoria_preprocessed(
        *_victoria_files("victoria-park", data_dir), name="victoria-park", **kw
    )


def _victoria_steer(data_dir: Path | None, seed: int | None) -> Log:
    """``victoria-park`` with ``steering_offset="laser"`` (kept as a name of its own for sweeps
    that predate the dataset options)."""
    from slamkit.datasets.victoria import load_victoria_preprocessed

    return load_victoria_preprocessed(
        *_victoria_files("victoria-park-steer", data_dir),
        name="victoria-park-steer",
        steering_offset="laser",
    )


def _carpark(data_dir: Path | None, seed: int | None, **options: str) -> Log:
    from slamkit.datasets.carpark import load_carpark

    kw = noise_options("carpark", options)
    d, b = (
        find_data_file(f, data_dir, dataset="carpark", how_to_get=_CARPARK_HOW)
        for f in CARPARK_FILES
    )
    return load_carpark(d, b, name="carpark", **kw)


register(
    DatasetInfo(
        name="victoria-park",
        kind="real",
        description="Victoria Park (ACFR): Ackermann speed/steering, laser tree detections "
        "(ids unknown), GPS truth",
        size="68889 poses (61945 inputs + scan times), 52966 detections, 4465 GPS fixes (4466 raw; one impossible jump dropped), 1549 s",
        source="shared/data: victoria_park_acfr/rfs_slam_preprocessed (kykleung/RFS-SLAM)",
        loader=_victoria,
        needs=VICTORIA_FILES,
        how_to_get=_VICTORIA_HOW,
        options=VICTORIA_OPTIONS,
    )
)

register(
    DatasetInfo(
        name="victoria-park-steer",
        kind="real",
        description="victoria-park with the steering-encoder offset calibrated from its own "
        "laser detections, no GPS (+5.5 mrad; meta['steering_offset_rad'])",
        size="as victoria-park",
        source="shared/data: victoria_park_acfr/rfs_slam_preprocessed (kykleung/RFS-SLAM)",
        loader=_victoria_steer,
        needs=VICTORIA_FILES,
        how_to_get=_VICTORIA_HOW,
    )
)

register(
    DatasetInfo(
        name="carpark",
        kind="real",
        description="Sydney Car Park (ACFR): Ackermann speed/steering, beacon detections from "
        "laser intensity (ids unknown), GPS truth, 15 surveyed beacons",
        size="5486 poses (5001 inputs + scan times), 961 detections, 626 GPS fixes, 125 s",
        source="shared/data: sydney_carpark (data_set.mat, beac_juan3.mat)",
        loader=_carpark,
        needs=CARPARK_FILES,
        how_to_get=_CARPARK_HOW,
        options=CARPARK_OPTIONS,
    )
)

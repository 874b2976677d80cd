"""Converters from recorded sources to a Log, by name: what ``slamkit convert SOURCE PATH...``
runs. Each takes the input path(s) and keyword options and returns a :class:`~slamkit.types.Log`.

- ``cmu``: Djugash-layout ``.mat`` (CMU Plaza1/2, Gesling1-3, UAH WiFi with ``DR_PROC``)
- ``victoria-pre``: Victoria Park, preprocessed: measurements.dat inputs.dat gps.dat
- ``victoria-acfr``: Victoria Park, ACFR originals: aa3_dr.mat aa3_gpsx.mat (no laser)
- ``victoria-acfr-laser``: the same with aa3_lsr2.mat (trees detected in the raw scans)
- ``victoria-gtsam``: GTSAM's victoria_park.txt (odometry + bearing-range, ids given)
- ``carpark``: Sydney Car Park: data_set.mat beac_juan3.mat
- ``pyfg``: a 2-D PyFG file (PyFactorGraph / CORA), vertex values read as truth unless they are
  the dead reckoning (:func:`slamkit.datasets.pyfg.read_pyfg`)
- ``g2o``: a planar g2o file, vertex values taken as the initial estimate (no truth)
  (:func:`slamkit.datasets.g2o.read_g2o`)

:func:`convert` runs one and writes the Log (``Log.save``); each reader is imported when its
converter runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from slamkit.errors import DatasetError

if TYPE_CHECKING:
    from slamkit.types import Log

__all__ = ["CONVERTERS", "Converter", "convert"]


@dataclass(frozen=True)
class Converter:
    """``run(paths, name) -> Log``; ``inputs`` names the files expected, in order (``[..]`` for
    optional ones)."""

    name: str
    description: str
    inputs: tuple[str, ...]
    run: Callable[[list[Path], str | None], Log]


def _count(source: str, paths: list[Path], lo: int, hi: int, inputs: tuple[str, ...]) -> None:
    if not lo <= len(paths) <= hi:
        raise DatasetError(
            f"convert {source}: expected {lo}..{hi} input file(s) ({' '.join(inputs)}), "
            f"got {len(paths)}"
        )


def _cmu(paths: list[Path], name: str | None) -> Log:
    from slamkit.datasets.cmu import load_cmu

    return load_cmu(paths[0], name=name)


def _victoria_pre(paths: list[Path], name: str | None) -> Log:
    from slamkit.datasets.victoria import load_victoria_preprocessed

    _count("victoria-pre", paths, 2, 3, _INPUTS["victoria-pre"])
    return load_victoria_preprocessed(
        paths[0], paths[1], paths[2] if len(paths) > 2 else None, name=name or "victoria-park"
    )


def _victoria_acfr(paths: list[Path], name: str | None) -> Log:
    from slamkit.datasets.victoria import load_victoria_acfr

    _count("victoria-acfr", paths, 1, 3, _INPUTS["victoria-acfr-laser"])
    rest = [*paths[1:], None, None]
    return load_victoria_acfr(paths[0], rest[0], rest[1], name=name or "victoria-park-acfr")


def _victoria_gtsam(paths: list[Path], name: str | None) -> Log:
    from slamkit.datasets.victoria_gtsam import load_victoria_gtsam

    _count("victoria-gtsam", paths, 0, 1, _INPUTS["victoria-gtsam"])
    log = load_victoria_gtsam(paths[0] if paths else None)
    return log if name is None else log.replace(name=name)


def _carpark(paths: list[Path], name: str | None) -> Log:
    from slamkit.datasets.carpark import load_carpark

    _count("carpark", paths, 1, 2, _INPUTS["carpark"])
    return load_carpark(paths[0], paths[1] if len(paths) > 1 else None, name=name or "carpark")


def _pyfg(paths: list[Path], name: str | None) -> Log:
    from slamkit.datasets.pyfg import read_pyfg

    _count("pyfg", paths, 1, 1, _INPUTS["pyfg"])
    return read_pyfg(paths[0], name=name)


def _g2o(paths: list[Path], name: str | None) -> Log:
    from slamkit.datasets.g2o import read_g2o

    _count("g2o", paths, 1, 1, _INPUTS["g2o"])
    return read_g2o(paths[0], name=name)


#: The files each converter takes, in order (``slamkit convert`` wants exactly these; the
#: functions also accept the shorter forms their docstrings name).
_INPUTS: dict[str, tuple[str, ...]] = {
    "victoria-pre": ("measurements.dat", "inputs.dat", "gps.dat"),
    "victoria-acfr": ("aa3_dr.mat", "aa3_gpsx.mat"),
    "victoria-acfr-laser": ("aa3_dr.mat", "aa3_gpsx.mat", "aa3_lsr2.mat"),
    "victoria-gtsam": ("victoria_park.txt",),
    "carpark": ("data_set.mat", "beac_juan3.mat"),
    "pyfg": ("FILE.pyfg",),
    "g2o": ("FILE.g2o",),
}

CONVERTERS: dict[str, Converter] = {
    "cmu": Converter(
        "cmu",
        "Djugash-layout .mat (CMU Plaza, Gesling1-3, UAH WiFi with DR_PROC)",
        ("FILE.mat",),
        _cmu,
    ),
    "victoria-pre": Converter(
        "victoria-pre",
        "Victoria Park, preprocessed tree detections (kykleung/RFS-SLAM) with GPS",
        _INPUTS["victoria-pre"],
        _victoria_pre,
    ),
    "victoria-acfr": Converter(
        "victoria-acfr",
        "Victoria Park, ACFR originals without the laser (odometry + GPS, no measurements)",
        _INPUTS["victoria-acfr"],
        _victoria_acfr,
    ),
    "victoria-acfr-laser": Converter(
        "victoria-acfr-laser",
        "Victoria Park, ACFR originals with the raw laser: trees detected in every scan",
        _INPUTS["victoria-acfr-laser"],
        _victoria_acfr,
    ),
    "victoria-gtsam": Converter(
        "victoria-gtsam",
        "GTSAM's victoria_park.txt (default: the copy in the gtsam wheel)",
        _INPUTS["victoria-gtsam"],
        _victoria_gtsam,
    ),
    "carpark": Converter(
        "carpark",
        "Sydney Car Park: beacon detections from laser intensity, GPS, surveyed beacons",
        _INPUTS["carpark"],
        _carpark,
    ),
    "pyfg": Converter(
        "pyfg",
        "a 2-D PyFG file (PyFactorGraph, CORA): odometry, ranges, points; truth from the vertices",
        _INPUTS["pyfg"],
        _pyfg,
    ),
    "g2o": Converter(
        "g2o",
        "a planar g2o file: EDGE_SE2 odometry, EDGE_SE2_XY points (vertices: initial estimate)",
        _INPUTS["g2o"],
        _g2o,
    ),
}


def convert(
    source: str, paths: list[str | Path], output: str | Path, name: str | None = None
) -> tuple[Log, Path]:
    """Convert the input files ``paths`` (those :attr:`Converter.inputs` names, in that order)
    of the recorded ``source`` to a Log, write it to ``output`` and return both.

    Raises
    ------
    DatasetError
        For an unknown source, or a number of inputs other than the converter takes (and
        whatever its reader raises for a missing or malformed file).
    """
    conv = CONVERTERS.get(source)
    if conv is None:
        raise DatasetError(f"convert: unknown source {source!r}; sources: {', '.join(CONVERTERS)}")
    if len(paths) != len(conv.inputs):
        raise DatasetError(
            f"convert {conv.name} takes {len(conv.inputs)} input(s): {' '.join(conv.inputs)}"
        )
    log = conv.run([Path(p) for p in paths], name)
    return log, log.save(output)

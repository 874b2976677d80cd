"""Converters from recorded sources to a Log, by name: what ``slamkit convert SOURCE PATH...``
runs. Each takes the input path(s) and :class:`ReadOptions` and returns a
:class:`~slamkit.types.Log`.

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

:func:`convert` runs one and writes the Log with :func:`write_log`: a Log ``.npz``
(``Log.save``), a PyFG file (:func:`~slamkit.datasets.pyfg.write_pyfg`) or a g2o file
(:func:`~slamkit.datasets.g2o.write_g2o`), by the output's suffix or ``to``; ``slamkit export``
writes any dataset's Log the same way. Each reader and writer is imported when it runs.

Rows a loader leaves out are counted in the Log's meta (:data:`DROP_COUNTS`; a graph file read
leniently, ``meta["dropped"]``); :func:`dropped_rows` reads them back, the command line warns
with the counts, and ``strict`` makes them an error. The rows left out: CMU ranges outside the
run's time span (they attach to no pose), ACFR detections outside the inputs' time span and GPS
fixes that are not finite, repeat a time or (Victoria) jump impossibly, and records of a graph
file that have no place in a Log.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal, NamedTuple, get_args

from slamkit.errors import DatasetError

if TYPE_CHECKING:
    from slamkit.types import Log

__all__ = [
    "CONVERTERS",
    "DROP_COUNTS",
    "FORMATS",
    "Conversion",
    "Converter",
    "Dropped",
    "ReadOptions",
    "check_output",
    "convert",
    "dropped_rows",
    "write_log",
]

#: What the vertex values of a graph file are (:func:`~slamkit.datasets.graph_text.graph_to_log`)
Truth = Literal["auto", "vertices", "landmarks", "none"]
#: The vertex values a graph file is written with
Vertices = Literal["auto", "truth", "dead-reckoning"]
#: The files :func:`write_log` writes, by suffix
Format = Literal["npz", "pyfg", "g2o"]
FORMATS: tuple[str, ...] = get_args(Format)
_BY_SUFFIX: dict[str, Format] = {"npz": "npz", "pyfg": "pyfg", "g2o": "g2o"}
TRUTH_MODES: tuple[str, ...] = get_args(Truth)
VERTICES: tuple[str, ...] = get_args(Vertices)


@dataclass(frozen=True)
class ReadOptions:
    """How a graph file (``pyfg``, ``g2o``) is read; other sources take none of these.

    truth : {"auto", "vertices", "landmarks", "none"}, optional
        What the vertex values are (default: each reader's, ``auto`` for PyFG, ``none`` for
        g2o).
    robot : str, optional
        The robot's letter in a multi-robot PyFG file.
    lenient : bool
        Drop the records a Log cannot carry (counted in ``meta["dropped"]``) instead of refusing
        the file (the readers' ``strict=False``).
    """

    truth: Truth | None = None
    robot: str | None = None
    lenient: bool = False

    def given(self) -> list[str]:
        """The options set, as the command line names them."""
        named = {"--truth": self.truth, "--robot": self.robot, "--lenient": self.lenient or None}
        return [flag for flag, value in named.items() if value is not None]


_NONE = ReadOptions()


@dataclass(frozen=True)
class Converter:
    """``run(paths, name, options) -> Log``; ``inputs`` names the files expected, in order
    (``[..]`` for optional ones); ``options`` which :class:`ReadOptions` it takes."""

    name: str
    description: str
    inputs: tuple[str, ...]
    run: Callable[[list[Path], str | None, ReadOptions], Log]
    options: tuple[str, ...] = field(default=())


def _count(source: str, paths: list[Path], lo: int, hi: int, inputs: tuple[str, ...]) -> None:
    if not lo <= len(paths) <= hi:
        raise DatasetError(
            f"convert {source}: expected {lo}..{hi} input file(s) ({' '.join(inputs)}), "
            f"got {len(paths)}"
        )


def _cmu(paths: list[Path], name: str | None, opts: ReadOptions = _NONE) -> Log:
    from slamkit.datasets.cmu import load_cmu

    return load_cmu(paths[0], name=name)


def _victoria_pre(paths: list[Path], name: str | None, opts: ReadOptions = _NONE) -> Log:
    from slamkit.datasets.victoria import load_victoria_preprocessed

    _count("victoria-pre", paths, 2, 3, _INPUTS["victoria-pre"])
    return load_victoria_preprocessed(
        paths[0], paths[1], paths[2] if len(paths) > 2 else None, name=name or "victoria-park"
    )


def _victoria_acfr(paths: list[Path], name: str | None, opts: ReadOptions = _NONE) -> Log:
    from slamkit.datasets.victoria import load_victoria_acfr

    _count("victoria-acfr", paths, 1, 3, _INPUTS["victoria-acfr-laser"])
    rest = [*paths[1:], None, None]
    return load_victoria_acfr(paths[0], rest[0], rest[1], name=name or "victoria-park-acfr")


def _victoria_gtsam(paths: list[Path], name: str | None, opts: ReadOptions = _NONE) -> Log:
    from slamkit.datasets.victoria_gtsam import load_victoria_gtsam

    _count("victoria-gtsam", paths, 0, 1, _INPUTS["victoria-gtsam"])
    log = load_victoria_gtsam(paths[0] if paths else None)
    return log if name is None else log.replace(name=name)


def _carpark(paths: list[Path], name: str | None, opts: ReadOptions = _NONE) -> Log:
    from slamkit.datasets.carpark import load_carpark

    _count("carpark", paths, 1, 2, _INPUTS["carpark"])
    return load_carpark(paths[0], paths[1] if len(paths) > 1 else None, name=name or "carpark")


def _pyfg(paths: list[Path], name: str | None, opts: ReadOptions = _NONE) -> Log:
    from slamkit.datasets.pyfg import read_pyfg

    _count("pyfg", paths, 1, 1, _INPUTS["pyfg"])
    truth = opts.truth or "auto"
    return read_pyfg(paths[0], name=name, truth=truth, robot=opts.robot, strict=not opts.lenient)


def _g2o(paths: list[Path], name: str | None, opts: ReadOptions = _NONE) -> Log:
    from slamkit.datasets.g2o import read_g2o

    _count("g2o", paths, 1, 1, _INPUTS["g2o"])
    return read_g2o(paths[0], name=name, truth=opts.truth or "none", strict=not opts.lenient)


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
        ("--truth", "--robot", "--lenient"),
    ),
    "g2o": Converter(
        "g2o",
        "a planar g2o file: EDGE_SE2 odometry, EDGE_SE2_XY points (vertices: initial estimate)",
        _INPUTS["g2o"],
        _g2o,
        ("--truth", "--lenient"),
    ),
}


#: The meta entries in which the loaders count the rows they leave out: what those rows are,
#: and of which part of the Log they would have been (``measurements`` or the GPS ``truth``).
DROP_COUNTS: dict[str, tuple[str, Literal["measurements", "truth"]]] = {
    "ranges_outside_run": ("ranges outside the run's time span", "measurements"),
    "detections_outside_inputs": ("detections outside the inputs' time span", "measurements"),
    "detections_thinner_dropped": ("detections thinner than min_diameter", "measurements"),
    "gps_dropped_nonfinite": ("GPS fixes with a non-finite position", "truth"),
    "gps_dropped_repeated_time": ("GPS fixes repeating the time before", "truth"),
    "gps_dropped_jumps": ("GPS fixes at impossible jumps", "truth"),
}


class Dropped(NamedTuple):
    """``rows`` rows of ``what`` left out, of ``total`` read (None where unknown)."""

    what: str
    rows: int
    total: int | None

    def __str__(self) -> str:
        of = f" of {self.total}" if self.total is not None else ""
        return f"{self.rows}{of} {self.what}"


def dropped_rows(log: Log) -> list[Dropped]:
    """The rows the loader of ``log`` left out, by kind (:data:`DROP_COUNTS`, and a graph file's
    ``meta["dropped"]``); empty when it kept every row."""
    meta = log.meta
    kept = {
        "measurements": len(log.measurements),
        "truth": 0 if log.truth is None else len(log.truth.times),
    }
    lost = {part: 0 for part in kept}
    for key, (_, part) in DROP_COUNTS.items():
        lost[part] += int(meta.get(key) or 0)
    out = [
        Dropped(what, int(meta[key]), kept[part] + lost[part])
        for key, (what, part) in DROP_COUNTS.items()
        if int(meta.get(key) or 0) > 0
    ]
    graph = meta.get("dropped")
    if isinstance(graph, dict):
        out += [
            Dropped(f"records a Log cannot hold: {what}", int(n), None)
            for what, n in graph.items()
            if n
        ]
    return out


class Conversion(NamedTuple):
    """What :func:`convert` made: the Log, the file written and the rows left out."""

    log: Log
    path: Path
    dropped: list[Dropped]


def check_output(
    output: str | Path,
    to: Format | None = None,
    vertices: Vertices = "auto",
    floor_sigma: float = 1e-4,
) -> tuple[Path, Format]:
    """The file :func:`write_log` writes and its format: ``to``, else the suffix of ``output``
    (``.npz``, ``.pyfg``, ``.g2o``; none: ``.npz``, added), after checking it and the graph
    files' options, so a conversion fails before it reads anything.

    Raises
    ------
    DatasetError
        In one line: an empty path, a folder, a suffix that names no format (or another than
        ``to``), a folder that cannot be written in, an unknown ``vertices``, or a
        ``floor_sigma`` outside ``0`` or ``[1e-150, 1e150]``.
    """
    from slamkit.validation import bound_text, check_value

    if not str(output).strip():
        raise DatasetError("output: the path is empty; name a file (e.g. -o run.npz)")
    path = Path(output)
    if to is not None and to not in FORMATS:
        raise DatasetError(f"output: unknown format {to!r}; formats: {', '.join(FORMATS)}")
    if vertices not in VERTICES:
        raise DatasetError(f"vertices must be one of {', '.join(VERTICES)}, got {vertices!r}")
    if check_value(floor_sigma, "sigma0") is not None:
        raise DatasetError(f"floor_sigma must be {bound_text('sigma0')}, got {floor_sigma!r}")
    if path.is_dir():
        raise DatasetError(f"output {str(path)!r} is a folder; name a file in it")
    suffix = path.suffix.lower().lstrip(".")
    if suffix in FORMATS and to is not None and suffix != to:
        raise DatasetError(f"output {str(path)!r} has the suffix of {suffix}, not of {to}")
    if to is None and suffix and suffix not in FORMATS:
        raise DatasetError(
            f"output {str(path)!r}: no format has the suffix .{suffix} (.npz, .pyfg, .g2o; or "
            "name one with --to)"
        )
    fmt = to or _BY_SUFFIX.get(suffix, "npz")
    if fmt == "npz" and path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    folder = next(p for p in [path.parent, *path.parent.parents] if p.exists())
    if not folder.is_dir():
        raise DatasetError(f"output {str(path)!r}: {str(folder)!r} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise DatasetError(f"output {str(path)!r}: cannot write in {str(folder)!r}")
    return path, fmt


def write_log(
    log: Log,
    output: str | Path,
    *,
    to: Format | None = None,
    vertices: Vertices = "auto",
    floor_sigma: float = 1e-4,
) -> Path:
    """Write ``log`` as the file :func:`check_output` names: a Log ``.npz`` (everything), or a
    PyFG or g2o graph file with ``vertices`` as the vertex values and ``floor_sigma`` added to
    the odometry's σ where the motion model's covariance is rank-deficient (see
    :func:`~slamkit.datasets.pyfg.write_pyfg`, :func:`~slamkit.datasets.g2o.write_g2o`: what
    each format cannot carry). Returns the path written.

    Raises
    ------
    DatasetError
        For what :func:`check_output` refuses, what the format cannot hold (a range-only row in
        g2o, an unknown association in PyFG), or a file that cannot be written.
    """
    path, fmt = check_output(output, to, vertices, floor_sigma)
    try:
        if fmt == "npz":
            return log.save(path)
        if fmt == "pyfg":
            from slamkit.datasets.pyfg import write_pyfg

            return write_pyfg(log, path, vertices=vertices, floor_sigma=floor_sigma)
        from slamkit.datasets.g2o import write_g2o

        return write_g2o(log, path, vertices=vertices, floor_sigma=floor_sigma)
    except OSError as exc:
        raise DatasetError(f"{path}: cannot write ({exc.strerror or exc})") from None


def convert(
    source: str,
    paths: list[str | Path],
    output: str | Path,
    name: str | None = None,
    *,
    options: ReadOptions = _NONE,
    strict: bool = False,
    to: Format | None = None,
    vertices: Vertices = "auto",
    floor_sigma: float = 1e-4,
) -> Conversion:
    """Convert the input files ``paths`` (those :attr:`Converter.inputs` names, in that order)
    of the recorded ``source`` to a Log (a graph file read with ``options``), write it to
    ``output`` (:func:`write_log`: the format by suffix or ``to``) and return both, with the
    rows the loader left out (:func:`dropped_rows`).

    Raises
    ------
    DatasetError
        For an unknown source, a number of inputs other than the converter takes, an option it
        does not take, an output :func:`check_output` refuses (checked before reading), with
        ``strict`` any row left out (``options.lenient`` and ``strict`` contradict), and
        whatever its reader or writer raises for a missing or malformed file.
    """
    conv = CONVERTERS.get(source)
    if conv is None:
        raise DatasetError(f"convert: unknown source {source!r}; sources: {', '.join(CONVERTERS)}")
    if len(paths) != len(conv.inputs):
        raise DatasetError(
            f"convert {conv.name} takes {len(conv.inputs)} input(s): {' '.join(conv.inputs)}"
        )
    foreign = [flag for flag in options.given() if flag not in conv.options]
    if foreign:
        takes = f"; it takes {', '.join(conv.options)}" if conv.options else ""
        raise DatasetError(f"convert {conv.name}: no option {', '.join(foreign)}{takes}")
    if strict and options.lenient:
        raise DatasetError(f"convert {conv.name}: --strict refuses the records --lenient drops")
    check_output(output, to, vertices, floor_sigma)
    log = conv.run([Path(p) for p in paths], name, options)
    dropped = dropped_rows(log)
    if strict and dropped:
        rows = "; ".join(map(str, dropped))
        raise DatasetError(f"convert {conv.name} {paths[0]}: would leave out {rows} (--strict)")
    path = write_log(log, output, to=to, vertices=vertices, floor_sigma=floor_sigma)
    return Conversion(log, path, dropped)

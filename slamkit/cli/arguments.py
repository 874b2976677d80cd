"""What the subcommands share: their common arguments, reading them back, and terminal tables.

Nothing here imports more than the standard library at import time; loading a dataset or a
calibration imports the registry when called.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from slamkit.errors import SlamkitError

if TYPE_CHECKING:
    from slamkit.datasets.converters import Dropped
    from slamkit.experiments.calibration import RangeCalibration
    from slamkit.types import Log

__all__ = [
    "WIDTH",
    "add_alignment",
    "add_data",
    "add_dataset_option",
    "add_file_output",
    "calibration",
    "clip",
    "dataset_options",
    "load_log",
    "parse_seed",
    "parse_sets",
    "say",
    "table",
    "warn_dropped",
]

#: the width of ``slamkit methods`` / ``slamkit datasets`` listings (at most the terminal's)
WIDTH = 100

DATASET_HELP = "a name from `slamkit datasets`, or a Log .npz (or a folder holding one)"


def parse_seed(text: str) -> int:
    """The ``type`` of a ``--seed`` argument: an integer that
    :func:`~slamkit.validation.check_seed` accepts (argparse says why it is not, in one line)."""
    from slamkit.validation import check_value

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    why = check_value(value, "seed")
    if why is not None:
        raise argparse.ArgumentTypeError(f"{why}, got {value}")
    return value


def add_dataset_option(sp: argparse.ArgumentParser) -> None:
    sp.add_argument(
        "--dataset-option",
        action="append",
        metavar="KEY=VALUE",
        help="a dataset loader option (repeatable; `slamkit datasets NAME` lists them)",
    )


def add_data(sp: argparse.ArgumentParser, dataset: bool = True) -> None:
    """``--dataset`` (required unless ``dataset`` is False), ``--data-dir``,
    ``--dataset-option``, ``--seed``."""
    if dataset:
        sp.add_argument("--dataset", required=True, help=DATASET_HELP)
    sp.add_argument("--data-dir", default=None, help="folder with data files (else $SLAMKIT_DATA)")
    add_dataset_option(sp)
    sp.add_argument(
        "--seed", type=parse_seed, default=None, help="seed of a simulated run / a method"
    )


def add_file_output(sp: argparse.ArgumentParser) -> None:
    """``-o``, ``--to``, ``--vertices``, ``--floor-sigma``: the file written and, for a graph
    file, its vertex values and odometry floor."""
    from slamkit.datasets.converters import FORMATS, VERTICES

    sp.add_argument(
        "-o", "--output", required=True, help="the file to write: .npz (a Log), .pyfg or .g2o"
    )
    sp.add_argument(
        "--to", choices=FORMATS, default=None, help="the format, whatever the suffix of -o"
    )
    sp.add_argument(
        "--vertices",
        choices=VERTICES,
        default="auto",
        help="graph files: the vertex values (auto: the truth where every pose has one, else "
        "the dead reckoning)",
    )
    sp.add_argument(
        "--floor-sigma",
        type=float,
        default=1e-4,
        metavar="SIGMA",
        help="graph files: σ added to the odometry where the motion model's covariance is "
        "rank-deficient (default 1e-4)",
    )


def warn_dropped(dropped: list[Dropped]) -> None:
    """One line on stderr per kind of row the reader left out."""
    for d in dropped:
        print(f"slamkit: warning: left out {d}", file=sys.stderr)


def add_alignment(sp: argparse.ArgumentParser) -> None:
    sp.add_argument(
        "--alignment",
        choices=["se2", "first", "none"],
        default="se2",
        help="how the estimate is aligned to the truth for ate_* and map_*",
    )


def add_calibrate_on(sp: argparse.ArgumentParser) -> None:
    sp.add_argument(
        "--calibrate-on",
        metavar="DATASET",
        default=None,
        help="fit the range model (scale, sigma) on this other run's truth and give "
        "it to every method with a range_scale option (never the run being "
        "scored), over the dataset's own (Plaza's comes calibrated on the other run)",
    )


def parse_sets(pairs: Sequence[str] | None) -> dict[str, str]:
    """``--set KEY=VALUE`` items as a dict (``-`` in a key read as ``_``; a later KEY wins)."""
    out: dict[str, str] = {}
    for pair in pairs or ():
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SlamkitError(f"--set expects key=value, got {pair!r}")
        out[key.strip().replace("-", "_")] = value.strip()
    return out


def dataset_options(args: argparse.Namespace) -> dict[str, str]:
    from slamkit.datasets.registry import parse_options

    return parse_options(getattr(args, "dataset_option", None))


def load_log(args: argparse.Namespace) -> Log:
    """The Log of ``--dataset`` with ``--data-dir``, ``--seed`` and ``--dataset-option``."""
    from slamkit.datasets.registry import load

    return load(args.dataset, data_dir=args.data_dir, seed=args.seed, options=dataset_options(args))


def calibration(args: argparse.Namespace, evaluated: Log) -> RangeCalibration:
    """The range model fitted on ``--calibrate-on`` for use on ``evaluated``."""
    from slamkit.datasets.registry import load
    from slamkit.experiments.calibration import range_calibration

    other = load(args.calibrate_on, data_dir=args.data_dir, seed=args.seed)
    return range_calibration(other, evaluated)


def say(line: str) -> None:
    """Print one line now (a long command's progress must not wait in a pipe's buffer)."""
    print(line, flush=True)


def clip(text: str, width: int) -> str:
    """``text`` cut to ``width`` characters, with ``…`` where it was cut."""
    return text if len(text) <= width else text[: max(width - 1, 0)] + "…"


def table(
    rows: list[list[str]], header: list[str], width: int | None = None, squeeze: int = -1
) -> str:
    """Left-aligned columns two spaces apart; with ``width``, the column ``squeeze`` is clipped
    so every line fits (``width`` is capped at the terminal's)."""
    rows = [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    if width is not None:
        width = min(width, max(shutil.get_terminal_size((width, 24)).columns, 40))
        i = squeeze % len(header)
        room = width - sum(widths) + widths[i] - 2 * (len(widths) - 1)
        widths[i] = max(min(widths[i], room), len(header[i]))
        rows = [[*r[:i], clip(r[i], widths[i]), *r[i + 1 :]] for r in rows]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))
    out = [line.rstrip(), "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    return "\n".join(out)

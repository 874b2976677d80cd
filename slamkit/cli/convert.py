"""``slamkit convert SOURCE PATH... -o OUT``: a recorded dataset or a graph file to a Log file
(``.npz``, which every command then takes as ``--dataset OUT.npz``), or to a PyFG or g2o file
(by the suffix of ``OUT``, or ``--to``). Rows the reader leaves out are counted on stderr;
``--strict`` refuses them."""

from __future__ import annotations

import argparse

from slamkit.cli.arguments import add_file_output, warn_dropped

__all__ = ["add_parser", "main"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from slamkit.datasets.converters import CONVERTERS, TRUTH_MODES

    sp = sub.add_parser(
        "convert",
        help="convert a recorded dataset or a graph file to a Log .npz, PyFG or g2o",
        epilog="sources: "
        + "; ".join(f"{c.name} {' '.join(c.inputs)}: {c.description}" for c in CONVERTERS.values()),
    )
    sp.add_argument("source", choices=sorted(CONVERTERS), help="the kind of input")
    sp.add_argument("paths", nargs="+", metavar="PATH", help="input file(s), in the order listed")
    add_file_output(sp)
    sp.add_argument("--name", default=None, help="name of the Log (default: from the input)")
    sp.add_argument(
        "--strict",
        action="store_true",
        help="refuse to leave out any row (ranges outside the run, GPS outliers, records a Log "
        "cannot hold) instead of warning",
    )
    sp.add_argument(
        "--truth",
        choices=TRUTH_MODES,
        default=None,
        help="pyfg, g2o: what the vertex values are (default auto for pyfg, none for g2o)",
    )
    sp.add_argument("--robot", default=None, metavar="LETTER", help="pyfg: the robot to read")
    sp.add_argument(
        "--lenient",
        action="store_true",
        help="pyfg, g2o: drop the records a Log cannot hold (counted) instead of refusing",
    )
    sp.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from slamkit.datasets.converters import ReadOptions, convert
    from slamkit.datasets.describe import summarise_log

    options = ReadOptions(truth=args.truth, robot=args.robot, lenient=args.lenient)
    log, written, dropped = convert(
        args.source,
        args.paths,
        args.output,
        args.name,
        options=options,
        strict=args.strict,
        to=args.to,
        vertices=args.vertices,
        floor_sigma=args.floor_sigma,
    )
    warn_dropped(dropped)
    s = summarise_log(log)
    print(
        f"wrote {written}: {s['poses']} poses, {s['measurements']} measurements, "
        f"{s['landmarks_observed']} landmarks observed"
    )
    return 0

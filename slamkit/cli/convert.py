"""``slamkit convert SOURCE PATH... -o OUT.npz``: a recorded dataset to a Log file, which every
command then takes as ``--dataset OUT.npz``."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "main"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from slamkit.datasets.converters import CONVERTERS

    sp = sub.add_parser(
        "convert",
        help="convert a recorded dataset to a Log .npz",
        epilog="sources: "
        + "; ".join(f"{c.name} {' '.join(c.inputs)}: {c.description}" for c in CONVERTERS.values()),
    )
    sp.add_argument("source", choices=sorted(CONVERTERS), help="the kind of input")
    sp.add_argument("paths", nargs="+", metavar="PATH", help="input file(s), in the order listed")
    sp.add_argument("-o", "--output", required=True, help="output .npz")
    sp.add_argument("--name", default=None, help="name of the Log (default: from the input)")
    sp.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from slamkit.datasets.converters import convert
    from slamkit.datasets.describe import summarise_log

    log, written = convert(args.source, args.paths, args.output, args.name)
    s = summarise_log(log)
    print(
        f"wrote {written}: {s['poses']} poses, {s['measurements']} measurements, "
        f"{s['landmarks_observed']} landmarks observed"
    )
    return 0

"""``slamkit export NAME -o OUT``: a dataset (a registered name, or a Log file) written as a Log
``.npz``, a PyFG file or a g2o file (by the suffix of ``OUT``, or ``--to``): e.g. a simulated run
for another solver, or a recorded one for CORA."""

from __future__ import annotations

import argparse

from slamkit.cli.arguments import DATASET_HELP, add_data, add_file_output, load_log, warn_dropped

__all__ = ["add_parser", "main"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sp = sub.add_parser("export", help="write a dataset (or a Log file) as a Log .npz, PyFG or g2o")
    sp.add_argument("name", metavar="NAME", help=DATASET_HELP)
    add_data(sp, dataset=False)
    add_file_output(sp)
    sp.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from slamkit.datasets.converters import check_output, dropped_rows, write_log
    from slamkit.datasets.describe import summarise_log

    # a bad output is refused before the dataset loads
    check_output(args.output, args.to, args.vertices, args.floor_sigma)
    args.dataset = args.name
    log = load_log(args)
    written = write_log(
        log, args.output, to=args.to, vertices=args.vertices, floor_sigma=args.floor_sigma
    )
    warn_dropped(dropped_rows(log))
    s = summarise_log(log)
    print(
        f"wrote {written}: {s['poses']} poses, {s['measurements']} measurements, "
        f"{s['landmarks_observed']} landmarks observed"
    )
    return 0

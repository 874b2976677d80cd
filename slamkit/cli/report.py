"""``slamkit report DIR``: one self-contained HTML page of a compare folder — the table, the
figures, each method's config, the command, versions and the dataset's provenance
(:func:`slamkit.experiments.report.write_report`)."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "main"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sp = sub.add_parser("report", help="one self-contained HTML page of a compare folder")
    sp.add_argument("dir", help="a folder written by `slamkit compare`")
    sp.add_argument("--out", default=None, help="the page to write (default DIR/report.html)")
    sp.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from slamkit.experiments.report import write_report

    print(f"wrote {write_report(args.dir, args.out)}")
    return 0

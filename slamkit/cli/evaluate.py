"""``slamkit evaluate ESTIMATE --dataset NAME``: score a saved estimate against a dataset's
truth."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from slamkit.cli.arguments import add_alignment, add_data, load_log

__all__ = ["add_parser", "main"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sp = sub.add_parser("evaluate", help="score a saved estimate against a dataset's truth")
    sp.add_argument("estimate", help="estimate.npz written by `slamkit run`")
    add_data(sp)
    sp.add_argument("--out", default=None, help="write the metrics as JSON here")
    add_alignment(sp)
    sp.add_argument(
        "--poses",
        choices=["poses", "online"],
        default="poses",
        help="score the final (smoothed) poses or the online ones",
    )
    sp.add_argument(
        "--force",
        action="store_true",
        help="score even an estimate whose provenance says it was made on other data",
    )
    sp.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from slamkit.experiments.single import metric_lines, score_estimate
    from slamkit.files import atomic_write
    from slamkit.types import Estimate

    est = Estimate.load(args.estimate)
    metrics = score_estimate(est, load_log(args), args.alignment, args.poses, force=args.force)
    for line in metric_lines(metrics):
        print(line)
    if args.out:
        atomic_write(Path(args.out), json.dumps(metrics, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0

"""``slamkit show NAME``: a dataset's summary and a picture of its truth and dead reckoning."""

from __future__ import annotations

import argparse
from pathlib import Path

from slamkit.cli.arguments import DATASET_HELP, add_data, load_log
from slamkit.errors import SlamkitError

__all__ = ["add_parser", "main"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sp = sub.add_parser("show", help="summary and a PNG of truth and dead reckoning")
    sp.add_argument("name", metavar="NAME", nargs="?", help=DATASET_HELP)
    sp.add_argument("--dataset", default=None, help="the same, as `run` and `compare` take it")
    add_data(sp, dataset=False)
    sp.add_argument("--out", default=None, help="PNG to write (default NAME.png)")
    sp.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from slamkit import plotting
    from slamkit.datasets.describe import noise_model, summarise_log
    from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning

    if args.name and args.dataset and args.name != args.dataset:
        raise SlamkitError(f"show: two datasets named, {args.name!r} and {args.dataset!r}")
    args.dataset = args.name or args.dataset
    if not args.dataset:
        raise SlamkitError(
            "show: name a dataset (`slamkit show NAME`; `slamkit datasets` lists them)"
        )
    log = load_log(args)
    for key, value in summarise_log(log).items():
        print(f"{key:>22}: {value:.3f}" if isinstance(value, float) else f"{key:>22}: {value}")
    shown = {"noise_model", "method_defaults", "method_defaults_provenance"}
    for key, value in log.meta.items():
        if key not in shown:
            print(f"{'meta.' + key:>22}: {value}")
    print("noise model and the dataset's method settings, with their provenance:")
    for key, value in noise_model(log):
        print(f"  {key}: {value}")
    out = Path(args.out) if args.out else Path(f"{log.name}.png")
    dr = dead_reckoning(log, DeadReckoningConfig(covariance=False))
    plotting.save_dataset_overview(log, dr, out)
    print(f"{'figure':>22}: {out}")
    return 0

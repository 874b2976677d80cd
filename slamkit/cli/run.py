"""``slamkit run METHOD --dataset NAME``: run an estimator; writes the Estimate, its trajectory,
its picture and, where the dataset has truth, its metrics (:func:`slamkit.experiments.single.run_single`)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from slamkit.cli.arguments import (
    add_alignment,
    add_calibrate_on,
    add_data,
    calibration,
    dataset_options,
    load_log,
    parse_sets,
    say,
)

__all__ = ["StageBars", "add_parser", "main", "method_options"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sp = sub.add_parser("run", help="run an estimator on a dataset")
    sp.add_argument("method", help="a name from `slamkit methods`")
    add_data(sp)
    sp.add_argument("--out", default=None, help="output folder (default runs/DATASET-METHOD)")
    sp.add_argument("--particles", type=int, default=None, help="particle count (particle filters)")
    add_calibrate_on(sp)
    sp.add_argument(
        "--association",
        choices=["known", "nn", "jcbb", "ml"],
        default=None,
        help="data association, where the method has the option (default: the method's)",
    )
    sp.add_argument("--no-ifls", action="store_true", help="hfslam: no fuzzy noise adaptation")
    sp.add_argument("--no-cso", action="store_true", help="hfslam: no cuckoo search")
    sp.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="a method option (repeatable)"
    )
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.add_argument(
        "--plot",
        action="store_true",
        help="also draw trajectory.png, the estimate against the truth (imports matplotlib: "
        "about 0.4 s, more than a short filter run takes)",
    )
    add_alignment(sp)
    sp.set_defaults(func=main)


def method_options(args: argparse.Namespace) -> dict[str, str]:
    """``--set`` with the flags that name an option (``--particles``, ``--association``,
    ``--no-ifls``, ``--no-cso``) on top."""
    options = parse_sets(args.set)
    if args.particles is not None:
        options["particles"] = str(args.particles)
    if args.association is not None:
        options["association"] = args.association
    if args.no_ifls:
        options["ifls"] = "false"
    if args.no_cso:
        options["cso"] = "false"
    return options


class StageBars:
    """A progress bar on stderr for each stage an estimator reports (:mod:`slamkit.progress`):
    a new bar when the stage changes or starts again (iSAM2 redone by QR)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.bar: Any = None
        self.stage = ""

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None or stage != self.stage or done <= self.bar.n:
            from tqdm import tqdm

            self.close()
            self.bar = tqdm(total=total, desc=stage, unit="step", mininterval=0.5, disable=None)
            self.stage = stage
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> StageBars:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def main(args: argparse.Namespace) -> int:
    from slamkit.experiments.methods import get_method, make_config
    from slamkit.experiments.single import run_single

    options = method_options(args)
    make_config(get_method(args.method), options)  # reject bad options before loading data
    if args.seed is None:  # drawn here, so that it seeds a simulated dataset and the method alike
        from slamkit.validation import draw_seed

        args.seed = draw_seed()
        say(f"seed {args.seed} (drawn; --seed {args.seed} repeats this run)")
    log = load_log(args)
    cal = calibration(args, log) if args.calibrate_on else None
    # tqdm draws nothing where stderr is not a terminal (disable=None): then no reporter at all
    bars_wanted = not args.no_progress and sys.stderr.isatty()
    with StageBars(enabled=bars_wanted) as bars:
        run_single(
            args.method,
            log,
            args.out,
            options=options,
            seed=args.seed,
            alignment=args.alignment,
            calibration=cal,
            dataset_options=dataset_options(args),
            progress=bars if bars_wanted else None,
            figure=args.plot,
            say=say,
        )
    return 0

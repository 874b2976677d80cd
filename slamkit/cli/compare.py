"""``slamkit compare --dataset NAME``: every applicable method × seeded runs on one dataset: the
table, ``results.csv``, ``summary.json`` and the figures
(:func:`slamkit.experiments.compare.compare_methods`)."""

from __future__ import annotations

import argparse

from slamkit.cli.arguments import (
    add_alignment,
    add_calibrate_on,
    add_data,
    calibration,
    dataset_options,
    parse_seed,
    parse_sets,
    say,
)

__all__ = ["add_parser", "main"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sp = sub.add_parser(
        "compare", help="run many methods × seeded runs on one dataset; table, CSV, figures"
    )
    add_data(sp, seed=None)  # compare's --seed below is the base of every run's seed
    sp.add_argument(
        "--methods", default=None, help="comma-separated names (default: every method that applies)"
    )
    sp.add_argument("--runs", type=int, default=1, help="Monte Carlo runs per method")
    sp.add_argument(
        "--seed",
        type=parse_seed,
        default=0,
        help="base seed; run i of method m is seeded from (seed, m, i)",
    )
    sp.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes (default: CPU count; 1 = in this process)",
    )
    sp.add_argument(
        "--backend",
        choices=["local", "dask"],
        default="local",
        help="local process pool, or Dask (a LocalCluster on 127.0.0.1 of --workers "
        "workers unless --scheduler is given)",
    )
    sp.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a Dask scheduler, e.g. tcp://10.0.0.5:8786 (implies --backend dask)",
    )
    sp.add_argument(
        "--out",
        default=None,
        help="output folder (default runs/compare-DATASET); rerunning into it resumes the sweep",
    )
    sp.add_argument(
        "--set",
        action="append",
        metavar="[METHOD.]KEY=VALUE",
        help="a method option, for one method or every method having it (repeatable)",
    )
    add_calibrate_on(sp)
    sp.add_argument(
        "--particles", type=int, default=None, help="particle count of every particle filter"
    )
    sp.add_argument("--steps", type=int, default=None, help="use only the first N steps")
    sp.add_argument(
        "--keep-estimates",
        choices=["all", "first", "none"],
        default="all",
        help="which runs' estimates to store (figures and ANEES need them)",
    )
    sp.add_argument("--retry-failed", action="store_true", help="rerun runs recorded as failed")
    sp.add_argument("--no-figures", action="store_true", help="skip the figures")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.add_argument(
        "--import",
        dest="imports",
        action="append",
        metavar="MODULE",
        help="import MODULE first, here and on every worker (extra methods)",
    )
    add_alignment(sp)
    sp.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from slamkit.experiments.compare import (
        CompareConfig,
        compare_methods,
        default_workers,
        load_first_log,
    )
    from slamkit.experiments.runner import Backend, import_modules

    import_modules(args.imports or [])
    backend: Backend = "dask" if args.scheduler else args.backend
    names = [m.strip() for m in (args.methods or "").split(",") if m.strip()]
    base = CompareConfig(
        dataset=args.dataset,
        methods=tuple(names) or None,
        runs=args.runs,
        seed=args.seed,
        data_dir=args.data_dir,
        alignment=args.alignment,
        steps=args.steps,
        backend=backend,
        workers=args.workers or default_workers(),
        scheduler=args.scheduler,
        keep_estimates=args.keep_estimates,
        retry_failed=args.retry_failed,
        imports=tuple(args.imports or ()),
        figures=not args.no_figures,
        dataset_options=dataset_options(args),
    )
    log = load_first_log(base)
    sets = parse_sets(args.set)
    cal = calibration(args, log) if args.calibrate_on else None
    compare_methods(
        base,
        log,
        args.out,
        sets=sets,
        particles=args.particles,
        calibration=cal,
        progress=not args.no_progress,
        say=say,
    ).raise_for_failures()
    return 0

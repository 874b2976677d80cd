"""``slamkit noise-fit --dataset NAME``: truth-free σ multipliers of the dataset's Q and R from
the batch graph, and what they mean (:func:`slamkit.experiments.noise_fit.fit_dataset_noise`)."""

from __future__ import annotations

import argparse

from slamkit.cli.arguments import add_data, dataset_options, load_log, parse_sets, say

__all__ = ["add_parser", "main"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sp = sub.add_parser(
        "noise-fit", help="truth-free σ multipliers of Q and R (variance components, batch SAM)"
    )
    add_data(sp)
    sp.add_argument(
        "--ids",
        default=None,
        metavar="ESTIMATE",
        help="estimate.npz of a front end (e.g. `slamkit run isam2 --association nn`) "
        "whose per-row ids to fit on, for data without landmark ids; the first "
        "solve starts from its estimate",
    )
    sp.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a sam option (repeatable), e.g. the starting control_scale",
    )
    sp.add_argument("--max-iterations", type=int, default=20, help="solves at most")
    sp.add_argument(
        "--probes",
        type=int,
        default=100,
        help="Hutchinson probes when the graph is too large for exact traces",
    )
    sp.add_argument("--out", default=None, help="write the fit (every solve) as JSON here")
    sp.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from slamkit.experiments.noise_fit import fit_dataset_noise, noise_fit_config

    sets = parse_sets(args.set)
    noise_fit_config(sets)  # reject bad options before loading data
    fit_dataset_noise(
        load_log(args),
        sets=sets,
        ids=args.ids,
        dataset=args.dataset,
        seed=args.seed,
        max_iterations=args.max_iterations,
        probes=args.probes,
        dataset_options=dataset_options(args),
        out=args.out,
        say=say,
    )
    return 0

"""``slamkit datasets [NAME]``: the datasets, one line each; or one dataset in full — its size,
source, loader options and what they mean, and its Log's noise model with its provenance."""

from __future__ import annotations

import argparse

from slamkit.cli.arguments import WIDTH, add_data, clip, dataset_options, table

__all__ = ["add_parser", "main"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sp = sub.add_parser(
        "datasets", help="list datasets and whether they are available; NAME: one in full"
    )
    sp.add_argument(
        "name", metavar="NAME", nargs="?", help="a dataset (or a Log .npz) to describe in full"
    )
    add_data(sp, dataset=False, seed="seed of a simulated run")
    sp.set_defaults(func=main)


def _listing(args: argparse.Namespace) -> None:
    from slamkit.datasets.registry import list_datasets

    datasets = list_datasets()
    rows = [
        [d.name, d.kind, d.description, "yes" if d.available(args.data_dir) else "no"]
        for d in datasets
    ]
    print(table(rows, ["name", "kind", "description", "here"], width=WIDTH, squeeze=2))
    with_options = [d for d in datasets if d.options]
    if with_options:
        print("\ndataset options (--dataset-option KEY=VALUE):")
        for d in with_options:
            for key, what in d.options.items():
                print(clip(f"  {d.name} {key}: {what}", WIDTH))
    print("(`slamkit datasets NAME` describes one in full)")


def _one(args: argparse.Namespace) -> None:
    from slamkit.datasets.describe import describe_dataset

    d = describe_dataset(args.name, args.data_dir, args.seed, dataset_options(args))
    info = d.info
    facts = [
        ("name", info.name),
        ("kind", info.kind),
        ("description", info.description),
        ("size", info.size),
        ("source", info.source),
        ("available", "yes" if d.available else f"no: {d.why_not}"),
    ]
    width = max(len(k) for k, _ in facts)
    for key, value in facts:
        print(f"{key:>{width}}: {value}")
    print("\nloader options (--dataset-option KEY=VALUE):" + ("" if info.options else " none"))
    pad = max((len(k) for k in info.options), default=0)
    for key, what in info.options.items():
        print(f"  {key:<{pad}}  {what}")
    if not d.available:
        return
    print("\nthe Log:")
    pad = max(len(k) for k in d.summary)
    for key, value in d.summary.items():
        print(
            f"  {key:<{pad}}  {value:.3f}"
            if isinstance(value, float)
            else f"  {key:<{pad}}  {value}"
        )
    print("\nnoise model (the Log's Q and R; the meta entries that record where they come from):")
    pad = max(len(k) for k, _ in d.noise)
    for key, value in d.noise:
        print(f"  {key:<{pad}}  {value}")


def main(args: argparse.Namespace) -> int:
    if args.name is None:
        _listing(args)
    else:
        _one(args)
    return 0

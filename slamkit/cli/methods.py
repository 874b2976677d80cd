"""``slamkit methods [NAME]``: the estimators, one line each; or one method's options — name,
type, default, bound and meaning, read from its config and the config's docstring."""

from __future__ import annotations

import argparse

from slamkit.cli.arguments import WIDTH, table

__all__ = ["add_parser", "main"]


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sp = sub.add_parser("methods", help="list estimators; NAME: its options")
    sp.add_argument("name", metavar="NAME", nargs="?", help="a method whose options to list")
    sp.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from slamkit.experiments.methods import get_method, list_methods

    if args.name is None:
        rows = [[m.name, m.family, m.description] for m in list_methods()]
        print(table(rows, ["name", "family", "description"], width=WIDTH))
        print("\n`slamkit methods NAME` lists a method's options (--set KEY=VALUE)")
        return 0
    from slamkit.experiments.options import describe_options

    info = get_method(args.name)
    config = info.config_type
    print(f"{info.name} ({info.family}): {info.description}")
    print(f"options (--set KEY=VALUE), {config.__module__}.{config.__qualname__}:\n")
    rows = [
        [o.name, o.type, o.default, o.bound or "-", o.meaning or "-"]
        for o in describe_options(config)
    ]
    print(table(rows, ["option", "type", "default", "bound", "meaning"]))
    return 0

"""The ``slamkit`` command.

``slamkit datasets [NAME]``      what data there is, and whether it is here; NAME: one in full
``slamkit methods [NAME]``       the estimators; NAME: its options
``slamkit show NAME``            a dataset's summary and a picture of its truth and dead reckoning
``slamkit convert SOURCE PATH... -o OUT``   a recorded dataset (e.g. cmu: a Djugash .mat) or a
                                 graph file to a Log .npz, or to PyFG or g2o (by OUT's suffix)
``slamkit export NAME -o OUT``   a dataset or a Log file as a Log .npz, a PyFG or a g2o file
``slamkit run METHOD --dataset NAME``     run an estimator; writes the Estimate and its metrics
``slamkit evaluate ESTIMATE --dataset NAME``  score a saved Estimate against a dataset's truth
``slamkit compare --dataset NAME``  every applicable method × seeded runs: table, CSV, JSON, figures
``slamkit noise-fit --dataset NAME``  truth-free σ multipliers of Q and R from the batch graph
``slamkit report DIR``           one self-contained HTML page of a compare folder

A dataset is a registered name or a Log ``.npz`` (``slamkit convert`` writes them). Each command
is one module here that parses its arguments and calls one library function; a module imports
what its command uses when it runs, so ``slamkit --help`` loads no numerical library.

Errors a user can cause print one line (``slamkit: error: ...``) and exit with status 2; a sweep
in which some runs failed lists them and exits with status 1.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from typing import NoReturn

from slamkit import __version__
from slamkit.cli import (
    compare,
    convert,
    datasets,
    evaluate,
    export,
    methods,
    noise_fit,
    report,
    run,
    show,
)
from slamkit.errors import RunsFailedError, SlamkitError

__all__ = ["build_parser", "main"]

#: the subcommands, in the order ``--help`` lists them
COMMANDS = (datasets, methods, show, convert, export, run, evaluate, compare, report, noise_fit)


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line, as slamkit's own are (the usage is ``--help``)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="slamkit", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--version", action="version", version=f"slamkit {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def _terminated(signum: int, frame: object) -> None:
    # SIGTERM unwinds like Ctrl-C, so a sweep stops its workers and keeps what it stored
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminated) if in_main_thread else None
    try:
        return int(args.func(args))
    except RunsFailedError as exc:  # the sweep ran; the runs that failed are listed
        print(f"slamkit: {exc}", file=sys.stderr)
        return 1
    except SlamkitError as exc:
        print(f"slamkit: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # an allocation no estimate foresaw: one line, not a traceback
        print(
            f"slamkit: error: out of memory ({exc or 'an allocation failed'}); ask for fewer "
            "particles, points or landmarks",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("slamkit: interrupted; finished runs are kept (rerun to resume)", file=sys.stderr)
        return 130
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)

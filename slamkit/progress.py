"""Progress of a long run, for whoever asked to see it.

An estimator's recursion in time iterates ``for k in steps(n, "ekf")`` instead of ``range(n)``.
With no reporter installed (the library's default, tests and the Monte Carlo workers) that *is*
``range(n)``; under :func:`reporting` each finished step calls the reporter with the stage's
name, the steps done and the total. ``slamkit run`` installs a progress bar this way, so a full
Victoria Park run (68 889 poses, minutes to tens of minutes) shows how far it has come without
every estimator taking a callback argument. A stage that starts again (iSAM2 redone by QR after
a Cholesky failure) reports from 1 again.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

__all__ = ["Reporter", "reporting", "steps"]

#: ``reporter(stage, done, total)``: called after each of a stage's ``total`` steps.
Reporter = Callable[[str, int, int], None]

_REPORTER: ContextVar[Reporter | None] = ContextVar("slamkit_progress", default=None)


@contextmanager
def reporting(reporter: Reporter) -> Iterator[None]:
    """Send the progress of every estimator loop run inside the block to ``reporter``."""
    token = _REPORTER.set(reporter)
    try:
        yield
    finally:
        _REPORTER.reset(token)


def steps(n: int, stage: str) -> Iterable[int]:
    """``range(n)``, reporting each finished step to the installed reporter, if any."""
    reporter = _REPORTER.get()
    if reporter is None:
        return range(n)
    return _reported(n, stage, reporter)


def _reported(n: int, stage: str, reporter: Reporter) -> Iterator[int]:
    for k in range(n):
        yield k
        reporter(stage, k + 1, n)

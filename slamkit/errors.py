"""The one error hierarchy of slamkit.

Every failure a user can cause (bad data, a missing file, an estimator that cannot go on) raises a
subclass of :class:`SlamkitError` with a message that says what went wrong and where, never a bare
``KeyError`` from deep inside.
"""

from __future__ import annotations


class SlamkitError(Exception):
    """Base class of every error slamkit raises on purpose."""


class DatasetError(SlamkitError, ValueError):
    """Malformed, inconsistent or missing input data.

    The message names the file or field and, where there is one, the offending row.
    """


class DataNotFoundError(DatasetError, FileNotFoundError):
    """A dataset needs a file that is not where slamkit looked; the message says what to get."""


class EvaluationError(SlamkitError, ValueError):
    """An estimate cannot be scored against the truth given (lengths, overlap, units)."""


class EstimatorError(SlamkitError, RuntimeError):
    """An estimator could not go on (numerical failure, unobservable variable)."""


class SlamkitWarning(UserWarning):
    """Warnings slamkit issues itself (the test suite turns them into errors)."""


class OutputError(SlamkitError, OSError):
    """An output cannot be written (its folder is a file, is not writable, the disk is full).

    The message names the path and the reason and, where a result was kept elsewhere, where.
    """


class RunsFailedError(SlamkitError):
    """A sweep ran, and some of its runs failed; ``failures`` lists them as (method, run, error).
    The command line lists them and exits with status 1 (not 2: the other runs are kept)."""

    def __init__(self, message: str, failures: list[tuple[str, int, str]]) -> None:
        super().__init__(message)
        self.failures = failures

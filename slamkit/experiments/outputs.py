"""What ``slamkit run`` and ``slamkit evaluate`` write and read, made safe.

- :func:`keep_estimate` writes a computed estimate whole into its folder (:mod:`slamkit.files`)
  and, when the folder cannot take it (a file where the folder should be, no permission, a full
  disk), into the system's temporary folder instead: the one-line error then says where it is,
  so a long run is never lost to a bad ``--out``.
- :func:`score_saved_estimate` scores a saved estimate against a dataset's truth after checking
  that it was made on that dataset's data (:func:`slamkit.provenance.check_estimate_matches`).

Check the output folder before the run with :func:`slamkit.files.output_dir`, and write the
other files with :func:`slamkit.files.atomic_write` / :func:`slamkit.files.atomic_path`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any, Literal

from slamkit.errors import OutputError, SlamkitError
from slamkit.files import atomic_write, os_reason
from slamkit.types import Estimate, Log

__all__ = ["keep_estimate", "score_saved_estimate"]


def _keep_elsewhere(est: Estimate) -> Path:
    fd, name = tempfile.mkstemp(prefix=f"slamkit-estimate-{est.method}-", suffix=".npz")
    os.close(fd)
    path = Path(name)
    try:
        est.save(path)
    except BaseException:
        with contextlib.suppress(OSError):
            path.unlink()
        raise
    return path


def keep_estimate(est: Estimate, folder: str | Path, name: str = "estimate.npz") -> Path:
    """Write ``est`` to ``folder/name`` (whole, or not at all); returns the path.

    Raises
    ------
    OutputError
        When ``folder`` cannot take it; the message says where the estimate was kept instead
        (the system's temporary folder), or that it could not be kept there either.
    """
    target = Path(folder) / name
    try:
        return atomic_write(target, est.save)
    except OutputError as exc:
        first = str(exc)
    try:
        kept = _keep_elsewhere(est)
    except OSError as exc:
        raise OutputError(
            f"{first}; the estimate could not be kept in {tempfile.gettempdir()} either "
            f"({os_reason(exc)})"
        ) from None
    raise OutputError(f"{first}; the estimate is kept in {kept}")


def score_saved_estimate(
    est: Estimate,
    log: Log,
    alignment: Literal["se2", "first", "none"] = "se2",
    poses: Literal["poses", "online"] = "poses",
    *,
    force: bool = False,
) -> dict[str, Any]:
    """The metrics of a saved ``est`` against ``log``'s truth (``slamkit evaluate``).

    Raises
    ------
    EvaluationError
        When ``est`` records other data than ``log``'s (its fingerprint differs), unless
        ``force``; one line naming both datasets.
    SlamkitError
        When ``log`` has no truth.
    """
    from slamkit.evaluation import evaluate
    from slamkit.provenance import check_estimate_matches

    if log.truth is None:
        raise SlamkitError(f"dataset {log.name!r} has no truth to evaluate against")
    check_estimate_matches(est, log, force=force)
    return evaluate(est, log, alignment, poses=poses, dataset=log.name).to_dict()

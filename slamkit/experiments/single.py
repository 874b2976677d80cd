"""One method on one dataset into a folder (``slamkit run``), and the score of a saved estimate
(``slamkit evaluate``).

:func:`run_single` fills in what the dataset asks of the method (an association where the Log
has rows without ids, its own settings; :func:`~slamkit.experiments.methods.unknown_association_options`)
and a range calibration if given, runs it, and writes ``estimate.npz``, ``trajectory.tum``,
``config.json``, ``trajectory.png`` and, where the Log has truth, ``metrics.json``. What it finds
on the way (the association chosen, a QR fallback, a start warning) it says through ``say``, one
line each, as the command prints them.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from slamkit.errors import SlamkitError
from slamkit.experiments.calibration import RangeCalibration, calibrated_options
from slamkit.experiments.methods import (
    describe_associations,
    get_method,
    run_method,
    unknown_association_options,
)
from slamkit.progress import Reporter, reporting
from slamkit.types import Estimate, Log

if TYPE_CHECKING:
    from slamkit.evaluation import Metrics

__all__ = [
    "METRIC_KEYS",
    "SingleRun",
    "evaluation_record",
    "metric_lines",
    "run_single",
    "score_estimate",
    "trajectory_figure",
]

#: the metrics ``slamkit run`` and ``slamkit evaluate`` print, in order
METRIC_KEYS = (
    "ate_mean",
    "ate_rmse",
    "ate_p90",
    "ate_abs_mean",
    "rel_trans_mean",
    "rel_rot_mean",
    "map_mean",
    "nees_mean",
    "ci_mean",
    "runtime_s",
)


@dataclass(frozen=True, eq=False)
class SingleRun:
    """What :func:`run_single` wrote: the folder, the estimate, its wall time, its metrics (None
    without truth) and its figure (None when not drawn)."""

    out: Path
    estimate: Estimate
    wall_s: float
    metrics: dict[str, Any] | None
    figure: Path | None


def evaluation_record(
    est: Estimate, log: Log, alignment: str = "se2", poses: str = "poses"
) -> Metrics | None:
    """The evaluator's record of ``est`` against ``log``'s truth, with its per-row series (None
    when the log has no truth)."""
    if log.truth is None:
        return None
    from slamkit.evaluation import evaluate

    return evaluate(est, log, alignment, poses=poses, dataset=log.name)  # type: ignore[arg-type]


def trajectory_figure(est: Estimate, log: Log, record: Metrics | None, path: Path) -> Path:
    """``run``'s picture: the estimate and its map over the truth after the evaluator's
    alignment (``record``), or in its own frame when the log has no truth (``record`` None)."""
    from slamkit import plotting

    if record is None:
        return plotting.save_figure(
            plotting.plot_estimates([est], title=f"{log.name}: {est.method} (no truth)"), path
        )
    fig = plotting.plot_trajectories(record, labels=[est.method])
    return plotting.save_figure(fig, path)


def metric_lines(metrics: Mapping[str, Any]) -> list[str]:
    """The metrics of :data:`METRIC_KEYS` one per line, each valued or with the evaluator's
    reason it is not."""
    reasons = metrics.get("reasons") or {}
    lines = []
    for key in METRIC_KEYS:
        value = metrics.get(key)
        if value is None:
            text = f"- ({reasons.get(key, 'not computed')})"
        else:
            text = f"{value:.4f}" if isinstance(value, float) else str(value)
            if key == "map_mean" and metrics.get("map_matching") == "distance":
                text += " (paired with the true landmarks by distance: no row has a true id)"
        lines.append(f"{key:>16}: {text}")
    return lines


def score_estimate(
    est: Estimate, log: Log, alignment: str = "se2", poses: str = "poses", *, force: bool = False
) -> dict[str, Any]:
    """The metrics of ``est`` against ``log``'s truth (``slamkit evaluate``), once its
    provenance says it was made on ``log``'s data (:func:`slamkit.provenance.check_estimate_matches`).

    Raises
    ------
    EvaluationError
        If ``est`` records other data than ``log``'s, unless ``force``: one line naming both.
    SlamkitError
        If ``log`` has no truth.
    """
    from slamkit.provenance import check_estimate_matches

    if log.truth is not None:
        check_estimate_matches(est, log, force=force)
    record = evaluation_record(est, log, alignment, poses)
    if record is None:
        raise SlamkitError(f"dataset {log.name!r} has no truth to evaluate against")
    return record.to_dict()


def _notes(est: Estimate) -> list[str]:
    """What the estimate's params say a user should know about how it was made."""
    p = est.params
    notes = []
    if p.get("cholesky_failure"):  # iSAM2's factorization="auto"
        notes.append(
            f"note: {p['cholesky_failure']}; the run was redone by QR "
            "(factorization=auto; --set factorization=qr skips the Cholesky attempt)"
        )
    if p.get("front_end_cholesky_failure"):  # SAM's association front end
        notes.append(
            f"note: {p['front_end_cholesky_failure']}; the association front end "
            "(iSAM2) was redone by QR"
        )
    if p.get("start_warning"):  # SAM stuck above its front end's solution
        notes.append(f"warning: {p['start_warning']}")
    if p.get("marginals_factorization") == "qr":
        notes.append(
            "note: the marginal covariances were computed by QR (Cholesky could not factor)"
        )
    return notes


def run_single(
    method: str,
    log: Log,
    out: str | Path | None = None,
    *,
    options: Mapping[str, Any] | None = None,
    seed: int | None = None,
    alignment: str = "se2",
    calibration: RangeCalibration | None = None,
    dataset_options: Mapping[str, str] | None = None,
    progress: Reporter | None = None,
    figure: bool = False,
    say: Callable[[str], None] = print,
) -> SingleRun:
    """Run ``method`` on ``log`` into the folder ``out`` (default ``runs/LOG-METHOD``).

    Parameters
    ----------
    options : mapping, optional
        The method's options (strings as on the command line, or values); the dataset's
        association and settings are added where the Log has rows without ids and the caller
        set none.
    seed : int, optional
        Seed of the method's generator; without one a seed is drawn, said, and recorded in
        ``config.json`` and the estimate, so that giving it repeats the run.
    alignment : {"se2", "first", "none"}
        How the estimate is aligned to the truth for the metrics and the figure.
    calibration : RangeCalibration, optional
        A range model fitted on another run, given to the method's ``range_scale`` and
        ``range_sigma`` (unless set in ``options``).
    dataset_options : mapping, optional
        The loader options ``log`` was made with, recorded in ``config.json``.
    progress : callable, optional
        A :data:`~slamkit.progress.Reporter` for the estimator's loops.
    figure : bool
        Also draw ``trajectory.png`` (off by default: matplotlib's import and the drawing take
        about 0.4 s, more than a short filter run's whole process; ``slamkit run --plot``).
    say : callable
        Where the lines saying what happens go.

    Every file is written whole (:mod:`slamkit.files`); the folder is checked before the run.

    Raises
    ------
    OutputError
        When ``out`` is a file or cannot be written (before the run), or a file cannot be
        written after it; the estimate is then kept in the system's temporary folder and the
        message says where (:func:`~slamkit.experiments.outputs.keep_estimate`).
    SlamkitError
        For an unknown method or option, a calibration the method cannot take, or an estimate
        that records a numerical failure (written, not scored).
    """
    from slamkit import __version__
    from slamkit.experiments.outputs import keep_estimate
    from slamkit.files import atomic_path, atomic_write, output_dir

    info = get_method(method)
    opts: dict[str, Any] = dict(options or {})
    by_method, chosen = unknown_association_options(log, [info.name], {info.name: opts})
    if by_method.get(info.name, {}) != opts:  # an association, or the dataset's settings
        say(describe_associations(log, chosen, {info.name: opts}, by_method))
        opts = by_method[info.name]
    if calibration is not None:
        calibrated, took = calibrated_options(calibration, [info.name], {info.name: opts})
        if not took:
            raise SlamkitError(f"--calibrate-on: {info.name} has no range_scale option to take it")
        opts = calibrated[info.name]
        say(calibration.describe())
    folder = Path(out) if out is not None else Path("runs") / f"{log.name}-{info.name}"
    output_dir(folder, "--out")
    say(
        f"running {info.name} on {log.name} ({log.num_poses} poses, "
        f"{len(log.measurements)} measurements)"
    )
    t0 = time.perf_counter()
    if progress is None:
        est = run_method(info.name, log, seed=seed, options=opts)
    else:
        with reporting(progress):
            est = run_method(info.name, log, seed=seed, options=opts)
    wall = time.perf_counter() - t0
    from slamkit.datasets.io import write_tum

    keep_estimate(est, folder)
    if seed is None:
        say(f"seed {est.seed} (drawn; --seed {est.seed} repeats the run)")
    atomic_write(folder / "trajectory.tum", lambda p: write_tum(p, est.times, est.poses))
    config = {
        "method": info.name,
        "dataset": log.name,
        "dataset_options": dict(dataset_options or {}),
        "seed": est.seed,
        "provenance": est.provenance,
        "params": dict(est.params),
        "wall_s": wall,
        "slamkit": __version__,
    }
    atomic_write(folder / "config.json", json.dumps(config, indent=2) + "\n")
    failure = est.params.get("failure")
    if failure:  # the estimate up to a numerical failure: kept for a look, not scored
        raise SlamkitError(
            f"{info.name} failed: {failure}; the estimate up to the failure (dead reckoning "
            f"after it) is in {folder}, not scored"
        )
    for note in _notes(est):
        say(note)
    say(f"wall time {wall:.2f} s; wrote {folder / 'estimate.npz'}, {folder / 'trajectory.tum'}")
    record = evaluation_record(est, log, alignment)
    drawn = None
    if figure:
        with atomic_path(folder / "trajectory.png") as tmp:
            trajectory_figure(est, log, record, tmp)
        drawn = folder / "trajectory.png"
    if record is None:
        where = f"; the estimate is drawn in {drawn}" if drawn is not None else ""
        say(f"{log.name} has no truth: no metrics written{where}")
        return SingleRun(folder, est, wall, None, drawn)
    metrics = record.to_dict()
    atomic_write(folder / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    for line in metric_lines(metrics):
        say(line)
    say(f"wrote {folder / 'metrics.json'}" + (f", {drawn}" if drawn is not None else ""))
    return SingleRun(folder, est, wall, metrics, drawn)

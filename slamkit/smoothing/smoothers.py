"""The two smoothers as callers run them, :func:`sam` and :func:`isam2`, with the Log's landmark
ids or with unknown association: the one place that dispatches between the back ends and the
association front end.

- ``association="known"``: the back end on the Log's ids, batch
  (:func:`~slamkit.smoothing.sam.sam_known`) or incremental
  (:func:`~slamkit.smoothing.isam2.isam2_known`).
- ``nn`` / ``jcbb``: the ids are found online by the iSAM2 front end
  (:func:`~slamkit.smoothing.frontend.isam2_front_end`). iSAM2's estimate is the front end's
  own; SAM solves the whole graph in batch on the ids the front end found (rejected rows left
  out), by default starting from the front end's estimate (:func:`sam_unknown`).

iSAM2's ``factorization="auto"`` is decided here too, for either path: a Cholesky run, and the
whole run again with QR where GTSAM fails numerically
(:func:`~slamkit.smoothing.isam2.cholesky_then_qr`).

The back ends (:mod:`.sam`, :mod:`.isam2`) and the front end (:mod:`.frontend`) do not import
this module; it imports them.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from slamkit.errors import EstimatorError
from slamkit.smoothing.frontend import associations, isam2_front_end, with_associations
from slamkit.smoothing.isam2 import Isam2Config, Update, cholesky_then_qr, isam2_known
from slamkit.smoothing.options import GraphOptions
from slamkit.smoothing.sam import SamConfig, Solve, sam_known
from slamkit.types import Estimate, Log

__all__ = ["WORSE_THAN_FRONT_END", "isam2", "sam", "sam_unknown", "worse_than_front_end"]


def isam2(
    log: Log, config: Isam2Config | None = None, *, record: list[Update] | None = None
) -> Estimate:
    """Incremental smoothing (iSAM2) over ``log``: see :mod:`slamkit.smoothing.isam2`, and with
    unknown association :mod:`slamkit.smoothing.frontend` (the ids it chose in
    ``params['association_ids']``).

    ``record``, when given, receives every ``(new_factors, new_values, pose)`` handed to
    ``ISAM2.update`` with known ids, in order, so the same updates can be replayed on a bare
    GTSAM loop (``benchmarks/bench_smoothing.py`` times that).

    Raises
    ------
    EstimatorError
        When the graph cannot be built (unobservable variable, named), for range-only rows with
        unknown association, or with ``on_failure="raise"`` on a numerical failure
        (``.partial`` holds the estimate so far).
    """
    config = config or Isam2Config()
    if config.factorization == "auto":
        return cholesky_then_qr(_isam2_run, log, config, record)
    return _isam2_run(log, config, record)


def _isam2_run(log: Log, config: Isam2Config, record: list[Update] | None) -> Estimate:
    """One iSAM2 run with its factorization decided, on the Log's ids or the front end's."""
    if config.association == "known":
        return isam2_known(log, config, record)
    return isam2_front_end(log, config)


def sam(
    log: Log,
    config: SamConfig | None = None,
    *,
    record: list[Solve] | None = None,
    start: Estimate | None = None,
    rng: np.random.Generator | None = None,
) -> Estimate:
    """Batch SAM on ``log`` (:func:`~slamkit.smoothing.sam.sam_known`, whose docstring gives the
    solve, ``record``, ``start`` and ``rng``); with unknown association on the ids its iSAM2 front
    end found (:func:`sam_unknown`; ``record`` and ``start`` are then unused).

    Raises
    ------
    EstimatorError
        For an unobservable variable (named), a numerical failure in GTSAM (the variable named),
        or a failed association front end.
    """
    config = config or SamConfig()
    if config.association == "known":
        return sam_known(log, config, record=record, start=start, rng=rng)
    return sam_unknown(log, config, rng)


#: SAM's batch solve counts as stuck when its total error exceeds its front end's on the same
#: ids by this factor (the two solve the same graph: within 1e-6 of each other when both
#: converge, tested; 4e-8 on Victoria).
WORSE_THAN_FRONT_END = 1.05


def worse_than_front_end(sam_error: float, front_error: float) -> str | None:
    """A warning when SAM's batch solve ended at a total error above ``WORSE_THAN_FRONT_END`` ×
    its iSAM2 front end's on the same ids: a worse local minimum than one SAM had at hand (on
    Victoria from dead reckoning: 1.64e6 against 4510, 73 m against 2.17 m of ATE)."""
    if not sam_error > WORSE_THAN_FRONT_END * front_error:
        return None
    return (
        f"SAM's batch solve ended at total error {sam_error:.6g}, above its iSAM2 front "
        f"end's {front_error:.6g} on the same ids: a worse local minimum (start it from "
        f"the front end's estimate, --set initial=front_end, or from growing prefixes, "
        f"--set initial=incremental)"
    )


def sam_unknown(log: Log, config: SamConfig, rng: np.random.Generator | None = None) -> Estimate:
    """Batch SAM with unknown association: the iSAM2 front end (:func:`isam2` with the same
    graph and association options) finds the ids, then the whole graph with those ids is solved
    in batch by :func:`~slamkit.smoothing.sam.sam_known` (rejected rows left out), from the front
    end's estimate (``initial="front_end"``) or with it as one candidate (``"global"``).

    Raises
    ------
    EstimatorError
        When the front end fails (a numerical failure in its iSAM2): its ids stop there, and a
        batch solve on them would score a run that was mostly not associated.
    """
    t0 = time.perf_counter()
    fields = {f.name for f in dataclasses.fields(GraphOptions)}
    graph_opts = {n: getattr(config, n) for n in fields}
    front = isam2(log, Isam2Config(**graph_opts, covariances="none"))
    if front.params.get("failure"):  # ids up to the failure only: never solve on them
        raise EstimatorError(
            f"sam: the iSAM2 association front end failed, so there are no ids for the whole "
            f"run: {front.params['failure']}"
        )
    ids = associations(front)
    t_front = time.perf_counter() - t0
    est = sam_known(
        with_associations(log, ids),
        dataclasses.replace(config, association="known"),
        start=front if config.initial in ("front_end", "global") else None,
        rng=rng,
    )
    params = {
        **est.params,
        "association_ids": ids.tolist(),
        "association_source": "iSAM2 online front end (slamkit.smoothing.frontend)",
        "front_end_seconds": t_front,
        "front_end_factorization": front.params["factorization_used"],
        "front_end_final_error": front.params["final_error"],
        "landmarks_pruned": front.params["landmarks_pruned"],
    }
    note = worse_than_front_end(est.params["final_error"], front.params["final_error"])
    if note:
        params["start_warning"] = note
    if "cholesky_failure" in front.params:
        params["front_end_cholesky_failure"] = front.params["cholesky_failure"]
    return dataclasses.replace(est, params=params)

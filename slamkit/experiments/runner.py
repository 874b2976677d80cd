"""The Monte Carlo runner: one seeded run per (method, run index), executed in-process, on a local
process pool or on a Dask cluster, with the same result rows whichever backend runs them.

Seeding (so that any run can be repeated alone):

- the **method seed** of run ``i`` of method ``m`` is drawn from
  ``SeedSequence([base_seed, 1, crc32(m), i])``: it seeds the ``numpy.random.Generator`` the method
  gets (:func:`run_seed`);
- the **data seed** of run ``i`` is drawn from ``SeedSequence([base_seed, 0, crc32("data"), i])``
  (:func:`data_seed`) and is shared by every method: in run ``i`` every method sees the same
  simulated world noise, so the comparison within a run is paired and fair, while the noise differs
  from run to run. Recorded datasets have no data seed (``None``); their runs differ only by the
  method seed (deterministic methods then repeat the same result in every run).

``zlib.crc32`` hashes the method name stably across processes and Python versions (Python's own
``hash()`` of a string is salted per process and must not be used).

A run is a picklable :class:`RunSpec`; :func:`execute_run` turns it into a :class:`RunResult`
(a flat row of metrics plus the estimate) and never raises for an ordinary exception: the error is
recorded in the row and the sweep goes on. :func:`execute` feeds many specs to a backend and calls
``on_result`` in the parent as each one finishes, so the caller can store it at once.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import json
import multiprocessing
import time
import traceback
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from slamkit.errors import SlamkitError
from slamkit.types import Estimate, Log

__all__ = [
    "ONLINE_FIELDS",
    "Backend",
    "RunResult",
    "RunSpec",
    "config_json",
    "data_seed",
    "derive_seed",
    "execute",
    "execute_run",
    "head",
    "head_seconds",
    "import_modules",
    "load_run_log",
    "run_seed",
]

Backend = Literal["local", "dask"]
BACKENDS: tuple[str, ...] = ("local", "dask")

#: Metrics of the online view (``Estimate.online_poses``) added to every row; ``None`` for a
#: method without online poses (batch SAM).
ONLINE_FIELDS: tuple[str, ...] = ("online_ate_mean", "online_ate_rmse", "online_ate_p90")

_DOMAIN = {"data": 0, "method": 1}

#: Seconds to wait for a Dask scheduler given with ``--scheduler``.
DASK_CONNECT_TIMEOUT_S = 30.0


def derive_seed(base_seed: int, kind: Literal["data", "method"], name: str, run: int) -> int:
    """A 63-bit seed from ``SeedSequence([base_seed, domain, crc32(name), run])``.

    ``kind`` separates the data seeds from the method seeds, so that a method called ``"data"``
    cannot collide with the dataset's stream.
    """
    if base_seed < 0 or run < 0:
        raise SlamkitError(f"seeds: base seed {base_seed} and run {run} must be non-negative")
    entropy = [int(base_seed), _DOMAIN[kind], zlib.crc32(name.encode("utf-8")), int(run)]
    state = np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))


def run_seed(base_seed: int, method: str, run: int) -> int:
    """The seed of the generator method ``method`` gets in run ``run`` (see the module doc)."""
    return derive_seed(base_seed, "method", method, run)


def data_seed(base_seed: int, run: int) -> int:
    """The seed of the simulated dataset of run ``run``, shared by every method."""
    return derive_seed(base_seed, "data", "data", run)


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to repeat one run, and nothing it cannot pickle.

    ``options`` are the method's option strings (as ``--set`` gives them); ``imports`` are modules
    the worker imports first (to register methods defined outside slamkit); ``steps`` keeps only
    the first ``steps`` steps of the log (quick looks; ``None`` = the whole run);
    ``dataset_options`` are the dataset loader's option strings (``--dataset-option``).
    """

    dataset: str
    method: str
    run: int
    seed: int
    data_seed: int | None
    options: tuple[tuple[str, str], ...] = ()
    data_dir: str | None = None
    alignment: str = "se2"
    steps: int | None = None
    imports: tuple[str, ...] = ()
    dataset_options: tuple[tuple[str, str], ...] = ()

    @property
    def key(self) -> tuple[str, int]:
        return (self.method, self.run)


@dataclass(frozen=True, eq=False)
class RunResult:
    """The outcome of one run: its row (see :mod:`slamkit.experiments.store` for the columns),
    the estimate (``None`` when the run failed) and, on failure, the traceback text."""

    spec: RunSpec
    row: Mapping[str, Any]
    estimate: Estimate | None = None
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        return self.row.get("status") == "ok"


# --------------------------------------------------------------------------------------------
# one run


def head(log: Log, steps: int) -> Log:
    """The first ``steps`` steps of ``log``: poses ``0..steps``, their controls and measurements,
    and the truth up to the last kept pose time (sparse truth such as GPS is cut by time)."""
    if steps < 1:
        raise SlamkitError(f"head: steps must be at least 1, got {steps}")
    if steps >= log.num_steps:
        return log
    from slamkit.types import Truth

    n = steps + 1
    log = log.select_measurements(log.measurements.pose_index < n)
    cov_q = log.control_cov if log.control_cov.ndim == 2 else log.control_cov[:steps]
    truth = log.truth
    if truth is not None:
        rows = truth.times <= log.times[steps]
        truth = Truth(
            truth.times[rows], truth.poses[rows], truth.landmarks, truth.source, truth.association
        )
    meta = {**log.meta, "head_steps": steps}
    return log.replace(
        times=log.times[:n],
        controls=log.controls[:steps],
        control_cov=cov_q,
        truth=truth,
        meta=meta,
    )


def head_seconds(log: Log, seconds: float | None) -> Log:
    """:func:`head` by time: the poses stamped before ``times[0] + seconds`` (all of ``log`` for
    None or a span at least the run's)."""
    if seconds is None:
        return log
    n = int(np.searchsorted(log.times, log.times[0] + seconds))
    return log if n >= log.num_poses else head(log, n - 1)


@functools.lru_cache(maxsize=4)
def _load_cached(
    name: str,
    data_dir: str | None,
    seed: int | None,
    steps: int | None,
    options: tuple[tuple[str, str], ...] = (),
) -> Log:
    from slamkit.datasets import load

    log = load(name, data_dir=data_dir, seed=seed, options=dict(options))
    return log if steps is None else head(log, steps)


def load_run_log(spec: RunSpec) -> Log:
    """The Log run ``spec`` reads (cached per process: consecutive runs on one recorded dataset
    load it once)."""
    return _load_cached(
        spec.dataset, spec.data_dir, spec.data_seed, spec.steps, spec.dataset_options
    )


def import_modules(modules: Iterable[str]) -> None:
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise SlamkitError(f"--import {name}: cannot import it ({exc})") from None


def config_json(method: str, options: Mapping[str, str]) -> str:
    """The method's resolved configuration (its defaults with ``options`` applied) as JSON."""
    from slamkit.experiments.methods import get_method, make_config

    cfg = make_config(get_method(method), options)
    return json.dumps(dataclasses.asdict(cfg), sort_keys=True, default=str)


def _metric_values(est: Estimate, log: Log, alignment: str) -> dict[str, Any]:
    """The evaluation record of ``est`` (smoothed poses) plus the online ATE."""
    from slamkit.evaluation import FIELDS, evaluate

    out: dict[str, Any] = {}
    if log.truth is None:
        out["unavailable"] = f"{log.name} has no truth: only the runtime is scored"
        secs = est.step_seconds
        out["runtime_s"] = None if secs is None else float(secs.sum())
        return out
    m = evaluate(est, log, alignment, dataset=log.name)  # type: ignore[arg-type]
    out.update({k: m.values.get(k) for k in FIELDS if k not in ("method", "dataset", "seed")})
    reasons = {k: v for k, v in m.reasons.items() if m.values.get(k) is None}
    if est.online_poses is not None:
        on = evaluate(est, log, alignment, poses="online", dataset=log.name)  # type: ignore[arg-type]
        out.update(
            {
                "online_ate_mean": on.ate_mean,
                "online_ate_rmse": on.ate_rmse,
                "online_ate_p90": on.ate_p90,
            }
        )
    else:
        reasons["online_ate_mean"] = "the method has no online poses"
    out["unavailable"] = "; ".join(f"{k}: {v}" for k, v in sorted(reasons.items()))
    return out


def execute_run(spec: RunSpec) -> RunResult:
    """Run one method once on one dataset and score it; never raises an ``Exception``.

    A failure (in loading, the method or the evaluation) gives a row with ``status="error"`` and
    the error's type and message; so does an estimate whose ``params['failure']`` says the
    method stopped early (iSAM2's ``on_failure="return"``): the poses after the failure are dead
    reckoning, not a result. ``KeyboardInterrupt`` and ``SystemExit`` still propagate.
    """
    from slamkit.experiments.methods import get_method, run_method

    row: dict[str, Any] = {
        "dataset": spec.dataset,
        "method": spec.method,
        "run": spec.run,
        "seed": spec.seed,
        "data_seed": spec.data_seed,
        "status": "error",
        "error": None,
        "family": None,
        "config": None,
        "steps": spec.steps,
    }
    try:
        import_modules(spec.imports)
        info = get_method(spec.method)
        row["family"] = info.family
        options = dict(spec.options)
        row["config"] = config_json(spec.method, options)
        log = load_run_log(spec)
        t0 = time.perf_counter()
        est = run_method(spec.method, log, seed=spec.seed, options=options)
        row["wall_s"] = time.perf_counter() - t0
        failure = est.params.get("failure")
        if failure:  # a smoother that returned the estimate up to a numerical failure
            row["error"] = f"EstimatorFailure: {' '.join(str(failure).split())}"[:2000]
            return RunResult(spec, row, None)
        row.update(_metric_values(est, log, spec.alignment))
        row["status"] = "ok"
        return RunResult(spec, row, est)
    except Exception as exc:
        text = " ".join(str(exc).split())
        row["error"] = f"{type(exc).__name__}: {text}"[:2000]
        return RunResult(spec, row, None, traceback.format_exc())


# --------------------------------------------------------------------------------------------
# backends


#: Seconds between a pool worker's checks that the process that started it is still alive.
PARENT_POLL_S = 0.5


def _exit_with_parent(parent: int) -> None:
    """Pool-worker initialiser: leave as soon as the parent process is gone.

    A parent killed outright (SIGKILL, or SIGTERM with no handler) runs no clean-up, and a worker
    in the middle of a long run would otherwise go on for minutes as an orphan.
    """
    import os
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="slamkit-parent-watch", daemon=True).start()


def _stop_now(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the running workers at once (on an interrupt)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # shutdown forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()


def _local(specs: Sequence[RunSpec], workers: int, on_result: Callable[[RunResult], None]) -> None:
    if workers <= 1:
        for spec in specs:
            on_result(execute_run(spec))
        return
    import os

    # spawn: a clean interpreter per worker (no forked locks or BLAS threads), as on macOS/Windows
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )
    pending: dict[Future[RunResult], RunSpec] = {}
    try:
        for spec in specs:
            pending[pool.submit(execute_run, spec)] = spec
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                spec = pending.pop(fut)
                try:
                    result = fut.result()
                except BrokenProcessPool as exc:
                    raise SlamkitError(
                        f"a worker process died while running {spec.method} run {spec.run} "
                        f"({exc}); the finished runs are saved: run the same command again to "
                        "resume"
                    ) from None
                on_result(result)
    except BaseException:
        # Ctrl-C, SIGTERM (the command turns it into SystemExit) or a failed store: the finished
        # runs are on disk already, so do not wait minutes for the running ones
        _stop_now(pool)
        raise
    pool.shutdown(wait=True)


def _dask(
    specs: Sequence[RunSpec],
    workers: int,
    scheduler: str | None,
    on_result: Callable[[RunResult], None],
) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise SlamkitError(
            "the dask backend needs dask[distributed]: pip install 'slamkit[distributed]'"
        ) from None
    import logging

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=max(workers, 1),
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S)
        except OSError as exc:
            raise SlamkitError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    try:
        futures = {
            client.submit(execute_run, s, pure=False, key=f"slamkit-{s.method}-{s.run}-{s.seed}"): s
            for s in specs
        }
        for fut in as_completed(list(futures)):
            spec = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or could not unpickle
                row = {
                    "dataset": spec.dataset,
                    "method": spec.method,
                    "run": spec.run,
                    "seed": spec.seed,
                    "data_seed": spec.data_seed,
                    "status": "error",
                    "steps": spec.steps,
                    "error": f"{type(exc).__name__} on the Dask cluster: {exc}",
                }
                result = RunResult(spec, row, None, traceback.format_exc())
            on_result(result)
            fut.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def execute(
    specs: Sequence[RunSpec],
    on_result: Callable[[RunResult], None],
    *,
    backend: Backend = "local",
    workers: int = 1,
    scheduler: str | None = None,
) -> None:
    """Run every spec and call ``on_result`` in this process as each finishes (in completion
    order, which differs between backends; the rows themselves do not).

    Parameters
    ----------
    backend : {"local", "dask"}
        ``local``: in this process when ``workers == 1``, else a spawn-context
        ``ProcessPoolExecutor``. ``dask``: the scheduler at ``scheduler`` (e.g.
        ``tcp://10.0.0.5:8786``), or a ``LocalCluster`` of ``workers`` single-threaded worker
        processes bound to 127.0.0.1 when ``scheduler`` is None.
    """
    if backend not in BACKENDS:
        raise SlamkitError(f"unknown backend {backend!r}; use one of {BACKENDS}")
    if scheduler is not None and backend != "dask":
        raise SlamkitError("--scheduler needs the dask backend (--backend dask)")
    if not specs:
        return
    if backend == "local":
        _local(specs, workers, on_result)
    else:
        _dask(specs, workers, scheduler, on_result)

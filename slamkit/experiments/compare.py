"""``slamkit compare``: every applicable method on one dataset, M seeded runs each, one table.

:func:`run_compare` locks the output folder, plans the runs (:func:`plan`), skips those already
in it, executes the rest on the chosen backend (:func:`slamkit.experiments.runner.execute`),
merges each row into ``results.csv`` as it arrives and rebuilds ``summary.json`` from all the
rows, then draws the figures and returns a :class:`CompareResult` whose :func:`summary_table` is
what the command prints and whose :meth:`CompareResult.raise_for_failures` makes a sweep with
failed runs fail.

Runs per method: a method that draws random numbers on the Log (``MethodInfo.is_stochastic``)
runs M times; a deterministic one runs M times on a simulated dataset (each run has its own data
seed) but only once on a recorded dataset, where every repetition would give the same estimate
and M copies of one run would pass for M independent ones in the ANEES bounds (the summary says
so). The EKF is deterministic unless it starts range-only beacons.

The summary over runs is the mean and the sample standard deviation (``ddof=1``) of each per-run
metric in docs/evaluation.md; ``anees`` over M > 1 runs is the time mean of the per-step ANEES
(``(1/M) Σ_i ε_ik``, Herranz et al. 2016, eq. 26) with the two-sided bounds ``χ²_{Mn}(α/2)/M``,
``χ²_{Mn}(1−α/2)/M`` (see docs/evaluation.md), computed from the stored estimates.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import shlex
import sys
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from slamkit.errors import RunsFailedError, SlamkitError
from slamkit.evaluation import Metrics, evaluate
from slamkit.experiments.runner import (
    Backend,
    RunResult,
    RunSpec,
    config_json,
    data_seed,
    execute,
    import_modules,
    load_run_log,
    run_seed,
)
from slamkit.experiments.store import ResultsStore
from slamkit.experiments.summary import anees_of_series, summarise, summary_table
from slamkit.files import atomic_write
from slamkit.types import Log
from slamkit.validation import check_seed

if TYPE_CHECKING:
    from slamkit.experiments.calibration import RangeCalibration

__all__ = [
    "CompareConfig",
    "CompareResult",
    "KeepEstimates",
    "RunsFailedError",
    "compare_methods",
    "load_first_log",
    "plan",
    "resolve_methods",
    "route_options",
    "run_compare",
    "summarise",
    "summary_table",
]

KeepEstimates = Literal["all", "first", "none"]


@dataclass(frozen=True)
class CompareConfig:
    """What to compare and how to run it.

    Parameters
    ----------
    dataset : str
        A registered dataset name.
    methods : tuple of str, optional
        Default: every registered method that applies to the dataset.
    runs : int
        Monte Carlo runs M per method (see the module docstring for deterministic methods).
    seed : int
        Base seed; run seeds come from (seed, method, run) and data seeds from (seed, run).
    options : mapping
        Per-method option strings ``{method: {key: value}}`` (as ``--set`` gives them).
    steps : int, optional
        Use only the first ``steps`` steps of the dataset (quick looks).
    backend, workers, scheduler
        See :func:`slamkit.experiments.runner.execute`.
    keep_estimates : {"all", "first", "none"}
        Which estimates to store (needed for the figures and the ANEES over runs).
    retry_failed : bool
        Run again the runs that failed in an earlier invocation (default: keep their error row).
    imports : tuple of str
        Modules to import first, in this process and on every worker (methods registered outside
        slamkit).
    figures : bool
        Write the figures.
    dataset_options : mapping
        The dataset loader's option strings (``--dataset-option``; ``DatasetInfo.options``).
    """

    dataset: str
    methods: tuple[str, ...] | None = None
    runs: int = 1
    seed: int = 0
    options: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    data_dir: str | None = None
    alignment: Literal["se2", "first", "none"] = "se2"
    steps: int | None = None
    backend: Backend = "local"
    workers: int = 1
    scheduler: str | None = None
    keep_estimates: KeepEstimates = "all"
    retry_failed: bool = False
    imports: tuple[str, ...] = ()
    figures: bool = True
    dataset_options: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise SlamkitError(f"compare: --runs must be at least 1, got {self.runs}")
        if self.workers < 1:
            raise SlamkitError(f"compare: --workers must be at least 1, got {self.workers}")
        if self.seed < 0:
            raise SlamkitError(f"compare: --seed must be non-negative, got {self.seed}")
        check_seed(self.seed, "compare: --seed")
        if self.keep_estimates not in ("all", "first", "none"):
            raise SlamkitError(f"compare: keep_estimates {self.keep_estimates!r} unknown")


@dataclass(frozen=True, eq=False)
class CompareResult:
    """What :func:`run_compare` did and found."""

    out: Path
    methods: tuple[str, ...]
    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    executed: list[tuple[str, int]]
    skipped: int
    figures: list[Path]

    @property
    def failures(self) -> list[tuple[str, int, str]]:
        """The failed runs in the folder as (method, run, the error's one line)."""
        return [
            (str(r["method"]), int(r["run"]), " ".join(str(r.get("error") or "").split()))
            for r in self.rows
            if r["status"] != "ok"
        ]

    def raise_for_failures(self) -> None:
        """Raise :class:`RunsFailedError` listing the failed runs, one line each, if any."""
        failures = self.failures
        if not failures:
            return
        lines = [
            f"{len(failures)} of {len(self.rows)} runs in {self.out} failed "
            "(--retry-failed runs them again):"
        ]
        lines += [f"  {m} run {r}: {e}" for m, r, e in failures]
        raise RunsFailedError("\n".join(lines), failures)


def _simulated(dataset: str) -> bool:
    from slamkit.datasets import registry

    return registry.get(dataset).kind == "simulated"


def _data_seed(cfg: CompareConfig, run: int) -> int | None:
    return data_seed(cfg.seed, run) if _simulated(cfg.dataset) else None


def _dataset_options(cfg: CompareConfig) -> tuple[tuple[str, str], ...]:
    return tuple(sorted((str(k), str(v)) for k, v in cfg.dataset_options.items()))


def _log_of(cfg: CompareConfig, method: str, run: int) -> Log:
    spec = RunSpec(
        cfg.dataset,
        method,
        run,
        0,
        _data_seed(cfg, run),
        data_dir=cfg.data_dir,
        steps=cfg.steps,
        dataset_options=_dataset_options(cfg),
    )
    return load_run_log(spec)


def load_first_log(cfg: CompareConfig) -> Log:
    """The Log of run 0 (what ``applies`` is decided on)."""
    return _log_of(cfg, "-", 0)


def resolve_methods(cfg: CompareConfig, log: Log) -> list[str]:
    """The methods to run: ``cfg.methods`` (checked) or every registered one that applies."""
    from slamkit.experiments.methods import get_method, list_methods, make_config

    import_modules(cfg.imports)
    if cfg.methods is None:
        names = [m.name for m in list_methods() if m.applies(log)]
    else:
        names = list(dict.fromkeys(cfg.methods))
        for name in names:
            if not get_method(name).applies(log):
                raise SlamkitError(f"method {name!r} does not apply to dataset {log.name!r}")
    unknown = sorted(set(cfg.options) - set(names))
    if unknown:
        raise SlamkitError(f"options given for {', '.join(unknown)}, which is not being run")
    for name in names:
        make_config(get_method(name), cfg.options.get(name, {}))  # reject bad options early
    return names


def _runs_of(cfg: CompareConfig, method: str, log: Log | None = None) -> int:
    from slamkit.experiments.methods import get_method, make_config

    info = get_method(method)
    config = make_config(info, cfg.options.get(method, {})) if log is not None else None
    if info.is_stochastic(log, config) or _simulated(cfg.dataset):
        return cfg.runs
    return 1


def plan(cfg: CompareConfig, methods: Sequence[str], log: Log | None = None) -> list[RunSpec]:
    """Every run of the sweep, run index first (so run 0 of every method comes early). With the
    dataset's ``log``, a method that draws no random numbers on it runs once on recorded data."""
    specs = []
    counts = {m: _runs_of(cfg, m, log) for m in methods}
    for run in range(cfg.runs):
        for m in methods:
            if run >= counts[m]:
                continue
            opts = tuple(sorted((k, str(v)) for k, v in cfg.options.get(m, {}).items()))
            specs.append(
                RunSpec(
                    dataset=cfg.dataset,
                    method=m,
                    run=run,
                    seed=run_seed(cfg.seed, m, run),
                    data_seed=_data_seed(cfg, run),
                    options=opts,
                    data_dir=cfg.data_dir,
                    alignment=cfg.alignment,
                    steps=cfg.steps,
                    imports=tuple(cfg.imports),
                    dataset_options=_dataset_options(cfg),
                )
            )
    return specs


def _manifest(cfg: CompareConfig, methods: Sequence[str]) -> dict[str, Any]:
    from slamkit import __version__

    return {
        "dataset": cfg.dataset,
        "base_seed": cfg.seed,
        "alignment": cfg.alignment,
        "steps": cfg.steps,
        "runs": cfg.runs,
        "methods": list(methods),
        "dataset_options": dict(_dataset_options(cfg)),
        "options": {m: dict(sorted(cfg.options.get(m, {}).items())) for m in methods},
        # the resolved configurations (defaults included): a resume after the code's defaults
        # changed would otherwise mix rows of two configurations under one method name
        "configs": {m: json.loads(config_json(m, cfg.options.get(m, {}))) for m in methods},
        "slamkit": __version__,
    }


# --------------------------------------------------------------------------------------------
# ANEES over the stored runs


def _stored_metrics(
    store: ResultsStore, cfg: CompareConfig, method: str, run: int
) -> Metrics | None:
    """Evaluate a stored estimate again (with its series, for figures and ANEES)."""
    est = store.load_estimate(method, run)
    if est is None:
        return None
    log = _log_of(cfg, method, run)
    if log.truth is None:
        return None
    return evaluate(est, log, cfg.alignment, dataset=log.name)


def _anees_over_runs(
    store: ResultsStore, cfg: CompareConfig, method: str, runs: list[int], alpha: float = 0.05
) -> dict[str, Any]:
    """ANEES over the stored runs of one method (see docs/evaluation.md), or the reason it is
    unavailable."""
    if len(runs) < 2:
        return {"reason": "fewer than two successful runs"}
    series = []
    for r in runs:
        m = _stored_metrics(store, cfg, method, r)
        if m is None or m.series is None:
            return {"reason": f"run {r}: no stored estimate or no truth to score it against"}
        if m.series.nees is None or m.series.nees_dof is None:
            return {"reason": "the method has no pose covariances"}
        series.append(m.series)
    return anees_of_series(series, alpha)


# --------------------------------------------------------------------------------------------
# the command


def _say_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _command_line(command: str | Sequence[str] | None) -> str:
    """What ``summary.json`` and the lock record as the command: ``command`` as given (a list
    is quoted for a shell), else this process's, with the program's path cut to its name."""
    if isinstance(command, str):
        return command
    argv = list(sys.argv if command is None else command)
    if argv:
        argv[0] = os.path.basename(argv[0]) or argv[0]
    return shlex.join(argv)


def run_compare(
    cfg: CompareConfig,
    out: str | Path,
    *,
    progress: bool = False,
    on_result: Callable[[RunResult], None] | None = None,
    say: Callable[[str], None] | None = None,
    command: str | Sequence[str] | None = None,
) -> CompareResult:
    """Run the sweep into ``out`` (resuming what is there), then summarise and draw it.

    Writes ``out/results.csv``, ``out/summary.json``, ``out/summary.md``, ``out/figures/*.png``
    (see :mod:`slamkit.experiments.store` for the layout), each whole and in place at once.
    The folder is locked for the sweep (:class:`~slamkit.experiments.lock.FolderLock`): a second
    sweep on it raises :class:`~slamkit.experiments.lock.LockHeldError` naming this one; a lock
    left by a dead process is taken over, and ``say`` (default: stderr) is told. The summary
    and the figures describe every row of ``results.csv``, those of earlier sweeps into the
    folder included, and the summary is rewritten after every stored run. ``command`` is what
    the folder records as the command (default: this process's command line). ``on_result`` is
    called in this process after each run is stored. On a Log with measurements that carry no
    landmark id, a method given no ``association`` gets its unknown-association default
    (:func:`~slamkit.experiments.methods.unknown_association_options`, as ``slamkit compare``
    does), recorded in the sweep's options (``sweep.json``).

    Failed runs do not raise: :attr:`CompareResult.failures` lists them and
    :meth:`CompareResult.raise_for_failures` raises :class:`RunsFailedError`.

    Raises
    ------
    OutputError
        When ``out`` is a file, cannot be written or fills up (what was stored stays).
    LockHeldError
        When another live sweep holds ``out``.
    """
    from slamkit.experiments.lock import FolderLock
    from slamkit.files import clean_temporaries, output_dir

    out = Path(out)
    say = _say_stderr if say is None else say
    log0 = load_first_log(cfg)
    methods = resolve_methods(cfg, log0)
    from slamkit.experiments.methods import unknown_association_options

    options, _ = unknown_association_options(log0, methods, cfg.options)
    cfg = dataclasses.replace(cfg, options={**cfg.options, **options})
    cmd = _command_line(command)
    output_dir(out, "compare: --out")
    with FolderLock(out, command=cmd, say=say):
        clean_temporaries(out)
        store = ResultsStore(out)
        store.open({**_manifest(cfg, methods), "commands": [cmd]})
        return _run_locked(cfg, store, methods, log0, cmd, progress, on_result)


def _run_locked(
    cfg: CompareConfig,
    store: ResultsStore,
    methods: list[str],
    log0: Log,
    cmd: str,
    progress: bool,
    on_result: Callable[[RunResult], None] | None,
) -> CompareResult:
    done = store.finished(cfg.retry_failed)
    specs = plan(cfg, methods, log0)
    todo = [s for s in specs if s.key not in done]
    executed: list[tuple[str, int]] = []
    context = _context(cfg, log0, cmd)

    from tqdm import tqdm

    bar = tqdm(
        total=len(todo),
        desc=f"compare {cfg.dataset}",
        unit="run",
        disable=not progress,
        file=None,
        dynamic_ncols=True,
    )
    failed = 0

    def store_one(result: RunResult) -> None:
        nonlocal failed
        keep = cfg.keep_estimates == "all" or (
            cfg.keep_estimates == "first" and result.spec.run == 0
        )
        store.append(result, keep_estimate=keep)
        _write_summary(store, cfg, log0, context, complete=False)
        executed.append(result.spec.key)
        failed += 0 if result.ok else 1
        bar.set_postfix_str(f"last {result.spec.method} #{result.spec.run}, failed {failed}")
        bar.update(1)
        if on_result is not None:
            on_result(result)

    try:
        execute(todo, store_one, backend=cfg.backend, workers=cfg.workers, scheduler=cfg.scheduler)
    finally:
        bar.close()
    store.finalise()
    summary, rows, every, anees_by = _write_summary(store, cfg, log0, context, complete=True)
    figures: list[Path] = []
    if cfg.figures:
        figures = _write_figures(store, cfg, every, rows, anees_by, log0)
    return CompareResult(
        store.root, tuple(every), rows, summary, executed, len(specs) - len(todo), figures
    )


def _context(cfg: CompareConfig, log0: Log, cmd: str) -> dict[str, Any]:
    """What the summary records about how the sweep was made: the command, the versions, the
    code revision, the dataset's provenance (run 0's Log)."""
    from slamkit.experiments.benchstamp import revision
    from slamkit.experiments.report import versions
    from slamkit.provenance import log_provenance

    return {
        "command": cmd,
        "versions": versions(),
        "revision": revision(),
        "provenance": {**log_provenance(log0), "source": log0.meta.get("source")},
    }


def _methods_in(store: ResultsStore, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The methods with rows in the folder, in the sweep's order."""
    present = {str(r["method"]) for r in rows}
    order = [m for m in store.manifest().get("methods", []) if m in present]
    return order + sorted(present - set(order))


def _write_summary(
    store: ResultsStore,
    cfg: CompareConfig,
    log0: Log,
    context: Mapping[str, Any],
    *,
    complete: bool,
) -> tuple[dict[str, Any], list[dict[str, Any]], list[str], dict[str, dict[str, Any]]]:
    """Rebuild ``summary.json`` and ``summary.md`` from the rows of ``results.csv`` (all of
    them, earlier sweeps' included); the ANEES over runs only when ``complete`` (it reads every
    stored estimate again). Returns the summary, the rows, their methods and the ANEES."""
    rows = store.ordered()
    every = _methods_in(store, rows)
    anees_by: dict[str, dict[str, Any]] = {}
    if complete and log0.truth is not None:
        for m in every:
            ok_runs = sorted(
                int(r["run"]) for r in rows if r["method"] == m and r["status"] == "ok"
            )
            if len(ok_runs) > 1:
                anees_by[m] = _anees_over_runs(store, cfg, m, ok_runs)
    per_method = summarise(rows, every, anees_by)
    notes = []
    if log0.truth is None:
        notes.append(f"{log0.name} has no truth: only runtimes are scored")
    single = [m for m in every if cfg.runs > 1 and _runs_once(cfg, m, log0)]
    if single:
        notes.append(f"deterministic on recorded data, run once: {', '.join(single)}")
    by_distance = sorted({r["method"] for r in rows if r.get("map_matching") == "distance"})
    if by_distance:  # the evaluator's kindest reading of a map, so the table says it was used
        notes.append(
            f"map_mean of {', '.join(by_distance)}: landmarks paired with the true ones "
            "by distance after alignment (no row carries a true id)"
        )
    if not complete:
        notes.append("the sweep is running: the ANEES over runs comes when it ends")
    manifest = store.manifest()
    summary: dict[str, Any] = {
        "dataset": cfg.dataset,
        "dataset_options": dict(_dataset_options(cfg)),
        "base_seed": cfg.seed,
        "runs": int(manifest.get("runs", cfg.runs)),
        "steps": cfg.steps,
        "alignment": cfg.alignment,
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "backend": cfg.backend,
        "workers": cfg.workers,
        "methods": per_method,
        "note": "; ".join(notes) or None,
        "complete": complete,
        "results": {"rows": len(rows), "sha256": store.results_sha256},
        **context,
        "commands": manifest.get("commands", []),
    }
    atomic_write(store.root / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    atomic_write(store.root / "summary.md", summary_table(summary, markdown=True) + "\n")
    return summary, rows, every, anees_by


def _runs_once(cfg: CompareConfig, method: str, log0: Log) -> bool:
    """Whether ``method`` runs once here (deterministic on recorded data); False for a method
    of an earlier sweep that is not registered in this process."""
    try:
        return _runs_of(cfg, method, log0) == 1
    except SlamkitError:
        return False


def _write_figures(
    store: ResultsStore,
    cfg: CompareConfig,
    methods: Sequence[str],
    rows: Sequence[Mapping[str, Any]],
    anees_by: Mapping[str, Mapping[str, Any]],
    log0: Log,
) -> list[Path]:
    from slamkit import plotting
    from slamkit import plotting as figs
    from slamkit.files import atomic_path

    d = store.root / "figures"
    written: list[Path] = []

    def draw(name: str, plot: Callable[[Path], object]) -> None:
        with atomic_path(d / name) as tmp:
            plot(tmp)
        written.append(d / name)

    ok0 = [
        m
        for m in methods
        if any(r["method"] == m and r["run"] == 0 and r["status"] == "ok" for r in rows)
    ]
    draw("runtime.png", lambda p: figs.plot_runtime_bars(summarise(rows, methods), path=p))
    if log0.truth is None:
        ests = [e for e in (store.load_estimate(m, 0) for m in ok0) if e is not None]
        if ests:
            title = f"{log0.name}: estimates (no truth)"
            draw("trajectories.png", lambda p: figs.plot_estimates(ests, title=title, path=p))
        return written
    records = [(m, _stored_metrics(store, cfg, m, 0)) for m in ok0]
    recs = [(m, r) for m, r in records if r is not None]
    if not recs:
        return written
    names = [m for m, _ in recs]
    ms = [r for _, r in recs]
    draw("trajectories.png", lambda p: plotting.plot_trajectories(ms, labels=names, path=p))
    draw("error-time.png", lambda p: plotting.plot_error_over_time(ms, "ate", labels=names, path=p))
    draw("error-cdf.png", lambda p: plotting.plot_error_cdf(ms, "ate", labels=names, path=p))
    with_cov = [(m, r) for m, r in recs if r.series is not None and r.series.nees is not None]
    if with_cov:
        draw(
            "nees.png",
            lambda p: plotting.plot_nees(
                [r for _, r in with_cov], labels=[m for m, _ in with_cov], path=p
            ),
        )
    curves = {m: a for m, a in anees_by.items() if "value" in a}
    if curves:
        draw("anees.png", lambda p: figs.plot_anees_panels(curves, path=p))
    return written


def default_workers() -> int:
    """Worker processes by default: the CPU count."""
    return max(1, os.cpu_count() or 1)


def route_options(
    sets: Mapping[str, str], particles: int | None, methods: Sequence[str]
) -> dict[str, dict[str, str]]:
    """Options per method from ``slamkit compare``'s ``--set``: ``METHOD.KEY`` (the method's
    name with ``_`` for ``-``) for that method, a bare ``KEY`` for every method that has the
    option (at least one must); ``particles`` for every method with a ``particles`` option.

    Raises
    ------
    SlamkitError
        For a ``METHOD.KEY`` of a method not compared, or a ``KEY`` none of them has.
    """
    from slamkit.experiments.methods import get_method

    fields = {m: {f.name for f in dataclasses.fields(get_method(m).config_type)} for m in methods}
    out: dict[str, dict[str, str]] = {}
    for key, value in sets.items():
        method, dot, opt = key.rpartition(".")
        if dot:
            method = method.replace("_", "-")
            if method not in fields:
                raise SlamkitError(f"--set {key}: {method!r} is not among the methods compared")
            out.setdefault(method, {})[opt] = value
            continue
        having = [m for m in methods if key in fields[m]]
        if not having:
            raise SlamkitError(f"--set {key}: none of the methods compared has this option")
        for m in having:
            out.setdefault(m, {})[key] = value
    if particles is not None:
        for m in methods:
            if "particles" in fields[m]:
                out.setdefault(m, {})["particles"] = str(particles)
    return out


def compare_methods(
    base: CompareConfig,
    log: Log,
    out: str | Path | None = None,
    *,
    sets: Mapping[str, str] | None = None,
    particles: int | None = None,
    calibration: RangeCalibration | None = None,
    progress: bool = False,
    say: Callable[[str], None] = print,
) -> CompareResult:
    """``slamkit compare``: the methods of ``base`` (every one that applies to ``log``, its
    first run's Log, when it names none) with ``sets`` routed to them (:func:`route_options`),
    the dataset's association and settings filled in where ``log`` has rows without ids, and a
    range ``calibration`` given to every method with a ``range_scale`` option; run into ``out``
    (default ``runs/compare-LOG``), saying what was chosen, the table and the files written."""
    from slamkit.experiments.calibration import calibrated_options
    from slamkit.experiments.methods import describe_associations, unknown_association_options

    methods = resolve_methods(base, log)
    options = route_options(sets or {}, particles, methods)
    filled, chosen = unknown_association_options(log, methods, options)
    if filled != options:  # an association, or the dataset's settings
        say(describe_associations(log, chosen, options, filled))
    options = filled
    if calibration is not None:
        options, took = calibrated_options(calibration, methods, options)
        say(f"{calibration.describe()}; taken by {', '.join(took) or 'no method'}")
    cfg = dataclasses.replace(base, methods=tuple(methods), options=options)
    folder = Path(out) if out is not None else Path("runs") / f"compare-{log.name}"
    where = cfg.scheduler or (
        f"{cfg.workers} worker(s)"
        if cfg.backend == "local"
        else f"a local Dask cluster of {cfg.workers} worker(s)"
    )
    say(
        f"comparing {', '.join(methods)} on {log.name} ({log.num_poses} poses, "
        f"{len(log.measurements)} measurements), {cfg.runs} run(s), seed {cfg.seed}, on {where}"
    )
    t0 = _time.perf_counter()
    res = run_compare(cfg, folder, progress=progress)
    wall = _time.perf_counter() - t0
    say(summary_table(res.summary))
    say(f"\n{len(res.executed)} run(s) executed, {res.skipped} already in {folder}; {wall:.1f} s")
    say(
        f"wrote {folder / 'results.csv'}, {folder / 'summary.json'}"
        + (f", {len(res.figures)} figures in {folder / 'figures'}" if res.figures else "")
    )
    return res

"""The Monte Carlo runner and the results store: seeding, one run repeated alone, the same rows
from every backend, resuming an interrupted sweep, failed runs recorded while the rest go on."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import subprocess
import sys
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from slamkit.errors import EstimatorError, SlamkitError
from slamkit.experiments.compare import (
    CompareConfig,
    plan,
    run_compare,
    summarise,
    summary_table,
)
from slamkit.experiments.methods import MethodInfo, register_method
from slamkit.experiments.runner import (
    RunSpec,
    data_seed,
    execute,
    execute_run,
    head,
    head_seconds,
    run_seed,
)
from slamkit.experiments.store import (
    COLUMNS,
    TIMING_COLUMNS,
    ResultsStore,
    comparable,
    format_cell,
    parse_cell,
)
from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning

# --------------------------------------------------------------------------------------------
# test-only methods, registered when this module is imported (also on the workers, through
# CompareConfig.imports = (THIS,))

THIS = __name__
FAIL_BELOW = 0.4


@dataclasses.dataclass(frozen=True)
class FlakyConfig:
    fail_below: float = FAIL_BELOW


def _flaky(log, rng, cfg):
    """Dead reckoning that fails when its first uniform draw is below ``fail_below``: which runs
    fail follows from their seeds alone, so the test can predict them."""
    u = rng.random()
    if u < cfg.fail_below:
        raise EstimatorError(f"injected failure (u={u:.3f})")
    return dead_reckoning(log, DeadReckoningConfig())


with contextlib.suppress(ValueError):  # already registered (imported twice under two names)
    register_method(
        MethodInfo(
            "test-flaky", "baseline", "fails on some seeds", FlakyConfig, _flaky, stochastic=True
        )
    )


@dataclasses.dataclass(frozen=True)
class SleepyConfig:
    pid_dir: str = ""
    seconds: float = 120.0


def _sleepy(log, rng, cfg):
    """Writes its worker's pid to ``pid_dir`` and sleeps: a run that outlives its parent."""
    import os
    import time
    from pathlib import Path

    Path(cfg.pid_dir, f"{os.getpid()}.pid").write_text("")
    time.sleep(cfg.seconds)
    return dead_reckoning(log, DeadReckoningConfig())


with contextlib.suppress(ValueError):
    register_method(
        MethodInfo("test-sleepy", "baseline", "sleeps (orphan test)", SleepyConfig, _sleepy)
    )


def _stops_early(log, rng, cfg):
    """Dead reckoning that says it failed, as iSAM2 does with ``on_failure='return'``."""
    est = dead_reckoning(log, DeadReckoningConfig())
    return dataclasses.replace(est, params={**est.params, "failure": "injected: stopped at pose 3"})


with contextlib.suppress(ValueError):
    register_method(
        MethodInfo(
            "test-stops-early",
            "baseline",
            "returns a failed estimate",
            DeadReckoningConfig,
            _stops_early,
        )
    )

CHEAP = ("dead-reckoning", "sam", "ekf")


def _cfg(**kw) -> CompareConfig:
    base = dict(
        dataset="sim-floor",
        methods=CHEAP,
        runs=3,
        seed=7,
        steps=120,
        workers=1,
        figures=False,
        imports=(THIS,),
    )
    base.update(kw)
    return CompareConfig(**base)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> Callable[[int], tuple[Any, Path]]:
    """``sweep(workers)``: the result and folder of ``_cfg(workers=workers)``'s sweep, made once
    for the tests that compare with it (they only read its folder)."""
    made: dict[int, tuple[Any, Path]] = {}

    def get(workers: int) -> tuple[Any, Path]:
        if workers not in made:
            out = tmp_path_factory.mktemp(f"sweep-{workers}")
            made[workers] = (run_compare(_cfg(workers=workers), out), out)
        return made[workers]

    return get


# --------------------------------------------------------------------------------------------
# seeding


def test_run_seed_is_the_documented_seed_sequence():
    for base, method, run in [(0, "ekf", 0), (7, "dead-reckoning", 12), (2**40, "sam", 3)]:
        entropy = [base, 1, zlib.crc32(method.encode()), run]
        want = int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0] >> np.uint64(1))
        assert run_seed(base, method, run) == want
    want = int(
        np.random.SeedSequence([5, 0, zlib.crc32(b"data"), 2]).generate_state(1, np.uint64)[0]
        >> np.uint64(1)
    )
    assert data_seed(5, 2) == want


def test_seeds_are_the_same_in_another_interpreter():
    """No salted hash(): a fresh process (with another PYTHONHASHSEED) derives the same seeds."""
    code = (
        "from slamkit.experiments.runner import run_seed, data_seed;"
        "print(run_seed(3, 'fastslam2', 9), data_seed(3, 9))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONHASHSEED": "12345", "PATH": ""},
    )
    assert out.stdout.split() == [str(run_seed(3, "fastslam2", 9)), str(data_seed(3, 9))]


def test_seeds_do_not_collide():
    """20 bases × 10 methods × 100 runs = 20 000 63-bit seeds: a collision among independent
    uniform seeds has probability ≈ n²/2⁶⁴ ≈ 2e-11 (the false-alarm rate of this test)."""
    methods = ["ekf", "fastslam1", "fastslam2", "ro-fastslam", "sam", "isam2", "a", "b", "ab", "ba"]
    seeds = {run_seed(b, m, r) for b in range(20) for m in methods for r in range(100)}
    assert len(seeds) == 20 * 10 * 100
    assert all(0 <= s < 2**63 for s in seeds)


def test_every_method_of_a_run_sees_the_same_data_seed():
    specs = plan(_cfg(), CHEAP)
    by_run: dict[int, set] = {}
    for s in specs:
        by_run.setdefault(s.run, set()).add(s.data_seed)
    assert all(len(v) == 1 for v in by_run.values())
    assert len({next(iter(v)) for v in by_run.values()}) == 3  # and differ between runs


def test_recorded_dataset_runs_deterministic_methods_once(plaza2):
    cfg = CompareConfig(dataset="plaza2", methods=("dead-reckoning", "ekf"), runs=4)
    specs = plan(cfg, cfg.methods)
    assert [s.run for s in specs if s.method == "dead-reckoning"] == [0]
    assert [s.run for s in specs if s.method == "ekf"] == [0, 1, 2, 3]
    assert {s.data_seed for s in specs} == {None}
    # plaza2 is range-only: with its Log the EKF still runs four times (its beacon filters draw)
    specs = plan(cfg, cfg.methods, plaza2)
    assert [s.run for s in specs if s.method == "ekf"] == [0, 1, 2, 3]


def test_ekf_on_bearing_range_data_draws_nothing_so_runs_once_on_recorded_data():
    """The EKF's only random numbers start range-only beacons: on bearing-range rows it leaves
    the generator untouched, so on a recorded bearing-range Log (here a simulated Log standing
    in for one: only its rows matter to the plan) compare runs it once, not M identical times
    whose ANEES bounds would count them as independent."""
    from slamkit.datasets import load
    from slamkit.experiments.methods import get_method
    from slamkit.filtering.ekf import run_ekf

    log = load("sim-floor", seed=1)
    assert not log.measurements.range_only.any()
    rng = np.random.default_rng(5)
    before = rng.bit_generator.state
    a = run_ekf(log, rng)
    assert rng.bit_generator.state == before
    b = run_ekf(log, np.random.default_rng(6))
    np.testing.assert_array_equal(a.poses, b.poses)
    info = get_method("ekf")
    assert info.is_stochastic() and not info.is_stochastic(log)
    cfg = CompareConfig(dataset="carpark", methods=("ekf",), runs=4)
    assert [s.run for s in plan(cfg, cfg.methods, log)] == [0]


# --------------------------------------------------------------------------------------------
# the store


@pytest.mark.parametrize("x", [0.1, 1 / 3, -2.5e-300, 1e300, 123456789.123456789, 0.0])
def test_float_cells_round_trip_exactly(x):
    assert parse_cell("ate_mean", format_cell(x)) == x
    assert format_cell(float("nan")) == "" and parse_cell("ate_mean", "") is None


def test_head_keeps_the_first_steps(rng):
    from slamkit.datasets import load

    log = load("sim-floor", seed=1)
    h = head(log, 50)
    assert h.num_poses == 51 and len(h.controls) == 50
    assert (h.measurements.pose_index <= 50).all()
    assert len(h.measurements) == int((log.measurements.pose_index <= 50).sum())
    assert h.truth is not None and h.truth.times[-1] <= h.times[-1]
    np.testing.assert_array_equal(h.times, log.times[:51])
    assert head(log, 10**6) is log
    with pytest.raises(SlamkitError, match="at least 1"):
        head(log, 0)


def test_head_seconds_is_head_by_time():
    from slamkit.datasets import load

    log = load("sim-floor", seed=1)
    span = float(log.times[40] - log.times[0])  # poses 0..39 lie before it
    h = head_seconds(log, span)
    assert h.num_poses == 40 and (h.times < log.times[0] + span).all()
    np.testing.assert_array_equal(h.measurements.range, head(log, 39).measurements.range)
    assert head_seconds(log, None) is log
    assert head_seconds(log, float(log.times[-1] - log.times[0]) + 1.0) is log


# --------------------------------------------------------------------------------------------
# one run alone, and the same rows from every backend


def test_a_run_repeated_alone_gives_its_row(sweep):
    res, folder = sweep(1)
    spec = next(s for s in plan(_cfg(), CHEAP) if s.method == "ekf" and s.run == 2)
    alone = execute_run(spec)
    assert alone.ok, alone.row.get("error")
    row = next(r for r in res.rows if r["method"] == "ekf" and r["run"] == 2)
    assert comparable([alone.row]) == comparable([row])
    assert alone.estimate is not None
    stored = ResultsStore(folder).load_estimate("ekf", 2)
    assert stored is not None
    np.testing.assert_array_equal(stored.poses, alone.estimate.poses)


def test_an_estimate_that_says_it_failed_is_a_failed_run_not_a_score():
    spec = RunSpec("sim-floor", "test-stops-early", 0, 1, 1, steps=50, imports=(THIS,))
    res = execute_run(spec)
    assert not res.ok and res.estimate is None
    assert res.row["error"] == "EstimatorFailure: injected: stopped at pose 3"
    assert "ate_rmse" not in res.row


def test_pool_of_two_workers_gives_the_in_process_rows(sweep):
    (one, one_dir), (two, two_dir) = sweep(1), sweep(2)
    assert len(one.rows) == len(two.rows) == 9
    assert all(r["status"] == "ok" for r in one.rows)
    assert comparable(one.rows) == comparable(two.rows)
    # the finalised files are the same line for line once the timing cells are blanked
    assert _untimed_lines(one_dir) == _untimed_lines(two_dir)


def _untimed_lines(root):
    import csv

    with (root / "results.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    idx = [COLUMNS.index(c) for c in TIMING_COLUMNS]
    return [[c if i not in idx else "" for i, c in enumerate(r)] for r in rows[1:]]


@pytest.mark.slow
def test_dask_local_cluster_gives_the_local_pool_rows(tmp_path, sweep):
    pytest.importorskip("distributed")
    pool, pool_dir = sweep(2)
    dask = run_compare(_cfg(workers=2, backend="dask"), tmp_path / "dask")
    assert comparable(pool.rows) == comparable(dask.rows)
    assert _untimed_lines(pool_dir) == _untimed_lines(tmp_path / "dask")


def test_scheduler_needs_the_dask_backend():
    with pytest.raises(SlamkitError, match="dask backend"):
        execute([RunSpec("sim-floor", "dead-reckoning", 0, 1, 1)], print, scheduler="tcp://x:1")


# --------------------------------------------------------------------------------------------
# interruption and resume


class _Interrupt:
    """Raises KeyboardInterrupt after ``n`` stored runs (as Ctrl-C or a kill would)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.seen: list[tuple[str, int]] = []

    def __call__(self, result) -> None:
        self.seen.append(result.spec.key)
        if len(self.seen) >= self.n:
            raise KeyboardInterrupt


@pytest.mark.parametrize("workers", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_an_interrupted_sweep_resumes_with_only_the_missing_runs(tmp_path, workers, sweep):
    cfg = _cfg(workers=workers)
    stop = _Interrupt(4)
    with pytest.raises(KeyboardInterrupt):
        run_compare(cfg, tmp_path, on_result=stop)
    store = ResultsStore(tmp_path)
    before = {(r["method"], r["run"]): r for r in store.rows()}
    assert set(before) == set(stop.seen[:4]) or set(stop.seen[:4]) <= set(before)
    assert 4 <= len(before) < 9
    res = run_compare(cfg, tmp_path)
    all_keys = {s.key for s in plan(cfg, CHEAP)}
    assert set(res.executed) == all_keys - set(before)
    assert res.skipped == len(before)
    after = {(r["method"], r["run"]): r for r in res.rows}
    assert set(after) == all_keys
    for key, row in before.items():  # untouched, timing included: they were not run again
        assert format_cell(after[key]["wall_s"]) == format_cell(row["wall_s"])
    fresh, _ = sweep(1)  # the same sweep uninterrupted, in one process
    assert comparable(fresh.rows) == comparable(res.rows)


def test_a_torn_last_line_is_dropped_and_that_run_redone(tmp_path):
    cfg = _cfg(methods=("dead-reckoning",), runs=3)
    full = run_compare(cfg, tmp_path)
    path = tmp_path / "results.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])  # killed mid-write
    assert len(ResultsStore(tmp_path).rows()) == 2
    again = run_compare(cfg, tmp_path)
    assert again.executed == [("dead-reckoning", 2)]
    assert comparable(again.rows) == comparable(full.rows)


def test_a_different_sweep_in_the_same_folder_is_refused(tmp_path):
    run_compare(_cfg(methods=("dead-reckoning",), runs=1), tmp_path)
    with pytest.raises(SlamkitError, match="base_seed"):
        run_compare(_cfg(methods=("dead-reckoning",), runs=1, seed=8), tmp_path)
    # more runs and new methods extend it
    res = run_compare(_cfg(methods=("dead-reckoning", "sam"), runs=2), tmp_path)
    assert sorted(res.executed) == [("dead-reckoning", 1), ("sam", 0), ("sam", 1)]


def test_a_resume_after_the_method_defaults_changed_is_refused(tmp_path):
    cfg = _cfg(methods=("dead-reckoning",), runs=1)
    run_compare(cfg, tmp_path)
    manifest = json.loads((tmp_path / "sweep.json").read_text())
    assert "dead-reckoning" in manifest["configs"]
    # what an edit of DeadReckoningConfig's defaults between two invocations looks like on disk
    key = next(iter(manifest["configs"]["dead-reckoning"]))
    manifest["configs"]["dead-reckoning"][key] = "an older default"
    (tmp_path / "sweep.json").write_text(json.dumps(manifest))
    with pytest.raises(SlamkitError, match=f"configuration differs.*{key}"):
        run_compare(dataclasses.replace(cfg, runs=2), tmp_path)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as fh:
            state = next(line for line in fh if line.startswith("State:"))
    except FileNotFoundError:
        return False
    return "Z" not in state.split()[1]  # a zombie has exited


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM"])
def test_killing_a_sweep_ends_its_pool_workers(tmp_path, how):
    import os
    import signal
    import time
    from pathlib import Path

    pids = tmp_path / "pids"
    pids.mkdir()
    code = (
        "import sys; from slamkit.cli import main; "
        f"sys.exit(main(['compare', '--dataset', 'sim-floor', '--methods', 'test-sleepy', "
        f"'--runs', '2', '--workers', '2', '--steps', '20', '--no-progress', '--no-figures', "
        f"'--import', '{THIS}', '--set', 'test-sleepy.pid_dir={pids}', '--out', "
        f"'{tmp_path / 'out'}']))"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}  # tests.…
    parent = subprocess.Popen([sys.executable, "-c", code], env=env, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while len(list(pids.iterdir())) < 2:
        assert parent.poll() is None, parent.stderr.read().decode()
        assert time.monotonic() < deadline, "the workers never started"
        time.sleep(0.2)
    workers = [int(p.stem) for p in pids.iterdir()]
    parent.send_signal(getattr(signal, how))
    rc = parent.wait(timeout=30)
    assert rc == (-signal.SIGKILL if how == "SIGKILL" else 128 + signal.SIGTERM)
    deadline = time.monotonic() + 20  # the runs would sleep 120 s more
    while any(_alive(pid) for pid in workers):
        assert time.monotonic() < deadline, f"orphaned workers {workers} still running"
        time.sleep(0.2)


# --------------------------------------------------------------------------------------------
# failures


@pytest.mark.parametrize("workers", [1, 2])
def test_failing_runs_are_recorded_and_the_others_complete(tmp_path, workers):
    cfg = _cfg(methods=("test-flaky", "dead-reckoning"), runs=8, workers=workers)
    expect_fail = {
        r for r in range(8) if np.random.default_rng(run_seed(7, "test-flaky", r)).random() < 0.4
    }
    assert 0 < len(expect_fail) < 8  # the seeds give a mix (checked, not assumed)
    res = run_compare(cfg, tmp_path)
    flaky = {r["run"]: r for r in res.rows if r["method"] == "test-flaky"}
    assert {r for r, row in flaky.items() if row["status"] == "error"} == expect_fail
    for r in expect_fail:
        assert "EstimatorError: injected failure" in flaky[r]["error"]
        assert flaky[r]["ate_mean"] is None
        assert (tmp_path / "errors" / f"test-flaky-run-{r:04d}.txt").exists()
    assert all(flaky[r]["ate_mean"] is not None for r in set(range(8)) - expect_fail)
    assert all(r["status"] == "ok" for r in res.rows if r["method"] == "dead-reckoning")
    entry = res.summary["methods"]["test-flaky"]
    assert (entry["ok"], entry["failed"]) == (8 - len(expect_fail), len(expect_fail))
    assert "test-flaky failed: run" in summary_table(res.summary)
    assert run_compare(cfg, tmp_path).executed == []  # failures count as done...
    retried = run_compare(dataclasses.replace(cfg, retry_failed=True, workers=1), tmp_path)
    assert sorted(retried.executed) == sorted(("test-flaky", r) for r in expect_fail)
    assert len(retried.rows) == 16  # ...and a retry replaces their rows, not adds to them


def test_unknown_method_is_an_error_before_anything_runs(tmp_path):
    with pytest.raises(SlamkitError, match="unknown method"):
        run_compare(_cfg(methods=("no-such",)), tmp_path)
    assert not (tmp_path / "results.csv").exists()


# --------------------------------------------------------------------------------------------
# summary


def test_summary_is_mean_and_sample_std_of_the_ok_runs():
    rows = [
        {
            "method": "m",
            "run": i,
            "status": "ok",
            "family": "filter",
            "config": "{}",
            "error": None,
            "ate_mean": v,
            "runtime_s": 1.0,
        }
        for i, v in enumerate([1.0, 2.0, 4.0])
    ] + [
        {
            "method": "m",
            "run": 3,
            "status": "error",
            "family": "filter",
            "config": None,
            "error": "boom",
            "ate_mean": None,
        }
    ]
    s = summarise(rows, ["m"])["m"]
    assert (s["runs"], s["ok"], s["failed"]) == (4, 3, 1)
    a = s["metrics"]["ate_mean"]
    assert a["mean"] == pytest.approx(7 / 3)
    assert a["std"] == pytest.approx(np.std([1.0, 2.0, 4.0], ddof=1))
    assert s["metrics"]["map_mean"] is None
    assert s["errors"] == ["run 3: boom"]


def test_anees_over_runs_matches_evaluate_runs_on_one_recorded_log(tmp_path):
    """On a recorded dataset every run shares the truth, so the sweep's ANEES must equal
    evaluation.evaluate_runs on the same estimates."""
    from slamkit.evaluation import evaluate_runs

    cfg = CompareConfig(
        dataset="plaza2", methods=("ekf",), runs=3, steps=200, seed=1, figures=False
    )
    res = run_compare(cfg, tmp_path)
    over = res.summary["methods"]["ekf"]["anees_over_runs"]
    store = ResultsStore(tmp_path)
    ests = [store.load_estimate("ekf", r) for r in range(3)]
    log = head(__import__("slamkit.datasets", fromlist=["load"]).load("plaza2"), 200)
    summary, _ = evaluate_runs(ests, log)
    assert over["value"] == pytest.approx(summary.anees, rel=1e-12)
    assert over["lo"] == pytest.approx(summary.anees_lo) and over["runs"] == 3
    json.dumps(res.summary)  # serialisable


def test_tuple_options_from_the_command_line() -> None:
    """``--set name=a,b`` gives a tuple of the field's element type, for every tuple field; a
    value that is not a number is refused by name."""
    from slamkit.errors import SlamkitError
    from slamkit.experiments.methods import get_method, make_config

    info = get_method("fastslam2")
    cfg = make_config(info, {"control_bias_sigmas": "0,1e-4", "control_sigmas": "0.5,0.05"})
    assert cfg.control_bias_sigmas == (0.0, 1e-4) and cfg.control_sigmas == (0.5, 0.05)
    assert make_config(info, {"control_bias_sigmas": "none"}).control_bias_sigmas is None
    with pytest.raises(SlamkitError, match="control_sigmas.*comma-separated float"):
        make_config(info, {"control_sigmas": "0.5,fast"})


def test_every_default_config_writes_as_strict_json() -> None:
    """``compare`` writes each method's options into ``summary.json`` without NaN or ∞ (strict
    JSON): every registered method's default config must be finite (a default of ∞ stopped the
    README's main command)."""
    from slamkit.experiments.methods import list_methods, make_config

    for info in list_methods():
        cfg = make_config(info)
        json.dumps(dataclasses.asdict(cfg), allow_nan=False, default=str)

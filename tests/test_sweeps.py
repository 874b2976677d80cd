"""Sweeps that can be trusted: one writer per folder, files written whole, a results.csv with
every (method, run) exactly once after two sweeps started together or one killed mid-write, a
summary that describes exactly the rows of results.csv, and failed runs that make the sweep
fail."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import errno
import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from slamkit.errors import EstimatorError, OutputError, SlamkitError
from slamkit.experiments.compare import CompareConfig, RunsFailedError, plan, run_compare
from slamkit.experiments.lock import LOCK_NAME, FolderLock, LockHeldError
from slamkit.experiments.methods import MethodInfo, register_method
from slamkit.experiments.store import COLUMNS, ResultsStore
from slamkit.files import TEMP_PREFIX, atomic_write, output_dir
from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning

METHODS = ("dead-reckoning", "ekf")


def _cfg(**kw) -> CompareConfig:
    base = {
        "dataset": "sim-pythonrobotics",
        "methods": METHODS,
        "runs": 3,
        "seed": 5,
        "steps": 30,
        "workers": 1,
        "figures": False,
    }
    return CompareConfig(**{**base, **kw})


def _keys_on_disk(folder: Path) -> list[tuple[str, int]]:
    """The (method, run) of every line of ``results.csv``, after checking the file is whole:
    it ends with a newline and every line has every column."""
    path = folder / "results.csv"
    data = path.read_bytes()
    assert data.endswith(b"\n"), "results.csv ends in a torn line"
    with path.open(newline="") as f:
        lines = list(csv.reader(f))
    assert tuple(lines[0]) == COLUMNS
    assert all(len(cells) == len(COLUMNS) for cells in lines[1:])
    m, r = COLUMNS.index("method"), COLUMNS.index("run")
    return [(cells[m], int(cells[r])) for cells in lines[1:]]


# --------------------------------------------------------------------------------------------
# files written whole


def test_concurrent_writers_of_one_file_never_mix_and_leave_no_temporary(tmp_path):
    target = tmp_path / "results.csv"
    texts = [f"{i}\n" * 20_000 for i in range(4)]  # large enough to take several writes

    def write(text: str) -> None:
        for _ in range(15):
            atomic_write(target, text)

    threads = [threading.Thread(target=write, args=(t,)) for t in texts]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert target.read_text() in texts
    assert [p.name for p in tmp_path.iterdir()] == ["results.csv"]


def test_a_failed_replace_leaves_the_old_file_and_says_why_in_one_line(tmp_path, monkeypatch):
    target = tmp_path / "summary.json"
    target.write_text("old\n")

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(OutputError, match="no space left on the device") as info:
        atomic_write(target, "new\n")
    assert "\n" not in str(info.value) and str(target) in str(info.value)
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_an_output_folder_under_a_file_is_refused_in_one_line(tmp_path):
    (tmp_path / "file").write_text("")
    for bad in (tmp_path / "file", tmp_path / "file" / "sub"):
        with pytest.raises(OutputError) as info:
            output_dir(bad, "--out")
        assert "\n" not in str(info.value) and str(bad) in str(info.value)
    with pytest.raises(OutputError, match="is a file"):
        run_compare(_cfg(runs=1), tmp_path / "file")


def test_a_sweep_on_a_full_disk_stops_with_one_line_and_keeps_what_it_stored(tmp_path, monkeypatch):
    out = tmp_path / "sweep"
    run_compare(_cfg(runs=1), out)
    before = (out / "results.csv").read_bytes()
    real = os.replace

    def full(src, dst):
        if Path(dst).name == "results.csv":
            raise OSError(errno.ENOSPC, "No space left on device")
        real(src, dst)

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(OutputError, match="no space left"):
        run_compare(_cfg(runs=2), out)
    assert (out / "results.csv").read_bytes() == before
    assert not (out / LOCK_NAME).exists()  # released on the way out


# --------------------------------------------------------------------------------------------
# the lock


def test_a_second_sweep_on_a_locked_folder_says_who_holds_it(tmp_path):
    with FolderLock(tmp_path, command="slamkit compare --dataset x"):
        with pytest.raises(LockHeldError) as info:
            FolderLock(tmp_path).acquire()
        with pytest.raises(LockHeldError):
            run_compare(_cfg(runs=1), tmp_path)
    message = str(info.value)
    assert "\n" not in message
    assert f"pid {os.getpid()}" in message and "slamkit compare --dataset x" in message
    assert info.value.holder["host"] and info.value.holder["started"]
    assert not (tmp_path / LOCK_NAME).exists()
    FolderLock(tmp_path).acquire().release()  # free again


def test_the_lock_of_a_killed_process_is_taken_over_with_a_message(tmp_path):
    code = textwrap.dedent(f"""
        import os, signal
        from slamkit.experiments.lock import FolderLock
        FolderLock({str(tmp_path)!r}, command="the dead sweep").acquire()
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    child = subprocess.run([sys.executable, "-c", code], timeout=120)
    assert child.returncode == -signal.SIGKILL
    assert (tmp_path / LOCK_NAME).exists()  # left behind
    said: list[str] = []
    lock = FolderLock(tmp_path, say=said.append).acquire()
    try:
        assert lock.taken_over is not None and lock.taken_over["command"] == "the dead sweep"
        assert len(said) == 1 and "stale lock" in said[0] and "the dead sweep" in said[0]
        assert "no longer running" in said[0]
    finally:
        lock.release()


# --------------------------------------------------------------------------------------------
# two sweeps at once, and a sweep killed mid-write, for real


_CHILD = """
import json, os, signal, sys, time
from pathlib import Path
from slamkit.experiments.compare import CompareConfig, run_compare
from slamkit.experiments.lock import LockHeldError

spec = json.loads(sys.argv[1])
out, gate = Path(spec["out"]), spec.get("gate")
kill_at = spec.get("kill_at")  # (name, nth): SIGKILL itself in the nth write of that file
if kill_at is not None:
    import slamkit.files as files
    calls = {"n": 0}
    real = os.replace

    def replace(src, dst):
        if Path(dst).name == kill_at[0]:
            calls["n"] += 1
            if calls["n"] == kill_at[1]:
                os.kill(os.getpid(), signal.SIGKILL)  # the temporary is whole, not yet moved
        real(src, dst)

    os.replace = replace
cfg = CompareConfig(**spec["cfg"])
if gate:
    Path(gate + f".{os.getpid()}").write_text("")
    while not Path(gate).exists():
        time.sleep(0.005)
try:
    res = run_compare(cfg, out, command=f"child {os.getpid()}")
except LockHeldError as exc:
    print(exc, file=sys.stderr)
    sys.exit(3)
print(json.dumps(sorted(res.executed)))
"""


def _child(out: Path, cfg: CompareConfig, **extra) -> subprocess.Popen[str]:
    fields = dataclasses.asdict(cfg)
    fields["methods"] = list(cfg.methods or ())
    spec = json.dumps({"out": str(out), "cfg": fields, **extra})
    return subprocess.Popen(
        [sys.executable, "-c", _CHILD, spec],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.parametrize("trial", range(2))
def test_two_sweeps_started_together_leave_every_row_once(tmp_path, trial):
    out = tmp_path / "sweep"
    cfg = _cfg()
    gate = tmp_path / "go"
    children = [_child(out, cfg, gate=str(gate)) for _ in range(2)]
    deadline = time.monotonic() + 120
    while len(list(tmp_path.glob("go.*"))) < 2:  # both imported and waiting
        assert all(c.poll() is None for c in children), [c.communicate() for c in children]
        assert time.monotonic() < deadline
        time.sleep(0.01)
    gate.write_text("")
    results = [(c.wait(timeout=300), *c.communicate()) for c in children]
    codes = sorted(rc for rc, _, _ in results)
    assert codes in ([0, 0], [0, 3]), results
    expected = sorted(s.key for s in plan(cfg, METHODS))
    assert sorted(_keys_on_disk(out)) == expected
    executed = [json.loads(so) for rc, so, _ in results if rc == 0]
    assert sorted(k for ran in executed for k in map(tuple, ran)) == expected  # none ran twice
    for rc, _, err in results:
        if rc == 3:  # refused at once, naming the holder
            lines = err.strip().splitlines()
            assert len(lines) == 1 and "is in use by pid" in lines[0] and "child" in lines[0]
    assert not (out / LOCK_NAME).exists()


@pytest.mark.parametrize(
    "kill_at", [("results.csv", 1), ("results.csv", 3), ("summary.json", 4), ("run-0001.npz", 1)]
)
def test_a_sweep_killed_mid_write_leaves_whole_files_and_resumes(tmp_path, kill_at):
    out = tmp_path / "sweep"
    cfg = _cfg()
    child = _child(out, cfg, kill_at=list(kill_at))
    child.wait(timeout=300)
    assert child.returncode == -signal.SIGKILL, child.communicate()
    keys = _keys_on_disk(out) if (out / "results.csv").exists() else []
    assert len(keys) == len(set(keys))  # each finished run once, none torn
    for method, run in keys:  # a row on disk has its estimate
        assert ResultsStore(out).load_estimate(method, run) is not None
    said: list[str] = []
    res = run_compare(cfg, out, say=said.append)
    assert any("stale lock" in line for line in said)
    expected = sorted(s.key for s in plan(cfg, METHODS))
    assert sorted(_keys_on_disk(out)) == expected
    assert sorted(res.executed) == sorted(set(expected) - set(keys))
    assert not list(out.rglob(f"{TEMP_PREFIX}*"))  # the killed writer's temporary is gone


def test_a_sweep_killed_at_a_random_moment_leaves_whole_files(tmp_path):
    out = tmp_path / "sweep"
    cfg = _cfg(runs=6)
    child = _child(out, cfg)
    deadline = time.monotonic() + 120
    while not (out / "results.csv").exists():
        assert child.poll() is None, child.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.005)
    time.sleep(0.3)
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=60)
    keys = _keys_on_disk(out)
    assert len(keys) == len(set(keys))
    run_compare(cfg, out, say=lambda line: None)
    assert sorted(_keys_on_disk(out)) == sorted(s.key for s in plan(cfg, METHODS))


# --------------------------------------------------------------------------------------------
# the summary describes exactly the rows of results.csv


def _summary_matches_results(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    keys = _keys_on_disk(out)
    assert summary["results"]["rows"] == len(keys)
    assert (
        summary["results"]["sha256"]
        == hashlib.sha256((out / "results.csv").read_bytes()).hexdigest()
    )
    per_method: dict[str, int] = {}
    for m, _ in keys:
        per_method[m] = per_method.get(m, 0) + 1
    assert {m: e["runs"] for m, e in summary["methods"].items()} == per_method
    return summary


def test_a_narrower_rerun_keeps_the_summary_of_every_row(tmp_path):
    run_compare(_cfg(runs=2), tmp_path)
    res = run_compare(_cfg(methods=("ekf",), runs=3), tmp_path)
    assert res.executed == [("ekf", 2)]
    summary = _summary_matches_results(tmp_path)
    assert set(summary["methods"]) == set(METHODS)
    assert summary["methods"]["dead-reckoning"]["runs"] == 2
    assert summary["methods"]["ekf"]["runs"] == 3
    assert summary["complete"] is True
    assert set(res.summary["methods"]) == set(METHODS)
    md = (tmp_path / "summary.md").read_text()
    assert all(m in md for m in METHODS)


def test_the_summary_is_rewritten_after_every_stored_run(tmp_path):
    seen: list[int] = []

    def check(result) -> None:
        seen.append(_summary_matches_results(tmp_path)["results"]["rows"])

    run_compare(_cfg(runs=2), tmp_path, on_result=check)
    assert seen == [1, 2, 3, 4]


def test_the_summary_records_how_the_sweep_was_made(tmp_path):
    res = run_compare(_cfg(runs=1), tmp_path, command=["slamkit", "compare", "--runs", "1"])
    s = res.summary
    assert s["command"] == "slamkit compare --runs 1" and s["commands"] == [s["command"]]
    assert {"slamkit", "numpy", "python"} <= set(s["versions"])
    prov = s["provenance"]
    assert prov["dataset"] == "sim-pythonrobotics" and prov["steps"] == 30
    assert len(prov["fingerprint"]) == 64


# --------------------------------------------------------------------------------------------
# failed runs make the sweep fail


@dataclasses.dataclass(frozen=True)
class _BrokenConfig:
    pass


def _broken(log, rng, cfg):
    """Dead reckoning that fails when its first coin flip (from the run's seed) comes up 0, with
    a two-line message."""
    if rng.integers(2) == 0:
        raise EstimatorError("injected failure\nwith a second line")
    return dead_reckoning(log, DeadReckoningConfig())


with contextlib.suppress(ValueError):  # registered already (the module imported twice)
    register_method(
        MethodInfo(
            "test-broken",
            "baseline",
            "fails on some seeds",
            _BrokenConfig,
            _broken,
            stochastic=True,
        )
    )


def test_failed_runs_are_listed_and_raise(tmp_path):
    cfg = _cfg(methods=("test-broken", "dead-reckoning"), runs=6)
    res = run_compare(cfg, tmp_path)
    failed = res.failures
    bad = sorted(r["run"] for r in res.rows if r["status"] != "ok")
    assert 0 < len(bad) < 6
    assert [(m, r) for m, r, _ in failed] == [("test-broken", r) for r in bad]
    assert all(e == "EstimatorError: injected failure with a second line" for _, _, e in failed)
    with pytest.raises(RunsFailedError) as info:
        res.raise_for_failures()
    lines = str(info.value).splitlines()
    assert lines[0].startswith(f"{len(bad)} of 12 runs")
    assert lines[1:] == [f"  test-broken run {r}: {e}" for _, r, e in failed]
    assert isinstance(info.value, SlamkitError) and info.value.failures == failed
    ok = run_compare(_cfg(runs=1), tmp_path / "ok")
    ok.raise_for_failures()  # nothing failed: no error


def test_slamkit_compare_exits_1_and_lists_the_failed_runs(tmp_path, capsys):
    from slamkit.cli import main

    argv = ["compare", "--dataset", "sim-pythonrobotics", "--methods", "test-broken,dead-reckoning"]
    argv += ["--runs", "6", "--steps", "30", "--workers", "1", "--no-figures", "--no-progress"]
    rc = main([*argv, "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert err[0].startswith("slamkit: ") and "runs in" in err[0] and "failed" in err[0]
    assert err[1:] and all(line.startswith("  test-broken run ") for line in err[1:])
    assert (tmp_path / "results.csv").is_file()  # the runs that worked are kept


def test_slamkit_report_writes_the_page_of_a_compare_folder(tmp_path, capsys):
    from slamkit.cli import main

    run_compare(_cfg(runs=1), tmp_path)
    assert main(["report", str(tmp_path)]) == 0
    page = tmp_path / "report.html"
    assert f"wrote {page}" in capsys.readouterr().out
    assert "<table" in page.read_text()

"""Which data an estimate came from, the seed it ran with, and outputs that are never lost."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import numpy as np
import pytest

from slamkit.association import hide_associations
from slamkit.datasets import load
from slamkit.errors import DatasetError, EvaluationError, OutputError, SlamkitError
from slamkit.experiments.methods import get_method, make_config, run_method
from slamkit.experiments.outputs import keep_estimate, score_saved_estimate
from slamkit.experiments.runner import head
from slamkit.provenance import check_estimate_matches, log_fingerprint
from slamkit.types import Estimate, Log
from slamkit.validation import SEED_LIMIT, check_seed, draw_seed


@pytest.fixture(scope="module")
def small() -> Log:
    return head(load("sim-pythonrobotics", seed=3), 40)


# --------------------------------------------------------------------------------------------
# the fingerprint


def test_the_fingerprint_survives_save_and_load_and_ignores_hidden_ids(small, tmp_path):
    fp = log_fingerprint(small)
    assert len(fp) == 64
    assert log_fingerprint(Log.load(small.save(tmp_path / "log.npz"))) == fp
    assert log_fingerprint(hide_associations(small)) == fp


@pytest.mark.parametrize(
    "change",
    [
        lambda log: log.replace(times=log.times + 1e-9),
        lambda log: log.replace(controls=log.controls * (1 + 1e-12)),
        lambda log: log.replace(control_cov=log.control_cov * 2),
        lambda log: log.replace(meas_cov=log.meas_cov * 2),
        lambda log: log.select_measurements(np.arange(len(log.measurements) - 1)),
        lambda log: log.replace(truth=None),
        lambda log: head(log, 39),
    ],
)
def test_the_fingerprint_sees_any_change_of_the_data(small, change):
    assert log_fingerprint(change(small)) != log_fingerprint(small)


def test_the_fingerprint_differs_between_seeds_and_datasets():
    a, b = load("sim-pythonrobotics", seed=1), load("sim-pythonrobotics", seed=2)
    assert log_fingerprint(a) != log_fingerprint(b)
    assert log_fingerprint(a) == log_fingerprint(load("sim-pythonrobotics", seed=1))


# --------------------------------------------------------------------------------------------
# provenance of an estimate


def test_an_estimate_records_its_data_and_keeps_it_through_save_and_load(tmp_path):
    log = load("sim-pythonrobotics", seed=4)
    est = run_method("ekf", head(log, 30), seed=1)
    p = est.provenance
    assert p is not None
    assert (p["dataset"], p["options"], p["seed"], p["steps"]) == ("sim-pythonrobotics", {}, 4, 30)
    assert p["fingerprint"] == log_fingerprint(head(log, 30))
    back = Estimate.load(est.save(tmp_path / "e.npz"))
    assert back.provenance == p
    with np.load(tmp_path / "e.npz", allow_pickle=False) as f:  # plain arrays, no pickles
        assert f["provenance"].dtype.kind == "U"


def test_a_recorded_dataset_records_no_seed_and_the_loader_options():
    log = load("sim-pythonrobotics", seed=None)
    assert log.meta["provenance"]["seed"] == log.meta["seed"]  # the simulator's default
    est = Estimate(np.arange(2.0), np.zeros((2, 3)), "x")
    assert est.provenance is None  # optional: estimates made outside the registry


def test_provenance_does_not_change_the_estimate(small):
    info = get_method("fastslam1")
    direct = info.run(small, np.random.default_rng(9), make_config(info, {"particles": "20"}))
    via = run_method("fastslam1", small, seed=9, options={"particles": "20"})
    for name in ("poses", "pose_covariances", "online_poses"):
        a, b = getattr(direct, name), getattr(via, name)
        assert (a is None and b is None) or np.array_equal(a, b, equal_nan=True)
    assert direct.landmarks.keys() == via.landmarks.keys()


def test_scoring_an_estimate_of_other_data_is_refused_in_one_line(tmp_path):
    est = run_method("dead-reckoning", load("sim-floor", seed=0), seed=0)
    est = Estimate.load(est.save(tmp_path / "floor.npz"))
    large = load("sim-large", seed=0)
    with pytest.raises(EvaluationError) as info:
        score_saved_estimate(est, large)
    message = str(info.value)
    assert "\n" not in message and "sim-floor" in message and "sim-large" in message
    with pytest.raises(EvaluationError):
        check_estimate_matches(est, large)
    assert check_estimate_matches(est, large, force=True) is False
    assert score_saved_estimate(est, large, force=True)["ate_mean"] is not None


def test_scoring_an_estimate_of_the_same_data_passes(tmp_path):
    log = head(load("sim-floor", seed=0), 30)
    est = Estimate.load(run_method("ekf", log, seed=0).save(tmp_path / "e.npz"))
    assert check_estimate_matches(est, log) is True
    assert check_estimate_matches(est, hide_associations(log)) is True
    again = head(load("sim-floor", seed=0), 30)  # loaded again, as `slamkit evaluate` does
    assert score_saved_estimate(est, again)["ate_mean"] >= 0


def test_an_estimate_without_provenance_is_scored_as_before(small):
    est = Estimate(small.times, small.truth.poses[: small.num_poses], "old")
    assert check_estimate_matches(est, small) is False
    assert score_saved_estimate(est, small)["ate_mean"] == pytest.approx(0, abs=1e-9)


# --------------------------------------------------------------------------------------------
# seeds


def test_a_run_without_a_seed_records_the_seed_that_repeats_it(small):
    a = run_method("fastslam1", small, options={"particles": "20"})
    b = run_method("fastslam1", small, options={"particles": "20"})
    assert a.seed is not None and b.seed is not None and a.seed != b.seed
    assert 0 <= a.seed < SEED_LIMIT
    assert not np.array_equal(a.poses, b.poses)  # two draws: two runs
    again = run_method("fastslam1", small, seed=a.seed, options={"particles": "20"})
    np.testing.assert_array_equal(again.poses, a.poses)
    np.testing.assert_array_equal(again.pose_covariances, a.pose_covariances)


def test_drawn_seeds_fit_numpy_and_json():
    seeds = {draw_seed() for _ in range(50)}
    assert len(seeds) == 50 and all(0 <= s < SEED_LIMIT for s in seeds)
    np.array(list(seeds), dtype=np.int64)  # no overflow


@pytest.mark.parametrize("seed", [-1, SEED_LIMIT, 99999999999999999999999, 1.5, True])
def test_seeds_numpy_cannot_take_are_refused(seed):
    with pytest.raises(SlamkitError, match="seed"):
        check_seed(seed, "here")
    with pytest.raises(DatasetError, match="seed"):
        load("sim-pythonrobotics", seed=seed)


@pytest.mark.parametrize("command", ["run", "compare"])
def test_a_huge_seed_is_refused_at_the_door(tmp_path, capsys, command):
    from slamkit.cli import main

    out = tmp_path / "out"
    argv = (
        ["run", "dead-reckoning"]
        if command == "run"
        else ["compare", "--methods", "dead-reckoning", "--no-progress", "--workers", "1"]
    )
    huge = "99999999999999999999999"
    with pytest.raises(SystemExit) as exit_:  # an argparse error, before anything runs
        main([*argv, "--dataset", "sim-pythonrobotics", "--seed", huge, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and "seed" in err[0]
    assert not out.exists()  # nothing ran


# --------------------------------------------------------------------------------------------
# a computed estimate is never lost


def _estimate() -> Estimate:
    return run_method("dead-reckoning", head(load("sim-pythonrobotics", seed=0), 20), seed=0)


def test_an_estimate_is_written_whole_into_its_folder(tmp_path):
    est = _estimate()
    path = keep_estimate(est, tmp_path / "run")
    assert path == tmp_path / "run" / "estimate.npz"
    np.testing.assert_array_equal(Estimate.load(path).poses, est.poses)
    assert [p.name for p in path.parent.iterdir()] == ["estimate.npz"]


def _kept(message: str) -> Path:
    kept = Path(message.rsplit("kept in ", 1)[1])
    assert kept.exists()
    return kept


def test_an_estimate_whose_folder_is_a_file_is_kept_in_the_temp_folder(tmp_path):
    est = _estimate()
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError) as info:
        keep_estimate(est, tmp_path / "file" / "run")
    message = str(info.value)
    assert "\n" not in message and str(tmp_path / "file") in message
    kept = _kept(message)
    try:
        np.testing.assert_array_equal(Estimate.load(kept).poses, est.poses)
        assert Estimate.load(kept).provenance == est.provenance
    finally:
        kept.unlink()


def test_an_estimate_on_a_full_disk_is_kept_in_the_temp_folder(tmp_path, monkeypatch):
    est = _estimate()

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(OutputError, match="no space left on the device") as info:
        keep_estimate(est, tmp_path / "run")
    kept = _kept(str(info.value))
    try:
        np.testing.assert_array_equal(Estimate.load(kept).poses, est.poses)
    finally:
        kept.unlink()
    assert not list((tmp_path / "run").iterdir())  # no half file left behind


# --------------------------------------------------------------------------------------------
# the same through the command


def _run(argv, capsys):
    from slamkit.cli import main

    rc = main(argv)
    captured = capsys.readouterr()
    return rc, captured.out, captured.err.strip().splitlines()


def test_slamkit_run_without_a_seed_records_the_one_that_repeats_it(small, tmp_path, capsys):
    import json

    data = small.save(tmp_path / "data.npz")  # recorded data: the seed is the method's alone
    base = ["run", "fastslam1", "--dataset", str(data), "--no-progress", "--particles", "10"]
    rc, out, _ = _run([*base, "--out", str(tmp_path / "a")], capsys)
    assert rc == 0
    seed = json.loads((tmp_path / "a" / "config.json").read_text())["seed"]
    assert isinstance(seed, int) and f"seed {seed} (drawn" in out
    rc, _, _ = _run([*base, "--seed", str(seed), "--out", str(tmp_path / "b")], capsys)
    assert rc == 0
    a, b = (Estimate.load(tmp_path / d / "estimate.npz") for d in "ab")
    assert a.seed == b.seed == seed
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.pose_covariances, b.pose_covariances)
    assert a.provenance == b.provenance
    assert a.provenance["fingerprint"] == log_fingerprint(small)


def test_slamkit_run_into_a_file_is_refused_before_the_run(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    argv = ["run", "dead-reckoning", "--dataset", "sim-pythonrobotics", "--no-progress"]
    rc, out, err = _run([*argv, "--out", str(tmp_path / "file")], capsys)
    assert rc == 2 and len(err) == 1 and "is a file" in err[0]
    assert "running" not in out


def test_slamkit_run_on_a_full_disk_says_where_the_estimate_is(tmp_path, capsys, monkeypatch):
    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    argv = ["run", "dead-reckoning", "--dataset", "sim-pythonrobotics", "--no-progress"]
    rc, _, err = _run([*argv, "--seed", "3", "--out", str(tmp_path / "run")], capsys)
    assert rc == 2 and len(err) == 1 and "no space left" in err[0]
    kept = _kept(err[0])
    try:
        assert Estimate.load(kept).seed == 3
    finally:
        kept.unlink()


def test_slamkit_evaluate_refuses_an_estimate_of_other_data(tmp_path, capsys):
    argv = ["run", "dead-reckoning", "--dataset", "sim-floor", "--no-progress", "--seed", "0"]
    rc, _, _ = _run([*argv, "--out", str(tmp_path)], capsys)
    assert rc == 0
    est = str(tmp_path / "estimate.npz")
    rc, _, err = _run(["evaluate", est, "--dataset", "sim-large"], capsys)
    assert rc == 2 and len(err) == 1 and "sim-floor" in err[0] and "sim-large" in err[0]
    rc, out, _ = _run(["evaluate", est, "--dataset", "sim-floor", "--seed", "0"], capsys)
    assert rc == 0 and "ate_mean" in out


def test_slamkit_evaluate_force_scores_an_estimate_of_other_data(tmp_path, capsys):
    argv = ["run", "dead-reckoning", "--dataset", "sim-floor", "--no-progress", "--seed", "0"]
    rc, _, _ = _run([*argv, "--out", str(tmp_path)], capsys)
    assert rc == 0
    est = str(tmp_path / "estimate.npz")
    out_json = tmp_path / "m.json"
    argv = ["evaluate", est, "--dataset", "sim-large", "--force", "--out", str(out_json)]
    rc, out, _ = _run(argv, capsys)
    assert rc == 0 and "ate_mean" in out and out_json.is_file()


def test_slamkit_run_on_simulated_data_without_a_seed_is_repeated_by_the_drawn_one(
    tmp_path, capsys
):
    """The drawn seed seeds the simulated world and the method alike."""
    import json

    base = ["run", "fastslam1", "--dataset", "sim-pythonrobotics", "--no-progress"]
    base += ["--particles", "10"]
    rc, _, _ = _run([*base, "--out", str(tmp_path / "a")], capsys)
    assert rc == 0
    cfg = json.loads((tmp_path / "a" / "config.json").read_text())
    rc, _, _ = _run([*base, "--seed", str(cfg["seed"]), "--out", str(tmp_path / "b")], capsys)
    assert rc == 0
    a, b = (Estimate.load(tmp_path / d / "estimate.npz") for d in "ab")
    np.testing.assert_array_equal(a.poses, b.poses)
    assert a.provenance == b.provenance

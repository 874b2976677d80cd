"""The dataset registry: embedded datasets available offline, file-based ones explain what is
missing, every registered dataset loads into a valid Log."""

from __future__ import annotations

import pytest

from slamkit.datasets import find_data_file, get, list_datasets, load
from slamkit.errors import DataNotFoundError, DatasetError


def test_embedded_datasets_need_no_data_dir(monkeypatch):
    monkeypatch.delenv("SLAMKIT_DATA", raising=False)
    available = {d.name for d in list_datasets() if d.available()}
    assert {"plaza1", "plaza2", "victoria-park-gtsam", "sim-floor", "sim-large"} <= available
    assert "sim-webmap" not in available  # needs Bailey's map file


def test_real_datasets_are_listed_first():
    kinds = [d.kind for d in list_datasets()]
    assert kinds == sorted(kinds)  # "real" < "simulated"


def test_missing_file_message_says_where_it_looked(monkeypatch, tmp_path):
    monkeypatch.setenv("SLAMKIT_DATA", str(tmp_path / "env"))
    (tmp_path / "dir").mkdir()
    with pytest.raises(DataNotFoundError) as info:
        find_data_file("x/y.mat", tmp_path / "dir", dataset="demo", how_to_get="Get it from Z.")
    msg = str(info.value)
    assert "dataset 'demo' needs file 'x/y.mat'" in msg
    assert str(tmp_path / "dir" / "x/y.mat") in msg and str(tmp_path / "env" / "x/y.mat") in msg
    assert msg.endswith("Get it from Z.")


def test_a_data_dir_that_is_not_a_folder_is_an_error_not_a_fall_back(monkeypatch, tmp_path):
    """The environment holds the file, but a ``data_dir`` that does not exist is refused rather
    than silently passed over (the user meant that folder)."""
    (tmp_path / "env").mkdir()
    (tmp_path / "env" / "f.txt").write_text("env")
    monkeypatch.setenv("SLAMKIT_DATA", str(tmp_path / "env"))
    for bad in (tmp_path / "missing", tmp_path / "env" / "f.txt", ""):
        with pytest.raises(DatasetError, match="is not a folder|is empty"):
            find_data_file("f.txt", bad)
    with pytest.raises(DatasetError, match="'/nonexistent' is not a folder"):
        load("plaza2", data_dir="/nonexistent")  # a dataset that needs no data_dir at all
    with pytest.raises(DatasetError, match="is not a folder"):
        get("sim-floor").available(tmp_path / "missing")


def test_data_dir_comes_before_the_environment(monkeypatch, tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "a" / "f.txt").write_text("a")
    (tmp_path / "b" / "f.txt").write_text("b")
    monkeypatch.setenv("SLAMKIT_DATA", str(tmp_path / "b"))
    assert find_data_file("f.txt", tmp_path / "a").read_text() == "a"
    assert find_data_file("f.txt").read_text() == "b"


@pytest.mark.parametrize("name", [d.name for d in list_datasets() if d.kind == "simulated"])
def test_every_simulated_dataset_loads_with_truth(name, shared_data):
    log = load(name, data_dir=shared_data, seed=1)
    assert log.truth is not None and log.truth.landmarks
    assert len(log.measurements) > 0
    assert get(name).available(shared_data)


def test_victoria_park_gtsam_loads(monkeypatch):
    log = load("victoria-park-gtsam")
    assert log.num_poses == 6969 and len(log.measurements.landmark_ids) == 151
    assert log.truth is None and not log.range_only


@pytest.mark.parametrize(("name", "poses", "beacons"), [("goats15", 473, 3), ("goats16", 201, 4)])
def test_goats_loads_with_beacon_truth_and_no_pose_truth(monkeypatch, name, poses, beacons):
    monkeypatch.delenv("SLAMKIT_DATA", raising=False)
    assert get(name).available()
    log = load(name)
    assert log.name == name and log.num_poses == poses and log.range_only
    assert log.truth is not None and not log.truth.known.any()
    assert sorted(log.truth.landmarks) == log.measurements.landmark_ids == list(range(beacons))
    assert log.initial_pose.tolist() == [0.0, 0.0, 0.0]

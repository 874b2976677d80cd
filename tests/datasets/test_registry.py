"""The dataset registry: embedded datasets available offline, file-based ones explain what is
missing, every registered dataset loads into a valid Log; and a Log file is a dataset: wherever a
dataset name is taken, the path of a Log ``.npz`` (or of a folder holding exactly one) loads it,
and anything else fails in one clear line."""

from __future__ import annotations

import numpy as np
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


# --------------------------------------------------------------------------------------------
# a Log file is a dataset


@pytest.fixture(scope="module")
def floor():
    return load("sim-floor", seed=4)


def _same(a, b) -> None:
    assert a.name == b.name and a.num_poses == b.num_poses
    np.testing.assert_array_equal(a.controls, b.controls)
    np.testing.assert_array_equal(a.measurements.range, b.measurements.range)
    np.testing.assert_array_equal(a.truth.poses, b.truth.poses)


def test_a_saved_log_loads_by_its_path_and_by_its_folder(floor, tmp_path):
    path = floor.save(tmp_path / "floor.npz")
    _same(load(str(path)), floor)
    _same(load(str(tmp_path)), floor)  # the folder's one .npz
    info = get(str(path))
    assert info.kind == "real"  # a fixed Log: deterministic methods run once on it
    assert info.source == str(path)


def test_a_log_file_takes_no_loader_options_and_ignores_the_seed(floor, tmp_path):
    path = floor.save(tmp_path / "floor.npz")
    _same(load(str(path), seed=9), floor)
    with pytest.raises(DatasetError, match="has no option 'steps'; its options: none"):
        load(str(path), options={"steps": "3"})


@pytest.mark.parametrize(
    ("files", "message"),
    [
        ([], "the folder holds no .npz"),
        (["a.npz", "b.npz"], "the folder holds 2 .npz files (a.npz, b.npz): name one"),
    ],
)
def test_a_folder_without_exactly_one_log_says_so(floor, tmp_path, files, message):
    for name in files:
        floor.save(tmp_path / name)
    with pytest.raises(DatasetError) as info:
        load(str(tmp_path))
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_missing_path_and_an_unknown_name_are_told_apart(tmp_path):
    with pytest.raises(DatasetError, match="no such file or folder"):
        load(str(tmp_path / "nowhere.npz"))
    with pytest.raises(DatasetError, match="unknown dataset 'nowhere'; known datasets: "):
        load("nowhere")


def test_a_file_that_is_not_a_log_is_refused_naming_it(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(3))
    with pytest.raises(DatasetError, match="bad.npz"):
        load(str(bad))

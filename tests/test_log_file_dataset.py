"""A Log file is a dataset: wherever a dataset name is taken, the path of a Log ``.npz`` (or of a
folder holding exactly one) loads it, and anything else fails in one clear line."""

from __future__ import annotations

import numpy as np
import pytest

from slamkit.datasets import get, load
from slamkit.errors import DatasetError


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

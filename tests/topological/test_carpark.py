"""Real data: the Sydney Car Park laser scans (shared/data/sydney_carpark/data_set.mat)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import savemat

from slamkit.errors import DatasetError
from slamkit.topological.carpark import carpark_check, load_carpark_scans


@pytest.fixture(scope="module")
def carpark_file(shared_data):
    path = shared_data / "sydney_carpark" / "data_set.mat"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    return path


def test_scans_load_with_gps_labels(carpark_file) -> None:
    t, scans, xy = load_carpark_scans(carpark_file, clip=30.0)
    assert scans.shape == (len(t), 361) and xy.shape == (len(t), 2)
    assert 500 < len(t) <= 586  # scans outside the GPS span dropped
    assert scans.max() <= 30.0 and scans.min() > 0
    assert (scans == 30.0).mean() > 0.5  # most beams of an open car park return nothing
    # the car moves at most ~10 m/s: consecutive GPS labels (0.2 s apart) are < 3 m apart
    assert np.hypot(*np.diff(xy, axis=0).T).max() < 3.0


def test_carpark_check_is_reproducible(carpark_file) -> None:
    a = carpark_check(carpark_file, np.random.default_rng(0))
    b = carpark_check(carpark_file, np.random.default_rng(0))
    assert a == b
    assert a.n_train + a.n_test > 500
    assert set(a.online_acc) == {"kmeans", "affinity"}
    assert all(0.0 <= v <= 1.0 for v in [*a.online_acc.values(), a.dual_precision, a.chance])


def test_malformed_file_names_the_field(tmp_path) -> None:
    bad = tmp_path / "data_set.mat"
    savemat(bad, {"Laser": np.zeros((3, 361)), "TimeLaser": np.arange(3.0)})
    with pytest.raises(DatasetError, match="TimeGPS"):
        load_carpark_scans(bad)

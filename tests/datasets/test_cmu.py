"""The Djugash-layout loader on the real Plaza files, on files of the Gesling/UAH layout that the
test writes itself, and on corrupted input (always a DatasetError, never another exception)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slamkit.cli import main
from slamkit.datasets import get, list_datasets, load
from slamkit.datasets.cmu import heading_offset, load_cmu, load_cmu_arrays
from slamkit.datasets.registry import gtsam_data_file
from slamkit.errors import DatasetError
from slamkit.geometry import wrap


def plaza_arrays(number: int, steps: int | None = None) -> dict[str, np.ndarray]:
    mat = scipy.io.loadmat(str(gtsam_data_file(f"Plaza{number}_.mat")))
    out = {k: np.asarray(v, dtype=float) for k, v in mat.items() if not k.startswith("__")}
    if steps is not None:
        t_end = out["DR"][steps - 1, 0]
        out["DR"] = out["DR"][:steps]
        out["DRp"] = out["DRp"][: steps + 1]
        out["GT"] = out["GT"][: steps + 1]
        out["TD"] = out["TD"][out["TD"][:, 0] <= t_end]
    return out


def test_plaza_datasets_are_listed_as_available_offline(monkeypatch):
    monkeypatch.delenv("SLAMKIT_DATA", raising=False)
    names = {d.name: d for d in list_datasets()}
    assert names["plaza1"].available() and names["plaza2"].available()
    assert get("plaza1").kind == "real"


def test_plaza1_counts(plaza1):
    assert plaza1.num_poses == 9658
    assert len(plaza1.measurements) == 3529
    assert plaza1.measurements.landmark_ids == [0, 1, 5, 6]
    assert plaza1.range_only and plaza1.motion.kind == "odometry"
    assert plaza1.truth is not None and len(plaza1.truth.times) == 9658
    assert sorted(plaza1.truth.landmarks) == [0, 1, 5, 6]
    assert plaza1.truth.known.all()


def test_plaza2_counts(plaza2):
    assert plaza2.num_poses == 4091
    assert len(plaza2.measurements) == 1816
    assert sorted(plaza2.truth.landmarks) == [0, 1, 5, 6]


def test_heading_convention_is_decided_by_the_data(plaza1, plaza2):
    """Plaza2's GT heading points backwards (offset ≈ π from the direction of travel); Plaza1's
    does not. After loading, both follow the direction of travel."""
    assert plaza1.meta["truth_heading_correction"] == 0.0
    assert plaza2.meta["truth_heading_correction"] == pytest.approx(np.pi)
    for log in (plaza1, plaza2):
        offset, resultant = heading_offset(log.truth.poses, np.sign(log.controls[:, 0]))
        assert abs(offset) < 0.1 and resultant > 0.9


def test_heading_correction_does_not_depend_on_the_name():
    """Plaza1 with its GT headings turned by π is corrected; Plaza2 with them turned back is not."""
    a1 = plaza_arrays(1, 2000)
    a1["GT"][:, 3] = wrap(a1["GT"][:, 3] + np.pi)
    assert load_cmu_arrays(a1, "plaza1-flipped").meta["truth_heading_correction"] == pytest.approx(
        np.pi
    )
    a2 = plaza_arrays(2, 2000)
    a2["GT"][:, 3] = wrap(a2["GT"][:, 3] + np.pi)
    assert load_cmu_arrays(a2, "plaza2-unflipped").meta["truth_heading_correction"] == 0.0


def test_ranges_attach_to_the_nearest_pose_and_keep_their_time(plaza1):
    m = plaza1.measurements
    t = plaza1.times
    gap = np.abs(m.time - t[m.pose_index])
    prev = np.abs(m.time - t[np.maximum(m.pose_index - 1, 0)])
    nxt = np.abs(m.time - t[np.minimum(m.pose_index + 1, len(t) - 1)])
    assert (gap <= prev + 1e-12).all() and (gap <= nxt + 1e-12).all()
    assert not np.isin(m.time, t).all()  # range times really lie between pose times
    assert plaza1.meta["range_pose_dt_max"] == pytest.approx(gap.max())


def test_odometry_reproduces_the_recorded_dead_reckoning(plaza2):
    """Integrating (Δd, 0, Δθ) from DRp's first pose gives DRp (Plaza2's DRp is consistent)."""
    arrays = plaza_arrays(2)
    drp = arrays["DRp"][:, 1:4]
    from slamkit.models import OdometryModel

    poses = OdometryModel().integrate(drp[0], plaza2.controls, plaza2.dt)
    assert np.abs(poses[:, :2] - drp[:, :2]).max() < 0.5  # float32-ish rounding over 4090 steps


def write_mat(path, arrays):
    scipy.io.savemat(str(path), arrays)
    return path


def test_any_file_of_the_layout_loads_by_path(tmp_path):
    """A Gesling-like file (DRp) and a UAH-like file (DR_PROC, beacon ids in the sender column)."""
    arrays = plaza_arrays(2, 500)
    g = load_cmu(write_mat(tmp_path / "Gesling1.mat", arrays))
    assert g.name == "Gesling1" and g.num_poses == 501
    uah = dict(arrays)
    uah["DR_PROC"] = uah.pop("DRp")
    uah["TD"] = uah["TD"][:, [0, 2, 1, 3]]  # beacon id now in column 1
    log = load_cmu(write_mat(tmp_path / "uah1.mat", uah), name="uah1")
    assert log.meta["dead_reckoning_field"] == "DR_PROC"
    np.testing.assert_array_equal(log.measurements.landmark_id, g.measurements.landmark_id)


def test_convert_command_round_trips(tmp_path, capsys):
    src = write_mat(tmp_path / "g.mat", plaza_arrays(2, 300))
    out = tmp_path / "g.npz"
    assert main(["convert", "cmu", str(src), "-o", str(out)]) == 0
    assert "301 poses" in capsys.readouterr().out
    from slamkit.types import Log

    back = Log.load(out)
    direct = load_cmu(src)
    np.testing.assert_array_equal(back.controls, direct.controls)
    np.testing.assert_array_equal(back.measurements.range, direct.measurements.range)


@pytest.mark.parametrize(
    ("corrupt", "message"),
    [
        (lambda a: a.pop("TD"), r"missing field 'TD'"),
        (lambda a: a.pop("TL"), r"missing field 'TL'"),
        (
            lambda a: a.update(DR=a["DR"][:, :2]),
            r"field 'DR' has shape \(\d+, 2\), expected \(N, 3\)",
        ),
        (
            lambda a: a["GT"].__setitem__((7, 1), np.nan),
            r"field 'GT' has a non-finite value in row 7",
        ),
        (
            lambda a: a["DR"].__setitem__((10, 0), a["DR"][5, 0]),
            r"field 'DR' time goes backwards at row 10",
        ),
        (lambda a: a["TD"].__setitem__((3, 3), -1.0), r"field 'TD' row \d+ has a negative range"),
        (lambda a: a["TD"].__setitem__((4, 2), 42), r"names beacon 42, which is not in 'TL'"),
    ],
    ids=[
        "missing TD",
        "missing TL",
        "wrong shape",
        "NaN",
        "time backwards",
        "negative range",
        "unknown beacon",
    ],
)
def test_malformed_input_names_file_field_and_row(tmp_path, corrupt, message):
    arrays = plaza_arrays(2, 200)
    corrupt(arrays)
    path = write_mat(tmp_path / "bad.mat", arrays)
    with pytest.raises(DatasetError, match=message) as info:
        load_cmu(path)
    assert "bad.mat" in str(info.value)


def test_unreadable_files(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        load_cmu(tmp_path / "absent.mat")
    (tmp_path / "junk.mat").write_bytes(b"\x00garbage" * 20)
    with pytest.raises(DatasetError, match="not a readable MATLAB .mat file"):
        load_cmu(tmp_path / "junk.mat")


BASE = plaza_arrays(2, 120)
KEYS = sorted(BASE)


@st.composite
def corruptions(draw):
    arrays = {k: v.copy() for k, v in BASE.items()}
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(KEYS))
        kind = draw(
            st.sampled_from(
                ["drop", "nan", "inf", "value", "shape", "empty", "text", "transpose", "swap"]
            )
        )
        a = arrays.get(key)
        if a is None or a.ndim != 2 or a.size == 0 or a.dtype.kind != "f":
            continue  # already dropped or corrupted beyond further corruption
        if kind == "drop":
            arrays.pop(key)
        elif kind in ("nan", "inf", "value"):
            i = draw(st.integers(0, a.shape[0] - 1))
            j = draw(st.integers(0, a.shape[1] - 1))
            a[i, j] = {"nan": np.nan, "inf": np.inf}.get(
                kind, draw(st.floats(-1e6, 1e6, allow_nan=False))
            )
        elif kind == "shape":
            arrays[key] = a[:, : draw(st.integers(0, a.shape[1]))]
        elif kind == "empty":
            arrays[key] = a[:0]
        elif kind == "text":
            arrays[key] = np.array(["x"] * 3)
        elif kind == "transpose":
            arrays[key] = a.T
        elif kind == "swap" and len(a) > 2:
            i, j = draw(st.integers(0, len(a) - 1)), draw(st.integers(0, len(a) - 1))
            a[[i, j]] = a[[j, i]]
    return arrays


@given(corruptions())
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_random_corruptions_raise_only_dataset_errors(arrays):
    try:
        log = load_cmu_arrays(arrays, "fuzzed.mat")
    except DatasetError as exc:
        assert "fuzzed.mat" in str(exc)
    else:  # a corruption can leave valid data (e.g. an in-range value): then it is a real Log
        assert log.num_poses >= 1


def test_loader_registry_errors():
    with pytest.raises(DatasetError, match="unknown dataset 'plaza9'; known datasets: .*plaza1"):
        load("plaza9")

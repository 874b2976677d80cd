"""The data model: validation on construction (each malformed input is a DatasetError naming the
field and row), immutability, and file round trips (.npz, TUM read by evo)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from slamkit.datasets.io import read_tum, write_tum
from slamkit.errors import DatasetError
from slamkit.types import (
    Estimate,
    Log,
    Measurements,
    MotionSpec,
    Truth,
    load_estimate,
    load_log,
    save_estimate,
    save_log,
)


def small_log(**changes) -> Log:
    k = 5
    fields = dict(
        name="tiny",
        times=np.arange(k + 1, dtype=float),
        controls=np.tile([1.0, 0.0, 0.1], (k, 1)),
        motion=MotionSpec("odometry"),
        control_cov=np.diag([0.01, 0.001, 0.001]),
        measurements=Measurements(
            np.array([0, 2, 2, 5]),
            np.array([7, 7, 8, -1]),
            np.array([3.0, 2.5, 4.0, 1.0]),
            np.array([0.1, np.nan, -0.3, 0.0]),
            np.array([0.0, 2.1, 2.0, 5.0]),
        ),
        meas_cov=np.diag([0.01, 0.001]),
        initial_pose=np.zeros(3),
        initial_cov=np.eye(3) * 1e-6,
        truth=Truth(
            np.arange(k + 1, dtype=float), np.zeros((k + 1, 3)), {7: [1.0, 2.0], 8: [3.0, 4.0]}
        ),
        meta={"source": "unit test"},
    )
    fields.update(changes)
    return Log(**fields)


def test_valid_log_and_conveniences():
    log = small_log()
    assert log.num_poses == 6 and log.num_steps == 5
    assert not log.range_only
    assert log.measurements.landmark_ids == [7, 8]
    assert log.measurements.at_pose(2) == slice(1, 3)
    np.testing.assert_array_equal(log.dt, np.ones(5))


def test_arrays_are_read_only_and_copied():
    times = np.arange(6, dtype=float)
    log = small_log(times=times)
    times[0] = -5  # the caller's array is not the log's
    assert log.times[0] == 0
    with pytest.raises(ValueError):
        log.times[0] = 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        log.name = "other"


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"times": np.array([0.0, 1, 2, 2, 4, 5])}, r"'times' must be strictly increasing; row 3"),
        (
            {"times": np.array([0.0, 1, np.nan, 3, 4, 5])},
            r"'times' has a non-finite value in row 2",
        ),
        ({"controls": np.zeros((4, 3))}, r"'controls' has shape \(4, 3\), expected \(5, 3\)"),
        ({"controls": np.zeros((5, 2))}, r"'controls' has shape"),
        (
            {"control_cov": np.array([[1.0, 2.0, 0], [0, 1, 0], [0, 0, 1]])},
            r"'control_cov' is not symmetric",
        ),
        ({"control_cov": -np.eye(3)}, r"'control_cov' is not positive semi-definite"),
        (
            {"control_cov": np.stack([np.eye(3)] * 2 + [-np.eye(3)] + [np.eye(3)] * 2)},
            r"'control_cov' is not positive semi-definite \(row 2\)",
        ),
        ({"meas_cov": np.diag([np.inf, 1.0])}, r"'meas_cov' has a non-finite value in row 0"),
        ({"meas_cov": np.diag([1.0, -1e-3])}, r"'meas_cov' is not positive semi-definite"),
        ({"initial_cov": np.diag([1.0, np.nan, 1.0])}, r"'initial_cov' has a non-finite value"),
        ({"initial_pose": np.zeros(2)}, r"'initial_pose' has shape \(2,\), expected \(3\)"),
        ({"meta": {"x": object()}}, r"'meta' must be JSON-serialisable"),
    ],
)
def test_log_validation_names_field_and_row(changes, message):
    with pytest.raises(DatasetError, match=message):
        small_log(**changes)


def test_unknown_motion_model():
    with pytest.raises(DatasetError, match="unknown motion model 'teleport'"):
        MotionSpec("teleport")  # type: ignore[arg-type]
    with pytest.raises(DatasetError, match="wheelbase"):
        MotionSpec("ackermann")


def test_measurement_pose_index_out_of_range():
    meas = Measurements(np.array([0, 9]), np.array([1, 1]), np.ones(2), np.zeros(2), np.zeros(2))
    with pytest.raises(
        DatasetError, match="measurement row 1 refers to pose 9 but the log has poses 0..5"
    ):
        small_log(measurements=meas)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("range", [1.0, -0.5], r"'range' is negative in row 1"),
        ("range", [1.0, np.nan], r"'range' has a non-finite value in row 1"),
        ("landmark_id", [1, -3], r"'landmark_id' must be ≥ -1"),
        ("pose_index", [3, 1], r"sorted by pose index; row 1"),
        ("bearing", [0.0, np.inf], r"'bearing' has a non-finite value in row 1"),
    ],
)
def test_measurement_validation(field, value, message):
    cols = dict(
        pose_index=[0, 1], landmark_id=[1, 1], range=[1.0, 1.0], bearing=[0.0, 0.0], time=[0.0, 1.0]
    )
    cols[field] = value
    with pytest.raises(DatasetError, match=message):
        Measurements(**{k: np.asarray(v) for k, v in cols.items()})


def test_truth_validation():
    with pytest.raises(DatasetError, match=r"truth.poses' has shape"):
        Truth(np.arange(3.0), np.zeros((4, 3)))
    with pytest.raises(DatasetError, match=r"truth.landmarks\[3\]' has shape"):
        Truth(np.arange(3.0), np.zeros((3, 3)), {3: [1.0, 2.0, 3.0]})
    gps = Truth(np.arange(3.0), np.c_[np.ones((3, 2)), np.full(3, np.nan)])
    assert not gps.has_headings and gps.known.all()


def test_truth_association_must_match_the_measurements(tmp_path):
    log = small_log()
    truth = Truth(log.truth.times, log.truth.poses, log.truth.landmarks, association=[7, 7, 8, 8])
    hidden = log.measurements.select(np.arange(4))
    back = load_log(save_log(log.replace(truth=truth, measurements=hidden), tmp_path / "a.npz"))
    np.testing.assert_array_equal(back.truth.association, [7, 7, 8, 8])
    short = Truth(log.truth.times, log.truth.poses, association=[7, 7])
    with pytest.raises(DatasetError, match="'truth.association' has 2 rows but there are 4"):
        log.replace(truth=short)


def test_estimate_validation():
    with pytest.raises(DatasetError, match=r"estimate of x: field 'poses' has shape"):
        Estimate(np.arange(3.0), np.zeros((2, 3)), "x")
    with pytest.raises(DatasetError, match=r"'step_seconds' has shape"):
        Estimate(np.arange(3.0), np.zeros((3, 3)), "x", step_seconds=np.zeros(3))
    cov = np.tile(np.eye(3), (3, 1, 1))
    with pytest.raises(DatasetError, match="online_pose_covariances given without online_poses"):
        Estimate(np.arange(3.0), np.zeros((3, 3)), "x", online_pose_covariances=cov)
    with pytest.raises(DatasetError, match=r"'online_pose_covariances' has shape"):
        Estimate(
            np.arange(3.0),
            np.zeros((3, 3)),
            "x",
            online_poses=np.zeros((3, 3)),
            online_pose_covariances=cov[:2],
        )


def test_log_npz_round_trip(tmp_path):
    log = small_log()
    path = save_log(log, tmp_path / "tiny")
    assert path.suffix == ".npz"
    back = load_log(path)
    for f in (
        "times",
        "controls",
        "control_cov",
        "meas_cov",
        "initial_pose",
        "initial_cov",
        "sensor_offset",
    ):
        np.testing.assert_array_equal(getattr(back, f), getattr(log, f))
    for f in ("pose_index", "landmark_id", "range", "bearing", "time"):
        np.testing.assert_array_equal(getattr(back.measurements, f), getattr(log.measurements, f))
    assert back.motion == log.motion and back.name == log.name and back.meta == log.meta
    assert back.truth is not None and log.truth is not None
    np.testing.assert_array_equal(back.truth.poses, log.truth.poses)
    assert {k: v.tolist() for k, v in back.truth.landmarks.items()} == {
        7: [1.0, 2.0],
        8: [3.0, 4.0],
    }


def test_npz_files_hold_no_pickles(tmp_path):
    path = save_log(small_log(), tmp_path / "tiny.npz")
    with np.load(path, allow_pickle=False) as data:  # raises if any array needed pickling
        assert all(data[k].dtype != object for k in data.files)


def test_load_log_errors(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        load_log(tmp_path / "absent.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="not a readable .npz"):
        load_log(tmp_path / "junk.npz")
    path = save_log(small_log(), tmp_path / "ok.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k != "controls"}
    np.savez(tmp_path / "missing.npz", **arrays)
    with pytest.raises(DatasetError, match=r"missing.npz: missing field 'controls'"):
        load_log(tmp_path / "missing.npz")
    arrays["format"] = np.array("something-else")
    np.savez(tmp_path / "wrong.npz", **arrays)
    with pytest.raises(DatasetError, match="field 'format' is 'something-else'"):
        load_log(tmp_path / "wrong.npz")


def test_estimate_round_trip(tmp_path, rng):
    n = 6
    est = Estimate(
        times=np.arange(n, dtype=float),
        poses=rng.normal(size=(n, 3)),
        method="test",
        pose_covariances=np.tile(np.eye(3), (n, 1, 1)),
        landmarks={3: [1.0, 2.0]},
        landmark_covariances={3: np.eye(2)},
        online_poses=rng.normal(size=(n, 3)),
        online_pose_covariances=np.tile(2 * np.eye(3), (n, 1, 1)),
        step_seconds=np.ones(n - 1),
        params={"particles": 10},
        seed=4,
    )
    back = load_estimate(save_estimate(est, tmp_path / "e.npz"))
    np.testing.assert_array_equal(back.poses, est.poses)
    np.testing.assert_array_equal(back.online_poses, est.online_poses)
    np.testing.assert_array_equal(back.pose_covariances, est.pose_covariances)
    np.testing.assert_array_equal(back.online_pose_covariances, est.online_pose_covariances)
    assert back.seed == 4 and back.params == {"particles": 10} and back.runtime_s == 5.0
    np.testing.assert_array_equal(back.landmark_covariances[3], np.eye(2))


def test_tum_round_trip_and_evo_reads_it(tmp_path, rng):
    t = np.arange(20, dtype=float) * 0.1
    poses = np.c_[rng.normal(size=(20, 2)), rng.uniform(-np.pi, np.pi, 20)]
    path = write_tum(tmp_path / "traj.tum", t, poses)
    t2, p2 = read_tum(path)
    np.testing.assert_allclose(t2, t)
    np.testing.assert_allclose(p2, poses, atol=1e-8)
    file_interface = pytest.importorskip("evo.tools.file_interface")
    traj = file_interface.read_tum_trajectory_file(str(path))
    np.testing.assert_allclose(traj.positions_xyz[:, :2], poses[:, :2], atol=1e-8)
    yaw = np.array([np.arctan2(m[1, 0], m[0, 0]) for m in traj.poses_se3])
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - poses[:, 2]))), 0, atol=1e-8)


def test_select_measurements_keeps_each_rows_r_and_true_id_with_it():
    from slamkit.datasets import load

    log = load("sim-floor", seed=2)
    n = len(log.measurements)
    R = np.tile(np.diag([0.1, 0.01]), (n, 1, 1)) * (1 + np.arange(n))[:, None, None]
    t = log.truth
    assert t is not None
    log = log.replace(meas_cov=R, truth=dataclasses.replace(t, association=np.arange(n)))
    rows = np.flatnonzero(np.arange(n) % 3 == 1)
    for mask in (rows, np.isin(np.arange(n), rows)):  # indices or a boolean mask: the same rows
        sub = log.select_measurements(mask)
        np.testing.assert_array_equal(sub.measurements.range, log.measurements.range[rows])
        np.testing.assert_array_equal(sub.meas_cov, R[rows])
        np.testing.assert_array_equal(sub.truth.association, rows)
        assert sub.num_poses == log.num_poses
        np.testing.assert_array_equal(sub.truth.poses, t.poses)


@pytest.mark.parametrize("bad", [np.nan, 2.5, np.inf])
def test_an_integer_field_given_a_non_integral_float_is_refused(bad: float) -> None:
    """A cast would turn NaN, inf or 2.5 into some integer (with only a RuntimeWarning)."""
    from slamkit.fields import check_array

    with pytest.raises(DatasetError, match="field 'ids' must hold integers \\(row 1\\)"):
        check_array("here", "ids", np.array([1.0, bad]), (None,), np.int64)
    np.testing.assert_array_equal(check_array("here", "ids", [1.0, 2.0], (None,), np.int64), [1, 2])

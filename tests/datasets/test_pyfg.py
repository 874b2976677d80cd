"""PyFG: the GOATS files shipped with GTSAM, round trips write → read, the reference parser's
rules on what the writer writes, and corrupted files (one DatasetError line naming the field)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slamkit.datasets.graph_text import (
    point_to_range_bearing,
    range_bearing_to_point,
    right_perturbation_jacobian,
)
from slamkit.datasets.pyfg import read_pyfg, write_pyfg
from slamkit.datasets.registry import gtsam_data_file
from slamkit.errors import DatasetError
from slamkit.geometry import between, compose, wrap
from slamkit.models import motion_model
from slamkit.models.motion import cumulative_compose
from slamkit.types import Log, Measurements, MotionSpec
from tests.helpers.graph_logs import assert_same_log, small_log

GOATS = {15: (473, 3, 786), 16: (201, 4, 572)}


# --------------------------------------------------------------------------------------------
# the GOATS files


@pytest.mark.parametrize("number", sorted(GOATS))
def test_goats_counts_and_noise(number):
    log = read_pyfg(gtsam_data_file(f"goats_{number}.pyfg"))
    poses, beacons, ranges = GOATS[number]
    assert log.num_poses == poses
    assert log.measurements.landmark_ids == list(range(beacons))
    assert len(log.measurements) == ranges and log.range_only
    np.testing.assert_allclose(log.control_cov, np.diag([4e-4, 4e-4, 4e-6]))
    assert log.meas_cov[0, 0] == 0.5625


@pytest.mark.parametrize("number", sorted(GOATS))
def test_goats_pose_vertices_are_the_dead_reckoning_and_carry_no_time(number):
    path = gtsam_data_file(f"goats_{number}.pyfg")
    log = read_pyfg(path, truth="vertices")
    dr = cumulative_compose(log.truth.poses[0], log.controls)
    assert np.abs(log.truth.poses[:, :2] - dr[:, :2]).max() < 1e-8
    assert np.abs(wrap(log.truth.poses[:, 2] - dr[:, 2])).max() < 1e-6
    stamps = {
        float(line.split()[1])
        for line in path.read_text().splitlines()
        if line.startswith(("VERTEX_SE2", "EDGE"))
    }
    assert stamps == {0.0}
    assert "pose index" in log.meta["time_unit"]
    # so 'auto' keeps the beacons, which are not first-sighting guesses, and drops the poses
    auto = read_pyfg(path)
    assert auto.truth is not None and not auto.truth.known.any()
    assert sorted(auto.truth.landmarks) == log.measurements.landmark_ids


@pytest.mark.parametrize("number", sorted(GOATS))
def test_goats_beacons_lie_in_another_frame_than_the_odometry(number):
    """The ranges from the dead reckoning at the origin cannot reach the given beacons: they are
    in a world frame of their own (hundreds of metres of disagreement)."""
    log = read_pyfg(gtsam_data_file(f"goats_{number}.pyfg"))
    dr = cumulative_compose(log.initial_pose, log.controls)
    m = log.measurements
    beacons = np.array([log.truth.landmarks[i] for i in m.landmark_id])
    d = np.hypot(*(beacons - dr[m.pose_index, :2]).T) - m.range
    assert np.median(np.abs(d)) > 100.0


@pytest.mark.parametrize("number", sorted(GOATS))
def test_goats_round_trip(tmp_path, number):
    log = read_pyfg(gtsam_data_file(f"goats_{number}.pyfg"))
    back = read_pyfg(write_pyfg(log, tmp_path / "g.pyfg"), truth="landmarks")
    assert_same_log(log, back)


# --------------------------------------------------------------------------------------------
# round trips


def test_round_trip_keeps_every_field_a_log_can_write(tmp_path, rng):
    log = small_log(rng)
    back = read_pyfg(write_pyfg(log, tmp_path / "s.pyfg"))
    assert_same_log(log, back)
    assert back.meta["truth"] == "pose and landmark vertices"
    assert back.meta["prior"] == "from the file"


def test_without_truth_the_written_guesses_read_back_as_no_truth(tmp_path, rng):
    log = small_log(rng, truth=False)
    back = read_pyfg(write_pyfg(log, tmp_path / "s.pyfg"))
    assert back.truth is None
    assert_same_log(log, back)


def test_a_velocity_log_is_written_as_its_increments(tmp_path, rng):
    k = 20
    u = np.column_stack([rng.uniform(0.5, 2, k), rng.normal(0, 0.3, k)])
    log = Log(
        name="v",
        times=np.arange(k + 1) * 0.5,
        controls=u,
        motion=MotionSpec("velocity"),
        control_cov=np.diag([0.01, 0.001]),
        measurements=Measurements.empty(),
        meas_cov=np.diag([0.1, 0.01]),
        initial_pose=np.array([1.0, 2.0, 0.5]),
        initial_cov=np.eye(3) * 1e-4,
    )
    back = read_pyfg(write_pyfg(log, tmp_path / "v.pyfg"))
    assert back.motion.kind == "odometry"
    dr = motion_model(log.motion).integrate(log.initial_pose, log.controls, log.dt)
    dr_back = cumulative_compose(back.initial_pose, back.controls)
    np.testing.assert_allclose(dr_back[:, :2], dr[:, :2], atol=1e-9)
    _, G = motion_model(log.motion).jacobians(np.zeros((k, 3)), u, log.dt)
    want = G @ log.control_cov @ np.swapaxes(G, 1, 2) + 1e-8 * np.eye(3)
    np.testing.assert_allclose(np.broadcast_to(back.control_cov, want.shape), want, rtol=1e-9)


def test_a_sensor_offset_is_folded_into_the_points(tmp_path, rng):
    log = small_log(rng)
    ro = log.measurements.range_only
    log = log.select_measurements(~ro).replace(sensor_offset=np.array([0.3, -0.1, 0.2]))
    back = read_pyfg(write_pyfg(log, tmp_path / "o.pyfg"))
    m, mb = log.measurements, back.measurements

    def points(lg: Log, meas: Measurements) -> np.ndarray:
        local = meas.range[:, None] * np.column_stack([np.cos(meas.bearing), np.sin(meas.bearing)])
        return compose(lg.sensor_offset, np.column_stack([local, np.zeros(len(meas))]))[:, :2]

    np.testing.assert_allclose(points(back, mb), points(log, m), atol=1e-9)


# --------------------------------------------------------------------------------------------
# the reference parser's rules (PyFactorGraph's pyfg_text reader, CORA's parser)

#: tokens per line, tag included, as the reference reader asserts them
REFERENCE_TOKENS = {
    "VERTEX_SE2": 6,
    "VERTEX_XY": 4,
    "VERTEX_SE2:PRIOR": 12,
    "EDGE_SE2": 13,
    "EDGE_SE2_XY": 9,
    "EDGE_RANGE": 6,
}


def test_written_file_follows_the_reference_parser(tmp_path, rng):
    text = write_pyfg(small_log(rng), tmp_path / "r.pyfg").read_text()
    lines = text.splitlines()
    assert lines[0].startswith("VERTEX_SE2 ")  # the reference reads the dimension there
    names = re.compile(r"^[A-Za-z]\d+$")
    for line in lines:
        parts = line.split(" ")  # single spaces, no trailing blank
        assert len(parts) == REFERENCE_TOKENS[parts[0]], line
        for p in parts[1:]:
            assert names.match(p) or np.isfinite(float(p)), line
        if parts[0] == "EDGE_SE2":  # odometry: same robot letter, consecutive indices
            a, b = int(parts[2][1:]), int(parts[3][1:])
            assert parts[2][0] == parts[3][0] and b == a + 1


# --------------------------------------------------------------------------------------------
# Jacobians of the conversions


def test_polar_covariance_is_the_first_order_propagation(rng):
    xy = rng.uniform(1, 10, (5, 2)) * rng.choice([-1, 1], (5, 2))
    S = np.array([np.diag(rng.uniform(0.01, 0.1, 2)) for _ in range(5)])
    rb, R = point_to_range_bearing(xy, S)
    h = 1e-6
    for i in range(5):
        J = np.empty((2, 2))
        for c in range(2):
            e = np.zeros(2)
            e[c] = h
            plus, _ = point_to_range_bearing(xy[i] + e, S[i])
            minus, _ = point_to_range_bearing(xy[i] - e, S[i])
            J[:, c] = (plus[0] - minus[0]) / (2 * h)
        np.testing.assert_allclose(R[i], J @ S[i] @ J.T, rtol=1e-6)
    back, S_back = range_bearing_to_point(rb, R)
    np.testing.assert_allclose(back, xy, rtol=1e-12)
    np.testing.assert_allclose(S_back, S, rtol=1e-9, atol=1e-15)


def test_right_perturbation_jacobian_maps_a_start_frame_error_to_the_end_frame(rng):
    z = np.array([1.2, -0.4, 0.7])
    J = right_perturbation_jacobian(z)
    h = 1e-6
    numeric = np.empty((3, 3))
    for c in range(3):
        w = np.zeros(3)
        w[c] = h
        numeric[:, c] = (between(z, z + w) - between(z, z - w)) / (2 * h)
    np.testing.assert_allclose(J, numeric, atol=1e-8)


# --------------------------------------------------------------------------------------------
# malformed input

VALID = """VERTEX_SE2 0 A0 0 0 0
VERTEX_SE2 1 A1 1 0 0
VERTEX_SE2 2 A2 2 0 0
VERTEX_XY L0 5 5
EDGE_SE2 1 A0 A1 1 0 0 0.01 0 0 0.01 0 0.001
EDGE_SE2 2 A1 A2 1 0 0 0.01 0 0 0.01 0 0.001
EDGE_RANGE 1 A1 L0 6.4 0.25
EDGE_SE2_XY 2 A2 L0 3 5 0.1 0 0.1
"""


def test_the_valid_sample_reads(tmp_path):
    p = tmp_path / "ok.pyfg"
    p.write_text(VALID)
    log = read_pyfg(p)
    assert log.num_poses == 3 and len(log.measurements) == 2


@pytest.mark.parametrize(
    ("old", "new", "expect"),
    [
        (
            "EDGE_RANGE 1 A1 L0 6.4 0.25",
            "EDGE_RANGE 1 A1 L0 six 0.25",
            "line 7: EDGE_RANGE: field 'range'",
        ),
        (
            "EDGE_RANGE 1 A1 L0 6.4 0.25",
            "EDGE_RANGE 1 A1 L9 6.4 0.25",
            "line 7: EDGE_RANGE: field 'to' names L9, which no",
        ),
        (
            "EDGE_RANGE 1 A1 L0 6.4 0.25",
            "EDGE_RANGE 1 A1 L0 6.4 -1",
            "line 7: EDGE_RANGE: field 'variance'",
        ),
        ("0.1 0 0.1", "0.1 0.5 0.1", "line 8: EDGE_SE2_XY: field 'cov' is not positive definite"),
        ("VERTEX_XY L0 5 5", "VERTEX_XY L0 5", "line 4: VERTEX_XY: needs 3 fields"),
        ("VERTEX_XY L0 5 5", "VERTEX_XYZ L0 5 5 0", "line 4: VERTEX_XYZ: 3-D"),
        ("VERTEX_XY L0 5 5", "LANDMARK L0 5 5", "line 4: LANDMARK: unknown record type"),
        ("EDGE_SE2 2 A1 A2", "EDGE_SE2 2 A0 A2", "line 6: EDGE_SE2: a pose-pose edge other than"),
        (
            "VERTEX_SE2 2 A2 2 0 0",
            "VERTEX_SE2 2 A1 2 0 0",
            "line 3: VERTEX_SE2: pose 1 is defined twice",
        ),
        (
            "VERTEX_SE2 1 A1 1 0 0",
            "VERTEX_SE2 1 1A 1 0 0",
            "line 2: VERTEX_SE2: field 'name' is '1A'",
        ),
    ],
)
def test_malformed_records_name_file_line_and_field(tmp_path, old, new, expect):
    p = tmp_path / "bad.pyfg"
    assert old in VALID
    p.write_text(VALID.replace(old, new, 1))
    with pytest.raises(DatasetError) as err:
        read_pyfg(p)
    msg = str(err.value)
    assert str(p) in msg and expect in msg and "\n" not in msg


def test_a_broken_chain_is_refused(tmp_path):
    p = tmp_path / "chain.pyfg"
    p.write_text(VALID.replace("EDGE_SE2 2 A1 A2 1 0 0 0.01 0 0 0.01 0 0.001\n", ""))
    with pytest.raises(DatasetError, match="no odometry edge from pose 1 to pose 2"):
        read_pyfg(p)


def test_unsupported_records_are_dropped_and_counted_when_not_strict(tmp_path):
    p = tmp_path / "lc.pyfg"
    extra = "EDGE_SE2 3 A0 A2 2 0 0 0.01 0 0 0.01 0 0.001\nVERTEX_XY:PRIOR 0 L0 5 5 1 0 1\n"
    p.write_text(VALID + extra)
    with pytest.raises(DatasetError, match="line 10: VERTEX_XY:PRIOR: a landmark prior"):
        read_pyfg(p)
    log = read_pyfg(p, strict=False)
    assert sum(log.meta["dropped"].values()) == 2 and log.num_poses == 3


def test_a_multi_robot_file_needs_the_robot(tmp_path):
    p = tmp_path / "mr.pyfg"
    p.write_text(VALID + "VERTEX_SE2 0 B0 9 9 0\nEDGE_RANGE 0 A0 B0 3 0.1\n")
    with pytest.raises(DatasetError, match="robots A, B: pass robot="):
        read_pyfg(p)
    log = read_pyfg(p, robot="A", strict=False)
    assert log.num_poses == 3 and log.meta["dropped"]


def test_writer_refuses_rows_of_unknown_association(tmp_path, rng):
    log = small_log(rng)
    lid = log.measurements.landmark_id.copy()
    lid[0] = -1
    m = log.measurements
    log = log.replace(measurements=Measurements(m.pose_index, lid, m.range, m.bearing, m.time))
    with pytest.raises(DatasetError, match="row 0 has no landmark id"):
        write_pyfg(log, tmp_path / "u.pyfg")


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    line=st.integers(0, VALID.count("\n") - 1),
    field=st.integers(0, 12),
    token=st.sampled_from(["", "x", "nan", "inf", "1e999", "-", "A", "A-1", "0.5.5"]),
)
def test_any_corrupted_field_gives_one_dataset_error_line(tmp_path, line, field, token):
    lines = VALID.splitlines()
    parts = lines[line].split()
    i = field % len(parts)
    if token:
        parts[i] = token
    else:
        del parts[i]
    lines[line] = " ".join(parts)
    p = tmp_path / "fuzz.pyfg"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError) as err:
        read_pyfg(p)
    msg = str(err.value)
    assert str(p) in msg and "\n" not in msg
    assert f"line {line + 1}" in msg or "no odometry edge" in msg or "no VERTEX_SE2" in msg

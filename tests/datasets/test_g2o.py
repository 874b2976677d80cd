"""g2o 2-D: the Victoria Park graphs (shared data and the gtsam wheel), GTSAM's readG2o on what the
writer writes, round trips write → read, and corrupted files."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slamkit.datasets.g2o import read_g2o, write_g2o
from slamkit.datasets.graph_text import right_perturbation_jacobian
from slamkit.datasets.registry import gtsam_data_file
from slamkit.datasets.victoria_gtsam import load_victoria_gtsam
from slamkit.errors import DatasetError
from slamkit.geometry import wrap
from slamkit.types import Measurements
from tests.helpers.graph_logs import assert_same_log, small_log


@pytest.fixture(scope="module")
def victoria_dir(shared_data):
    d = shared_data / "victoria_park_acfr" / "g2o"
    if not d.is_dir():
        pytest.skip(f"{d} not found")
    return d


@pytest.fixture(scope="module")
def victoria_full(victoria_dir):
    return read_g2o(victoria_dir / "victoriaPark-full.g2o", truth="auto")


def bearing_only_rows(log):
    return log.select_measurements(~log.measurements.range_only)


# --------------------------------------------------------------------------------------------
# the real files


def test_victoria_full_counts_and_no_truth(victoria_full):
    log = victoria_full
    assert log.num_poses == 6969 and len(log.measurements) == 3640
    assert len(log.measurements.landmark_ids) == 151
    # its vertices are the dead reckoning and the landmarks' first-sighting guesses, to print
    # precision: 'auto' finds no truth in them
    assert log.truth is None and log.meta["truth"].startswith("none")


def test_victoria_full_is_gtsams_victoria_park_txt(victoria_full):
    """The same odometry and sightings as GTSAM's victoria_park.txt, to the files' 6 digits."""
    txt = load_victoria_gtsam()
    g = victoria_full
    np.testing.assert_allclose(g.controls, txt.controls, rtol=1e-5, atol=1e-9)
    m, t = g.measurements, txt.measurements
    np.testing.assert_array_equal(m.pose_index, t.pose_index)
    np.testing.assert_array_equal(m.landmark_id, t.landmark_id)
    np.testing.assert_allclose(m.range, t.range, rtol=1e-5)
    np.testing.assert_allclose(wrap(m.bearing - t.bearing), 0, atol=1e-5)


def test_victoria_g2o_information_is_one_over_sigma(victoria_dir):
    """A fact of the files, not of the reader: the g2o graphs store 1/σ where g2o's information
    1/σ² belongs (GTSAM's victoria_park.txt: odometry variances 1e-4, 4e-6, 4e-6, sightings 0.4;
    the g2o: 100, 500, 500 and 1.58114), so read as g2o they are √ of the txt's variances."""
    g2o = (victoria_dir / "victoriaPark-full.g2o").read_text().splitlines()
    txt = gtsam_data_file("victoria_park.txt").read_text().splitlines()
    edge = next(ln.split() for ln in g2o if ln.startswith("EDGE_SE2 "))
    odo = next(ln.split() for ln in txt if ln.startswith("ODOMETRY"))
    info = np.array(edge[6:12], dtype=float)[[0, 3, 5]]
    var = np.array(odo[6:12], dtype=float)[[0, 3, 5]]
    np.testing.assert_allclose(info, 1 / np.sqrt(var), rtol=1e-5)
    point = next(ln.split() for ln in g2o if ln.startswith("EDGE_SE2_XY"))
    sight = next(ln.split() for ln in txt if ln.startswith("LANDMARK"))
    np.testing.assert_allclose(float(point[5]), 1 / np.sqrt(float(sight[5])), rtol=1e-5)


def test_victoria_noassoc_is_the_full_graph_without_ids(victoria_dir, victoria_full):
    log = read_g2o(victoria_dir / "victoriaPark-noassoc.g2o")
    m, f = log.measurements, victoria_full.measurements
    assert (m.landmark_id == -1).all()
    a, b = np.lexsort((m.range, m.pose_index)), np.lexsort((f.range, f.pose_index))
    np.testing.assert_array_equal(m.pose_index[a], f.pose_index[b])
    np.testing.assert_allclose(m.range[a], f.range[b], rtol=1e-12)  # within a pose the order
    np.testing.assert_allclose(m.bearing[a], f.bearing[b], rtol=1e-12)  # of the files differs
    assert "fixed" in log.meta["prior"]


def test_the_reduced_victoria_in_the_wheel_is_the_start_of_the_full_graph(victoria_full):
    """Its odometry is the full file's first 999 steps and each LANDMARK2 record is an
    EDGE_SE2_XY of the full file (606 of the 613 sightings from those poses)."""
    red = read_g2o(gtsam_data_file("victoriaPark_reduced_1k.g2o"))
    assert red.num_poses == 1000
    np.testing.assert_allclose(red.controls, victoria_full.controls[:999], rtol=1e-12)
    f = victoria_full.measurements
    full = {
        (int(k), int(j)): (r, b)
        for k, j, r, b in zip(f.pose_index, f.landmark_id, f.range, f.bearing, strict=True)
        if k < 1000
    }
    m = red.measurements
    rows = list(zip(m.pose_index, m.landmark_id, m.range, m.bearing, strict=True))
    assert len(rows) == 606 and len(full) == 613
    for k, j, r, b in rows:
        np.testing.assert_allclose(full[int(k), int(j)], (r, b), rtol=1e-5)


def test_city_trees_reads_with_its_own_landmark_numbering():
    log = read_g2o(gtsam_data_file("cityTrees_reduced_1k.g2o"))
    assert log.num_poses == 1000 and len(log.measurements) == 406
    assert len(log.measurements.landmark_ids) == 66
    # information 50, 50, 100 → σ² 0.02, 0.02, 0.01 (isotropic: the same in either frame)
    np.testing.assert_allclose(log.control_cov, np.diag([0.02, 0.02, 0.01]), rtol=1e-12, atol=1e-18)


def test_a_3d_file_is_refused_by_name():
    path = gtsam_data_file("toyExample.g2o")
    with pytest.raises(DatasetError, match=r"toyExample.g2o: line 1: VERTEX_SE3:QUAT: 3-D"):
        read_g2o(path)


# --------------------------------------------------------------------------------------------
# what GTSAM reads from the writer's files


def test_gtsam_reads_the_written_graph_as_the_logs_factors(tmp_path, rng):
    log = bearing_only_rows(small_log(rng))
    path = write_g2o(log, tmp_path / "s.g2o")
    graph, values = gtsam.readG2o(str(path), False)
    base = max(log.truth.landmarks) + 1
    between = [graph.at(i) for i in range(graph.size())]
    assert len(between) == log.num_steps  # GTSAM skips the point edges and the prior
    for k, f in enumerate(between):
        assert (f.keys()[0], f.keys()[1]) == (base + k, base + k + 1)
        m = f.measured()
        np.testing.assert_allclose([m.x(), m.y(), m.theta()], log.controls[k], rtol=1e-10)
        J = right_perturbation_jacobian(log.controls[k])
        want = J @ log.control_cov[k] @ J.T
        np.testing.assert_allclose(f.noiseModel().covariance(), want, rtol=1e-8, atol=1e-14)
    for k in range(log.num_poses):
        p = values.atPose2(base + k)
        np.testing.assert_allclose([p.x(), p.y()], log.truth.poses[k, :2], rtol=1e-10)
    for j, xy in log.truth.landmarks.items():
        np.testing.assert_allclose(values.atPoint2(gtsam.symbol("l", j)), xy, rtol=1e-10)


def test_the_written_factors_are_those_slamkit_sam_builds(tmp_path, rng):
    """The between factors GTSAM reads from the file equal the odometry factors of the Log."""
    from slamkit.smoothing.odometry import odometry_factors

    log = bearing_only_rows(small_log(rng))
    graph, _ = gtsam.readG2o(str(write_g2o(log, tmp_path / "s.g2o")), False)
    ours = odometry_factors(log, np.arange(log.num_poses))
    for k in range(graph.size()):
        np.testing.assert_allclose(graph.at(k).noiseModel().covariance(), ours.cov[k], rtol=1e-8)


# --------------------------------------------------------------------------------------------
# round trips


def test_round_trip_with_truth(tmp_path, rng):
    log = bearing_only_rows(small_log(rng))
    log = log.replace(times=np.arange(log.num_poses, dtype=float))
    log = log.replace(
        measurements=Measurements(
            log.measurements.pose_index,
            log.measurements.landmark_id,
            log.measurements.range,
            log.measurements.bearing,
            log.times[log.measurements.pose_index],
        ),
        truth=log.truth.__class__(log.times, log.truth.poses, log.truth.landmarks),
    )
    back = read_g2o(write_g2o(log, tmp_path / "t.g2o"), truth="auto")
    assert_same_log(log, back)


def test_round_trip_of_unknown_association_and_no_truth(tmp_path, rng):
    log = bearing_only_rows(small_log(rng, truth=False))
    m = log.measurements
    lid = np.where(np.arange(len(m)) % 3 == 0, -1, m.landmark_id)
    log = log.replace(
        times=np.arange(log.num_poses, dtype=float),
        measurements=Measurements(m.pose_index, lid, m.range, m.bearing, m.pose_index * 1.0),
    )
    path = write_g2o(log, tmp_path / "u.g2o")
    assert "DATA_FEATURE_POINTXY 0 2 " in path.read_text()
    back = read_g2o(path, truth="auto")
    assert back.truth is None
    assert_same_log(log, back)


def test_victoria_full_round_trip(tmp_path, victoria_full):
    back = read_g2o(write_g2o(victoria_full, tmp_path / "v.g2o"))
    assert_same_log(victoria_full, back)


def test_range_only_rows_cannot_be_written(tmp_path, rng):
    with pytest.raises(DatasetError, match="range-only; g2o has no planar range edge"):
        write_g2o(small_log(rng), tmp_path / "r.g2o")


# --------------------------------------------------------------------------------------------
# malformed input

VALID = """VERTEX_SE2 10 0 0 0
VERTEX_SE2 11 1 0 0
DATA_FEATURE_POINTXY 0 2 2 1 10 0 10
VERTEX_SE2 12 2 0 0
VERTEX_XY 3 5 5
EDGE_SE2 10 11 1 0 0 100 0 0 100 0 1000
EDGE_SE2 11 12 1 0 0 100 0 0 100 0 1000
EDGE_SE2_XY 12 3 3 5 10 0 10
"""


def test_the_valid_sample_reads(tmp_path):
    p = tmp_path / "ok.g2o"
    p.write_text(VALID)
    log = read_g2o(p)
    assert log.num_poses == 3
    np.testing.assert_array_equal(log.measurements.landmark_id, [-1, 3])
    np.testing.assert_array_equal(log.measurements.pose_index, [1, 2])
    np.testing.assert_allclose(log.control_cov, np.diag([0.01, 0.01, 0.001]))


@pytest.mark.parametrize(
    ("old", "new", "expect"),
    [
        ("VERTEX_XY 3 5 5", "VERTEX_XY 3 5 five", "line 5: VERTEX_XY: field 'y' is 'five'"),
        ("VERTEX_XY 3 5 5", "VERTEX_XY 11 5 5", "id 11 is used for a pose and a landmark"),
        (
            "100 0 0 100 0 1000\nEDGE_SE2 11",
            "100 0 0 -1 0 1000\nEDGE_SE2 11",
            "line 6: EDGE_SE2: field 'info' is not positive definite",
        ),
        (
            "DATA_FEATURE_POINTXY 0 2",
            "DATA_FEATURE_POINTXY 1 2",
            "line 3: DATA_FEATURE_POINTXY: fields 'appearance_dim position_dim'",
        ),
        ("EDGE_SE2 11 12", "EDGE_SE2 10 12", "line 7: EDGE_SE2: a pose-pose edge other than"),
        (
            "EDGE_SE2_XY 12 3 3 5 10 0 10",
            "EDGE_SE2_XY 12 3 3 5 10 0",
            "line 8: EDGE_SE2_XY: needs 7",
        ),
        ("VERTEX_SE2 12 2 0 0", "VERTEX_SE2 -12 2 0 0", "line 4: VERTEX_SE2: field 'id' is '-12'"),
        ("VERTEX_XY 3 5 5", "VERTEX_SE3:QUAT 3 0 0 0 0 0 0 1", "line 5: VERTEX_SE3:QUAT: 3-D"),
        (
            "VERTEX_XY 3 5 5",
            "EDGE_BEARING_SE2_XY 12 3 0.1 10",
            "line 5: EDGE_BEARING_SE2_XY: a record type without a place",
        ),
    ],
)
def test_malformed_records_name_file_line_and_field(tmp_path, old, new, expect):
    p = tmp_path / "bad.g2o"
    assert old in VALID
    p.write_text(VALID.replace(old, new, 1))
    with pytest.raises(DatasetError) as err:
        read_g2o(p)
    msg = str(err.value)
    assert str(p) in msg and expect in msg and "\n" not in msg


def test_gtsam_drops_the_edges_after_a_fix_line(tmp_path):
    """Why the writer writes no FIX: GTSAM 4.3's readG2o reads no edge after one."""
    p = tmp_path / "fix.g2o"
    p.write_text(VALID.replace("VERTEX_XY 3 5 5\n", "VERTEX_XY 3 5 5\nFIX 10\n"))
    graph, _ = gtsam.readG2o(str(p), False)
    assert graph.size() == 0
    assert read_g2o(p).num_steps == 2


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    line=st.integers(0, VALID.count("\n") - 1),
    field=st.integers(0, 11),
    token=st.sampled_from(["", "x", "nan", "inf", "0x10", "1e999", "1,5"]),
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
    p = tmp_path / "fuzz.g2o"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError) as err:
        read_g2o(p)
    msg = str(err.value)
    assert str(p) in msg and "\n" not in msg

"""ACFR loaders: Victoria Park (preprocessed and originals), Sydney Car Park, tree and beacon
detection on synthetic scans, malformed files, converters.

Real-file tests read ``shared/data`` through the ``shared_data`` fixture (skipped when absent).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from slamkit.datasets import load
from slamkit.datasets.acfr import CARPARK_FILES, VICTORIA_FILES
from slamkit.datasets.carpark import load_carpark
from slamkit.datasets.converters import CONVERTERS
from slamkit.datasets.scans import (
    LASER_DELTA,
    beam_angles,
    detect_beacons,
    detect_trees,
    detection_spread,
    runs,
)
from slamkit.datasets.victoria import (
    VICTORIA_VEHICLE,
    load_victoria_acfr,
    load_victoria_preprocessed,
)
from slamkit.errors import DatasetError
from slamkit.models.motion import AckermannModel
from slamkit.types import Log

PRE = "victoria_park_acfr/rfs_slam_preprocessed"


# --------------------------------------------------------------------------------------------
# synthetic scans


def ray_trace(trees: np.ndarray, n_beams: int = 361, no_return: float = 81.91) -> np.ndarray:
    """Ranges from the laser origin along beams at k·0.5° (laser frame) to circles
    ``trees`` (T, 3) = (x, y, diameter); no hit → ``no_return``."""
    ang = beam_angles(n_beams)
    d = np.stack([np.cos(ang), np.sin(ang)], -1)  # (B, 2)
    c = trees[:, :2]  # (T, 2)
    b = d @ c.T  # (B, T)
    disc = b**2 - ((c**2).sum(1) - (trees[:, 2] / 2) ** 2)[None, :]
    hit = (disc >= 0) & (b > 0)
    t = np.where(hit, b - np.sqrt(np.where(hit, disc, 0.0)), np.inf)
    r = t.min(1)
    return np.where(np.isfinite(r), r, no_return)


def random_trees(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` trunks in front of the laser, 4-25 m away, 0.15-1 m wide and at least 2.2 beams wide
    (a thinner one can fall between two beams), not overlapping in angle."""
    out: list[np.ndarray] = []
    while len(out) < n:
        D, phi = rng.uniform(4, 25), rng.uniform(0.2, np.pi - 0.2)
        dia = rng.uniform(max(0.15, 2.2 * LASER_DELTA * D), 1.0)
        clear = all(abs(phi - np.arctan2(t[1], t[0])) > 0.12 for t in out)
        if clear:
            out.append(np.array([D * np.cos(phi), D * np.sin(phi), dia]))
    return np.array(out)


def test_runs_break_at_rows_gaps_and_jumps():
    mask = np.array([[1, 1, 0, 1, 1, 1], [1, 1, 1, 1, 0, 1]], bool)
    vals = np.array([[5, 5, 0, 5, 9, 9], [1, 1, 1, 1, 0, 1]], float)
    s, e = runs(mask, vals, jump=1.0)
    # row 0: [0,1], [3], [4,5]; row 1: [6..9], [11]
    assert s.tolist() == [0, 3, 4, 6, 11]
    assert e.tolist() == [1, 3, 5, 9, 11]


def test_detect_trees_recovers_known_trunks(rng):
    """Monte Carlo over random layouts: every trunk found once, with the errors the 0.5° beam
    spacing allows (bearing ≤ δ/2 + arcsin-quantisation, range and diameter ≤ D·δ + 1 cm)."""
    for _ in range(20):
        trees = random_trees(rng, 5)
        f = detect_trees(ray_trace(trees)[None])
        D = np.hypot(trees[:, 0], trees[:, 1])
        B = np.arctan2(trees[:, 1], trees[:, 0])
        assert len(f) == len(trees)
        order = np.argsort(B)
        # detections are sorted by beam, i.e. by bearing
        D, B, dia = D[order], B[order], trees[order, 2]
        assert np.all(np.abs(f.bearing - B) <= LASER_DELTA / 2 + 1e-9)
        assert np.all(np.abs(f.range - D) <= D * LASER_DELTA + 0.01)
        assert np.all(np.abs(f.diameter - dia) <= D * LASER_DELTA + 0.01)


def test_detect_trees_rejects_occluded_edge_and_wide_objects():
    near = np.array([[0.0, 8.0, 0.6]])  # straight ahead
    behind = np.array([[0.35, 14.0, 0.6]])  # half hidden behind it
    r = ray_trace(np.vstack([near, behind]))
    f = detect_trees(r[None])
    assert len(f) == 1 and abs(f.range[0] - 8.0) < 0.1
    # a trunk cut by the edge of the scan (beam 0) is not reported
    r_edge = ray_trace(np.array([[6.0, 0.0, 0.6]]))
    assert len(detect_trees(r_edge[None])) == 0
    # a wall (long run) exceeds max_diameter
    wall = np.full(361, 81.91)
    wall[100:200] = 10.0
    assert len(detect_trees(wall[None])) == 0


def test_detect_trees_stack_equals_per_scan_loop(rng):
    scans = np.stack([ray_trace(random_trees(rng, 4)) for _ in range(6)])
    f = detect_trees(scans)
    for i, s in enumerate(scans):
        one = detect_trees(s[None])
        sel = f.scan == i
        np.testing.assert_array_equal(f.range[sel], one.range)
        np.testing.assert_array_equal(f.bearing[sel], one.bearing)
        np.testing.assert_array_equal(f.diameter[sel], one.diameter)


def test_detect_beacons_mid_angle_and_mean_range():
    r = np.full((2, 361), 81.91)
    inten = np.zeros((2, 361), np.uint16)
    r[0, 100:103], inten[0, 100:103] = [10.0, 10.1, 10.2], 8192
    r[1, 300], inten[1, 300] = 5.0, 16384
    f = detect_beacons(r, inten)
    assert f.scan.tolist() == [0, 1]
    np.testing.assert_allclose(f.range, [10.1, 5.0])
    np.testing.assert_allclose(f.bearing, [101 * LASER_DELTA, 300 * LASER_DELTA])


# --------------------------------------------------------------------------------------------
# Victoria Park, real files


@pytest.fixture(scope="module")
def victoria(shared_data) -> Log:
    return load("victoria-park", shared_data)


def test_victoria_counts_spans_units(victoria, shared_data):
    raw = np.loadtxt(shared_data / VICTORIA_FILES[0])
    inputs = np.loadtxt(shared_data / VICTORIA_FILES[1])
    assert raw.shape == (52974, 4) and inputs.shape == (61945, 3)
    log = victoria
    m = log.measurements
    inside = (raw[:, 0] >= inputs[0, 0]) & (raw[:, 0] <= inputs[-1, 0])
    assert len(m) == inside.sum() == log.meta["detections"] - log.meta["detections_outside_inputs"]
    assert log.times[0] == inputs[0, 0] and log.times[-1] == inputs[-1, 0]
    assert 1540 < log.times[-1] - log.times[0] < 1560  # ~26 min
    # every input time is a pose; every detection sits exactly on its pose's time
    assert np.isin(inputs[:, 0], log.times).all()
    np.testing.assert_array_equal(log.times[m.pose_index], m.time)
    assert (m.landmark_id == -1).all()
    # units: metres, radians, body-frame bearings
    assert m.range.min() > 1.0 and m.range.max() < 80.0
    assert np.abs(m.bearing).max() <= np.pi / 2 + 1e-9
    assert log.controls[:, 0].max() < 10.0 and np.abs(log.controls[:, 1]).max() < 0.7
    assert log.motion.kind == "ackermann" and log.motion.params["a"] == pytest.approx(3.78)
    # GPS as sparse truth: positions only
    t = log.truth
    assert t is not None and len(t.times) == 4465 and not t.has_headings  # one jump dropped
    assert 100 < np.ptp(t.poses[:, 0]) < 1000 and 100 < np.ptp(t.poses[:, 1]) < 1000


def test_victoria_preprocessed_inputs_are_the_acfr_originals(shared_data):
    """One clock: the preprocessed inputs are aa3_dr.mat with t = (ms − 20967)/1000."""
    d = scipy.io.loadmat(shared_data / "victoria_park_acfr/aa3_dr.mat")
    g = scipy.io.loadmat(shared_data / "victoria_park_acfr/aa3_gpsx.mat")
    inputs = np.loadtxt(shared_data / VICTORIA_FILES[1])
    gps = np.loadtxt(shared_data / VICTORIA_FILES[2])
    t0 = float(g["timeGps"][0, 0])
    np.testing.assert_allclose(inputs[:, 0], (d["time"].ravel() - t0) / 1000, atol=1e-9)
    np.testing.assert_allclose(gps[:, 0], (g["timeGps"].ravel() - t0) / 1000, atol=1e-9)
    np.testing.assert_allclose(inputs[:, 1], d["speed"].ravel(), atol=1e-3)
    np.testing.assert_allclose(inputs[:, 2], d["steering"].ravel(), atol=1e-4)


def test_victoria_acfr_originals(shared_data):
    base = shared_data / "victoria_park_acfr"
    log = load_victoria_acfr(base / "aa3_dr.mat", base / "aa3_gpsx.mat")
    assert log.num_poses == 61945 and len(log.measurements) == 0
    assert log.times[0] == pytest.approx(21.940) and log.times[-1] == pytest.approx(1570.540)
    np.testing.assert_allclose(np.median(log.dt), 0.025)
    assert log.truth is not None and len(log.truth.times) == 4465  # one jump dropped


def test_laser_offset_decided_by_the_data(victoria, shared_data):
    """The forward offset L + a = 3.78 m explains the tree detections better than the a = 0.95
    or swapped readings of info.txt (detections a few seconds apart agree in the world)."""
    log = victoria
    rear = AckermannModel(VICTORIA_VEHICLE.L, VICTORIA_VEHICLE.H).integrate(
        np.zeros(3), log.controls, log.dt
    )
    m = log.measurements
    sel = m.time < 600  # keep the test short

    def spread(a: float, b: float) -> np.ndarray:
        args = (m.time[sel], m.range[sel], m.bearing[sel], (a, b, 0.0), (0.5, 1.0, 2.0))
        return detection_spread(log.times, rear, *args)

    best = spread(3.78, 0.5)
    for a, b in [(0.95, 0.5), (0.5, 0.95), (0.0, 0.0)]:
        assert (best < spread(a, b)).all(), (a, b)


def test_victoria_nearest_mode(shared_data):
    f = [shared_data / p for p in VICTORIA_FILES]
    log = load_victoria_preprocessed(*f, laser_times="nearest")
    assert log.num_poses == 61945
    assert log.meta["meas_pose_dt_max"] <= 0.0125 + 1e-9


# --------------------------------------------------------------------------------------------
# Car Park, real files


@pytest.fixture(scope="module")
def carpark(shared_data) -> Log:
    return load("carpark", shared_data)


def test_carpark_counts_spans_units(carpark, shared_data):
    log = carpark
    raw = scipy.io.loadmat(shared_data / CARPARK_FILES[0])
    assert raw["Velocity"].size == 5001 and raw["Laser"].shape == (586, 361)
    assert np.isin(raw["Time_VS"].ravel(), log.times).all()
    assert log.times[-1] - log.times[0] == pytest.approx(125.0)
    m = log.measurements
    assert log.meta["scans_with_beacons"] <= 586 and len(m) > 500
    assert (m.landmark_id == -1).all()
    assert m.range.max() < 81.0 and np.abs(m.bearing).max() <= np.pi / 2 + 1e-9
    t = log.truth
    assert t is not None and len(t.times) == 626 and len(t.landmarks) == 15


def test_carpark_beacon_detections_land_on_surveyed_beacons(carpark):
    """Over the first 20 s dead reckoning from the GPS-frame prior is good to decimetres: the
    detections placed through it fall on the surveyed beacons (checks range, bearing frame,
    laser offset and the x = Lon, y = Lat pairing at once)."""
    from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning

    log = carpark
    poses = dead_reckoning(log, DeadReckoningConfig(covariance=False)).poses
    m = log.measurements
    sel = m.time < log.times[0] + 20
    p = poses[m.pose_index[sel]]
    ang = p[:, 2] + m.bearing[sel]
    X = p[:, :2] + m.range[sel, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    B = np.array(list(log.truth.landmarks.values()))
    d = np.linalg.norm(X[:, None] - B[None], axis=-1).min(1)
    assert sel.sum() > 50
    assert np.median(d) < 0.5 and np.percentile(d, 90) < 1.0


def test_carpark_offset_decided_by_the_data(carpark):
    log = carpark
    rear = AckermannModel(2.83, 0.76).integrate(np.zeros(3), log.controls, log.dt)
    m = log.measurements

    def spread(a: float, b: float) -> np.ndarray:
        args = (log.times, rear, m.time, m.range, m.bearing, (a, b, 0.0), (0.5, 1.0))
        return detection_spread(*args)

    best = spread(3.78, 0.5)
    for a, b in [(0.95, 0.5), (0.5, 3.78), (3.78, -0.5)]:
        assert (best < spread(a, b)).all(), (a, b)


# --------------------------------------------------------------------------------------------
# malformed copies → DatasetError naming file, field and row


@pytest.fixture
def victoria_copy(shared_data, tmp_path) -> list[Path]:
    out = []
    for rel in VICTORIA_FILES:
        dst = tmp_path / Path(rel).name
        shutil.copy(shared_data / rel, dst)
        out.append(dst)
    return out


def test_truncated_measurements_named(victoria_copy):
    m = victoria_copy[0]
    lines = m.read_text().splitlines()
    cut = " ".join(lines[20000].split()[:2])  # the file ends inside row 20000, after 2 numbers
    m.write_text("\n".join([*lines[:20000], cut]))
    with pytest.raises(DatasetError, match=r"measurements\.dat: row 20000 has 2 numbers"):
        load_victoria_preprocessed(*victoria_copy)


def test_nan_in_inputs_named(victoria_copy):
    u = victoria_copy[1]
    lines = u.read_text().splitlines()
    lines[1000] = "  25.973   nan  0.01"
    u.write_text("\n".join(lines))
    with pytest.raises(DatasetError, match=r"inputs\.dat: field 'speed' .* row 1000"):
        load_victoria_preprocessed(*victoria_copy)


def test_time_backwards_and_text_named(victoria_copy):
    g = victoria_copy[2]
    lines = g.read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]
    g.write_text("\n".join(lines))
    with pytest.raises(DatasetError, match=r"gps\.dat: field 'gps time' .* row 11"):
        load_victoria_preprocessed(*victoria_copy)
    lines[10], lines[11] = lines[11], lines[10]
    lines[5] = "1.0 abc 2.0"
    g.write_text("\n".join(lines))
    with pytest.raises(DatasetError, match=r"gps\.dat: row 5 is not numeric"):
        load_victoria_preprocessed(*victoria_copy)


def test_wrong_keys_and_truncated_mat(shared_data, tmp_path):
    d = scipy.io.loadmat(shared_data / "victoria_park_acfr/aa3_dr.mat")
    scipy.io.savemat(
        tmp_path / "dr.mat", {"Speed": d["speed"], "steering": d["steering"], "time": d["time"]}
    )
    with pytest.raises(DatasetError, match=r"dr\.mat: missing field 'speed' \(file has: Speed"):
        load_victoria_acfr(tmp_path / "dr.mat")
    raw = (shared_data / "victoria_park_acfr/aa3_dr.mat").read_bytes()
    (tmp_path / "cut.mat").write_bytes(raw[: len(raw) // 3])
    with pytest.raises(DatasetError, match=r"cut\.mat: not a readable MATLAB"):
        load_victoria_acfr(tmp_path / "cut.mat")
    steer = d["steering"].copy()
    steer[77] = np.nan
    scipy.io.savemat(
        tmp_path / "nan.mat", {"speed": d["speed"], "steering": steer, "time": d["time"]}
    )
    with pytest.raises(DatasetError, match=r"nan\.mat: field 'steering' .* row 77"):
        load_victoria_acfr(tmp_path / "nan.mat")


def test_carpark_malformed(shared_data, tmp_path):
    d = {
        k: v
        for k, v in scipy.io.loadmat(shared_data / CARPARK_FILES[0]).items()
        if not k.startswith("__")
    }
    bad = dict(d)
    del bad["Intensity"]
    scipy.io.savemat(tmp_path / "a.mat", bad)
    with pytest.raises(DatasetError, match=r"a\.mat: missing field 'Intensity'"):
        load_carpark(tmp_path / "a.mat")
    bad = dict(d, TimeLaser=d["TimeLaser"][:, :-5])
    scipy.io.savemat(tmp_path / "b.mat", bad)
    with pytest.raises(DatasetError, match=r"b\.mat: field 'TimeLaser' has 581 rows"):
        load_carpark(tmp_path / "b.mat")
    v = d["Velocity"].copy()
    v[0, 321] = np.inf
    scipy.io.savemat(tmp_path / "c.mat", dict(d, Velocity=v))
    with pytest.raises(DatasetError, match=r"c\.mat: field 'speed' .* row 321"):
        load_carpark(tmp_path / "c.mat")
    scipy.io.savemat(tmp_path / "beac.mat", {"estbeac": np.zeros((15, 3))})
    with pytest.raises(DatasetError, match=r"beac\.mat: field 'estbeac' has shape \(15, 3\)"):
        load_carpark(shared_data / CARPARK_FILES[0], tmp_path / "beac.mat")


# --------------------------------------------------------------------------------------------
# the raw-laser path end to end, on files written here


def _synthetic_acfr(tmp_path, rng, steering_error: float = 0.0):
    """aa3_dr/aa3_gpsx/aa3_lsr2 of a known 30 s drive past 40 known trees (the recorded steering
    is the true one plus ``steering_error``); returns the trees and the three paths."""
    dt, n = 0.025, 1200  # 30 s
    speed = np.full(n, 3.0)
    steer = 0.05 * np.sin(np.linspace(0, 3 * np.pi, n))
    t_ms = (1000 + 25 * np.arange(n)).astype(np.int32)
    model = AckermannModel(2.83, 0.76, 3.78, 0.5)
    x0 = np.array([0.0, 0.0, 0.3])
    truth = model.integrate(x0, np.column_stack([speed, steer])[:-1], dt)
    trees = np.column_stack(
        [rng.uniform(-20, 110, 40), rng.uniform(-20, 70, 40), rng.uniform(0.2, 0.6, 40)]
    )
    scan_idx = np.arange(0, n, 8)  # 5 Hz
    scans = []
    for k in scan_idx:  # a recursion over scans, each vectorised over beams and trees
        x, y, th = truth[k]
        # tree in the laser frame: laser x axis = vehicle right, y = vehicle forward
        dx, dy = trees[:, 0] - x, trees[:, 1] - y
        fwd = np.cos(th) * dx + np.sin(th) * dy
        left = -np.sin(th) * dx + np.cos(th) * dy
        scans.append(ray_trace(np.column_stack([-left, fwd, trees[:, 2]])))
    laser = np.round(np.array(scans) * 100).astype(np.uint16)
    laser[laser > 8000] = 8191
    scipy.io.savemat(
        tmp_path / "aa3_dr.mat",
        {
            "speed": speed[:, None],
            "steering": steer[:, None] + steering_error,
            "time": t_ms[:, None],
        },
    )
    g_ms = t_ms[::8]
    scipy.io.savemat(
        tmp_path / "aa3_gpsx.mat",
        {"timeGps": g_ms[:, None] - 3, "Lo_m": truth[::8, :1], "La_m": truth[::8, 1:2]},
    )
    scipy.io.savemat(tmp_path / "aa3_lsr2.mat", {"LASER": laser, "TLsr": t_ms[scan_idx, None] + 5})
    return trees, [tmp_path / f for f in ("aa3_dr.mat", "aa3_gpsx.mat", "aa3_lsr2.mat")]


def test_victoria_acfr_with_synthetic_laser(tmp_path, rng):
    """The converter's trees, placed through the Log's own dead reckoning, land on the true
    trunks."""
    trees, paths = _synthetic_acfr(tmp_path, rng)
    log = CONVERTERS["victoria-acfr-laser"].run(paths, None)
    from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning

    poses = dead_reckoning(log, DeadReckoningConfig(covariance=False)).poses
    m = log.measurements
    assert len(m) > 100
    p = poses[m.pose_index]
    ang = p[:, 2] + m.bearing
    X = p[:, :2] + m.range[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    d = np.linalg.norm(X[:, None] - trees[None, :, :2], axis=-1).min(1)
    # errors: the GPS-chord heading of the prior, 5 ms laser/pose offset, 0.5° beams
    assert np.median(d) < 0.15 and np.percentile(d, 95) < 0.5


def test_victoria_acfr_steering_offset_from_the_laser(tmp_path, rng):
    """A steering reading 4 mrad low: ``steering_offset="laser"`` finds +4 mrad from the trunks
    alone, a given offset is added as it is, and "laser" without a laser file is an error."""
    _, (dr, gps, lsr) = _synthetic_acfr(tmp_path, rng, steering_error=-0.004)
    raw = load_victoria_acfr(dr, gps, lsr)
    cal = load_victoria_acfr(dr, gps, lsr, steering_offset="laser")
    assert cal.meta["steering_offset"] == "laser"
    assert cal.meta["steering_offset_rad"] == pytest.approx(0.004, abs=0.001)
    np.testing.assert_allclose(
        cal.controls[:, 1] - raw.controls[:, 1], cal.meta["steering_offset_rad"], atol=1e-12
    )
    given = load_victoria_acfr(dr, gps, lsr, steering_offset=0.002)
    np.testing.assert_allclose(given.controls[:, 1] - raw.controls[:, 1], 0.002, atol=1e-12)
    with pytest.raises(DatasetError, match="pass the laser file"):
        load_victoria_acfr(dr, gps, steering_offset="laser")


# --------------------------------------------------------------------------------------------
# converters and round trip


def test_converters_round_trip(shared_data, tmp_path):
    paths = [shared_data / p for p in CARPARK_FILES]
    log = CONVERTERS["carpark"].run(paths, None)
    back = Log.load(log.save(tmp_path / "carpark.npz"))
    np.testing.assert_array_equal(back.times, log.times)
    np.testing.assert_array_equal(back.measurements.bearing, log.measurements.bearing)
    assert back.truth is not None and len(back.truth.landmarks) == 15
    for name, conv in CONVERTERS.items():
        assert conv.inputs and conv.description, name
    with pytest.raises(DatasetError, match="expected 1..2 input"):
        CONVERTERS["carpark"].run([], None)

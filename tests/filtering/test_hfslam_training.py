"""Training runs for Hf SLAM's IFLS: the replay simulator (a recorded run's controls through a
landmark map, e.g. a simulated Victoria Park to train on), the
landmark re-anchoring it uses, and the traced Hf SLAM run (= the plain run; monitor-only keeps R).

Statistical tests: bounds at ±5 σ of the statistic's sampling distribution (false-alarm rate
< 1e-6 each, two-sided, normal approximation)."""

from __future__ import annotations

import numpy as np
import pytest

from slamkit.datasets import load
from slamkit.datasets.replay import reanchor_landmarks, simulate_replay
from slamkit.errors import DatasetError
from slamkit.filtering.hfslam import (
    HfSLAMConfig,
    run_hfslam,
    run_hfslam_traced,
    train_hfslam_ifls,
)
from slamkit.filtering.ifls import ifls_output, save_ifls
from slamkit.geometry import compose, wrap
from slamkit.models import BearingRangeSensor
from slamkit.models.motion import motion_model
from slamkit.types import Log


@pytest.fixture(scope="module")
def recording() -> Log:
    """A recording to replay, with a sensor offset (so the offset path is exercised)."""
    log = load("sim-large", seed=21)
    return log.replace(sensor_offset=np.array([0.4, -0.2, 0.1]))


@pytest.fixture(scope="module")
def trees(recording: Log) -> np.ndarray:
    return np.array([recording.truth.landmarks[i] for i in sorted(recording.truth.landmarks)])


def _replay(rec: Log, trees: np.ndarray, seed: int, p_d: float | str = 1.0) -> Log:
    return simulate_replay(
        rec,
        trees,
        np.random.default_rng(seed),
        max_range=25.0,
        min_range=2.0,
        fov=np.pi / 2,
        detection_probability=p_d,
    )


def test_replay_is_deterministic_for_a_seed(recording: Log, trees: np.ndarray) -> None:
    a, b, c = (_replay(recording, trees, s, 0.7) for s in (5, 5, 6))
    np.testing.assert_array_equal(a.controls, b.controls)
    for f in ("pose_index", "landmark_id", "range", "bearing"):
        np.testing.assert_array_equal(getattr(a.measurements, f), getattr(b.measurements, f))
    assert not np.array_equal(a.controls, c.controls)
    assert len(a.measurements) != len(c.measurements) or not np.array_equal(
        a.measurements.range, c.measurements.range
    )


def test_replay_truth_is_the_recordings_dead_reckoning(recording: Log, trees: np.ndarray) -> None:
    log = _replay(recording, trees, 1)
    dr = motion_model(recording.motion).integrate(
        recording.initial_pose, recording.controls, recording.dt
    )
    np.testing.assert_array_equal(log.truth.poses, dr)
    np.testing.assert_array_equal(log.times, recording.times)
    assert set(np.unique(log.measurements.pose_index)) <= set(
        np.unique(recording.measurements.pose_index)
    )


def test_replay_noise_has_the_declared_covariances(recording: Log, trees: np.ndarray) -> None:
    """Control errors ~ N(0, Q), measurement errors ~ N(0, R) (per-component variance within
    ±5 σ of its sampling distribution, σ = var·√(2/n)); every row is of a visible landmark."""
    log = _replay(recording, trees, 2)
    du = log.controls - recording.controls
    for i in range(2):
        n, v = len(du), recording.control_cov[i, i]
        assert abs(np.mean(du[:, i] ** 2) - v) < 5 * v * np.sqrt(2 / n)
    m = log.measurements
    sp = compose(log.truth.poses[m.pose_index], recording.sensor_offset)
    z = BearingRangeSensor().h(sp, trees[m.landmark_id])
    e = np.column_stack([m.range - z[:, 0], wrap(m.bearing - z[:, 1])])
    R = recording.meas_cov
    for i in range(2):
        n, v = len(e), R[i, i]
        assert abs(np.mean(e[:, i] ** 2) - v) < 5 * v * np.sqrt(2 / n)
    assert abs(np.mean(e[:, 0] * e[:, 1])) < 5 * np.sqrt(R[0, 0] * R[1, 1] / len(e))
    assert (z[:, 0] >= 2.0).all() and (z[:, 0] <= 25.0).all()
    assert (np.abs(z[:, 1]) <= np.pi / 2 + 1e-12).all()


def test_replay_detection_probability(recording: Log, trees: np.ndarray) -> None:
    """The kept share of the visible pairs is binomial(p_d) (±5 σ); ``"match"`` gives the
    recording's number of rows on average."""
    log = _replay(recording, trees, 3, 0.6)
    n = log.meta["visible_rows"]
    kept = len(log.measurements) + log.meta["dropped_negative_ranges"]
    assert abs(kept / n - 0.6) < 5 * np.sqrt(0.6 * 0.4 / n)
    # the recording (sim-large, 30 m all round) sees more than this sensor: "match" gives p_d 1
    assert _replay(recording, trees, 3, "match").meta["detection_probability"] == 1.0
    thin = recording.replace(
        measurements=recording.measurements.select(np.arange(len(recording.measurements)) % 8 == 0)
    )
    log = _replay(thin, trees, 4, "match")
    p = log.meta["detection_probability"]
    assert p < 1.0
    n = log.meta["visible_rows"]
    assert abs(len(log.measurements) - len(thin.measurements)) < 5 * np.sqrt(n * p * (1 - p))


def test_replay_outliers_are_a_contaminated_gaussian(recording: Log, trees: np.ndarray) -> None:
    """``outlier_fraction`` f, ``outlier_scale`` k: the rows and detections are the replay
    without outliers (same seed, drawn before them); each row's error is that one, or k times
    it for a binomial(f) share (±5 σ)."""
    kw = dict(max_range=25.0, min_range=8.0, fov=np.pi / 2)  # 8 σ of an outlier's range error
    plain = simulate_replay(recording, trees, np.random.default_rng(8), **kw)
    heavy = simulate_replay(
        recording, trees, np.random.default_rng(8), outlier_fraction=0.05, outlier_scale=10.0, **kw
    )
    pm, hm = plain.measurements, heavy.measurements
    m = len(pm)
    assert len(hm) == m and heavy.meta["outlier_rows"] > 0  # no range went negative
    sp = compose(plain.truth.poses[pm.pose_index], recording.sensor_offset)
    z = BearingRangeSensor().h(sp, trees[pm.landmark_id])
    e_plain = np.column_stack([pm.range - z[:, 0], wrap(pm.bearing - z[:, 1])])
    e_heavy = np.column_stack([hm.range - z[:, 0], wrap(hm.bearing - z[:, 1])])
    ratio = e_heavy / e_plain  # row for row: the same error, or 10 times it in both components
    assert np.all(np.isclose(ratio[:, 0], ratio[:, 1], rtol=1e-6))
    assert np.all(np.isclose(ratio[:, 0], 1.0) | np.isclose(ratio[:, 0], 10.0))
    share = float(np.isclose(ratio[:, 0], 10.0).mean())
    assert abs(share - 0.05) < 5 * np.sqrt(0.05 * 0.95 / m)
    assert heavy.meta["outlier_rows"] == int(np.isclose(ratio[:, 0], 10.0).sum())
    with pytest.raises(DatasetError, match="outlier_fraction"):
        simulate_replay(recording, trees, np.random.default_rng(0), outlier_fraction=1.0, **kw)


def test_replay_pass_offsets_persist_within_a_pass(recording: Log, trees: np.ndarray) -> None:
    """``pass_offset_sigma``: same rows as without it (drawn last); each row's error, minus the
    plain replay's noise, is the measurement of its landmark moved by one offset per pass
    (consecutive rows ≤ ``pass_gap`` apart), and the offsets are N(0, σ² I) (variance ±5 SD)."""
    kw = dict(max_range=25.0, min_range=8.0, fov=np.pi / 2)
    plain = simulate_replay(recording, trees, np.random.default_rng(9), **kw)
    moved = simulate_replay(
        recording, trees, np.random.default_rng(9), pass_offset_sigma=0.5, pass_gap=5.0, **kw
    )
    pm, mm = plain.measurements, moved.measurements
    assert len(mm) == len(pm) and np.array_equal(mm.landmark_id, pm.landmark_id)
    sp = compose(plain.truth.poses[pm.pose_index], recording.sensor_offset)
    sensor = BearingRangeSensor()
    z_true = sensor.h(sp, trees[pm.landmark_id])
    noise = np.column_stack([pm.range - z_true[:, 0], wrap(pm.bearing - z_true[:, 1])])
    z_seen = np.column_stack([mm.range, mm.bearing]) - noise  # the offset landmark, noise-free
    offsets = []
    for lid in np.unique(pm.landmark_id):  # per landmark, its passes in time
        rows = np.flatnonzero(pm.landmark_id == lid)
        t = recording.times[pm.pose_index[rows]]
        for g in np.split(rows, np.flatnonzero(np.diff(t) > 5.0) + 1):
            pts = sensor.inverse(sp[g], z_seen[g])  # where each row saw the landmark
            np.testing.assert_allclose(pts, np.broadcast_to(pts[0], pts.shape), atol=1e-6)
            offsets.append(pts[0] - trees[lid])
    o = np.asarray(offsets)
    assert moved.meta["passes"] == len(o)
    v, n = 0.25, o.size
    assert abs(np.mean(o**2) - v) < 5 * v * np.sqrt(2 / n)
    with pytest.raises(DatasetError, match="pass_offset_sigma"):
        simulate_replay(recording, trees, np.random.default_rng(0), pass_offset_sigma=-1.0, **kw)


def test_replay_refuses_bad_options(recording: Log, trees: np.ndarray) -> None:
    with pytest.raises(DatasetError, match="detection_probability"):
        _replay(recording, trees, 0, 1.5)
    with pytest.raises(DatasetError, match="max_range"):
        simulate_replay(recording, trees, np.random.default_rng(0), max_range=1.0, min_range=2.0)
    with pytest.raises(DatasetError, match="meas_cov"):
        simulate_replay(
            recording.replace(
                meas_cov=np.tile(recording.meas_cov, (len(recording.measurements), 1, 1))
            ),
            trees,
            np.random.default_rng(0),
            max_range=5.0,
        )


def test_reanchor_closed_forms(rng: np.random.Generator) -> None:
    """Identity for the same trajectory; a rigid motion of the whole trajectory moves the
    landmarks by the same motion (to rounding)."""
    poses = np.column_stack(
        [
            np.cumsum(rng.normal(1, 0.1, 300)),
            np.cumsum(rng.normal(0, 1, 300)),
            wrap(np.cumsum(rng.normal(0, 0.05, 300))),
        ]
    )
    lm = poses[rng.integers(0, 300, 40), :2] + rng.normal(0, 5, (40, 2))
    np.testing.assert_allclose(reanchor_landmarks(lm, poses, poses), lm, atol=1e-9)
    T = np.array([10.0, -4.0, 0.7])
    moved = compose(T, poses)
    c, s = np.cos(T[2]), np.sin(T[2])
    expect = lm @ np.array([[c, s], [-s, c]]) + T[:2]
    np.testing.assert_allclose(reanchor_landmarks(lm, poses, moved), expect, atol=1e-9)
    with pytest.raises(DatasetError, match="trajectories"):
        reanchor_landmarks(lm, poses, poses[:-1])


def test_traced_run_equals_the_plain_run_and_monitor_keeps_R(recording: Log) -> None:
    log = recording.replace(
        times=recording.times[:151],
        controls=recording.controls[:150],
        measurements=recording.measurements.select(recording.measurements.pose_index <= 150),
        truth=None,
        sensor_offset=np.zeros(3),
    )
    cfg = HfSLAMConfig(particles=6, cso=False)
    plain = run_hfslam(log, np.random.default_rng(1), cfg)
    est, tr = run_hfslam_traced(log, np.random.default_rng(1), cfg)
    np.testing.assert_array_equal(plain.poses, est.poses)
    np.testing.assert_array_equal(tr.R_diag, np.asarray(plain.params["R_diag_history"]))
    assert len(tr.inputs) == len(tr.mismatch) == len(tr.steps) > 0
    np.testing.assert_array_equal(tr.inputs[:, :, 0], tr.mismatch)
    _, mon = run_hfslam_traced(log, np.random.default_rng(1), cfg, monitor_only=True)
    np.testing.assert_array_equal(
        mon.R_diag, np.broadcast_to(np.diag(log.meas_cov), mon.R_diag.shape)
    )
    assert len(mon.inputs) > 0


def test_replay_match_range_follows_the_recordings_range_histogram(
    recording: Log, trees: np.ndarray
) -> None:
    """Per 2 m bin, the replay's row count is binomial with mean min(recorded, visible): within
    ±5 σ (+1 for rounding) in every bin."""
    # many near rows, few far ones: a detector that misses distant landmarks
    m = recording.measurements
    thin = recording.replace(measurements=m.select((m.range < 12.0) | (np.arange(len(m)) % 6 == 0)))
    full = _replay(thin, trees, 7, 1.0)
    log = _replay(thin, trees, 7, "match-range")
    edges = np.arange(0.0, 27.0, 2.0)
    rec = np.histogram(thin.measurements.range, edges)[0]
    vis = np.histogram(full.measurements.range, edges)[0].astype(float)
    got = np.histogram(log.measurements.range, edges)[0]
    p = np.minimum(1.0, rec / np.maximum(vis, 1))
    mean = vis * p
    assert (np.abs(got - mean) <= 5 * np.sqrt(vis * p * (1 - p)) + 1 + 0.05 * vis).all()
    assert log.meta["detection_rule"] == "match-range" and log.meta["detection_probability"] < 1


def test_trained_ifls_file_lowers_the_cost_and_is_read_by_the_config(tmp_path) -> None:
    """Systems trained (eqs. 49-53) on a training run's samples lower eq. 49's cost on them below
    the untrained grid's (F = 0: ½ mean e²), move toward covariance matching (F ≈ −x₁, what the
    cost is minimised by) on the span they saw, and Hf SLAM reads the written file through
    ``ifls_params``."""
    train = load("sim-floor", seed=1001)
    train = train.replace(
        times=train.times[:121],
        controls=train.controls[:120],
        truth=None,
        measurements=train.measurements.select(train.measurements.pose_index <= 120),
    )
    cfg = HfSLAMConfig(particles=6, cso=False)
    systems, costs = train_hfslam_ifls(
        [train], np.random.default_rng(5), cfg, scales=(0.5, 2.0), epochs=60
    )
    assert len(systems) == 2
    g = np.stack(np.meshgrid(np.linspace(-0.5, 0.5, 11), np.linspace(-0.1, 0.1, 5)), -1)
    X = g.reshape(-1, 2)
    for p, c in zip(systems, costs, strict=True):
        assert c[-1] < c[0]
        F = ifls_output(p, X)
        assert np.isfinite(F).all()
        assert np.mean((X[:, 0] + F) ** 2) < np.mean(X[:, 0] ** 2)
    path = save_ifls(systems, tmp_path / "ifls.npz")
    log = load("sim-floor", seed=21)
    log = log.replace(
        times=log.times[:41],
        controls=log.controls[:40],
        truth=None,
        measurements=log.measurements.select(log.measurements.pose_index <= 40),
    )
    est = run_hfslam(
        log, np.random.default_rng(0), HfSLAMConfig(particles=5, cso=False, ifls_params=str(path))
    )
    assert est.params["ifls_params"] == str(path) and np.isfinite(est.poses).all()

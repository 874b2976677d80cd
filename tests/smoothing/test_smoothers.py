"""Tests of slamkit.smoothing: closed forms, equivalences, seeded Monte Carlo with stated bounds."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X

from slamkit.calibration import fit_range_model
from slamkit.errors import EstimatorError
from slamkit.experiments.runner import head
from slamkit.geometry import between, compose, wrap
from slamkit.models import BearingRangeSensor, motion_model
from slamkit.smoothing import Isam2Config, SamConfig, isam2, sam
from slamkit.smoothing.factors import bearing_range_offset_factor, range_scale_factor
from slamkit.smoothing.graph import build_graph
from slamkit.smoothing.init import grid_vote, init_range_landmark, multilaterate
from slamkit.smoothing.odometry import compose_covariance, odometry_factors
from slamkit.smoothing.options import GraphOptions
from slamkit.smoothing.problem import build_problem
from slamkit.smoothing.sam import solve_batch
from slamkit.types import Log, Measurements, MotionSpec, Truth

BEACONS = {0: (-5.0, -5.0), 1: (25.0, -4.0), 2: (24.0, 22.0), 3: (-4.0, 23.0), 4: (10.0, 9.0)}


def simulate(
    rng: np.random.Generator,
    steps: int = 240,
    range_only: bool = True,
    bias: float = 0.0,
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    sigmas: tuple[float, float, float] = (0.02, 0.005, 0.004),
    range_sigma: float = 0.3,
    every: int = 2,
) -> Log:
    """A robot driving a rounded square around beacons, odometry controls ``(d, 0, dθ)`` with
    diagonal noise, a range (or range-bearing) to every beacon each ``every`` steps."""
    model = motion_model(MotionSpec("odometry"))
    side = steps // 4
    turn = np.zeros(steps)
    for c in range(4):
        turn[c * side + side - 6 : c * side + side] = (np.pi / 2) / 6
    u_true = np.column_stack([np.full(steps, 0.4), np.zeros(steps), turn])
    x0 = np.array([0.0, 0.0, 0.0])
    truth = model.integrate(x0, u_true, np.ones(steps))
    Q = np.diag(np.square(sigmas))
    u_meas = u_true + rng.multivariate_normal(np.zeros(3), Q, size=steps)
    sensor = BearingRangeSensor(offset)
    rows = []
    for k in range(0, steps + 1, every):
        for lid, m in BEACONS.items():
            z = sensor.h(truth[k], np.array(m))
            r = z[0] + bias + range_sigma * rng.standard_normal()
            b = np.nan if range_only else wrap(z[1] + 0.02 * rng.standard_normal())
            rows.append((k, lid, r, b))
    rows_a = np.array(rows)
    meas = Measurements(
        rows_a[:, 0].astype(np.int64),
        rows_a[:, 1].astype(np.int64),
        rows_a[:, 2],
        rows_a[:, 3],
        rows_a[:, 0].astype(float),
    )
    return Log(
        name="sim-square",
        times=np.arange(steps + 1, dtype=float),
        controls=u_meas,
        motion=MotionSpec("odometry"),
        control_cov=Q,
        measurements=meas,
        meas_cov=np.diag([range_sigma**2, 0.02**2]),
        initial_pose=x0,
        initial_cov=np.diag([1e-6, 1e-6, 1e-6]),
        sensor_offset=np.asarray(offset),
        truth=Truth(
            np.arange(steps + 1, dtype=float), truth, {k: np.array(v) for k, v in BEACONS.items()}
        ),
    )


def _unicycle_log(rng: np.random.Generator, steps: int = 30) -> Log:
    u = np.column_stack([np.full(steps, 1.0), 0.2 * np.sin(np.arange(steps) / 3.0)])
    return Log(
        name="uni",
        times=np.arange(steps + 1) * 0.5,
        controls=u,
        motion=MotionSpec("velocity"),
        control_cov=np.diag([0.05**2, 0.02**2]),
        measurements=Measurements.empty(),
        meas_cov=np.eye(2),
        initial_pose=np.zeros(3),
        initial_cov=np.eye(3) * 1e-6,
    )


# ------------------------------------------------------------------------------------ closed forms


def test_single_step_odometry_covariance_is_rotated_Q() -> None:
    """One odometry step: Σ_e = R(dθ)ᵀ Q R(dθ) (G = I at the identity, noise moved to the right)."""
    log = simulate(np.random.default_rng(0), steps=40)
    odo = odometry_factors(log, np.arange(log.num_poses))
    k = 35  # inside a turn
    c, s = np.cos(log.controls[k, 2]), np.sin(log.controls[k, 2])
    Rt = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(odo.cov[k], Rt @ log.control_cov @ Rt.T, atol=1e-15)
    np.testing.assert_allclose(odo.delta[k], log.controls[k])


def test_multilateration_exact_without_noise() -> None:
    rng = np.random.default_rng(1)
    s = rng.uniform(-10, 10, size=(8, 2))
    m = np.array([3.0, -4.0])
    z = np.linalg.norm(s - m, axis=1)
    np.testing.assert_allclose(multilaterate(s, z), m, atol=1e-9)
    np.testing.assert_allclose(init_range_landmark("grid", s, z), m, atol=1e-6)


def test_grid_vote_resolves_mirror_of_a_straight_approach() -> None:
    """Positions on a line with one small detour: the grid picks the right side of the line."""
    x = np.linspace(0, 20, 40)
    s = np.column_stack([x, np.where(x > 18, 2.0, 0.0)])
    m = np.array([10.0, 8.0])
    z = np.linalg.norm(s - m, axis=1)
    est = init_range_landmark("grid", s, z)
    assert np.linalg.norm(est - m) < 0.05
    assert np.linalg.norm(grid_vote(s, z) - m) < 2.0


def test_noise_free_offset_sensor_recovers_truth() -> None:
    """Sensor offset handled: with (almost) noise-free data SAM returns the true poses and map."""
    rng = np.random.default_rng(2)
    for range_only in (True, False):
        log = simulate(
            rng,
            steps=120,
            range_only=range_only,
            offset=(0.5, 0.2, 0.3),
            sigmas=(1e-4, 1e-4, 1e-5),
            range_sigma=1e-3,
        )
        est = sam(log, SamConfig(covariances="none", landmark_init="multilateration"))
        assert np.abs(est.poses[:, :2] - log.truth.poses[:, :2]).max() < 0.01
        for lid, m in BEACONS.items():
            assert np.linalg.norm(est.landmarks[lid] - m) < 0.01


def test_bearing_range_offset_factor_jacobians_match_numerical() -> None:
    off = np.array([0.4, -0.2, 0.3])
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 1.0)
    f = bearing_range_offset_factor(X(0), L(0), np.array([5.0, 0.3]), np.eye(2), off, noise)
    v = gtsam.Values()
    pose = gtsam.Pose2(1.0, 2.0, 0.7)
    pt = gtsam.Point2(4.0, 6.0)
    v.insert(X(0), pose)
    v.insert(L(0), pt)
    H = f.linearize(v).jacobian()[0]  # whitened = unwhitened here (σ = 1): [A_x A_l]
    eps = 1e-6
    num = np.zeros((2, 5))
    e0 = f.unwhitenedError(v)
    for i in range(5):
        d = np.zeros(5)
        d[i] = eps
        w = gtsam.Values()
        w.insert(X(0), pose.retract(d[:3]))
        w.insert(L(0), pt + d[3:])
        de = f.unwhitenedError(w) - e0
        de[1] = wrap(de[1])
        num[:, i] = de / eps
    np.testing.assert_allclose(H, num, atol=1e-5)


# ------------------------------------------------------------------------------------ Monte Carlo


@pytest.mark.parametrize("kind", ["odometry", "velocity"])
def test_merged_odometry_covariance_matches_monte_carlo(kind: str) -> None:
    """Composed noisy increments over 12 steps: the sample covariance of e = between(Δ, Δ_noisy)
    matches Σ_e. Whitened sample covariance W = Σ^{-1/2} S Σ^{-1/2} ≈ I: each entry of W has std
    ≈ √(2/N) ≤ 0.0072 (N = 40 000); the bound 0.045 (> 6 std, plus the small linearisation error)
    gives a false-alarm rate below 1e-8 per entry."""
    rng = np.random.default_rng(3)
    log = simulate(rng, steps=40) if kind == "odometry" else _unicycle_log(rng)
    a, b = 4, 16
    delta, _ = compose_covariance(log, [a], [b])
    odo = odometry_factors(log, np.array([0, a, b, log.num_steps]))
    Sigma = odo.cov[1]
    N = 40_000
    c = log.motion.control_dim
    model = motion_model(log.motion)
    pose = np.zeros((N, 3))
    Q = log.control_cov
    for k in range(a, b):
        u = log.controls[k] + rng.multivariate_normal(np.zeros(c), Q, size=N)
        pose = model.predict(pose, u, log.dt[k])
    np.testing.assert_allclose(odo.delta[1], delta[0], atol=1e-12)
    e = between(np.broadcast_to(delta[0], pose.shape), pose)
    S = np.cov(e.T)
    w, V = np.linalg.eigh(Sigma)
    Wh = V @ np.diag(w**-0.5) @ V.T
    W = Wh @ S @ Wh
    assert np.abs(W - np.eye(3)).max() < 0.045, W


def test_range_bias_estimated_in_graph() -> None:
    """A 2 m range bias on a simulated beacon field: the per-sensor bias variable recovers it and
    the poses improve on ignoring it. Over 2000 ranges with σ 0.3 the bias is fixed to ~0.02 m;
    the bound 0.15 m is > 6 σ (false alarm < 1e-8)."""
    log = simulate(np.random.default_rng(4), bias=2.0)
    with_bias = sam(log, SamConfig(covariances="none", range_bias="sensor"))
    without = sam(log, SamConfig(covariances="none"))
    assert abs(with_bias.params["range_bias_estimate"]["c0"] - 2.0) < 0.15
    err = [
        np.linalg.norm(e.poses[:, :2] - log.truth.poses[:, :2], axis=1).mean()
        for e in (with_bias, without)
    ]
    assert err[0] < 0.5 * err[1]


@pytest.mark.slow
def test_anees_of_sam_on_simulated_range_only_world() -> None:
    """ANEES of the SAM pose marginals over 50 seeded runs, against the two-sided χ² bounds for
    M=50, n=3, α=0.05: [2.360, 3.716] (see docs/evaluation.md). Checked at every 20th pose; a
    run-averaged NEES outside the bounds at more than 20 % of them fails (expected ~5 % when
    consistent)."""
    from slamkit.geometry import pose_residual

    runs = 50
    ks = np.arange(0, 241, 20)[1:]
    nees = np.zeros((runs, len(ks)))
    for r in range(runs):
        log = simulate(np.random.default_rng(100 + r))
        est = sam(log, SamConfig(covariances="poses", covariance_stride=20))
        e = pose_residual(est.poses[ks], log.truth.poses[ks])
        P = est.pose_covariances[ks]
        nees[r] = np.einsum("ki,kij,kj->k", e, np.linalg.inv(P), e)
    anees = nees.mean(0)
    outside = (anees < 2.360) | (anees > 3.716)
    assert outside.mean() <= 0.2, anees


@pytest.mark.slow
def test_online_anees_of_isam2_is_consistent_and_flags_a_stated_noise_too_small() -> None:
    """ANEES of iSAM2's online poses (``online_pose_covariances``) over 50 seeded bearing-range
    runs, every 20th pose, against the χ² bounds for M = 50, n = 3, α = 0.05: outside at ≤ 20 %
    of the checks (~5 % expected). The same runs with the Log stating half the true σ (Q and R
    × ¼) must lie above the M = 20 upper bound at every check (NEES ≈ 4 × 3)."""
    from slamkit.evaluation.consistency import chi2_bounds
    from slamkit.geometry import pose_residual

    ks = np.arange(0, 241, 20)[1:]

    def online_nees(runs: int, scale: float) -> np.ndarray:
        out = np.zeros((runs, len(ks)))
        for r in range(runs):
            log = simulate(np.random.default_rng(100 + r), range_only=False)
            log = log.replace(control_cov=scale * log.control_cov, meas_cov=scale * log.meas_cov)
            cfg = Isam2Config(covariances="none", online_covariances=True, final_iterations=0)
            est = isam2(log, cfg)
            e = pose_residual(est.online_poses[ks], log.truth.poses[ks])
            out[r] = np.einsum("ki,kij,kj->k", e, np.linalg.inv(est.online_pose_covariances[ks]), e)
        return out.mean(0)

    lo, hi = chi2_bounds(50, 3)
    a = online_nees(50, 1.0)
    assert ((a < lo) | (a > hi)).mean() <= 0.2, a
    assert (online_nees(20, 0.25) > chi2_bounds(20, 3)[1]).all()


# ------------------------------------------------------------------------------------ equivalences


def test_isam2_equals_batch_sam_on_simulated_run() -> None:
    """iSAM2's final estimate equals batch SAM's: every pose within 1 cm."""
    log = simulate(np.random.default_rng(5), range_only=True, bias=1.0)
    opts = dict(covariances="none", range_bias="sensor")
    s = sam(log, SamConfig(**opts))
    i = isam2(log, Isam2Config(**opts))
    assert "failure" not in i.params
    assert np.linalg.norm(s.poses[:, :2] - i.poses[:, :2], axis=1).max() < 0.01
    assert np.abs(wrap(s.poses[:, 2] - i.poses[:, 2])).max() < 1e-3
    assert i.online_poses is not None
    # the online estimate at k uses only data up to k: it differs from the smoothed one
    assert np.linalg.norm(i.online_poses[:, :2] - i.poses[:, :2], axis=1).max() > 1e-3


def test_isam2_final_rounds_reach_batch_sam_with_no_relinearisation_before() -> None:
    """A threshold above every delta: no variable is relinearised during the updates, so the
    final forced rounds alone (each relinearising every variable) must carry the estimate from
    the first linearisation to batch SAM's minimum (every pose within 1 cm)."""
    log = simulate(np.random.default_rng(5), range_only=True, bias=1.0)
    opts = dict(covariances="none", range_bias="sensor")
    s = sam(log, SamConfig(**opts))
    i = isam2(log, Isam2Config(relinearize_threshold=1e3, **opts))
    assert "failure" not in i.params and i.params["final_rounds"] >= 2
    assert np.linalg.norm(s.poses[:, :2] - i.poses[:, :2], axis=1).max() < 0.01


def test_isam2_online_pose_is_the_full_back_substitution_after_each_update() -> None:
    """The online estimate of the newest pose (its marginal's mean) equals what a full
    back-substitution of the Bayes tree gives for it (``calculateBestEstimate``), after every
    update of a replay of the run's own updates."""
    from slamkit.smoothing.isam2 import isam2_params, newest_pose

    log = simulate(np.random.default_rng(6), range_only=False, steps=120)
    cfg = Isam2Config(covariances="none", factorization="cholesky")
    updates: list = []
    est = isam2(log, cfg, record=updates)
    replay = gtsam.ISAM2(isam2_params(cfg))
    for graph, values, k in updates:
        replay.update(graph, values)
        online = np.array(newest_pose(replay, X(k), values.atPose2(X(k))))
        best = replay.calculateBestEstimate().atPose2(X(k))
        assert np.abs(online - [best.x(), best.y(), best.theta()]).max() < 1e-9, k
        assert np.abs(online - est.online_poses[k]).max() < 1e-12, k


def test_isam2_batched_updates_equal_batch() -> None:
    log = simulate(np.random.default_rng(6), range_only=False)
    s = sam(log, SamConfig(covariances="none"))
    i = isam2(log, Isam2Config(covariances="none", update_every=7, update_on_measurement=False))
    assert np.linalg.norm(s.poses[:, :2] - i.poses[:, :2], axis=1).max() < 0.01
    assert i.params["updates"] < log.num_poses / 5


def test_isam2_with_qr_elimination_equals_batch_sam() -> None:
    """The factorization changes how the Bayes tree is eliminated, not the minimum."""
    log = simulate(np.random.default_rng(6), range_only=False)
    s = sam(log, SamConfig(covariances="none"))
    q = isam2(log, Isam2Config(covariances="none", factorization="qr"))
    assert "failure" not in q.params
    assert np.linalg.norm(s.poses[:, :2] - q.poses[:, :2], axis=1).max() < 0.01
    with pytest.raises(EstimatorError, match="factorization must be"):
        isam2(log, Isam2Config(factorization="lu"))  # type: ignore[arg-type]


def test_decimation_keeps_measurement_poses_and_fills_the_rest() -> None:
    log = simulate(np.random.default_rng(7), every=6)
    full = sam(log, SamConfig(covariances="none"))
    dec = sam(log, SamConfig(covariances="none", decimation="measurements", decimate_every=12))
    assert dec.params["num_pose_variables"] < log.num_poses / 4
    # merged odometry with its propagated covariance: the decimated solution stays close
    assert np.linalg.norm(dec.poses[:, :2] - full.poses[:, :2], axis=1).max() < 0.1


def test_robust_kernels_resist_outliers() -> None:
    rng = np.random.default_rng(8)
    log = simulate(rng)
    m = log.measurements
    r = np.array(m.range)
    bad = rng.choice(len(r), size=len(r) // 20, replace=False)
    r[bad] += 15.0
    log = log.replace(measurements=Measurements(m.pose_index, m.landmark_id, r, m.bearing, m.time))
    err = {}
    for kernel in ("none", "huber", "cauchy", "tukey"):
        e = sam(log, SamConfig(covariances="none", robust=kernel))
        err[kernel] = np.linalg.norm(e.poses[:, :2] - log.truth.poses[:, :2], axis=1).mean()
    for kernel in ("huber", "cauchy", "tukey"):
        assert err[kernel] < err["none"], err


# ------------------------------------------------------------------------------------ observability


def _with_weak_beacon(log: Log) -> Log:
    m = log.measurements
    extra_k = np.array([10, 11])
    keep = m.pose_index >= 0
    pi = np.concatenate([m.pose_index[keep], extra_k])
    order = np.argsort(pi, kind="stable")
    cat = lambda a, b: np.concatenate([a, b])[order]  # noqa: E731
    meas = Measurements(
        pi[order],
        cat(m.landmark_id, [7, 7]),
        cat(m.range, [5.0, 5.1]),
        cat(m.bearing, [np.nan, np.nan]),
        cat(m.time, extra_k.astype(float)),
    )
    return log.replace(measurements=meas, meas_cov=log.meas_cov)


def test_weak_beacon_is_reported_by_name() -> None:
    log = _with_weak_beacon(simulate(np.random.default_rng(9), steps=80))
    with pytest.raises(EstimatorError, match="l7"):
        sam(log, SamConfig(covariances="none", unobservable="raise"))
    est = sam(log, SamConfig(covariances="none"))
    assert "l7" in est.params["observability"]["weak"]
    assert 7 not in est.landmarks


def _chain(link_sigma: float) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """Three poses: a prior on x0, a link of σ ``link_sigma`` to x1, a loose one to x2."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    unit = gtsam.noiseModel.Isotropic.Sigma(3, 1.0)
    graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), unit))
    tight = gtsam.noiseModel.Isotropic.Sigma(3, link_sigma)
    graph.add(gtsam.BetweenFactorPose2(X(0), X(1), gtsam.Pose2(1.0, 0.0, 0.1), tight))
    graph.add(gtsam.BetweenFactorPose2(X(1), X(2), gtsam.Pose2(1.0, 0.0, 0.1), unit))
    for k in range(3):
        values.insert(X(k), gtsam.Pose2(float(k), 0.0, 0.1 * k))
    return graph, values


def test_marginals_by_qr_where_cholesky_cannot_factor() -> None:
    """A 1e-8 link squares to an information of 1e16 beside 1: ``gtsam.Marginals``' Cholesky
    reports an indeterminate system. ``auto`` falls back to QR, whose marginals equal those of the
    same chain with a 1e-4 link (Cholesky factors it) to 1e-6, and where Cholesky factors a
    well-conditioned chain, QR gives its marginals to round-off."""
    from types import SimpleNamespace

    from slamkit.smoothing.solution import marginal_covariances

    problem = SimpleNamespace(
        landmark_ids=[], kept=np.arange(3), log=SimpleNamespace(num_poses=3, name="chain")
    )
    graph, values = _chain(1e-8)
    with pytest.raises(EstimatorError, match="chain: marginals: .*Indeterminate"):
        marginal_covariances(graph, values, problem, "poses", factorization="cholesky")  # type: ignore[arg-type]
    cov, _, used = marginal_covariances(graph, values, problem, "poses")  # type: ignore[arg-type]
    assert used == "qr"
    ref, _, ref_used = marginal_covariances(
        *_chain(1e-4), problem, "poses", factorization="cholesky"
    )  # type: ignore[arg-type]
    assert ref_used == "cholesky"
    np.testing.assert_allclose(cov, ref, atol=1e-6)
    well = _chain(0.1)
    chol, _, _ = marginal_covariances(*well, problem, "poses", factorization="cholesky")  # type: ignore[arg-type]
    qr, _, _ = marginal_covariances(*well, problem, "poses", factorization="qr")  # type: ignore[arg-type]
    np.testing.assert_allclose(qr, chol, rtol=1e-12, atol=1e-13)  # equal where both factor


def test_gtsam_failure_names_the_variable() -> None:
    """Without the check, GTSAM's IndeterminateSystem becomes an EstimatorError naming l7."""
    from slamkit.smoothing.sam import solve_batch

    log = simulate(np.random.default_rng(10), steps=80)
    graph, values = build_graph(build_problem(log, GraphOptions()))
    # one range: the beacon lies anywhere on a ring, the linear system is singular
    graph.add(gtsam.RangeFactor2D(X(10), L(7), 5.0, gtsam.noiseModel.Isotropic.Sigma(1, 0.1)))
    p = log.truth.poses[10]
    values.insert(L(7), gtsam.Point2(*compose(p, [5.0, 0.0, 0.0])[:2]))
    with pytest.raises(EstimatorError, match="l7"):
        solve_batch(graph, values, SamConfig(optimizer="gn"), "test")


# ------------------------------------------------------------------------------------ real data


def test_victoria_park_file_reads() -> None:
    from slamkit.datasets.victoria_gtsam import load_victoria_gtsam

    log = load_victoria_gtsam()
    assert log.num_poses == 6969
    assert len(log.measurements.landmark_ids) == 151
    assert log.control_cov.shape == (6968, 3, 3)
    assert log.meas_cov.shape == (len(log.measurements), 2, 2)
    # the first sighting: LANDMARK 4 5 11.5387 -3.2007 (body x, y) from pose 4
    m = log.measurements
    assert m.pose_index[0] == 4 and m.landmark_id[0] == 5
    np.testing.assert_allclose(m.range[0], np.hypot(11.5387, -3.2007))
    np.testing.assert_allclose(m.bearing[0], np.arctan2(-3.2007, 11.5387))


def test_victoria_malformed_line_names_file_and_line(tmp_path) -> None:
    from slamkit.datasets.victoria_gtsam import load_victoria_gtsam
    from slamkit.errors import DatasetError

    p = tmp_path / "v.txt"
    p.write_text("ODOMETRY 0 1 1 0 0 0.01 0 0 0.01 0 0.01\nLANDMARK 1 5 3 4 0.4 0\n")
    with pytest.raises(DatasetError, match="line 2"):
        load_victoria_gtsam(p)


@pytest.mark.slow
def test_isam2_equals_sam_on_plaza2() -> None:
    """Real ranges with a sensor bias: on Plaza2's first 2000 steps (half the run; the whole run
    took 4x the CPU for the same agreement) iSAM2 updating every 5th pose ends at batch SAM's
    poses, within 1 cm (measured 1.2 mm; 0.6 mm on the whole run)."""
    import slamkit.datasets as ds

    log = head(ds.load("plaza2"), 2000)
    opts = dict(covariances="none", range_bias="sensor", control_sigmas=(0.01, 0.01, 0.001))
    s = sam(log, SamConfig(**opts))
    i = isam2(log, Isam2Config(update_every=5, **opts))
    assert np.linalg.norm(s.poses[:, :2] - i.poses[:, :2], axis=1).max() < 0.01


def test_isam2_reaches_batch_minimum_on_victoria_prefix() -> None:
    """Victoria Park, first 1200 poses: iSAM2 runs to the end without a
    numerical failure and its final total factor error is within 1 % of batch SAM's (from the
    incremental start); the two estimates agree pose by pose. From dead reckoning, LM stops in a
    worse basin on the full run; the test also records that the incremental start is no worse."""
    from slamkit.datasets.victoria_gtsam import load_victoria_gtsam

    log = head(load_victoria_gtsam(), 1199)
    s = sam(log, SamConfig(covariances="none", initial="incremental", initial_chunk=200))
    d = sam(log, SamConfig(covariances="none"))
    i = isam2(log, Isam2Config(covariances="none", update_every=10))
    assert "failure" not in i.params
    assert abs(i.params["final_error"] - s.params["final_error"]) <= 0.01 * s.params["final_error"]
    assert s.params["final_error"] <= d.params["final_error"] * (1 + 1e-6)
    assert np.linalg.norm(s.poses[:, :2] - i.poses[:, :2], axis=1).max() < 0.05


def test_online_covariance_is_the_batch_marginal_of_the_data_so_far() -> None:
    """``online_covariances``: the covariance of iSAM2's online pose k is batch SAM's marginal of
    pose k on the data up to k (what a filter would hold), within 1 % (iSAM2 relinearises only
    past its threshold). With ``decimation="measurements"`` the poses between kept ones are
    interpolated: within 3 % of the every-pose run (2.2 % at a turn)."""
    log = simulate(np.random.default_rng(7), range_only=False)
    e = isam2(log, Isam2Config(covariances="none", online_covariances=True))
    oc = e.online_pose_covariances
    assert oc is not None and np.isfinite(oc).all()
    for k in (2, 60, 121, 180, 240):
        s = sam(head(log, k), SamConfig(covariances="poses"))
        P = s.pose_covariances[k]
        assert np.abs(oc[k] - P).max() <= 0.01 * np.abs(P).max(), k
    dec = isam2(
        log, Isam2Config(covariances="none", online_covariances=True, decimation="measurements")
    )
    assert dec.params["updates"] < 0.6 * e.params["updates"]
    d = np.abs(dec.online_pose_covariances - oc).max(axis=(1, 2))
    assert (d <= 0.03 * np.abs(oc).max(axis=(1, 2))).all()
    assert isam2(log, Isam2Config(covariances="none")).online_pose_covariances is None


def test_control_noise_per_metre_is_proportional_to_distance() -> None:
    """``control_noise_unit="metre"``: a step's σ is σ_per_metre · d + floor (in quadrature), so a
    standing step keeps only the floor and a 0.4 m step gets 0.4 σ (one step, noise in its frame)."""
    log = simulate(np.random.default_rng(11), steps=40)
    u = np.array(log.controls)
    u[5] = 0.0  # standing still
    log = log.replace(controls=u)
    opts = GraphOptions(
        control_sigmas=(0.05, 0.05, 0.01),
        control_noise_unit="metre",
        control_floor_sigmas=(1e-3, 1e-3, 1e-4),
        odometry_floor_sigma=0.0,
    )
    p = build_problem(log, opts)
    np.testing.assert_allclose(np.diag(p.odometry.cov[5]), [1e-6, 1e-6, 1e-8], rtol=1e-9)
    d = np.hypot(*u[3, :2])
    want = (np.array([0.05, 0.05, 0.01]) * d) ** 2 + np.array([1e-6, 1e-6, 1e-8])
    np.testing.assert_allclose(np.diag(p.odometry.cov[3]), want, rtol=1e-6)
    with pytest.raises(EstimatorError, match="control_sigmas"):
        build_problem(log, GraphOptions(control_noise_unit="metre"))


# ------------------------------------------------------------------------------ range scale model


def _scaled_ranges(log: Log, scale: float) -> Log:
    m = log.measurements
    meas = Measurements(m.pose_index, m.landmark_id, m.range * scale, m.bearing, m.time)
    return log.replace(measurements=meas)


def test_fit_range_model_recovers_a_noise_free_scale() -> None:
    """Closed form: noise-free ranges times 1.07 (the robot and its truth coincide, sensor at the
    body origin) give scale 1.07, offset 0 and zero residual, for both fits."""
    log = simulate(np.random.default_rng(21), steps=80, range_sigma=0.0)
    fit = fit_range_model(_scaled_ranges(log, 1.07))
    assert fit.scale == pytest.approx(1.07, abs=1e-9)
    assert fit.scale_only == pytest.approx(1.07, abs=1e-9)
    assert abs(fit.offset) < 1e-8
    assert fit.sigma < 1e-8 and fit.n == len(log.measurements)


def test_range_scale_equals_the_unscaled_problem() -> None:
    """Equivalence: ranges multiplied by s, solved with ``range_scale=s`` and σ·s, give the same
    estimate as the original ranges with σ (the factor divides z and σ by s exactly)."""
    log = simulate(np.random.default_rng(22), steps=120)
    s = 1.07
    a = sam(log, SamConfig(covariances="none", range_sigma=0.3))
    b = sam(
        _scaled_ranges(log, s), SamConfig(covariances="none", range_sigma=0.3 * s, range_scale=s)
    )
    np.testing.assert_allclose(a.poses, b.poses, atol=1e-7)
    for lid, m in a.landmarks.items():
        np.testing.assert_allclose(m, b.landmarks[lid], atol=1e-7)
    with pytest.raises(EstimatorError, match="range_scale"):
        SamConfig(range_scale=0.0)


def test_revote_takes_a_beacon_out_of_its_mirror_basin() -> None:
    """sim-beacons seed 1000: from dead reckoning, the grid vote puts beacon 11 ~10 m off and LM
    stays there (total error ~2.1x the minimum reached from the truth). Re-voting on the solved
    poses must reach the truth-start minimum to 1 % and move beacon 11 within 1 m (its error from
    the truth start is ~0.3 m); without it the error stays > 1.5x (deterministic, one seed)."""
    import slamkit.datasets as ds
    from slamkit.datasets.worlds import DEFAULT_BEACONS, beacon_field

    world = beacon_field(DEFAULT_BEACONS)
    log = ds.simulate(world, np.random.default_rng(1000), seed=1000)
    cfg = SamConfig(covariances="none")
    problem = build_problem(log, cfg)
    graph, _ = build_graph(problem)
    start = gtsam.Values()
    for k in problem.kept:
        start.insert(X(int(k)), gtsam.Pose2(*map(float, log.truth.poses[k])))
    for lid in problem.landmark_ids:
        start.insert(L(lid), gtsam.Point2(*map(float, log.truth.landmarks[lid])))
    best, _ = solve_batch(graph, start, cfg, "truth start")
    floor = graph.error(best)
    plain = sam(log, cfg)
    revoted = sam(log, SamConfig(covariances="none", revote_rounds=3))
    assert plain.params["final_error"] > 1.5 * floor
    assert revoted.params["final_error"] <= 1.01 * floor
    assert np.linalg.norm(revoted.landmarks[11] - log.truth.landmarks[11]) < 1.0
    assert revoted.params["revotes"][0]["beacons"][0] == 11


def test_range_scale_factor_jacobians_match_numerical() -> None:
    off = np.array([0.4, -0.2, 0.3])
    noise = gtsam.noiseModel.Isotropic.Sigma(1, 1.0)
    f = range_scale_factor(X(0), L(0), gtsam.symbol("s", 0), 7.0, off, noise)
    v = gtsam.Values()
    pose, pt, eps_s = gtsam.Pose2(1.0, 2.0, 0.7), gtsam.Point2(4.0, 6.0), 0.07
    v.insert(X(0), pose)
    v.insert(L(0), pt)
    v.insert(gtsam.symbol("s", 0), eps_s)
    H = f.linearize(v).jacobian()[0]  # [A_x A_l A_s], σ = 1
    sensor = compose(np.array([1.0, 2.0, 0.7]), off)
    assert f.unwhitenedError(v)[0] == pytest.approx(
        1.07 * np.hypot(*(np.array(pt) - sensor[:2])) - 7
    )
    h, num = 1e-6, np.zeros((1, 6))
    e0 = f.unwhitenedError(v)
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        w = gtsam.Values()
        w.insert(X(0), pose.retract(d[:3]))
        w.insert(L(0), pt + d[3:5])
        w.insert(gtsam.symbol("s", 0), eps_s + d[5])
        num[:, i] = (f.unwhitenedError(w) - e0) / h
    np.testing.assert_allclose(H, num, atol=1e-5)


def test_range_scale_variable_estimated_in_graph() -> None:
    """Ranges 7 % long (``z = 1.07 d + n``, σ 0.3 m): the scale variable recovers ε = 0.07 and the
    poses beat ignoring it. Measured over seeds 20-29: ε̂ in [0.063, 0.084], spread σ ≈ 0.006
    (the scale trades off with the odometry's noise); the bound 0.02 is > 3 σ of that spread
    (false alarm ~0.3 % per seed; this seed gives 0.064), and the mean pose error improves
    2.5-10x on every one of those seeds (the bound asks for 2x)."""
    log = _scaled_ranges(simulate(np.random.default_rng(23), range_sigma=0.3), 1.07)
    with_scale = sam(
        log,
        SamConfig(covariances="none", range_bias="scale", bias_prior_sigma=0.2, revote_rounds=3),
    )
    without = sam(log, SamConfig(covariances="none", revote_rounds=3))
    assert abs(with_scale.params["range_bias_estimate"]["s0"] - 0.07) < 0.02
    err = [
        np.linalg.norm(e.poses[:, :2] - log.truth.poses[:, :2], axis=1).mean()
        for e in (with_scale, without)
    ]
    assert err[0] < 0.5 * err[1]


def test_heading_bias_profile_finds_a_gyro_drift() -> None:
    """Odometry whose Δθ under-reads by 0.002 rad per 1 s step (0.48 rad over the run): SAM's
    profile likelihood over a grid of biases lands near it without the truth, and beats ignoring
    it. Deterministic (one seed); measured b̂ = −0.00213 here and −0.00203 / −0.00207 / −0.00192
    on seeds 25-27; the bound 0.0005 (half the grid step) is > 3x the largest miss seen."""
    log = simulate(np.random.default_rng(24))
    u = np.array(log.controls)
    u[:, 2] -= 0.002 * log.dt
    log = log.replace(controls=u)
    grid = tuple(np.round(np.arange(-0.004, 0.0041, 0.001), 6))
    est = sam(log, SamConfig(covariances="none", heading_bias_grid=grid))
    plain = sam(log, SamConfig(covariances="none"))
    b = est.params["heading_rate_bias"]
    assert abs(b - (-0.002)) < 0.0005, b
    assert len(est.params["heading_bias_profile"]) == len(grid)
    err = [
        np.linalg.norm(e.poses[:, :2] - log.truth.poses[:, :2], axis=1).mean() for e in (est, plain)
    ]
    assert err[0] < err[1]
    with pytest.raises(EstimatorError, match="heading_bias_grid"):
        SamConfig(heading_bias_grid=(0.0, 0.1))


def test_isam2_equals_sam_with_the_range_scale_variable() -> None:
    """The scale variable rides iSAM2's bias path: iSAM2's final estimate equals SAM's (1 cm)."""
    log = _scaled_ranges(simulate(np.random.default_rng(25), range_sigma=0.3), 1.07)
    opts = dict(covariances="none", range_bias="scale", bias_prior_sigma=0.2)
    s = sam(log, SamConfig(**opts))
    i = isam2(log, Isam2Config(**opts))
    assert "failure" not in i.params
    assert np.linalg.norm(s.poses[:, :2] - i.poses[:, :2], axis=1).max() < 0.01
    assert abs(s.params["range_bias_estimate"]["s0"] - i.params["range_bias_estimate"]["s0"]) < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize(
    ("run", "other", "sigmas", "goal"),
    [
        ("plaza1", "plaza2", (0.01, 0.01, 0.01), (0.45, 0.60)),
        ("plaza2", "plaza1", (0.06, 0.06, 0.0025), (0.30, 0.45)),
    ],
)
def test_sam_meets_the_plaza_goals_calibrated_on_the_other_run(
    run: str, other: str, sigmas: tuple[float, float, float], goal: tuple[float, float]
) -> None:
    """Accuracy bounds on Plaza (ate_mean, map_mean) with the range model fitted on the *other*
    run's truth and the per-metre control σ that ``benchmarks/bench_smoothing.py`` chose on that
    run (its grid); measured 0.259 / 0.065 m (Plaza1) and 0.163 / 0.040 m (Plaza2)."""
    import slamkit.datasets as ds
    from slamkit.evaluation import evaluate

    fit = fit_range_model(ds.load(other))
    log = ds.load(run)
    cfg = SamConfig(
        covariances="none",
        control_sigmas=sigmas,
        control_noise_unit="metre",
        control_floor_sigmas=(0.001, 0.001, 0.0001),
        range_scale=fit.scale_only,
        range_sigma=fit.sigma_scale_only,
        revote_rounds=3,
    )
    m = evaluate(sam(log, cfg), log, alignment="se2")
    assert m.ate_mean <= goal[0] and m.map_mean <= goal[1], (m.ate_mean, m.map_mean)


# ------------------------------------------------------- speed paths equal their reference


@pytest.mark.parametrize("kind", ["odometry", "velocity", "ackermann"])
def test_cumulative_dead_reckoning_equals_the_stepwise_recursion(
    kind: str, rng: np.random.Generator
) -> None:
    """``integrate_cumulative`` (one cumulative composition) = ``integrate`` (a loop over steps)
    to rounding, over 3000 steps with headings running past ±π many times."""
    params = {"wheelbase": 2.8, "H": 0.7, "a": 3.7, "b": 0.5} if kind == "ackermann" else {}
    model = motion_model(MotionSpec(kind, params))
    K = 3000
    if kind == "odometry":
        u = np.column_stack([rng.uniform(0, 1, K), rng.normal(0, 0.1, K), rng.normal(0.05, 0.2, K)])
    else:
        u = np.column_stack([rng.uniform(0, 3, K), rng.normal(0.1, 0.2, K)])
    dt = rng.uniform(0.05, 0.3, K)
    x0 = np.array([3.0, -2.0, 3.1])
    ref = model.integrate(x0, u, dt)
    fast = model.integrate_cumulative(x0, u, dt)
    assert abs(wrap(ref[:, 2] - fast[:, 2])).max() < 1e-9
    assert abs(ref[:, :2] - fast[:, :2]).max() < 1e-8 * (1 + abs(ref[:, :2]).max())
    assert (fast[:, 2] >= -np.pi).all() and (fast[:, 2] < np.pi).all()


def test_read_poses_in_one_call_equals_pose_by_pose() -> None:
    """``read_poses`` reads every pose with GTSAM's ``extractPose2`` when the Values hold exactly
    the kept poses, and pose by pose otherwise; both give the same array."""
    from slamkit.smoothing.solution import read_poses

    values = gtsam.Values()
    kept = np.array([0, 3, 4, 10, 11])
    for k in kept:
        values.insert(X(int(k)), gtsam.Pose2(0.5 * k, -float(k), wrap(0.7 * k)))
    values.insert(L(4), gtsam.Point2(1.0, 2.0))
    values.insert(gtsam.symbol("s", 0), 0.07)
    want = np.array([[0.5 * k, -float(k), wrap(0.7 * k)] for k in kept])
    assert np.allclose(read_poses(values, kept), want, atol=1e-12)  # the one-call path
    assert np.allclose(read_poses(values, kept[[0, 2, 4]]), want[[0, 2, 4]], atol=1e-12)  # loop


def test_grid_cost_equals_the_hypot_reference(rng: np.random.Generator) -> None:
    """The in-place ``sqrt(dx² + dy²)`` Cauchy cost equals the plain formula to rounding."""
    from slamkit.smoothing.init import _cauchy_cost

    s = rng.uniform(0, 50, (150, 2))
    z = rng.uniform(5, 60, 150)
    G = rng.uniform(-40, 90, (500, 2))
    ref = np.log1p(((np.hypot(*(G[:, None] - s[None]).transpose(2, 0, 1)) - z) / 2.0) ** 2).sum(1)
    assert np.allclose(_cauchy_cost(G, s, z, 2.0), ref, rtol=1e-12, atol=1e-9)


def test_recorded_solves_replay_to_the_same_result() -> None:
    """``sam(record=...)`` hands out exactly the optimiser runs it made (here the solve and the
    re-vote re-solves on sim-beacons seed 1000, where beacon 11 moves): replaying the last one
    on a bare GTSAM optimiser reaches SAM's final error to 1e-9 (relative)."""
    import slamkit.datasets as ds
    from slamkit.datasets.worlds import DEFAULT_BEACONS, beacon_field

    log = ds.simulate(beacon_field(DEFAULT_BEACONS), np.random.default_rng(1000), seed=1000)
    cfg = SamConfig(covariances="none", revote_rounds=3)
    record: list = []
    est = sam(log, cfg, record=record)
    moved = est.params["revotes"]
    assert len(record) == 1 + len(moved) >= 2
    kept_rounds = [m for m in moved if m["error_gain"] > 0]
    graph, start, n = record[len(kept_rounds)]
    assert n == graph.size()
    params = gtsam.LevenbergMarquardtParams()
    params.setOrderingType("COLAMD")
    params.setMaxIterations(cfg.max_iterations)
    params.setRelativeErrorTol(cfg.relative_tolerance)
    params.setAbsoluteErrorTol(0.0)
    res = gtsam.LevenbergMarquardtOptimizer(graph, start, params).optimize()
    assert abs(graph.error(res) - est.params["final_error"]) <= 1e-9 * est.params["final_error"]
    sec = est.params["seconds"]
    assert sec["optimize"] + sec["revote"] + sec["landmark_init"] <= sec["total"]


@pytest.mark.parametrize("n", [1, 16, 60])
def test_bounded_grid_selection_equals_full_evaluation(n: int, rng: np.random.Generator) -> None:
    """``_lowest`` (most points scored on a quarter of the votes, pruned by a bound) returns the
    same ``n`` lowest-cost points as scoring every point on every vote, with the same costs."""
    from slamkit.smoothing.init import _cauchy_cost, _lowest

    t = np.linspace(0, 1, 180)
    s = np.column_stack([40 * t, 3 * np.sin(2 * t)]) + rng.normal(0, 0.2, (180, 2))
    z = np.linalg.norm(s - [25.0, 18.0], axis=1) + rng.normal(0, 0.8, 180)
    G = rng.uniform(-40, 90, (3000, 2))
    full = _cauchy_cost(G, s, z, 2.0)
    idx, c = _lowest(G, s, z, 2.0, n)
    want = np.argsort(full)[:n]
    assert set(idx.tolist()) == set(want.tolist())
    assert np.allclose(np.sort(c), full[want], rtol=1e-12)


def test_measurement_decimation_leaves_out_a_grid_pose_a_fraction_of_a_step_away() -> None:
    """A scan stamped 1 ms after the control step on the grid (Victoria Park's laser times): the
    grid pose goes, the measurement pose stays, and no two kept poses are closer than half the
    median step; grid poses elsewhere, 0 and K stay."""
    from slamkit.smoothing.problem import kept_poses

    log = simulate(np.random.default_rng(3), steps=200, range_only=False, every=200)
    t = np.arange(201, dtype=float)
    t[41:] += 0.001 - 1.0  # pose 41 is 1 ms after pose 40 (a grid pose of decimate_every=20)
    t[42:] += 1.0 - 0.001
    meas = log.measurements
    rows = Measurements(
        np.full(2, 41), np.array([0, 1]), meas.range[:2], meas.bearing[:2], np.full(2, t[41])
    )
    tiny = log.replace(times=t, measurements=rows, meas_cov=log.meas_cov, truth=None)
    k = kept_poses(tiny, GraphOptions(decimation="measurements", decimate_every=20))
    assert 41 in k and 40 not in k
    assert {0, 20, 60, 200} <= set(k.tolist())
    assert np.diff(t[k]).min() >= 0.5


def test_sam_from_dead_reckoning_that_cannot_step_solves_the_incremental_start_too() -> None:
    """On this sim-pythonrobotics world (its unmodelled yaw-rate offset drawn large) the
    optimiser takes no step from dead reckoning: SAM at its defaults then solves the incremental
    start too and reaches iSAM2's minimum (every pose within 1 cm); where the first solve moves,
    nothing else is tried."""
    from slamkit.datasets import load

    log = load("sim-pythonrobotics", seed=8365476538346940116)
    plain = sam(log, SamConfig(covariances="none", initial="incremental"))
    est = sam(log, SamConfig(covariances="none"))
    assert est.params["initial_fallback"] == "incremental"
    ref = isam2(log, Isam2Config(covariances="none"))
    assert np.linalg.norm(est.poses[:, :2] - ref.poses[:, :2], axis=1).max() < 0.01
    np.testing.assert_allclose(est.poses, plain.poses, atol=1e-9)
    ordinary = sam(load("sim-pythonrobotics", seed=0), SamConfig(covariances="none"))
    assert ordinary.params["initial_fallback"] is None and ordinary.params["iterations"] > 0

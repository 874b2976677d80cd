"""FastSLAM 1.0/2.0 and range-only FastSLAM: vectorised = reference loop on the same random
numbers, and accuracy on simulated runs."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from scipy import stats

from slamkit.errors import EstimatorError
from slamkit.filtering.beacon_pf import ring_init
from slamkit.filtering.fastslam import (
    FastSLAMConfig,
    ParticleSet,
    StepDraws,
    fastslam_predict,
    fastslam_step,
    run_fastslam,
    walk_bias,
)
from slamkit.filtering.ro_fastslam import (
    BeaconParticles,
    ROFastSLAMConfig,
    ro_fastslam_observe,
    run_ro_fastslam,
)
from slamkit.filtering.ufastslam import UParticles
from slamkit.geometry import wrap
from slamkit.models import BearingRangeSensor, OdometryModel, RangeSensor, UnicycleModel
from slamkit.models.motion import AckermannModel
from slamkit.types import Estimate, Log
from tests.helpers.fastslam import check_learns_a_yaw_rate_offset, reference_step
from tests.helpers.worlds import small_world


@pytest.mark.parametrize("offset", [False, True])
@pytest.mark.parametrize("motion_noise", ["control", "pose"])
@pytest.mark.parametrize("motion", ["unicycle", "odometry"])
@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_vectorised_step_equals_reference_loop(
    variant: str, motion: str, motion_noise: str, offset: bool
) -> None:
    """Six steps of 40 particles observing 3-4 landmarks (one mapped twice in a step, one new),
    fed the same random draws: the vectorised step matches the loop to rounding. The unicycle
    (2 controls) takes the explicit 2×2 proposal on steps with distinct landmarks, odometry (3
    controls) the matrix form; both ways of drawing the motion noise; one control for all
    particles, or (``offset``) each particle's own after a random-walk step of its control
    offset (:func:`walk_bias`)."""
    rng = np.random.default_rng(11)
    model = UnicycleModel() if motion == "unicycle" else OdometryModel()
    c = model.control_dim
    sensor = BearingRangeSensor(offset=(0.2, 0.05, 0.1))
    N, L = 40, 5
    ps = ParticleSet.initial([0.0, 0.0, 0.1], N, L)
    ps = replace(
        ps, poses=ps.poses + 0.05 * rng.standard_normal((N, 3)), log_w=np.log(rng.random(N))
    )
    lm = np.array([[3.0, 1.0], [1.0, 4.0], [-2.0, 2.0], [4.0, -1.0], [0.0, 6.0]])
    Q = np.diag([0.1, 0.05] if c == 2 else [0.01, 0.005, 0.005]) ** 2
    ps = replace(ps, bias=0.05 * rng.standard_normal((N, c)))
    ref = ps
    for k in range(6):
        u = np.array([1.0, 0.2] if c == 2 else [0.1, 0.0, 0.02])
        cols = np.array([0, 1, 2] if k < 2 else [0, 1, 1, 3], dtype=np.int64)
        if k == 4:
            cols = np.array([4, 0, 3], dtype=np.int64)
        truth = np.array([0.1 * (k + 1), 0.0, 0.1])
        z = sensor.h(truth, lm[cols]) + rng.standard_normal((len(cols), 2)) * [0.1, 0.02]
        R = np.tile(np.diag([0.1, 0.02]) ** 2, (len(cols), 1, 1))
        draws = StepDraws.draw(rng, N, c, bias=offset)
        if offset:
            assert draws.bias is not None
            ps, u = walk_bias(ps, u, 0.1, [0.02] * c, draws.bias)
            assert u.shape == (N, c)
        if k == 5:  # a step without observations: every particle draws from the motion model
            cols, z, R = cols[:0], z[:0], R[:0]
        ps = fastslam_step(ps, model, sensor, u, Q, 0.1, cols, z, R, variant, draws, motion_noise)  # type: ignore[arg-type]
        ref = reference_step(
            ref, model, sensor, u, Q, 0.1, cols, z, R, variant, draws, motion_noise
        )
        np.testing.assert_allclose(ps.poses, ref.poses, atol=1e-9)
        np.testing.assert_allclose(ps.mu, ref.mu, atol=1e-9)
        np.testing.assert_allclose(ps.Sigma, ref.Sigma, atol=1e-9)
        np.testing.assert_allclose(ps.log_w, ref.log_w, rtol=1e-9, atol=1e-8)
        assert (ps.seen == ref.seen).all()


def test_ro_fastslam_update_equals_reference_loop() -> None:
    """The vectorised beacon-filter update and path weight (Herranz et al. 2016, Alg. 2 lines 15,
    17) equal a loop over path particles and beacon points (no resampling: threshold 0)."""
    rng = np.random.default_rng(12)
    N, L, B = 30, 3, 50
    sensor = RangeSensor(offset=(0.1, 0.0, 0.0))
    bp = BeaconParticles.initial([0.0, 0.0, 0.0], N, L, B)
    poses = rng.standard_normal((N, 3)) * 0.3
    pts, plw = ring_init(sensor.sensor_pose(poses)[:, :2], 5.0, 0.3, B, rng)
    points = bp.points.copy()
    points[:, 1] = pts
    point_lw = bp.point_log_w.copy()
    point_lw[:, 1] = plw + rng.standard_normal((N, B))
    seen = bp.seen.copy()
    seen[:, 1] = True
    bias = rng.standard_normal(N) * 0.5
    bp = BeaconParticles(poses, np.log(rng.random(N)), points, point_lw, seen, bias)
    cfg = ROFastSLAMConfig(beacon_resample_threshold=0.0)
    out = ro_fastslam_observe(bp, 1, 4.7, 0.09, sensor, cfg, rng)
    for i in range(N):  # reference loop over path particles and points
        s = sensor.sensor_pose(poses[i])[:2]
        w = np.exp(point_lw[i, 1] - np.logaddexp.reduce(point_lw[i, 1]))
        lik = np.array(
            [
                np.exp(-0.5 * (4.7 - np.linalg.norm(p - s) - bias[i]) ** 2 / 0.09)
                / np.sqrt(2 * np.pi * 0.09)
                for p in points[i, 1]
            ]
        )
        pred = float(w @ lik)
        np.testing.assert_allclose(out.log_w[i], bp.log_w[i] + np.log(pred), rtol=1e-10)
        np.testing.assert_allclose(np.exp(out.point_log_w[i, 1]), w * lik / pred, atol=1e-12)
    np.testing.assert_array_equal(out.points, bp.points)


@pytest.mark.parametrize("motion_noise", ["control", "pose"])
@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_fastslam_tracks_a_small_world(variant: str, motion_noise: str) -> None:
    """On the bearing-range circle (150 steps) with 50 particles, both variants with either
    motion-noise draw keep the pose within 0.3 m and the landmarks within 0.3 m of the truth
    over 3 seeds."""
    for seed in range(3):
        log = small_world(np.random.default_rng(200 + seed))
        cfg = FastSLAMConfig(particles=50, variant=variant, motion_noise=motion_noise)  # type: ignore[arg-type]
        est = run_fastslam(log, np.random.default_rng(seed), cfg)
        assert log.truth is not None
        assert np.linalg.norm(est.poses[:, :2] - log.truth.poses[:, :2], axis=1).max() < 0.3
        for i, m in est.landmarks.items():
            assert np.linalg.norm(m - log.truth.landmarks[i]) < 0.3


def test_ro_fastslam_tracks_a_small_world() -> None:
    """Range-only circle (300 steps, σ_r 0.1 m) with 50 path particles × 200 beacon points:
    mean pose error below 0.5 m and every beacon within 1 m, over 2 seeds. (Measured with the
    shared, mirror-tested start-up: 0.03 / 0.10 m mean pose error, beacons within 0.13 m; with
    ``beacon_init="ring"``, Herranz et al. 2016, Alg. 2 as written, 0.97 / 0.58 m and beacons 4-11 m
    off.)"""
    for seed in range(2):
        log = small_world(np.random.default_rng(300 + seed), steps=300, range_only=True)
        est = run_ro_fastslam(log, np.random.default_rng(seed), ROFastSLAMConfig(particles=50))
        assert log.truth is not None
        err = np.linalg.norm(est.poses[:, :2] - log.truth.poses[:, :2], axis=1)
        assert err.mean() < 0.5
        for i, m in est.landmarks.items():
            assert np.linalg.norm(m - log.truth.landmarks[i]) < 1.0


@pytest.mark.parametrize("sensor_type", [BearingRangeSensor, RangeSensor])
def test_fused_prediction_equals_h_and_jacobians(
    sensor_type: type, rng: np.random.Generator
) -> None:
    """``h_and_jacobians`` (one shared offset computation, used by FastSLAM) returns what
    ``h`` and ``jacobians`` return, with an offset sensor, broadcast over particles × landmarks
    and for a single pose."""
    sensor = sensor_type(offset=(0.3, -0.2, 0.4))
    pose = rng.normal(size=(6, 1, 3))
    lm = rng.normal(size=(6, 4, 2)) * 5.0
    for p, m in ((pose, lm), (pose[0, 0], lm[0, 0])):
        fused = sensor.h_and_jacobians(p, m)
        separate = (sensor.h(p, m), *sensor.jacobians(p, m))
        for a, b in zip(fused, separate, strict=True):
            assert a.shape == b.shape
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)


def _proposal_closed_form(x0, model, sensor, u, Q, dt, cols, z, R, mu, Sig):  # type: ignore[no-untyped-def]
    """Montemerlo 2003 eqs. 11-13 in covariance form for one particle: the stacked observations
    of ``cols`` (a landmark observed twice shares its Σ in Q_z), ``K = P_x H_xᵀ S⁻¹``,
    ``μ = x̂ + K ν``, ``Σ = (I − K H_x) P_x (I − K H_x)ᵀ + K Q_z Kᵀ``."""
    xh = model.predict(x0, u, dt)
    _, G = model.jacobians(x0, u, dt)
    Px = G @ Q @ G.T
    m = sensor.dim
    Hx = np.vstack([sensor.jacobians(xh, mu[c])[0] for c in cols])
    Hm = [sensor.jacobians(xh, mu[c])[1] for c in cols]
    nu = np.concatenate([sensor.residual(z[j], sensor.h(xh, mu[c])) for j, c in enumerate(cols)])
    Qz = np.zeros((len(cols) * m, len(cols) * m))
    for a, ca in enumerate(cols):
        for b, cb in enumerate(cols):
            if ca == cb:
                Qz[a * m : (a + 1) * m, b * m : (b + 1) * m] = Hm[a] @ Sig[ca] @ Hm[b].T
        Qz[a * m : (a + 1) * m, a * m : (a + 1) * m] += R[a]
    S = Hx @ Px @ Hx.T + Qz
    K = Px @ Hx.T @ np.linalg.inv(S)
    IKH = np.eye(3) - K @ Hx
    return xh + K @ nu, IKH @ Px @ IKH.T + K @ Qz @ K.T, Px


@pytest.mark.parametrize(
    ("motion", "cols"),
    [("unicycle", [0, 1, 2]), ("odometry", [0, 1, 2]), ("unicycle", [0, 1, 1])],
    ids=["2x2-form", "3-controls", "repeated-landmark"],
)
def test_proposal_draw_has_the_proposal_mean_and_covariance(
    motion: str, cols: list[int], rng: np.random.Generator
) -> None:
    """Monte Carlo check of the FastSLAM 2.0 pose draw ``μ + A L ε`` (5fc92d7): n = 20000
    copies of one particle take one step; the drawn poses must follow ``N(μ, Σ)`` of the
    covariance-form proposal (:func:`_proposal_closed_form`, computed independently). Σ is
    singular for two controls, so the draws are whitened on its range ``y = Λ^-½ Uᵀ (x − μ)``
    (rank r) and must have no component in its null space (to 1e-9 rad/m). Then with μ and Σ
    known, ``n ȳᵀȳ ~ χ²_r`` exactly, and the likelihood-ratio statistic for ``Cov y = I``,
    ``n (tr S − log det S − r)`` with ``S = (1/n) Σ y yᵀ``, is asymptotically ``χ²_{r(r+1)/2}``;
    each is bounded by its 1 − 1e-4 quantile: false-alarm rate ≤ 2e-4 per case (Bonferroni),
    6e-4 over the three cases. The cases cover the explicit 2×2 path (unicycle, distinct
    landmarks), the matrix information form (odometry, 3 controls) and the stacked covariance
    form (a landmark observed twice). The proposal is made informative (landmarks known to
    ~2 cm, P_x ~ 0.3 m), so the motion-model draw or a transposed root would fail."""
    from scipy import stats

    model = UnicycleModel() if motion == "unicycle" else OdometryModel()
    c = model.control_dim
    sensor = BearingRangeSensor(offset=(0.2, 0.05, 0.1))
    n, dt = 20000, 0.5
    x0 = np.array([0.3, -0.2, 0.4])
    lm = np.array([[3.0, 1.0], [1.0, 4.0], [-2.0, 2.0]])
    Sig_l = np.array(
        [[[4e-4, 1e-4], [1e-4, 3e-4]], [[2e-4, 0.0], [0.0, 5e-4]], [[3e-4, -1e-4], [-1e-4, 4e-4]]]
    )
    Q = (np.array([[0.5, 0.1], [0.1, 0.3]]) if c == 2 else np.diag([0.3, 0.2, 0.1])) ** 2
    u = np.array([1.0, 0.3] if c == 2 else [0.4, 0.1, 0.15])
    colsa = np.array(cols, dtype=np.int64)
    R = np.tile(np.diag([0.1, 0.03]) ** 2, (len(cols), 1, 1))
    truth = model.predict(x0, u, dt) + np.array([0.15, -0.1, 0.05])  # the observations disagree
    z = sensor.h(truth, lm[colsa]) + rng.standard_normal((len(cols), 2)) * [0.1, 0.03]
    ps = ParticleSet(
        np.tile(x0, (n, 1)),
        mu=np.tile(lm, (n, 1, 1)),
        Sigma=np.tile(Sig_l, (n, 1, 1, 1)),
        seen=np.ones((n, 3), bool),
        log_w=np.full(n, -np.log(n)),
    )
    out = fastslam_step(ps, model, sensor, u, Q, dt, colsa, z, R, "2.0", StepDraws.draw(rng, n, c))
    mu, Sx, Px = _proposal_closed_form(x0, model, sensor, u, Q, dt, colsa, z, R, lm, Sig_l)
    assert np.trace(Sx) < 0.5 * np.trace(Px)  # informative
    mean_test = _assert_draws_follow(out.poses, mu, Sx, rank=min(c, 3))
    bound = stats.chi2.ppf(1 - 1e-4, min(c, 3))
    assert mean_test(model.predict(x0, u, dt)) > 100 * bound  # the predicted pose would fail


def _assert_draws_follow(x: np.ndarray, mu: np.ndarray, Sx: np.ndarray, rank: int):  # type: ignore[no-untyped-def]
    """Assert that the draws ``x (n, 3)`` follow ``N(mu, Sx)``, Sx possibly singular: whitened
    on its range, ``y = Λ^-½ Uᵀ (x − μ)`` (rank r, checked), with no component in its null
    space (1e-9); ``n ȳᵀȳ ~ χ²_r`` and the likelihood-ratio statistic for ``Cov y = I``,
    ``n (tr S − log det S − r)``, asymptotically ``χ²_{r(r+1)/2}``, each below its 1 − 1e-4
    quantile. Returns the mean statistic ``n ȳᵀȳ`` of another candidate mean (for checking
    that a wrong mean would fail)."""
    from scipy import stats

    n = len(x)
    e = x - mu
    e[:, 2] = wrap(e[:, 2])
    lam, U = np.linalg.eigh(Sx)
    keep = lam > 1e-12 * lam.max()
    r = int(keep.sum())
    assert r == rank
    assert np.abs(e @ U[:, ~keep]).max(initial=0.0) < 1e-9  # in the range of Σ
    y = (e @ U[:, keep]) / np.sqrt(lam[keep])
    ybar = y.mean(0)
    assert n * ybar @ ybar < stats.chi2.ppf(1 - 1e-4, r)
    S = y.T @ y / n
    lr = n * (np.trace(S) - np.linalg.slogdet(S)[1] - r)
    assert lr < stats.chi2.ppf(1 - 1e-4, r * (r + 1) // 2)

    def mean_statistic(other: np.ndarray) -> float:
        d = (other - mu) @ U[:, keep] / np.sqrt(lam[keep])
        return float(n * d @ d)

    return mean_statistic


def _ackermann_step() -> tuple[AckermannModel, np.ndarray, np.ndarray, np.ndarray, float]:
    """A Victoria-like Ackermann step (the laser 3.78 m ahead and 0.5 m left of the rear axle,
    the speed read on a wheel 0.76 m to the side), turning: model, pose, control, Q, dt."""
    model = AckermannModel(wheelbase=2.83, H=0.76, a=3.78, b=0.5)
    return (
        model,
        np.array([1.0, -2.0, 0.3]),
        np.array([3.0, 0.25]),
        np.diag([0.5, 0.08]) ** 2,
        0.5,
    )


def test_pose_motion_noise_draws_the_linearised_gaussian(rng: np.random.Generator) -> None:
    """``motion_noise="pose"``: the draws of one step from one pose follow ``N(f(x, u), G Q
    Gᵀ)`` (n = 200000, the tests of :func:`_assert_draws_follow`), while the control draws of
    the same step are off ``f(x, u)`` by the Ackermann yaw rate's curvature in α (the same
    mean test exceeds its bound 5-fold; 24-fold with rng seed 0), as the module docstring says."""
    from scipy import stats

    model, x0, u, Q, dt = _ackermann_step()
    n = 200000
    poses = np.tile(x0, (n, 1))
    eps = rng.standard_normal((n, 2))
    _, G = model.jacobians(x0, u, dt)
    mean_test = _assert_draws_follow(
        fastslam_predict(poses, model, u, Q, dt, eps, "pose"),
        model.predict(x0, u, dt),
        G @ Q @ G.T,
        rank=2,
    )
    x_hat = model.predict(x0, u, dt)
    off = fastslam_predict(poses, model, u, Q, dt, eps) - x_hat
    off[:, 2] = wrap(off[:, 2])
    assert mean_test(x_hat + off.mean(0)) > 5 * stats.chi2.ppf(1 - 1e-4, 2)


def test_pose_and_control_draws_agree_to_first_order_in_the_noise() -> None:
    """The same normals through both ways of drawing: the difference is second order in the
    noise, so halving every σ quarters it as σ → 0 (the ratio at σ/8 against σ/4 and at σ/16
    against σ/8 within 3.8-4.4 and nearer 4 at the smaller σ; measured 4.22, 4.08, and 4.57 at
    σ/2 against σ), while the pose draws move off ``f(x, u)`` at first order."""
    model, x0, u, Q, dt = _ackermann_step()
    eps = np.random.default_rng(7).standard_normal((2000, 2))
    poses = np.tile(x0, (len(eps), 1))

    def gap(scale: float) -> tuple[float, float]:
        a = fastslam_predict(poses, model, u, scale**2 * Q, dt, eps, "pose")
        b = fastslam_predict(poses, model, u, scale**2 * Q, dt, eps)
        d = a - b
        d[:, 2] = wrap(d[:, 2])
        spread = a - model.predict(x0, u, dt)
        return float(np.abs(d).max()), float(np.abs(spread).max())

    (_, s1), (_, s2), (d4, _), (d8, _), (d16, _) = (
        gap(s) for s in (1, 1 / 2, 1 / 4, 1 / 8, 1 / 16)
    )
    assert 3.8 < d4 / d8 < 4.4 and 3.8 < d8 / d16 < 4.4
    assert abs(d8 / d16 - 4) < abs(d4 / d8 - 4)
    assert 1.9 < s1 / s2 < 2.1


@pytest.mark.parametrize("tau", [None, 2.0])
def test_control_offset_walks_with_its_stated_intensity(tau: float | None) -> None:
    """Without observations the particles' control offsets after K steps of Δt are
    ``N(0, σ_b² K Δt)`` per component (a random walk), or with correlation time τ
    ``N(0, σ_b² τ/2 (1 − e^{−2KΔt/τ}))`` (Gauss-Markov, here 5 s against τ = 2 s): the sample
    variance of 4000 particles lies inside the χ² distribution's 99.9 % range (seeded Monte
    Carlo), and the weights stay equal."""
    sig, K, dt, N = np.array([0.1, 0.02]), 50, 0.1, 4000
    model, sensor = UnicycleModel(), BearingRangeSensor()
    rng = np.random.default_rng(5)
    ps = replace(ParticleSet.initial([0.0, 0.0, 0.0], N, 1), bias=np.zeros((N, 2)))
    empty = np.zeros(0, np.int64)
    for _ in range(K):
        draws = StepDraws.draw(rng, N, 2, bias=True)
        assert draws.bias is not None
        ps, u = walk_bias(ps, [1.0, 0.1], dt, sig, draws.bias, tau)
        ps = fastslam_step(
            ps,
            model,
            sensor,
            u,
            np.diag([0.01, 0.001]),
            dt,
            empty,
            np.zeros((0, 2)),
            np.zeros((0, 2, 2)),
            "2.0",
            draws,
        )
    assert ps.bias is not None
    expected = sig**2 * (K * dt if tau is None else tau / 2 * -np.expm1(-2 * K * dt / tau))
    ratio = ps.bias.var(axis=0, ddof=1) / expected
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], N - 1) / (N - 1)
    assert ((lo < ratio) & (ratio < hi)).all(), ratio
    np.testing.assert_allclose(ps.log_w, -np.log(N))


@pytest.mark.parametrize("association", ["known", "ml"])
def test_control_offset_learns_an_unmodelled_yaw_rate_offset(association: str) -> None:
    """:func:`check_learns_a_yaw_rate_offset` for FastSLAM 2.0, known ids and ML. Without the
    offset it turns too far (pose RMSE 0.76-0.98 m on these seeds when written, known ids); with
    it the offset was 0.001-0.003 rad/s off and the RMSE 0.04-0.11 m."""

    def run(log: Log, rng: np.random.Generator, sigmas: tuple[float, ...] | None) -> Estimate:
        cfg = FastSLAMConfig(
            particles=50, variant="2.0", control_bias_sigmas=sigmas, association=association
        )  # type: ignore[arg-type]
        return run_fastslam(log, rng, cfg)

    check_learns_a_yaw_rate_offset(run)


def test_control_offset_options_are_checked() -> None:
    with pytest.raises(EstimatorError, match="control_bias_sigmas"):
        FastSLAMConfig(control_bias_sigmas=(0.0, -1.0))
    with pytest.raises(EstimatorError, match="control_bias_tau"):
        FastSLAMConfig(control_bias_sigmas=(0.0, 1.0), control_bias_tau=0.0)
    log = small_world(np.random.default_rng(0), steps=5)
    with pytest.raises(EstimatorError, match="3 values for 2 controls"):
        run_fastslam(log, np.random.default_rng(0), FastSLAMConfig(control_bias_sigmas=(0, 0, 1)))
    # all zeros is no offset: the plain filter's random numbers and estimate
    plain = run_fastslam(log, np.random.default_rng(0), FastSLAMConfig(particles=10))
    zero = run_fastslam(
        log, np.random.default_rng(0), FastSLAMConfig(particles=10, control_bias_sigmas=(0.0, 0.0))
    )
    np.testing.assert_array_equal(plain.poses, zero.poses)
    assert "control_bias_mean" not in zero.params


@pytest.mark.parametrize("state", ["fastslam", "ufastslam"])
def test_resampling_and_map_growth_keep_every_array_aligned(state: str) -> None:
    """``take`` picks the same particles from every array and resets the weights; ``add_slots``
    appends empty slots to exactly the landmark-axis arrays, leaving the old ones untouched."""
    rng = np.random.default_rng(3)
    N, L = 4, 3
    if state == "fastslam":
        ps: Any = ParticleSet.initial([0.0, 0.0, 0.0], N, L)
    else:
        ps = UParticles.initial([0.0, 0.0, 0.0], N, L, np.eye(3))
    ps = replace(
        ps,
        mu=rng.normal(size=(N, L, 2)),
        seen=rng.random((N, L)) < 0.5,
        log_w=rng.normal(size=N),
        counts=rng.integers(0, 5, (N, L)),
        ids=rng.integers(0, 9, (N, L)),
        bias=rng.normal(size=(N, 2)),
    )
    idx = np.array([2, 2, 0, 3])
    picked = ps.take(idx)
    np.testing.assert_array_equal(picked.mu, ps.mu[idx])
    np.testing.assert_array_equal(picked.ids, ps.ids[idx])
    np.testing.assert_array_equal(picked.bias, ps.bias[idx])
    np.testing.assert_allclose(picked.log_w, -np.log(N))
    assert picked.desc_sum is None
    grown = ps.add_slots(2)
    assert grown.mu.shape == (N, L + 2, 2) and grown.Sigma.shape == (N, L + 2, 2, 2)
    np.testing.assert_array_equal(grown.mu[:, :L], ps.mu)
    np.testing.assert_array_equal(grown.Sigma[:, L:], np.broadcast_to(np.eye(2), (N, 2, 2, 2)))
    assert not grown.seen[:, L:].any() and (grown.ids[:, L:] == -1).all()
    assert (grown.counts[:, L:] == 0).all() and grown.ids.dtype == ps.ids.dtype
    np.testing.assert_array_equal(grown.bias, ps.bias)  # no landmark axis: unchanged
    np.testing.assert_array_equal(grown.log_w, ps.log_w)
    assert ps.add_slots(0) is ps

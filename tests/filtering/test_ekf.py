"""EKF-SLAM and the range-only beacon initialisation (slamkit.filtering.ekf, beacon_pf).

Tiers: closed forms (the EKF on a linear-Gaussian model is the Kalman filter; Joseph form equals
the textbook update), seeded Monte Carlo with stated bounds (Mardia's test rejects a Gaussian at
its level; ANEES of 50 runs inside the χ² bounds), and accuracy on a small simulated world.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from slamkit.filtering.beacon_pf import (
    beacon_converged,
    mardia_test,
    ring_init,
    single_cluster,
    update_ranges,
)
from slamkit.filtering.common import gaussian_logpdf, joseph_update
from slamkit.filtering.ekf import EKFConfig, run_ekf
from slamkit.filtering.ekf_core import ekf_predict, ekf_update
from slamkit.geometry import FloatArray, pose_residual
from slamkit.models import MotionModel
from slamkit.types import Log, Measurements
from tests.helpers.worlds import small_world

# ------------------------------------------------------------------ closed forms


class LinearModel(MotionModel):
    """x⁺ = A x + B u (a linear model dressed as a motion model)."""

    kind = "linear"
    control_dim = 3

    def __init__(self, A: FloatArray, B: FloatArray) -> None:
        self.A, self.B = A, B

    def predict(self, pose, u, dt=1.0):  # type: ignore[no-untyped-def]
        return pose @ self.A.T + np.asarray(u) @ self.B.T

    def jacobians(self, pose, u, dt=1.0):  # type: ignore[no-untyped-def]
        return self.A, self.B


def test_ekf_on_a_linear_gaussian_model_is_the_kalman_filter(rng: np.random.Generator) -> None:
    """ekf_predict/ekf_update on x⁺ = A x + B u, z = H x (two 'landmark' states) reproduce the
    textbook Kalman filter x + K (z − H x), P − K S Kᵀ to rounding."""
    A = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 1.0]])
    B = np.eye(3) * 0.5
    model = LinearModel(A, B)
    Q = np.diag([0.1, 0.2, 0.05])
    n = 5
    x = rng.standard_normal(n)
    M = rng.standard_normal((n, n))
    P = M @ M.T + np.eye(n)
    xk, Pk = x.copy(), P.copy()
    F = np.eye(n)
    F[:3, :3] = A
    Gfull = np.zeros((n, 3))
    Gfull[:3] = B
    for _ in range(30):
        u = rng.standard_normal(3)
        x, P = ekf_predict(x, P, model, u, Q, 0.1)
        xk = F @ xk + Gfull @ u
        Pk = F @ Pk @ F.T + Gfull @ Q @ Gfull.T
        cols = [0, 1, 3, 4]
        Hc = rng.standard_normal((2, 4))
        R = np.diag([0.3, 0.4])
        H = np.zeros((2, n))
        H[:, cols] = Hc
        z = rng.standard_normal(2)
        x, P, S = ekf_update(x, P, cols, Hc, z - Hc @ x[cols], R)
        Sk = H @ Pk @ H.T + R
        K = Pk @ H.T @ np.linalg.inv(Sk)
        xk = xk + K @ (z - H @ xk)
        Pk = Pk - K @ Sk @ K.T
        np.testing.assert_allclose(S, Sk, rtol=1e-9)
    np.testing.assert_allclose(x, xk, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(P, Pk, rtol=1e-8, atol=1e-10)


def test_joseph_update_batched_equals_textbook(rng: np.random.Generator) -> None:
    M = rng.standard_normal((7, 3, 3))
    P = M @ np.swapaxes(M, -1, -2) + np.eye(3)
    H = rng.standard_normal((7, 2, 3))
    R = np.tile(np.diag([0.5, 0.2]), (7, 1, 1))
    x = rng.standard_normal((7, 3))
    nu = rng.standard_normal((7, 2))
    out = joseph_update(x, P, H, R, nu)
    for i in range(7):
        S = H[i] @ P[i] @ H[i].T + R[i]
        K = P[i] @ H[i].T @ np.linalg.inv(S)
        np.testing.assert_allclose(out.x[i], x[i] + K @ nu[i])
        np.testing.assert_allclose(out.P[i], P[i] - K @ S @ K.T, atol=1e-10)
        np.testing.assert_allclose(
            gaussian_logpdf(nu[i], S), stats.multivariate_normal(np.zeros(2), S).logpdf(nu[i])
        )


# ------------------------------------------------------------------ beacon particle filter


def test_mardia_skewness_equals_the_pairwise_sum() -> None:
    """The O(B d³) tensor form of b₁ equals Mardia's Σ_ij w_i w_j (d_iᵀ S⁻¹ d_j)³ and b₂ equals
    Σ_i w_i (d_iᵀ S⁻¹ d_i)², on a skewed weighted cloud."""
    rng = np.random.default_rng(11)
    p = rng.standard_normal((300, 2)) @ np.array([[2.0, 0.3], [0.0, 0.5]])
    p[:, 0] += p[:, 1] ** 2
    lw = rng.standard_normal(300)
    w = np.exp(lw - lw.max())
    w /= w.sum()
    m = w @ p
    d = p - m
    S = (w[:, None] * d).T @ d
    G = d @ np.linalg.inv(S) @ d.T
    res = mardia_test(p, lw)
    assert res.skewness == pytest.approx(float(w @ G**3 @ w), rel=1e-10)
    assert res.kurtosis == pytest.approx(float(w @ np.diag(G) ** 2), rel=1e-10)


def test_mardia_false_rejection_rate_matches_its_level() -> None:
    """On 300 Gaussian clouds of 200 points, each statistic rejects at α = 0.05 about 5 % of the
    time. The count is binomial(300, p); it is tested inside [3, 33] (p = 0.05 puts 1e-4 outside;
    Mardia's asymptotics at n = 200 are slightly conservative for kurtosis, hence the low end)."""
    rng = np.random.default_rng(5)
    C = np.array([[4.0, 1.5], [1.5, 1.0]])
    L = np.linalg.cholesky(C)
    p_s, p_k = [], []
    for _ in range(300):  # 300 independent test samples (not particles)
        res = mardia_test(rng.standard_normal((200, 2)) @ L.T)
        p_s.append(res.p_skewness)
        p_k.append(res.p_kurtosis)
    for p in (np.array(p_s), np.array(p_k)):
        assert 3 <= int((p < 0.05).sum()) <= 33


def test_ring_is_not_converged_and_gaussian_blob_is(rng: np.random.Generator) -> None:
    pts, lw = ring_init(np.array([1.0, 2.0]), 10.0, 0.5, 500, rng)
    assert mardia_test(pts, lw).p_kurtosis < 1e-6
    assert not beacon_converged(pts, lw, 0.05)
    blob = rng.standard_normal((500, 2)) * [0.5, 0.3] + [4.0, 4.0]
    assert single_cluster(blob, np.zeros(500))
    two = np.concatenate([blob, blob + np.array([6.0, 0.0])])
    assert not single_cluster(two, np.zeros(1000))


def test_beacon_filter_localises_a_beacon_from_known_poses(rng: np.random.Generator) -> None:
    """Ranges (σ 0.2 m) from a circle of sensor positions: the cloud converges and its mean is
    within 4 of its own standard deviations (and 0.5 m) of the beacon."""
    from slamkit.filtering.beacon_pf import resample_regularized
    from slamkit.filtering.common import weighted_mean_cov

    beacon = np.array([3.0, -2.0])
    a = np.linspace(0, 2 * np.pi, 60)
    sensors = np.column_stack([8 * np.cos(a), 8 * np.sin(a)])
    r = np.linalg.norm(sensors - beacon, axis=1) + 0.2 * rng.standard_normal(60)
    pts, lw = ring_init(sensors[0], r[0], 0.2, 500, rng)
    for j in range(1, 60):
        lw, _ = update_ranges(pts, lw, sensors[j], r[j], 0.04)
        pts, lw = resample_regularized(pts, lw, 0.5, 1.0, rng)
    mean, cov = weighted_mean_cov(pts, lw, axis=0)
    err = mean - beacon
    assert np.linalg.norm(err) < 0.5
    assert float(err @ np.linalg.solve(cov, err)) < 16.0


def test_refine_beacon_finds_the_mirror_basin_and_reports_the_gap(rng: np.random.Generator) -> None:
    """Ranges from a straight path cannot tell a beacon from its mirror image (gap ≈ 0); from an
    L-shaped path they can, and a start on the wrong side still ends at the true beacon."""
    from slamkit.filtering.beacon_pf import mirror_point, refine_beacon

    beacon = np.array([4.0, 3.0])
    line = np.column_stack([np.linspace(-5, 5, 40), np.zeros(40)])
    r = np.linalg.norm(line - beacon, axis=1) + 0.05 * rng.standard_normal(40)
    fit = refine_beacon(line, r, 0.05**2, [4.2, -2.8])
    np.testing.assert_allclose(mirror_point(line, beacon), [4.0, -3.0], atol=1e-9)
    assert fit.gap < 1.0  # the data cannot decide
    ell = np.concatenate([line, np.column_stack([np.full(20, 5.0), np.linspace(0, 8, 20)])])
    r = np.linalg.norm(ell - beacon, axis=1) + 0.05 * rng.standard_normal(60)
    fit = refine_beacon(ell, r, 0.05**2, [4.2, -2.8])  # started in the wrong basin
    assert np.linalg.norm(fit.state - beacon) < 0.1
    assert fit.gap > 100.0
    err = fit.state - beacon
    assert float(err @ np.linalg.solve(fit.cov, err)) < 13.8  # χ²₂ 0.999


def test_refine_beacon_with_bias_is_the_linear_least_squares_at_the_optimum(
    rng: np.random.Generator,
) -> None:
    """With a bias column the Gauss-Newton fit recovers (m, b) from ranges all round the beacon
    (noise-free: exactly), and its covariance is (JᵀWJ + prior)⁻¹ at the optimum."""
    from slamkit.filtering.beacon_pf import refine_beacon

    beacon, b = np.array([1.0, -2.0]), 2.5
    a = np.linspace(0, 2 * np.pi, 30, endpoint=False)
    s = np.column_stack([10 * np.cos(a), 6 * np.sin(a)])
    r = np.linalg.norm(s - beacon, axis=1) + b
    fit = refine_beacon(s, r, 0.25, np.add(beacon, (1.5, 1.0)), bias_sigma=3.0)
    np.testing.assert_allclose(fit.state, [*beacon, b], atol=5e-3)  # the prior pulls b by ~2e-3
    d = beacon - s
    J = np.column_stack([d / np.linalg.norm(d, axis=1)[:, None], np.ones(30)])
    info = J.T @ J / 0.25 + np.diag([0, 0, 1 / 9])
    np.testing.assert_allclose(fit.cov, np.linalg.inv(info), rtol=1e-3)


# ------------------------------------------------------------------ the filter on simulated runs


def _nees(log: Log, poses: FloatArray, covs: FloatArray) -> FloatArray:
    assert log.truth is not None
    e = pose_residual(poses, log.truth.poses)
    return np.einsum("ki,kij,kj->k", e, np.linalg.inv(covs), e)


def test_ekf_bearing_range_anees_inside_chi2_bounds() -> None:
    """ANEES of the pose over M = 50 seeded runs (150 steps) on a benign world.

    Per step the bounds χ²_{150}(0.025)/50, χ²_{150}(0.975)/50 = [2.36, 3.72] hold with
    probability 0.95 for a consistent filter; steps are correlated, so the test asks that the
    time-averaged ANEES is inside them and that at least 75 % of the steps are (a consistent
    filter fails the latter with probability well below 1 %)."""
    M = 50
    nees = np.empty((M, 150))
    for m in range(M):  # Monte Carlo runs
        log = small_world(np.random.default_rng(100 + m))
        est = run_ekf(log, np.random.default_rng(m))
        assert est.pose_covariances is not None
        nees[m] = _nees(log, est.poses, est.pose_covariances)[1:]
    anees = nees.mean(0)
    lo, hi = stats.chi2.ppf([0.025, 0.975], M * 3) / M
    assert lo <= anees.mean() <= hi
    assert ((anees >= lo) & (anees <= hi)).mean() >= 0.75


def test_ekf_bearing_range_maps_the_world() -> None:
    log = small_world(np.random.default_rng(7))
    est = run_ekf(log, np.random.default_rng(0))
    assert log.truth is not None
    err = np.linalg.norm(est.poses[:, :2] - log.truth.poses[:, :2], axis=1)
    assert err.max() < 0.5
    for i, m in est.landmarks.items():
        d = m - log.truth.landmarks[i]
        assert float(d @ np.linalg.solve(est.landmark_covariances[i], d)) < 20.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [8, 9, 10, 11])
def test_ekf_range_only_initialises_beacons_and_tracks(seed: int) -> None:
    """Range-only run on the circle (σ_r 0.1 m, 300 steps): every beacon converges and enters the
    state, the trajectory stays within 0.5 m of the truth and the map within 0.5 m.

    Before the mirror test of :func:`refine_beacon` three of these four seeds failed (pose
    errors 3-5.5 m): after a short arc a beacon's cloud collapsed onto the mirror image of the
    beacon across the path and passed Mardia's test there (measured: beacon 4 of seed 8 entered
    5.1 m off with σ 0.14 m)."""
    log = small_world(np.random.default_rng(seed), steps=300, range_only=True)
    est = run_ekf(log, np.random.default_rng(1), EKFConfig())
    assert log.truth is not None
    assert est.params["beacons_not_converged"] == []
    assert sorted(est.landmarks) == [0, 1, 2, 3, 4]
    err = np.linalg.norm(est.poses[:, :2] - log.truth.poses[:, :2], axis=1)
    assert err.max() < 0.5
    for i, m in est.landmarks.items():
        assert np.linalg.norm(m - log.truth.landmarks[i]) < 0.5


def test_ekf_rejects_unknown_association() -> None:
    from slamkit.errors import EstimatorError

    log = small_world(np.random.default_rng(9), steps=5)
    m = log.measurements
    bad = Measurements(m.pose_index, np.full(len(m), -1), m.range, m.bearing, m.time)
    with pytest.raises(EstimatorError, match="known data association"):
        run_ekf(log.replace(measurements=bad), np.random.default_rng(0))


# ------------------------------------------------------------------ range scale (ranges read long)


def test_update_ranges_with_scale_is_the_update_on_the_implied_distance(
    rng: np.random.Generator,
) -> None:
    """``r = a d + b + ε`` with σ² is ``(r − b)/a = d + ε/a`` with σ²/a²: the same normalised
    weights, and a predictive density larger by the Jacobian ``a`` (log-likelihood + log a)."""
    a, b, var = 1.07, 0.3, 0.3
    pts = rng.standard_normal((4, 50, 2)) * 5.0
    lw = rng.standard_normal((4, 50))
    s = rng.standard_normal((4, 2))
    r = np.array([3.0, 5.5, 7.0, 2.0])
    lw1, ll1 = update_ranges(pts, lw, s, r, var, b, scale=a)
    lw2, ll2 = update_ranges(pts, lw, s, (r - b) / a, var / a**2)
    np.testing.assert_allclose(lw1, lw2, atol=1e-10)
    np.testing.assert_allclose(ll1, ll2 - np.log(a), atol=1e-10)


def test_ring_init_with_scale_divides_the_radii() -> None:
    s = np.array([1.0, -2.0])
    p1, _ = ring_init(s, 10.0, 0.5, 200, np.random.default_rng(3), bias=0.4, scale=1.07)
    p0, _ = ring_init(s, 10.0, 0.5, 200, np.random.default_rng(3), bias=0.4)
    np.testing.assert_allclose(
        np.linalg.norm(p1 - s, axis=1), np.linalg.norm(p0 - s, axis=1) / 1.07, rtol=1e-12
    )


def _scaled_ranges(log: Log, a: float) -> Log:
    m = log.measurements
    return log.replace(
        measurements=Measurements(m.pose_index, m.landmark_id, a * m.range, m.bearing, m.time)
    )


@pytest.mark.parametrize("seed", [10, 12])
def test_ekf_range_scale_maps_ranges_that_read_long(seed: int) -> None:
    """Range-only circle with every range 7 % long (the CMU Plaza sensor's scale, σ 0.107 m):
    with ``range_scale=1.07`` the trajectory and every beacon stay within 0.5 m (the bounds of
    the unscaled test above), and the map is better than when the filter ignores the scale
    (measured on seeds 8-12: max beacon error 0.08-0.19 m with the scale, 0.41-0.95 m without)."""
    log = _scaled_ranges(small_world(np.random.default_rng(seed), steps=300, range_only=True), 1.07)
    assert log.truth is not None
    worst = {}
    for a in (1.0, 1.07):
        est = run_ekf(log, np.random.default_rng(1), EKFConfig(range_scale=a, range_sigma=0.107))
        worst[a] = max(np.linalg.norm(m - log.truth.landmarks[i]) for i, m in est.landmarks.items())
        if a == 1.07:
            assert est.params["beacons_not_converged"] == []
            err = np.linalg.norm(est.poses[:, :2] - log.truth.poses[:, :2], axis=1)
            assert err.max() < 0.5
            assert worst[a] < 0.5
    assert worst[1.07] < worst[1.0]


def test_ro_fastslam_range_scale_tracks_ranges_that_read_long() -> None:
    """The same long ranges through range-only FastSLAM (50 path particles, 100 per beacon):
    mean pose error below 0.2 m with the scale (measured 0.07-0.14 m on seeds 8-12; without it
    0.21-0.41 m), and below the run that ignores the scale on the same random numbers."""
    from slamkit.filtering.ro_fastslam import ROFastSLAMConfig, run_ro_fastslam

    log = _scaled_ranges(small_world(np.random.default_rng(11), steps=300, range_only=True), 1.07)
    assert log.truth is not None
    mean_err = {}
    for a in (1.0, 1.07):
        cfg = ROFastSLAMConfig(particles=50, beacon_points=100, range_scale=a, range_sigma=0.107)
        est = run_ro_fastslam(log, np.random.default_rng(1), cfg)
        mean_err[a] = float(
            np.linalg.norm(est.poses[:, :2] - log.truth.poses[:, :2], axis=1).mean()
        )
    assert mean_err[1.07] < 0.2
    assert mean_err[1.07] < mean_err[1.0]


def test_range_scale_must_be_positive() -> None:
    from slamkit.errors import EstimatorError

    with pytest.raises(EstimatorError, match="range_scale"):
        EKFConfig(range_scale=0.0)


def test_ro_fastslam_heading_bias_follows_a_gyro_drift() -> None:
    """Range-only circle whose odometry under-reads ω by γ = 0.05 rad/s: with a per-particle
    heading-rate bias (prior σ 0.1 rad/s) the weighted estimate of γ lands in (0.01, 0.1) and the
    mean pose error is below 0.8 × that of the filter without it (measured on seeds 8-11 with these
    random numbers: γ̂ 0.017-0.044, error ratio 0.16-0.79)."""
    from slamkit.filtering.ro_fastslam import ROFastSLAMConfig, run_ro_fastslam

    log = small_world(np.random.default_rng(9), steps=300, range_only=True)
    assert log.truth is not None
    controls = log.controls.copy()
    controls[:, 1] -= 0.05
    drifting = log.replace(controls=controls)
    err = {}
    for hb in (0.0, 0.1):
        cfg = ROFastSLAMConfig(particles=50, beacon_points=100, heading_bias_sigma=hb)
        est = run_ro_fastslam(drifting, np.random.default_rng(1), cfg)
        err[hb] = float(np.linalg.norm(est.poses[:, :2] - log.truth.poses[:, :2], axis=1).mean())
        if hb > 0:
            assert 0.01 < est.params["heading_bias_estimate"] < 0.1
        else:
            assert "heading_bias_estimate" not in est.params
    assert err[0.1] < 0.8 * err[0.0]


def test_innovation_stats_closed_form() -> None:
    """One 2-D innovation: NIS, −log p and the component sums by hand."""
    from slamkit.filtering.ekf import InnovationStats

    s = InnovationStats()
    nu, S = np.array([0.3, -0.1]), np.diag([0.04, 0.01])
    s.add(nu, S)
    d = s.to_dict()
    q = 0.3**2 / 0.04 + 0.1**2 / 0.01
    assert d["nis_per_dof"] == pytest.approx(q / 2)
    assert d["nll_per_update"] == pytest.approx(0.5 * (q + np.log((2 * np.pi) ** 2 * 0.04 * 0.01)))
    assert d["range_innovation_mean"] == pytest.approx(0.3)
    assert d["bearing_innovation_rms"] == pytest.approx(0.1)
    assert InnovationStats().to_dict()["nis_per_dof"] is None


def test_ekf_innovations_are_chi2_and_the_true_noise_has_the_highest_likelihood() -> None:
    """Seeded Monte Carlo, M = 20 runs of the benign world with known association.

    A consistent filter's innovations are white with covariance S, so the NIS summed over all
    D = 29 800 innovation components is χ²_D: its mean per component lies in
    χ²_D(0.0005)/D .. χ²_D(0.9995)/D (a consistent filter fails this with probability 0.001).
    With the measurement σ doubled the mean falls below 0.5, and the filter's negative
    log-likelihood of the data is lowest at the true σ (against σ/2 and 2σ)."""
    totals: dict[float, list[float]] = {}
    for scale in (0.5, 1.0, 2.0):
        nis = dof = nll = 0.0
        for m in range(20):  # Monte Carlo runs
            log = small_world(np.random.default_rng(300 + m))
            cfg = EKFConfig(range_sigma=0.1 * scale, bearing_sigma=0.02 * scale)
            d = run_ekf(log, np.random.default_rng(m), cfg).params["innovations"]
            nis += d["nis_per_dof"] * 2 * d["updates"]
            dof += 2 * d["updates"]
            nll += d["nll_per_update"] * d["updates"]
        totals[scale] = [nis / dof, dof, nll]
    mean, D, _ = totals[1.0]
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], D) / D
    assert lo <= mean <= hi
    assert totals[2.0][0] < 0.5
    assert totals[1.0][2] < min(totals[0.5][2], totals[2.0][2])

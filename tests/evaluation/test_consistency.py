"""NEES, ANEES, consistency index and particle covariances: closed forms, equivalences and seeded
Monte Carlo with stated false-alarm rates (docs/evaluation.md, Herranz et al. 2016, eqs. 25-27)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binom, chi2

from slamkit.errors import EvaluationError
from slamkit.evaluation import (
    anees,
    body_to_world_covariance,
    chi2_bounds,
    consistency_index,
    covariance_status,
    evaluate,
    evaluate_runs,
    nees,
    weighted_covariance,
)
from slamkit.geometry import compose, pose_residual, wrap
from slamkit.types import Estimate, Truth

#: False-alarm rate of every two-sided χ² check below.
ALPHA_TEST = 1e-6


def random_spd(rng: np.random.Generator, n: int, size: int) -> np.ndarray:
    A = rng.normal(size=(size, n, n))
    return A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(n)


def sample(rng: np.random.Generator, P: np.ndarray) -> np.ndarray:
    """One draw from N(0, P_k) per matrix of the stack."""
    L = np.linalg.cholesky(P)
    return (L @ rng.normal(size=(*P.shape[:-1], 1)))[..., 0]


def chi2_mean_interval(count: int, dof: int, alpha: float = ALPHA_TEST) -> tuple[float, float]:
    """Interval of the mean of ``count`` independent χ²_dof variables (exact: χ²_{count·dof})."""
    k = count * dof
    return chi2.ppf(alpha / 2, k) / count, chi2.ppf(1 - alpha / 2, k) / count


def test_anees_bounds_for_50_runs_of_3_dof() -> None:
    lo, hi = chi2_bounds(50, 3, 0.05)
    assert (round(lo, 3), round(hi, 3)) == (2.360, 3.716)
    with pytest.raises(EvaluationError):
        chi2_bounds(0, 3)


def test_consistency_index_closed_form() -> None:
    # CI = D² / χ²_{r,0.95}; χ²_{3,0.95} = 7.8147, χ²_{2,0.95} = 5.9915
    ci = consistency_index([7.814727903251178, 5.991464547107979 / 2], [3, 2])
    np.testing.assert_allclose(ci, [1.0, 0.5], rtol=1e-12)


@pytest.mark.parametrize("n", [2, 3])
def test_nees_of_draws_from_the_covariance_averages_to_the_dimension(n: int) -> None:
    # ε_k ~ χ²_n exactly, so Σ ε_k ~ χ²_{Nn}: the mean lies in the interval below except with
    # probability ALPHA_TEST (about ±4.9 σ, σ = sqrt(2n/N) ≈ 0.011-0.014 here).
    rng = np.random.default_rng(10 + n)
    N = 40_000
    P = random_spd(rng, n, N)
    r = nees(sample(rng, P), P)
    assert r.valid.all()
    lo, hi = chi2_mean_interval(N, n)
    assert lo < r.values.mean() < hi
    assert abs(r.values.mean() - n) < 5 * np.sqrt(2 * n / N)


def test_nees_vectorised_equals_reference_loop() -> None:
    rng = np.random.default_rng(20)
    P = random_spd(rng, 3, 50)
    e = rng.normal(size=(50, 3))
    ref = np.array([ek @ np.linalg.inv(Pk) @ ek for ek, Pk in zip(e, P, strict=True)])
    np.testing.assert_allclose(nees(e, P).values, ref, rtol=1e-10)


def test_covariance_status() -> None:
    P = np.stack([np.eye(3), np.zeros((3, 3)), np.full((3, 3), np.nan), np.diag([1, 1, -1.0])])
    assert covariance_status(P).tolist() == [0, 2, 1, 2]


def consistent_runs(rng: np.random.Generator, M: int, K: int, scale: float = 1.0):
    """M estimates of one true trajectory whose errors are drawn from their own covariances
    (``scale`` < 1: the reported covariance is ``scale`` times the true one, i.e. optimistic)."""
    inc = np.column_stack([np.full(K - 1, 1.0), np.zeros(K - 1), rng.normal(0, 0.3, K - 1)])
    x = [np.zeros(3)]
    for u in inc:
        x.append(compose(x[-1], u))
    true = np.array(x)
    P = random_spd(rng, 3, K) * 0.01
    truth = Truth(np.arange(K, dtype=float), true)
    runs = []
    for _ in range(M):
        err = sample(rng, P)
        est = true + err
        est[:, 2] = wrap(est[:, 2])
        runs.append(Estimate(np.arange(K, dtype=float), est, "mc", pose_covariances=P * scale))
    return truth, runs


def test_anees_over_monte_carlo_runs_is_inside_the_bounds() -> None:
    rng = np.random.default_rng(30)
    M, K = 50, 100
    truth, runs = consistent_runs(rng, M, K)
    summary, per_run = evaluate_runs(runs, truth, alignment="none")
    stack = np.stack([r.series.nees for r in per_run])
    a = anees(stack)
    lo, hi = chi2_bounds(M, 3)
    inside = np.mean((a >= lo) & (a <= hi))
    # each step is inside with probability 0.95 independently: below 0.85 has probability
    # binom.cdf(84, 100, 0.95) ≈ 3e-5
    assert binom.cdf(84, K, 0.95) < 1e-4
    assert inside >= 0.85
    assert summary.anees_runs == M
    assert (summary.anees_lo, summary.anees_hi) == pytest.approx((lo, hi))
    assert summary.anees == pytest.approx(a.mean())
    assert summary.anees_frac_inside == pytest.approx(inside)
    # the time mean of the ANEES is a mean of M·K independent χ²_3
    assert chi2_mean_interval(M * K, 3)[0] < summary.anees < chi2_mean_interval(M * K, 3)[1]


def test_optimistic_covariance_is_detected() -> None:
    rng = np.random.default_rng(31)
    truth, runs = consistent_runs(rng, 20, 60, scale=0.25)  # reported P four times too small
    summary, _ = evaluate_runs(runs, truth, alignment="none")
    lo, hi = chi2_mean_interval(20 * 60, 3)
    assert 4 * lo < summary.anees < 4 * hi  # ANEES ≈ 12, far above the [2.2, 3.9] band
    assert summary.anees_frac_inside < 0.2
    assert summary.ci_mean > 1.0  # optimistic (Herranz et al. 2016, eq. 27): 12 / 7.81 ≈ 1.5


def test_anees_refuses_missing_values() -> None:
    a = np.ones((3, 4))
    a[1, 2] = np.nan
    with pytest.raises(EvaluationError, match="run 1, step 2"):
        anees(a)
    with pytest.raises(EvaluationError, match=r"\(M, K\)"):
        anees(np.ones(4))


# --------------------------------------------------------------------------------------------
# weighted particle covariance


def test_weighted_covariance_equals_repeated_particles() -> None:
    rng = np.random.default_rng(40)
    x = rng.normal(size=(30, 3))
    x[:, 2] = wrap(np.pi + 0.3 * x[:, 2])  # headings straddle ±π
    counts = rng.integers(1, 5, 30)
    mean_w, cov_w = weighted_covariance(x, np.log(counts) - 17.0)  # log weights shifted
    mean_r, cov_r = weighted_covariance(np.repeat(x, counts, 0), np.zeros(counts.sum()))
    np.testing.assert_allclose(mean_w, mean_r, atol=1e-12)
    np.testing.assert_allclose(cov_w, cov_r, atol=1e-12)


def test_weighted_covariance_handles_heading_on_the_circle() -> None:
    # particles drawn from N(μ, P) with μ's heading at π - 0.05: a naive mean of the wrapped
    # numbers would land near 0. Sample-covariance error per entry has std
    # sqrt((P_ii P_jj + P_ij²)/N); 6 σ gives a false-alarm rate below 1e-8 per entry.
    rng = np.random.default_rng(41)
    N = 100_000
    mu = np.array([2.0, -1.0, np.pi - 0.05])
    P = np.array([[0.5, 0.1, 0.01], [0.1, 0.3, 0.0], [0.01, 0.0, 0.01]])
    x = mu + rng.multivariate_normal(np.zeros(3), P, N)
    x[:, 2] = wrap(x[:, 2])
    mean, cov = weighted_covariance(x, np.zeros(N))
    se_mean = np.sqrt(np.diag(P) / N)
    assert np.all(np.abs(pose_residual(mean, mu)) < 6 * se_mean)
    se_cov = np.sqrt((np.outer(np.diag(P), np.diag(P)) + P**2) / N)
    assert np.all(np.abs(cov - P) < 6 * se_cov)
    with pytest.raises(EvaluationError):
        weighted_covariance(x[:, :2], np.zeros(3))


# --------------------------------------------------------------------------------------------
# GTSAM marginals are in the body frame


def test_gtsam_marginals_rotated_to_the_world_frame() -> None:
    gtsam = pytest.importorskip("gtsam")
    rng = np.random.default_rng(50)
    theta = 1.1
    sig = np.array([0.3, 0.02, 0.01])
    graph = gtsam.NonlinearFactorGraph()
    graph.add(
        gtsam.PriorFactorPose2(
            0, gtsam.Pose2(4.0, 5.0, theta), gtsam.noiseModel.Diagonal.Sigmas(sig)
        )
    )
    values = gtsam.Values()
    values.insert(0, gtsam.Pose2(4.0, 5.0, theta))
    body = gtsam.Marginals(graph, values).marginalCovariance(0)
    np.testing.assert_allclose(body, np.diag(sig**2), atol=1e-12)  # local coordinates
    pose = np.array([4.0, 5.0, theta])
    world = body_to_world_covariance(pose, body)
    # the long axis (σ = 0.3 along the robot's x) points along the heading in the world
    _, V = np.linalg.eigh(world[:2, :2])
    assert abs(abs(V[:, -1] @ [np.cos(theta), np.sin(theta)]) - 1) < 1e-9

    # draws through GTSAM's own retraction have world-frame NEES ≈ 3 with the rotated P
    # (first order; σ small, so the check is the χ² one at ALPHA_TEST, to within 2 %)
    N = 20_000
    p0 = gtsam.Pose2(*pose)
    xi = rng.normal(size=(N, 3)) * sig
    draws = np.array([[q.x(), q.y(), q.theta()] for q in (p0.retract(v) for v in xi)])
    e = pose_residual(draws, pose)
    r_world = nees(e, np.broadcast_to(world, (N, 3, 3)))
    r_body = nees(e, np.broadcast_to(body, (N, 3, 3)))
    lo, hi = chi2_mean_interval(N, 3)
    assert 0.98 * lo < r_world.values.mean() < 1.02 * hi
    assert r_body.values.mean() > 10 * hi  # unrotated, the test fails loudly

    est = Estimate(np.zeros(1), pose[None], "sam", pose_covariances=world[None])
    m = evaluate(est, Truth(np.zeros(1), pose[None] + [0.3, 0.0, 0.0]), alignment="none")
    expected = nees(np.array([[0.3, 0.0, 0.0]]), world[None]).values[0]
    assert m.nees_mean == pytest.approx(expected)

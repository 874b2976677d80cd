"""Scaled unscented transform: closed forms (linear maps, x²), angle handling, square roots."""

from __future__ import annotations

import numpy as np
import pytest

from slamkit.errors import EstimatorError
from slamkit.filtering.unscented import (
    matrix_sqrt,
    sigma_points,
    sigma_weights,
    unscented_mean,
    unscented_transform,
)


@pytest.mark.parametrize(
    ("alpha", "beta", "kappa"), [(1.0, 2.0, 0.0), (0.5, 2.0, 1.0), (1e-3, 0.0, 0.0)]
)
def test_weights_sum_to_one(alpha: float, beta: float, kappa: float) -> None:
    w = sigma_weights(4, alpha, beta, kappa)
    assert w.wm.sum() == pytest.approx(1.0)
    assert w.wc.sum() == pytest.approx(1.0 + 1.0 - alpha**2 + beta)
    assert w.gamma**2 == pytest.approx(4 + w.lam)


@pytest.mark.parametrize(
    ("alpha", "beta", "kappa"), [(1.0, 2.0, 0.0), (0.3, 2.0, 0.0), (1.0, 0.0, 2.0)]
)
def test_exact_for_linear_maps(
    rng: np.random.Generator, alpha: float, beta: float, kappa: float
) -> None:
    """y = A x + b: the UT gives A m + b, A P Aᵀ and P Aᵀ exactly (stack of 5 Gaussians)."""
    n, d = 3, 2
    m = rng.normal(size=(5, n))
    B = rng.normal(size=(5, n, n))
    P = B @ np.swapaxes(B, -1, -2) + 0.1 * np.eye(n)
    A = rng.normal(size=(d, n))
    b = rng.normal(size=d)
    w = sigma_weights(n, alpha, beta, kappa)
    y, Pyy, Pxy = unscented_transform(lambda X: X @ A.T + b, m, P, w)
    # the β term only adds (1 − α² + β)·0 at the centre for a linear map
    np.testing.assert_allclose(y, m @ A.T + b, atol=1e-10)
    np.testing.assert_allclose(Pyy, A @ P @ A.T, atol=1e-9)
    np.testing.assert_allclose(Pxy, P @ A.T, atol=1e-9)


def test_square_matches_closed_form() -> None:
    """x ~ N(μ, σ²), y = x²: E y = μ² + σ², Var y = 4μ²σ² + 2σ⁴; the UT with α = 1, κ = 3 − n,
    β = 0 matches the Gaussian kurtosis and is exact for both."""
    mu, sig = 1.7, 0.6
    w = sigma_weights(1, 1.0, 0.0, 2.0)
    y, Pyy, _ = unscented_transform(lambda X: X**2, np.array([mu]), np.array([[sig**2]]), w)
    assert y[0] == pytest.approx(mu**2 + sig**2, rel=1e-12)
    assert Pyy[0, 0] == pytest.approx(4 * mu**2 * sig**2 + 2 * sig**4, rel=1e-12)


def test_polar_to_cartesian_mean_closed_form() -> None:
    """(r, θ) with θ ~ N(0, s²), r fixed: E[r cos θ] = r e^{−s²/2}. The UT (α = 1, κ = 2) is
    accurate to the fourth order in s: the error is below s⁶ r."""
    r, s = 10.0, 0.2
    w = sigma_weights(1, 1.0, 0.0, 2.0)
    y, _, _ = unscented_transform(
        lambda X: np.concatenate([r * np.cos(X), r * np.sin(X)], -1),
        np.zeros(1),
        np.array([[s**2]]),
        w,
    )
    assert abs(y[0] - r * np.exp(-(s**2) / 2)) < r * s**6
    assert abs(y[1]) < 1e-12


def test_angle_mean_wraps() -> None:
    """Sigma points straddling ±π average near π, not near 0."""
    w = sigma_weights(1, 1.0, 2.0, 0.0)
    X = sigma_points(np.array([np.pi - 0.05]), np.array([[0.2**2]]), w)
    X = (X + np.pi) % (2 * np.pi) - np.pi
    m = unscented_mean(X, w.wm, (0,))
    assert abs(abs(m[0]) - (np.pi - 0.05)) < 1e-2
    assert abs(unscented_mean(X, w.wm)[0]) < 1.0  # the naive mean is wrong


def test_matrix_sqrt_cholesky_and_failure(rng: np.random.Generator) -> None:
    B = rng.normal(size=(4, 3, 3))
    P = B @ np.swapaxes(B, -1, -2) + np.eye(3)
    A = matrix_sqrt(P, "cholesky")
    np.testing.assert_allclose(A @ np.swapaxes(A, -1, -2), P, atol=1e-12)
    P[2] = np.diag([1.0, 0.0, 2.0])  # singular
    with pytest.raises(EstimatorError, match=r"index \(2,\) is not positive definite"):
        matrix_sqrt(P, "cholesky", "test")
    A = matrix_sqrt(P, "clip")
    np.testing.assert_allclose(A @ np.swapaxes(A, -1, -2), P, atol=1e-12)
    P[1] = np.diag([1.0, -1e-3, 2.0])  # slightly indefinite: clipped
    A = matrix_sqrt(P, "clip")
    np.testing.assert_allclose(
        (A @ np.swapaxes(A, -1, -2))[1], np.diag([1.0, 0.0, 2.0]), atol=1e-12
    )


def test_semidefinite_cholesky(rng: np.random.Generator) -> None:
    """``cholesky-psd``: the Cholesky factor of positive definite matrices; a lower-triangular
    root of rank-deficient ones (where ``np.linalg.cholesky`` fails) and of zero."""
    B = rng.normal(size=(20, 5, 5))
    P = B @ np.swapaxes(B, -1, -2) + 0.1 * np.eye(5)
    np.testing.assert_allclose(matrix_sqrt(P, "cholesky-psd"), np.linalg.cholesky(P), atol=1e-12)
    for n, r in ((3, 2), (3, 1), (5, 3), (2, 1)):
        B = rng.normal(size=(20, n, r))
        P = B @ np.swapaxes(B, -1, -2)
        A = matrix_sqrt(P, "cholesky-psd")
        np.testing.assert_allclose(A @ np.swapaxes(A, -1, -2), P, atol=1e-10)
        np.testing.assert_array_equal(np.triu(A, 1), 0.0)
        with pytest.raises(np.linalg.LinAlgError):
            np.linalg.cholesky(P)
    assert not matrix_sqrt(np.zeros((4, 3, 3)), "cholesky-psd").any()
    # the explicit factor (the fallback) is a root of the same rank-deficient matrices
    from slamkit.filtering.unscented import cholesky_psd

    A = cholesky_psd(P)
    np.testing.assert_allclose(A @ np.swapaxes(A, -1, -2), P, atol=1e-10)
    np.testing.assert_allclose(A, matrix_sqrt(P, "cholesky-psd"), atol=1e-5)

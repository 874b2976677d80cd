"""Resampling schemes and log-space weights (slamkit.filtering.resampling)."""

from __future__ import annotations

import numpy as np
import pytest

from slamkit.errors import EstimatorError
from slamkit.filtering.resampling import (
    RESAMPLERS,
    effective_sample_size,
    multinomial_from_uniforms,
    normalize_log_weights,
    resample,
    stratified_from_uniforms,
    systematic_from_uniforms,
)

SCHEMES = sorted(RESAMPLERS)


def _counts(idx: np.ndarray, n: int) -> np.ndarray:
    """Offspring counts per row: (..., N) indices -> (..., N) counts."""
    flat = idx.reshape(-1, idx.shape[-1])
    out = np.zeros((len(flat), n), dtype=np.int64)
    np.add.at(out, (np.arange(len(flat))[:, None], flat), 1)
    return out.reshape(*idx.shape[:-1], n)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_one_hot_weights_copy_that_particle(scheme: str) -> None:
    w = np.zeros(9)
    w[4] = 1.0
    idx = resample(scheme, w, np.random.default_rng(0))  # type: ignore[arg-type]
    assert idx.shape == (9,)
    assert (idx == 4).all()


@pytest.mark.parametrize("scheme", SCHEMES)
def test_unbiased_offspring_counts(scheme: str) -> None:
    """E[count_i] = N w_i. M = 4000 resamplings in one batched call; each count's variance is at
    most N w (1 − w) (the multinomial's, the largest of the four schemes), so the mean is tested
    against 5 of its standard deviations: false-alarm rate < 1e-5 over the 8 weights."""
    rng = np.random.default_rng(1)
    n, M = 8, 4000
    w = rng.random(n) ** 2
    w /= w.sum()
    idx = resample(scheme, np.tile(w, (M, 1)), rng)  # type: ignore[arg-type]
    mean = _counts(idx, n).mean(0)
    sd = np.sqrt(n * w * (1 - w) / M)
    assert np.all(np.abs(mean - n * w) <= 5 * sd + 1e-12)


@pytest.mark.parametrize("scheme", ["systematic", "residual", "stratified"])
def test_low_variance_schemes_keep_the_integer_part(scheme: str) -> None:
    """Systematic: every count is floor(N w) or ceil(N w). Residual: at least floor(N w).
    Stratified: within floor(N w) − 1 … ceil(N w) + 1."""
    rng = np.random.default_rng(2)
    n = 50
    w = rng.random((200, n)) ** 3
    w /= w.sum(-1, keepdims=True)
    c = _counts(resample(scheme, w, rng), n)  # type: ignore[arg-type]
    lo, hi = np.floor(n * w), np.ceil(n * w)
    if scheme == "systematic":
        assert ((c >= lo) & (c <= hi)).all()
    elif scheme == "residual":
        assert (c >= lo).all()
    else:
        assert ((c >= lo - 1) & (c <= hi + 1)).all()
    assert (c.sum(-1) == n).all()


def test_batched_equals_row_loop_on_same_uniforms() -> None:
    rng = np.random.default_rng(3)
    w = rng.random((5, 4, 30))
    u_sys = rng.random((5, 4))
    u_str = rng.random((5, 4, 30))
    batch_sys = systematic_from_uniforms(w, u_sys)
    batch_str = stratified_from_uniforms(w, u_str)
    batch_mul = multinomial_from_uniforms(w, np.sort(u_str, -1))
    for i in range(5):
        for j in range(4):
            assert (systematic_from_uniforms(w[i, j], u_sys[i, j]) == batch_sys[i, j]).all()
            assert (stratified_from_uniforms(w[i, j], u_str[i, j]) == batch_str[i, j]).all()
            cdf = np.cumsum(w[i, j]) / w[i, j].sum()
            ref = np.searchsorted(cdf, np.sort(u_str[i, j]), side="right")
            assert (np.minimum(ref, 29) == batch_mul[i, j]).all()


def test_log_weights_and_effective_sample_size() -> None:
    lw = np.array([1e4, 1e4 + np.log(3.0), -np.inf])
    nl = normalize_log_weights(lw)
    np.testing.assert_allclose(np.exp(nl), [0.25, 0.75, 0.0])
    np.testing.assert_allclose(effective_sample_size(lw), 1 / (0.25**2 + 0.75**2))
    assert effective_sample_size(np.zeros(17)) == pytest.approx(17)
    with pytest.raises(EstimatorError, match="zero"):
        normalize_log_weights(np.full(3, -np.inf))
    with pytest.raises(EstimatorError, match="unknown resampling"):
        resample("bogus", np.ones(3), np.random.default_rng(0))  # type: ignore[arg-type]

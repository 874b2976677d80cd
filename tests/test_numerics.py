"""The numerical helpers every family shares (slamkit.numerics)."""

from __future__ import annotations

import numpy as np

from slamkit import numerics
from slamkit.filtering import resampling
from slamkit.numerics import logsumexp
from slamkit.topological import hmm


def test_logsumexp_is_the_log_of_the_sum_and_minus_inf_for_an_all_zero_row() -> None:
    """Rows of an ``(R, N)`` array: ``log Σ exp`` equals scipy's at magnitudes where the plain
    sum overflows, and a row of ``−inf`` weights gives ``−inf`` without a warning (the guard: the
    shift by the row's maximum would compute ``−inf − (−inf)`` = NaN)."""
    from scipy.special import logsumexp as scipy_logsumexp

    lw = np.array([[1e4, 1e4 + np.log(3.0), -np.inf], [-5.0, 2.0, 0.5], [-np.inf] * 3])
    with np.errstate(all="raise"):
        out = logsumexp(lw)
    np.testing.assert_allclose(out[:2], scipy_logsumexp(lw[:2], axis=-1), rtol=1e-15)
    np.testing.assert_allclose(out[0], 1e4 + np.log(4.0), rtol=1e-15)
    assert out[2] == -np.inf


def test_logsumexp_over_any_axis_or_all_elements_is_the_log_of_the_sum() -> None:
    """Closed form on probabilities with zeros: over each axis of a ``(2, 3)`` array, and over
    all of it with ``axis=None``, ``exp`` of the result is the plain sum (a zero is ``−inf``)."""
    p = np.array([[0.1, 0.0, 0.3], [0.0, 0.0, 0.6]])
    with np.errstate(divide="ignore"):
        lp = np.log(p)
    for axis in (0, 1, -1):
        np.testing.assert_allclose(np.exp(logsumexp(lp, axis=axis)), p.sum(axis), rtol=1e-15)
    total = logsumexp(lp, axis=None)
    assert np.ndim(total) == 0 and np.isclose(np.exp(total), 1.0, rtol=1e-15)
    assert logsumexp(np.array([-np.inf, -np.inf])) == -np.inf


def test_the_filters_and_the_hmms_use_the_one_logsumexp() -> None:
    """The names the particle filters' and the HMMs' modules offer are this one function, not
    copies that could drift apart."""
    assert resampling.logsumexp is numerics.logsumexp
    assert hmm.logsumexp is numerics.logsumexp

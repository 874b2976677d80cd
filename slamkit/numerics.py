"""Numerical helpers below every family of estimators (filters, topological HMMs, evaluation):
plain numpy, importing nothing else of slamkit, so any module may use them."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["logsumexp"]


def logsumexp(a: ArrayLike, axis: int | None = -1) -> NDArray[np.float64]:
    """``log Σ exp(a)`` over ``axis`` (the last by default; all elements with ``None``), shifted
    by the maximum so that it neither overflows nor underflows, and exact for entries of ``−inf``:
    ``−inf`` where every term is (an all-zero set of weights, an impossible HMM path), never NaN.
    Plain numpy: scipy's costs more on the small arrays of a filter step."""
    x = np.asarray(a, dtype=float)
    top = x.max(axis=axis, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        out: NDArray[np.float64] = np.log(np.exp(x - top).sum(axis=axis)) + np.squeeze(
            top, axis=axis
        )
    return out

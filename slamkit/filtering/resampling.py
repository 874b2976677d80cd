"""Resampling schemes and log-space weight helpers, vectorised over leading axes.

Every scheme is a pure function ``(weights, rng) -> indices``: ``weights`` has shape ``(..., N)``
(normalised or not, non-negative), the result ``(..., N)`` holds, for each leading index, the
indices of the ancestors drawn from that row. The leading axes let one call resample many small
filters at once (e.g. the per-beacon particle filters of range-only FastSLAM, ``(N, L, B)``).

Each scheme also has a deterministic form ``*_from_uniforms(weights, u)`` taking the uniform
numbers explicitly, so a reference loop can be fed the same random numbers in the tests.

References
----------
R. Douc, O. Cappé, E. Moulines, "Comparison of resampling schemes for particle filtering",
ISPA 2005 (multinomial, residual, stratified, systematic).
J. S. Liu, R. Chen, "Sequential Monte Carlo methods for dynamic systems", JASA 93, 1998 (N_eff).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray
from slamkit.numerics import logsumexp  # re-exported, and used by the log-weight helpers

__all__ = [
    "RESAMPLERS",
    "ResamplingScheme",
    "effective_sample_size",
    "logsumexp",
    "multinomial",
    "multinomial_from_uniforms",
    "normalize_log_weights",
    "resample",
    "residual",
    "stratified",
    "stratified_from_uniforms",
    "systematic",
    "systematic_from_uniforms",
]

IntArray = NDArray[np.int64]
ResamplingScheme = Literal["multinomial", "systematic", "stratified", "residual"]
RESAMPLING_SCHEMES: tuple[str, ...] = get_args(ResamplingScheme)


def normalize_log_weights(log_w: ArrayLike) -> FloatArray:
    """Log-weights shifted so that ``logsumexp(log_w, axis=-1) == 0`` along the last axis."""
    log_w = np.asarray(log_w, dtype=float)
    total = logsumexp(log_w)
    if not np.isfinite(total).all():
        raise EstimatorError(
            "normalize_log_weights: every weight of a filter is zero (or NaN); "
            "the measurements are incompatible with all particles"
        )
    return log_w - total[..., None]


def effective_sample_size(log_w: ArrayLike) -> FloatArray:
    """``N_eff = 1 / Σ w_i²`` of normalised weights, along the last axis (Liu & Chen 1998)."""
    lw = normalize_log_weights(log_w)
    return np.exp(-logsumexp(2.0 * lw))


def _weights(weights: ArrayLike) -> FloatArray:
    w = np.asarray(weights, dtype=float)
    if w.shape[-1] == 0:
        raise EstimatorError("resampling: no particles")
    if (w < 0).any() or not np.isfinite(w).all():
        raise EstimatorError("resampling: weights must be finite and non-negative")
    total = w.sum(-1, keepdims=True)
    if (total <= 0).any():
        raise EstimatorError("resampling: all weights of a filter are zero")
    return w / total


def _search(w: FloatArray, points: FloatArray) -> IntArray:
    """Indices ``i`` with ``cumsum(w)[i-1] <= point < cumsum(w)[i]``, row by row."""
    cdf = np.cumsum(w, axis=-1)
    cdf[..., -1] = 1.0  # guard rounding: the last bin closes at exactly 1
    n = w.shape[-1]
    lead = w.shape[:-1]
    flat_cdf = cdf.reshape(-1, n)
    flat_pts = points.reshape(-1, points.shape[-1])
    # One searchsorted over all rows: offset row r by r so rows do not overlap.
    offs = np.arange(flat_cdf.shape[0])[:, None]
    idx = np.searchsorted((flat_cdf + offs).ravel(), (flat_pts + offs).ravel(), side="right")
    idx = idx.reshape(flat_pts.shape) - offs * n
    return np.minimum(idx, n - 1).reshape(*lead, points.shape[-1]).astype(np.int64)


def multinomial_from_uniforms(weights: ArrayLike, u: ArrayLike) -> IntArray:
    """Multinomial resampling: ancestor ``i`` for each uniform in ``u`` ``(..., M)``."""
    w = _weights(weights)
    u = np.broadcast_to(np.asarray(u, dtype=float), (*w.shape[:-1], np.shape(u)[-1]))
    return _search(w, u)


def stratified_from_uniforms(weights: ArrayLike, u: ArrayLike) -> IntArray:
    """Stratified resampling: one point ``(i + u_i)/N`` in each stratum, ``u`` ``(..., N)``."""
    w = _weights(weights)
    n = w.shape[-1]
    u = np.broadcast_to(np.asarray(u, dtype=float), w.shape)
    return _search(w, (np.arange(n) + u) / n)


def systematic_from_uniforms(weights: ArrayLike, u: ArrayLike) -> IntArray:
    """Systematic resampling: the comb ``(i + u)/N`` with one uniform ``u`` ``(...)`` per row."""
    w = _weights(weights)
    n = w.shape[-1]
    u = np.broadcast_to(np.asarray(u, dtype=float), w.shape[:-1])
    return _search(w, (np.arange(n) + u[..., None]) / n)


def multinomial(weights: ArrayLike, rng: np.random.Generator) -> IntArray:
    """Multinomial resampling: ``N`` i.i.d. draws from the weights (sorted uniforms)."""
    w = np.asarray(weights, dtype=float)
    return multinomial_from_uniforms(w, np.sort(rng.random(w.shape), axis=-1))


def stratified(weights: ArrayLike, rng: np.random.Generator) -> IntArray:
    """Stratified resampling (Kitagawa 1996)."""
    w = np.asarray(weights, dtype=float)
    return stratified_from_uniforms(w, rng.random(w.shape))


def systematic(weights: ArrayLike, rng: np.random.Generator) -> IntArray:
    """Systematic resampling (Carpenter, Clifford & Fearnhead 1999)."""
    w = np.asarray(weights, dtype=float)
    return systematic_from_uniforms(w, rng.random(w.shape[:-1]))


def residual(weights: ArrayLike, rng: np.random.Generator) -> IntArray:
    """Residual resampling: ``floor(N w_i)`` copies of each particle, the rest multinomially
    from the residual weights ``N w_i − floor(N w_i)`` (Liu & Chen 1998)."""
    w = _weights(weights)
    n = w.shape[-1]
    lead = w.shape[:-1]
    flat = w.reshape(-1, n)
    copies = np.floor(n * flat).astype(np.int64)
    rest = n * flat - copies
    n_rest = n - copies.sum(-1)  # (rows,)
    # Deterministic part: row-wise repeat via a cumulative-count search (vectorised).
    ccount = np.cumsum(copies, axis=-1)
    pos = np.arange(n)
    offs = np.arange(flat.shape[0])[:, None]
    det = np.searchsorted((ccount + offs * n).ravel(), (pos + offs * n).ravel(), side="right")
    det = det.reshape(flat.shape) - offs * n
    # Random part: multinomial draws from the residual weights fill slots n - n_rest … n - 1.
    safe_rest = np.where(rest.sum(-1, keepdims=True) > 0, rest, 1.0)
    draws = multinomial_from_uniforms(safe_rest, rng.random(flat.shape))  # i.i.d., any order
    use_det = pos[None, :] < (n - n_rest)[:, None]
    out = np.where(use_det, np.minimum(det, n - 1), draws)
    return out.reshape(*lead, n)


RESAMPLERS: dict[str, Callable[[ArrayLike, np.random.Generator], IntArray]] = {
    "multinomial": multinomial,
    "systematic": systematic,
    "stratified": stratified,
    "residual": residual,
}


def resample(scheme: ResamplingScheme, weights: ArrayLike, rng: np.random.Generator) -> IntArray:
    """Dispatch to the named scheme."""
    try:
        fn = RESAMPLERS[scheme]
    except KeyError:
        raise EstimatorError(
            f"unknown resampling scheme {scheme!r}; known: {', '.join(RESAMPLERS)}"
        ) from None
    return fn(weights, rng)

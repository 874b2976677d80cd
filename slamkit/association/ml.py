"""Per-particle maximum-likelihood association for the FastSLAM family (Montemerlo 2003 §4.3):
each particle picks its own landmark, ``argmax_j N(z; ẑ_j, S_j)`` inside the gate, vectorised
over particles ``(N, L)``; and the bookkeeping of each particle's landmark arrays after it
(paired rows written back, counters, new landmarks in free slots, the chosen ancestry's ids).

References
----------
M. Montemerlo, "FastSLAM: a factored solution to the simultaneous localization and mapping
problem with unknown data association", PhD thesis, CMU, 2003 (§4.3 data association, §4.3.4
feature elimination).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.association.config import REJECT
from slamkit.association.descriptors import MLDescriptorTests, ml_with_descriptor
from slamkit.association.gating import gates, like_d2, new_or_reject
from slamkit.association.nearest import best_allowed
from slamkit.association.pruning import predicted_visible, update_counters
from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray
from slamkit.types import IntArray, Log

__all__ = [
    "MLScan",
    "PairedLandmarks",
    "StepAssociation",
    "ml_max_range",
    "ml_per_particle",
    "ml_scan",
    "place_new_landmarks",
    "scatter_paired",
    "trace_associations",
]


def ml_per_particle(
    D2: ArrayLike,
    logdet: ArrayLike,
    accept: float | ArrayLike,
    new: float | ArrayLike,
    exclusive: bool = True,
    valid: ArrayLike | None = None,
    D2_accept: ArrayLike | None = None,
    D2_new: ArrayLike | None = None,
) -> tuple[IntArray, FloatArray]:
    """Per-particle maximum-likelihood association (Montemerlo 2003 §4.3), vectorised over
    particles.

    ``D2``, ``logdet`` (N, M, L) from :func:`mahalanobis2` with per-particle ``ẑ``, ``S``;
    ``valid`` (N, L) marks the landmarks a particle has (its map may be shorter than L).
    Each particle takes ``argmax_j log N(z_i; ẑ_j, S_j) = −½ (D² + log det 2πS)`` among the
    landmarks inside the acceptance gate (exclusive: greedy by likelihood). ``D2_accept``
    (same shape): the D² of the acceptance test when it is made at another R
    (:attr:`AssociationConfig.accept_scale`); the likelihoods and the new-landmark test keep
    ``D2``. ``D2_new``: the new-landmark test's, when it differs (a descriptor in the acceptance
    test only, :attr:`AssociationConfig.descriptor_new`). ``accept`` and ``new`` are scalars or
    broadcast against ``D2`` (per-pair gates, :func:`descriptor_gates`).

    Returns
    -------
    assoc (N, M)
        Landmark index, :data:`NEW` or :data:`REJECT`, per particle.
    loglik (N, M)
        ``log N(z; ẑ, S)`` of the chosen landmark (NaN for NEW/REJECT), for the weights.
    """
    D2 = np.asarray(D2, dtype=float)
    D2a, D2n = like_d2("ml_per_particle", D2, D2_accept=D2_accept, D2_new=D2_new)
    ll = -0.5 * (D2 + np.asarray(logdet, dtype=float))
    if valid is not None:
        v = np.asarray(valid, dtype=bool)[:, None, :]
        D2 = np.where(v, D2, np.inf)
        D2a = np.where(v, D2a, np.inf)
        D2n = np.where(v, D2n, np.inf)
        ll = np.where(v, ll, -np.inf)
    allowed = np.asarray(accept) >= D2a
    a = best_allowed(np.where(allowed, -ll, np.inf), allowed, exclusive)  # most likely first
    out = new_or_reject(a, D2n, new)
    chosen = (
        np.take_along_axis(ll, np.maximum(out, 0)[..., None], -1)[..., 0]
        if ll.shape[-1]
        else (np.zeros(out.shape))
    )
    return out, np.where(out >= 0, chosen, np.nan)


@dataclass(frozen=True)
class MLScan:
    """One scan's per-particle ML association (:func:`ml_scan`): the result and the quantities
    the particles' weights are made of."""

    assoc: IntArray  # (N, M) landmark slot, NEW or REJECT
    D2: FloatArray  # (N, M, L) the likelihood's D² (with the descriptor, if any)
    logdet: FloatArray  # (N, M, L)
    log_p0: FloatArray  # (M,) a new landmark's density per row (Montemerlo's p₀)
    cue: MLDescriptorTests | None  # the descriptor's terms, when used


def ml_scan(
    D2: FloatArray,
    logdet: FloatArray,
    D2_accept: FloatArray | None,
    R: FloatArray,
    valid: ArrayLike,
    accept_prob: float,
    new_prob: float,
    *,
    descriptors: ArrayLike | None = None,
    desc_sum: ArrayLike | None = None,
    desc_n: ArrayLike | None = None,
    descriptor_sigma: float | None = None,
    descriptor_new: bool = True,
    who: str = "ml_scan",
) -> MLScan:
    """Per-particle ML association of one scan from the geometric tests (:func:`mahalanobis2`'s
    ``D2``, ``logdet`` (N, M, L), the acceptance test's ``D2_accept``), with Montemerlo's
    ``log p₀ = −½ (χ²_new + log det 2πR)`` per row of ``R`` (M, 2, 2); with ``descriptor_sigma``
    the particles' descriptors as well (:func:`ml_with_descriptor`). The FastSLAM family's steps
    share it."""
    acc, new = gates(2, accept_prob, new_prob)
    _, ld = np.linalg.slogdet(2.0 * np.pi * R)
    log_p0 = -0.5 * (new + ld)
    D2n: FloatArray | None = None
    acc_g: float | FloatArray = acc
    new_g: float | FloatArray = new
    cue: MLDescriptorTests | None = None
    if descriptor_sigma is not None:
        if descriptors is None or desc_sum is None or desc_n is None:
            raise EstimatorError(
                f"{who}: descriptor_sigma needs descriptors and a particle set with desc_sum/desc_n"
            )
        cue = ml_with_descriptor(
            D2,
            logdet,
            D2_accept,
            ld,
            descriptors,
            desc_sum,
            desc_n,
            descriptor_sigma,
            accept_prob,
            new_prob,
            descriptor_new,
        )
        D2, logdet, D2_accept, D2n = cue.D2, cue.logdet, cue.D2_accept, cue.D2_new
        acc_g, new_g, log_p0 = cue.accept, cue.new, cue.log_p0
    assoc, _ = ml_per_particle(D2, logdet, acc_g, new_g, True, valid, D2_accept, D2n)
    return MLScan(assoc, D2, logdet, log_p0, cue)


@dataclass(frozen=True)
class PairedLandmarks:
    """The landmark arrays of every particle after its paired rows were folded in (copies)."""

    mu: FloatArray  # (N, L, 2)
    Sigma: FloatArray  # (N, L, 2, 2)
    seen: NDArray[np.bool_]  # (N, L)
    counts: IntArray  # (N, L)
    ids: IntArray  # (N, L)
    rows: IntArray  # (N, M): each row's landmark id, REJECT where unpaired (new ones come later)


def scatter_paired(
    mu: FloatArray,
    Sigma: FloatArray,
    seen: NDArray[np.bool_],
    counts: IntArray,
    ids: IntArray,
    assoc: IntArray,
    updated_mu: FloatArray,
    updated_Sigma: FloatArray,
    *,
    prune: bool,
    z_hat: FloatArray,
    valid: NDArray[np.bool_],
    max_range: float | None,
    fov: float,
) -> PairedLandmarks:
    """Write each paired row's updated landmark ``updated_mu/Sigma (N, M, ...)`` back into slot
    ``assoc (N, M)`` of its particle (pairing is exclusive: one row per landmark per particle),
    and update the counters: +1 for a paired landmark; with ``prune`` (and a ``max_range``)
    Montemerlo's elimination (2003 §4.3.4) — −1 for a landmark ``z_hat (N, L, 2)`` predicts
    visible but no row paired, removed below zero."""
    N, M = assoc.shape
    L = seen.shape[1]
    mu, Sigma = mu.copy(), Sigma.copy()
    n_i, m_i = np.nonzero(assoc >= 0)
    l_i = assoc[n_i, m_i]
    mu[n_i, l_i] = updated_mu[n_i, m_i]
    Sigma[n_i, l_i] = updated_Sigma[n_i, m_i]
    seen = seen.copy()
    rows = np.full((N, M), REJECT, np.int64)
    rows[n_i, m_i] = ids[n_i, l_i]
    paired = np.zeros((N, L), bool)
    paired[n_i, l_i] = True
    if prune and max_range is not None:
        visible = predicted_visible(z_hat, max_range, fov) & valid
        counts, remove = update_counters(counts, paired, visible, exists=valid)
        seen &= ~remove
    else:
        counts = counts + paired
    return PairedLandmarks(mu, Sigma, seen, counts, ids.copy(), rows)


def place_new_landmarks(
    seen: NDArray[np.bool_],
    counts: IntArray,
    ids: IntArray,
    rows: IntArray,
    is_new: NDArray[np.bool_],
    next_id: int,
) -> tuple[IntArray, IntArray, IntArray, int]:
    """Give every ``is_new (N, M)`` row a free slot of its particle (free slots in order; the
    caller has made room), mark it seen with count 1 and a fresh id (``next_id`` onwards, also
    written to ``rows``). Changes ``seen``, ``counts``, ``ids`` and ``rows`` in place.

    Returns ``(particle, row, slot, next_id)``: where the caller puts each new landmark's mean
    and covariance, and the next unused id.
    """
    n_i, m_i = np.nonzero(is_new)
    if len(n_i) == 0:
        return n_i, m_i, n_i, next_id
    order = np.argsort(seen, axis=1, kind="stable")  # free slots first
    rank = (np.cumsum(is_new, 1) - 1)[n_i, m_i]
    slot = order[n_i, rank]
    seen[n_i, slot] = True
    counts[n_i, slot] = 1
    new_ids = next_id + np.arange(len(n_i))
    ids[n_i, slot] = new_ids
    rows[n_i, m_i] = new_ids
    return n_i, m_i, slot, next_id + len(n_i)


def ml_max_range(configured: float | None, log: Log) -> float | None:
    """The sensor range the ML association predicts visibility with: the configured one, else
    the Log's ``meta['max_range']``, else none."""
    if configured is not None:
        return configured
    meta = log.meta.get("max_range")
    return None if meta is None else float(meta)


#: One filter step of an ML run: its measurement rows, each particle's landmark id for every
#: row ``(N, M)``, and the resampling indices that followed (None: no resampling).
StepAssociation = tuple[slice, IntArray, IntArray | None]


def trace_associations(history: list[StepAssociation], n_rows: int, best: int) -> IntArray:
    """Each measurement row's landmark id in the ancestry of particle ``best`` of the last step:
    back through the steps, following each resampling to the parent (REJECT where unpaired)."""
    assoc = np.full(n_rows, REJECT, np.int64)
    b = best
    for rows_slice, rows, parents in reversed(history):
        if parents is not None:
            b = int(parents[b])
        if rows.shape[1]:
            assoc[rows_slice] = rows[b]
    return assoc

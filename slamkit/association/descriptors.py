"""A descriptor as an association cue: a scalar the sensor measures of the landmark itself
(Victoria Park: the trunk diameter), tested like a third measured component.

:func:`descriptor_d2` adds the descriptor's share to the geometric ``D²`` of each pair that has
one, and :func:`descriptor_gates` gives those pairs one more degree of freedom. A landmark's
descriptor is the mean of the values paired with it: :class:`DescriptorMeans` for one global
map (the online front end), running sums per particle for the FastSLAM family
(:func:`particle_descriptors`, :func:`ml_with_descriptor`). :func:`descriptor_scatter` pools the
within-landmark spread of an association's descriptors, the σ that association says.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.association.gating import gates
from slamkit.errors import EstimatorError, EvaluationError
from slamkit.geometry import FloatArray
from slamkit.lazy import chi2  # scipy.stats.chi2, imported at first use
from slamkit.types import IntArray, Log

__all__ = [
    "DescriptorMeans",
    "MLDescriptorTests",
    "NNTests",
    "add_particle_descriptors",
    "descriptor_d2",
    "descriptor_gates",
    "descriptor_scatter",
    "descriptors_after_step",
    "descriptors_for",
    "ml_with_descriptor",
    "particle_descriptors",
    "place_new_descriptors",
    "with_descriptor",
]


def descriptor_d2(
    d: ArrayLike, d_hat: ArrayLike, var_hat: ArrayLike, sigma: float
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The descriptor's share of the compatibility test, and where it applies.

    ``d`` (M,) measured descriptors, ``d_hat`` (..., L) the landmarks' and ``var_hat`` (..., L)
    their variances (leading axes: particles); ``sigma`` the σ of one measured value. Returns
    ``(..., M, L)``: ``(d_i − d̂_j)² / (σ² + var_j)`` (the squared innovation over its variance,
    a χ²₁ term when the descriptor is Gaussian and independent of range and bearing), 0 where
    ``d_i`` or ``d̂_j`` is NaN; and the mask of the pairs that have both.
    """
    d = np.asarray(d, dtype=float)
    dh = np.asarray(d_hat, dtype=float)[..., None, :]
    both = np.isfinite(d)[:, None] & np.isfinite(dh)
    nu = np.where(both, d[:, None] - np.where(np.isfinite(dh), dh, 0.0), 0.0)
    return nu**2 / (sigma**2 + np.asarray(var_hat, dtype=float)[..., None, :]), both


def particle_descriptors(
    desc_sum: ArrayLike, desc_n: ArrayLike, sigma: float
) -> tuple[FloatArray, FloatArray]:
    """Each particle's landmark descriptors from running sums: ``(d̂, var)`` ``(N, L)``, the mean
    of the ``desc_n`` values paired with a slot and ``σ² / n`` (NaN and ∞ where ``n = 0``), as
    :class:`DescriptorMeans` for one map."""
    n = np.asarray(desc_n, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (
            np.where(n > 0, np.asarray(desc_sum, dtype=float) / n, np.nan),
            np.where(n > 0, sigma**2 / n, np.inf),
        )


def add_particle_descriptors(
    desc_sum: FloatArray, desc_n: IntArray, slots: IntArray, d: ArrayLike
) -> None:
    """Fold row ``m``'s descriptor ``d[m]`` into slot ``slots[n, m]`` of particle ``n`` (``(N, M)``;
    negative slots and NaN values skipped), in place."""
    d = np.asarray(d, dtype=float)
    n_i, m_i = np.nonzero((slots >= 0) & np.isfinite(d)[None, :])
    np.add.at(desc_sum, (n_i, slots[n_i, m_i]), d[m_i])
    np.add.at(desc_n, (n_i, slots[n_i, m_i]), 1)


@dataclass(frozen=True)
class MLDescriptorTests:
    """Per-particle ML association's inputs with a descriptor (:func:`ml_with_descriptor`)."""

    D2: FloatArray  # (N, M, L) the likelihood's (and by default the new test's) D²
    logdet: FloatArray  # (N, M, L)
    D2_accept: FloatArray | None  # the acceptance test's, when it differs
    D2_new: FloatArray | None  # the new-landmark test's, when it differs
    accept: FloatArray  # (N, M, L) gates
    new: float | FloatArray
    log_p0: FloatArray  # (M,) a new landmark's density, per row
    loglik: FloatArray  # (N, M, L) the descriptor's own log-likelihood (0 for rows without one)

    def paired(self, assoc: IntArray) -> FloatArray:
        """``(N, M)``: the descriptor's log-likelihood of each paired row (0 for the others), the
        part of a paired row's weight the geometric update does not give."""
        got = np.take_along_axis(self.loglik, np.maximum(assoc, 0)[..., None], -1)[..., 0]
        return np.where(assoc >= 0, got, 0.0)


def ml_with_descriptor(
    D2: FloatArray,
    logdet: FloatArray,
    D2_accept: FloatArray | None,
    logdet_R: FloatArray,
    d: ArrayLike,
    desc_sum: ArrayLike,
    desc_n: ArrayLike,
    sigma: float,
    accept_prob: float,
    new_prob: float,
    in_new_test: bool = True,
) -> MLDescriptorTests:
    """Per-particle ML association's tests with a descriptor as a third measured component,
    independent of range and bearing, of variance ``σ²`` about the landmark's value.

    ``D2``, ``logdet`` (N, M, L) and ``D2_accept`` the geometric ones
    (:func:`mahalanobis2`); ``logdet_R`` (M,) ``log det 2πR`` per row; ``d`` (M,) the rows'
    descriptors; ``desc_sum``, ``desc_n`` (N, L) each particle's running sums
    (:func:`particle_descriptors`). Each pair with both values gains :func:`descriptor_d2` in
    its ``D²``, ``log 2π(σ² + σ²/n)`` in its ``logdet`` and a degree of freedom in its gates; a
    row with a descriptor gets ``p₀`` at the 3-dof new-landmark gate with ``σ²`` in the volume
    (``log p₀ = −½ (χ²₃ + log det 2πR + log 2πσ²)``), so paired and new rows weigh in the same
    units. A row with a descriptor paired with a landmark that has none (created from a NaN row)
    learns nothing from it, so its descriptor is weighed as a new landmark's would be: the
    pair's ``logdet`` gains ``χ²₃ − χ²₂ + log 2πσ²``, the descriptor's share of ``p₀``, and its
    gates stay at two degrees of freedom. Then every candidate of a row, and its ``p₀``, are
    densities over the same three components. ``in_new_test=False`` keeps the new-landmark test
    on range and bearing.
    """
    d_hat, var = particle_descriptors(desc_sum, desc_n, sigma)
    Dd, both = descriptor_d2(d, d_hat, var, sigma)
    acc, new3 = descriptor_gates(both, accept_prob, new_prob)
    n2, n3 = gates(2, accept_prob, new_prob)[1], gates(3, accept_prob, new_prob)[1]
    has = np.isfinite(np.asarray(d, dtype=float))
    as_new = n3 - n2 + np.log(2.0 * np.pi * sigma**2)  # the descriptor's share of −2 log p₀
    logdet_d = np.where(
        both,
        np.log(2.0 * np.pi * (sigma**2 + var[:, None, :])),
        np.where(has[:, None], as_new, 0.0),
    )
    log_p0 = -0.5 * (n2 + logdet_R + np.where(has, as_new, 0.0))
    return MLDescriptorTests(
        D2 + Dd,
        logdet + logdet_d,
        None if D2_accept is None else D2_accept + Dd,
        None if in_new_test else D2,
        acc,
        new3 if in_new_test else n2,
        log_p0,
        -0.5 * (Dd + logdet_d),
    )


def descriptors_after_step(
    desc_sum: FloatArray, desc_n: IntArray, assoc: IntArray, d: ArrayLike
) -> tuple[FloatArray, IntArray]:
    """Copies of a particle set's descriptor sums with each paired row ``assoc (N, M) ≥ 0``
    folded in (:func:`add_particle_descriptors`)."""
    s, n = desc_sum.copy(), desc_n.copy()
    add_particle_descriptors(s, n, assoc, d)
    return s, n


def place_new_descriptors(
    desc_sum: FloatArray, desc_n: IntArray, n_i: IntArray, slot: IntArray, values: ArrayLike
) -> None:
    """New landmarks' descriptor sums (from :func:`place_new_landmarks`' particles and slots):
    the one value each was created from (none if NaN), in place."""
    v = np.asarray(values, dtype=float)
    desc_sum[n_i, slot] = np.where(np.isfinite(v), v, 0.0)
    desc_n[n_i, slot] = np.isfinite(v)


def descriptor_gates(
    both: NDArray[np.bool_], accept_prob: float, new_prob: float
) -> tuple[FloatArray, FloatArray]:
    """``(accept, new)`` χ² thresholds per pair ``(M, L)``: three degrees of freedom where the pair
    has a descriptor term (``both``, from :func:`descriptor_d2`), two where it has not."""
    a2, n2 = gates(2, accept_prob, new_prob)
    a3, n3 = gates(3, accept_prob, new_prob)
    return np.where(both, a3, a2), np.where(both, n3, n2)


@dataclass(frozen=True)
class NNTests:
    """One scan's NN tests with a descriptor (:func:`with_descriptor`), the arguments of
    :func:`nearest_neighbour`."""

    D2: FloatArray  # (M, L) the acceptance test's
    D2_new: FloatArray  # (M, L) the new-landmark test's
    accept: FloatArray  # (M, L) per-pair gates
    new: float | FloatArray
    score: FloatArray  # (M, L) the ranking: D², or −log P(χ²_k > D²) when k differs by pair


def with_descriptor(
    D2: FloatArray,
    D2_new: FloatArray | None,
    d: ArrayLike,
    means: DescriptorMeans,
    ids: Sequence[int],
    accept_prob: float,
    new_prob: float,
    in_new_test: bool = True,
) -> NNTests:
    """The NN tests of one scan with the descriptor, for :func:`nearest_neighbour`.

    ``D2`` (M, L) the geometric acceptance test's, ``D2_new`` the new-landmark test's (``None``:
    the same), ``d`` (M,) the rows' descriptors against ``means`` of landmarks ``ids``. The
    acceptance test always gains :func:`descriptor_d2` and per-pair gates; the new-landmark test
    only with ``in_new_test`` (otherwise it stays at two degrees of freedom). Where a scan's pairs
    differ in degrees of freedom (a row or a landmark without a descriptor), D² values of two and
    three components are not comparable, so the candidates are ranked by the χ² tail probability
    of their D² instead; where they all have the same, by D² as without the cue.
    """
    Dd, both = descriptor_d2(d, *means.estimate(ids), means.sigma)
    acc, new3 = descriptor_gates(both, accept_prob, new_prob)
    geo_new = D2 if D2_new is None else D2_new
    D2a = D2 + Dd
    score = D2a
    if both.any() and not both.all():
        score = -chi2.logsf(D2a, np.where(both, 3, 2))
    if in_new_test:
        return NNTests(D2a, geo_new + Dd, acc, new3, score)
    return NNTests(D2a, geo_new, acc, gates(2, accept_prob, new_prob)[1], score)


@dataclass
class DescriptorMeans:
    """Each landmark's descriptor: the mean of the finite values paired with it, with variance
    ``σ² / n`` (independent measurements of a constant). A landmark without one is NaN."""

    sigma: float
    sums: dict[int, float] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)

    def estimate(self, ids: Sequence[int]) -> tuple[FloatArray, FloatArray]:
        """``(d̂, var)`` of ``ids``, each ``(L,)``; NaN and ∞ for a landmark without a value."""
        n = np.array([self.counts.get(int(i), 0) for i in ids], dtype=float)
        tot = np.array([self.sums.get(int(i), 0.0) for i in ids], dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(n > 0, tot / n, np.nan), np.where(n > 0, self.sigma**2 / n, np.inf)

    def add(self, ids: ArrayLike, values: ArrayLike) -> None:
        """Pair measured ``values`` with landmark ``ids`` (negative ids and NaN values skipped)."""
        for i, v in zip(
            np.asarray(ids).tolist(), np.asarray(values, dtype=float).tolist(), strict=True
        ):
            if i >= 0 and np.isfinite(v):
                self.sums[i] = self.sums.get(i, 0.0) + v
                self.counts[i] = self.counts.get(i, 0) + 1

    def remove(self, i: int) -> None:
        self.sums.pop(i, None)
        self.counts.pop(i, None)


def descriptors_for(sigma: float | None, log: Log, who: str) -> FloatArray | None:
    """The Log's per-row descriptors when a filter's ``assoc_descriptor_sigma`` is set (None when
    it is not); ``EstimatorError`` naming the filter when the Log has none."""
    if sigma is None:
        return None
    d = log.measurements.descriptor
    if d is None:
        raise EstimatorError(
            f"{who} on '{log.name}': assoc_descriptor_sigma is set but the Log's "
            "measurements have no descriptor"
        )
    return np.asarray(d)


def descriptor_scatter(ids: ArrayLike, descriptors: ArrayLike) -> tuple[float, int]:
    """The pooled within-landmark SD of the descriptors, and its degrees of freedom.

    ``ids`` (M,) an association's landmark id per row (negative: unpaired, skipped), ``descriptors``
    (M,) the rows' values (NaN skipped). ``sqrt(Σ_j Σ_i (d_ij − d̄_j)² / Σ_j (n_j − 1))``: the
    one-way ANOVA's within-group estimate of the σ of one measured value, the
    ``descriptor_sigma`` an association on those ids says. No truth is read; a wrong pairing
    inflates it. ``EvaluationError`` when no landmark has two values.
    """
    i = np.asarray(ids, dtype=np.int64)
    d = np.asarray(descriptors, dtype=float)
    if i.shape != d.shape:
        raise EvaluationError(f"descriptor_scatter: {len(i)} ids for {len(d)} descriptors")
    ok = (i >= 0) & np.isfinite(d)
    _, g, n = np.unique(i[ok], return_inverse=True, return_counts=True)
    dof = int((n - 1).sum())
    if dof == 0:
        raise EvaluationError("descriptor_scatter: no landmark has two descriptor values")
    mean = np.bincount(g, d[ok]) / n
    return float(np.sqrt(np.sum((d[ok] - mean[g]) ** 2) / dof)), dof

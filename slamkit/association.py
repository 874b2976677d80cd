"""Data association when landmark ids are unknown: the one module both families call.

Every function works on *predicted* measurements, so it does not care where they came from (an
EKF's joint state, one particle's landmark EKFs, iSAM2's marginals):

- :func:`predict` — ``ẑ``, Jacobians and the innovation covariance without R for landmarks
  ``(…, L, 2)`` seen from a pose with covariance, optionally with pose-landmark cross terms.
- :func:`mahalanobis2` — individual compatibility ``D²_ij = ν_ijᵀ S_ij⁻¹ ν_ij``,
  ``ν_ij = z_i − ẑ_j`` with the bearing wrapped, vectorised over any leading axes (particles).
- :func:`gates` — χ² gates for a ``d``-dimensional innovation.
- :func:`descriptor_d2` — the same test for a scalar the sensor measures of the landmark itself
  (a *descriptor*: Victoria Park's trunk diameter), added to the geometric ``D²``; the gates then
  count one more degree of freedom for each pair that has one (:func:`descriptor_gates`). A
  landmark's descriptor is the mean of the values paired with it (:class:`DescriptorMeans`).
- :func:`greedy_assign` — exclusive assignment (each landmark at most once per scan) by best
  score first, vectorised over a leading particle axis.
- :func:`nearest_neighbour` — NN with a Mahalanobis gate: a measurement within ``accept`` of a
  landmark is paired with it, one farther than ``new`` from every landmark starts a new landmark
  (:data:`NEW`), anything in between is rejected (:data:`REJECT`) as ambiguous (Bailey's
  ``gate_reject``/``gate_augment``). The two tests may use different R
  (:attr:`AssociationConfig.accept_scale`): pairing at a tighter R than the new-landmark test
  rejects a near miss instead of pairing it with a neighbouring landmark or starting a duplicate.
- :func:`jcbb` — joint compatibility branch and bound (Neira & Tardós 2001) on the joint
  innovation covariance of an EKF-style state.
- :func:`ml_per_particle` — per-particle maximum-likelihood association for the FastSLAM family
  (Montemerlo 2003 §4: each particle picks its own, ``argmax_j N(z; ẑ_j, S_j)``), vectorised
  over particles ``(N, L)``.
- :class:`OnlineAssociator` — a stateful front end for smoothers (iSAM2) or filters that keep a
  global landmark list: marginal covariances in, global landmark ids out, new ids allocated,
  tentative landmarks pruned by :func:`update_counters`.
- :func:`update_counters` — Montemerlo's landmark pruning: a tentative landmark's counter goes up
  when seen, down when predicted visible but not seen; below zero it is removed.
- :func:`hide_associations` and :func:`score_association` — hide a Log's ids (keeping them in
  ``Truth.association``) and score an association against them.

Conventions: measurement ``z = (range, bearing)``; R is the measurement noise covariance (the
project's convention); the result of an association is, per measurement, the index of the
landmark among the candidates passed in, :data:`NEW` (−1) or :data:`REJECT` (−2).

References
----------
J. Neira, J. D. Tardós, "Data association in stochastic mapping using the joint compatibility
test", IEEE T-RA 17(6), 2001. M. Montemerlo, "FastSLAM: a factored solution to the simultaneous
localization and mapping problem with unknown data association", PhD thesis, CMU, 2003 (§4.3
data association, §4.3.4 feature elimination). T. Bailey, SLAM simulator (``data_associate.m``:
``gate_reject``, ``gate_augment``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import EstimatorError, EvaluationError
from slamkit.geometry import FloatArray, wrap
from slamkit.lazy import chi2  # scipy.stats.chi2, imported at first use
from slamkit.models.sensors import BearingRangeSensor
from slamkit.types import IntArray, Log, Truth

__all__ = [
    "NEW",
    "REJECT",
    "AssociationConfig",
    "AssociationMethod",
    "AssociationScore",
    "DescriptorMeans",
    "MLDescriptorTests",
    "MLScan",
    "NNTests",
    "OnlineAssociator",
    "PairedLandmarks",
    "StepAssociation",
    "add_particle_descriptors",
    "associate_known_poses",
    "check_accept_scale",
    "check_descriptor_sigma",
    "descriptor_d2",
    "descriptor_gates",
    "descriptor_scatter",
    "descriptors_after_step",
    "descriptors_for",
    "gates",
    "greedy_assign",
    "hide_associations",
    "innovations",
    "jcbb",
    "mahalanobis2",
    "match_landmark_ids",
    "ml_max_range",
    "ml_per_particle",
    "ml_scan",
    "ml_with_descriptor",
    "nearest_neighbour",
    "particle_descriptors",
    "pass_index",
    "place_new_descriptors",
    "place_new_landmarks",
    "predict",
    "predicted_visible",
    "scatter_paired",
    "score_association",
    "trace_associations",
    "update_counters",
    "with_descriptor",
]

#: Start a new landmark with this measurement.
NEW = -1
#: Ignore this measurement (ambiguous, or a landmark already taken in this scan).
REJECT = -2

AssociationMethod = Literal["known", "nn", "jcbb", "ml"]


@dataclass(frozen=True)
class AssociationConfig:
    """Options of an association.

    method : {"known", "nn", "jcbb", "ml"}
        ``known`` uses the ids in the Log; ``nn`` nearest neighbour, ``jcbb`` joint compatibility
        (EKF), ``ml`` per-particle maximum likelihood (FastSLAM family).
    accept_prob : float
        χ² probability of the acceptance gate (``D² ≤ χ²_d(accept_prob)`` pairs).
    new_prob : float
        χ² probability of the new-landmark gate (``D² > χ²_d(new_prob)`` for every landmark
        starts a new one); between the two gates a measurement is rejected.
    exclusive : bool
        Each landmark takes at most one measurement per scan.
    prune : bool
        Remove tentative landmarks whose counter drops below zero (:func:`update_counters`).
    accept_scale : float
        σ multiplier of R in the acceptance test only: a measurement pairs when its D² with
        ``C + accept_scale² R`` is within the accept gate, while the new-landmark test keeps
        ``C + R``. ``1`` (default) is the single-R NN above. Below 1 it pairs only what a smaller
        R accepts (e.g. the R a noise fit finds on the estimator's own residuals,
        :mod:`slamkit.smoothing.noise_fit`) without creating more landmarks: the measurements
        in between are rejected. It also rejects the right pairings in the errors' tails (the
        noise fit's ``tail`` share); on the real Victoria run it breaks the loop closures
        (docs/design.md, "An acceptance gate at the fitted R").
    descriptor_sigma : float or None
        σ of one measured descriptor (``Measurements.descriptor``; Victoria: the trunk diameter
        [m]). Set, a pair's ``D²`` gains :func:`descriptor_d2` and its gates a degree of freedom
        (:func:`descriptor_gates`); ``None`` (default) ignores descriptors. NN only.
    descriptor_new : bool
        With a descriptor: ``True`` (default) makes the new-landmark test with it too, so a row
        whose descriptor alone disagrees with every landmark nearby starts a new one; ``False``
        keeps that test on range and bearing alone, so such a row is rejected instead (the
        descriptor can veto a pairing, not create a landmark).
    """

    method: AssociationMethod = "nn"
    accept_prob: float = 0.999
    new_prob: float = 0.99999
    exclusive: bool = True
    prune: bool = True
    accept_scale: float = 1.0
    descriptor_sigma: float | None = None
    descriptor_new: bool = True

    def __post_init__(self) -> None:
        if self.method not in ("known", "nn", "jcbb", "ml"):
            raise EstimatorError(f"association: unknown method {self.method!r}")
        if not 0 < self.accept_prob <= self.new_prob < 1:
            raise EstimatorError(
                f"association: need 0 < accept_prob ≤ new_prob < 1, got {self.accept_prob}, "
                f"{self.new_prob}"
            )
        check_accept_scale(self.accept_scale)
        if self.accept_scale != 1.0 and self.method == "known":
            raise EstimatorError("association: accept_scale has no effect with known ids")
        check_descriptor_sigma(self.descriptor_sigma, self.method)


def check_accept_scale(scale: float, name: str = "accept_scale") -> None:
    """``EstimatorError`` unless ``scale`` is a finite positive σ multiplier."""
    if not (np.isfinite(scale) and scale > 0):
        raise EstimatorError(f"association: {name} must be a finite positive number, got {scale}")


def check_descriptor_sigma(
    sigma: float | None, method: str, name: str = "descriptor_sigma",
    allowed: tuple[str, ...] = ("nn",),
) -> None:  # fmt: skip
    """``EstimatorError`` unless ``sigma`` is None or a finite positive σ with an association
    ``method`` among ``allowed`` (this module's NN; the filters' NN or per-particle ML)."""
    if sigma is None:
        return
    if not (np.isfinite(sigma) and sigma > 0):
        raise EstimatorError(f"association: {name} must be a finite positive σ or None, got "
                             f"{sigma}")  # fmt: skip
    if method not in allowed:
        raise EstimatorError(f"association: {name} is used with association "
                             f"{' or '.join(map(repr, allowed))} only, not {method!r}")  # fmt: skip


@functools.lru_cache(maxsize=64)
def gates(dof: int, accept_prob: float = 0.999, new_prob: float = 0.99999) -> tuple[float, float]:
    """``(accept, new)`` χ² thresholds for a ``dof``-dimensional innovation (cached: the front
    ends ask once per scan, and ``chi2.ppf`` costs more than the rest of a small scan's test)."""
    return float(chi2.ppf(accept_prob, dof)), float(chi2.ppf(new_prob, dof))


# --------------------------------------------------------------------------------------------
# prediction and individual compatibility


def predict(
    sensor: BearingRangeSensor,
    pose: ArrayLike,
    landmarks: ArrayLike,
    P_pose: ArrayLike | None = None,
    P_landmarks: ArrayLike | None = None,
    P_cross: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Predicted measurements of landmarks and their covariance without R.

    Parameters
    ----------
    pose : (..., 3)
        Robot pose(s); leading axes broadcast against the landmarks' (e.g. particles ``(N, 1, 3)``
        against ``(N, L, 2)``).
    landmarks : (..., L, 2)
    P_pose : (..., 3, 3), optional
        Pose covariance (zero when omitted: a particle's pose is exact).
    P_landmarks : (..., L, 2, 2), optional
    P_cross : (..., L, 3, 2), optional
        Pose-landmark cross-covariance (an EKF has it; marginals do not).

    Returns
    -------
    z_hat (..., L, 2), Hx (..., L, 2, 3), Hm (..., L, 2, 2), C (..., L, 2, 2)
        ``C = Hx Pxx Hxᵀ + Hm Pll Hmᵀ + Hx Pxl Hmᵀ + (Hx Pxl Hmᵀ)ᵀ``; the innovation covariance
        is ``S = C + R``.
    """
    pose = np.asarray(pose, dtype=float)
    lm = np.asarray(landmarks, dtype=float)
    p = pose[..., None, :] if pose.ndim == lm.ndim - 1 else pose
    z_hat = sensor.h(p, lm)
    Hx, Hm = sensor.jacobians(p, lm)
    C = np.zeros((*z_hat.shape, 2))
    if P_pose is not None:
        Pxx = np.asarray(P_pose, dtype=float)
        Pxx = Pxx[..., None, :, :] if Pxx.ndim == lm.ndim else Pxx
        C = C + Hx @ Pxx @ np.swapaxes(Hx, -1, -2)
    if P_landmarks is not None:
        C = C + Hm @ np.asarray(P_landmarks, dtype=float) @ np.swapaxes(Hm, -1, -2)
    if P_cross is not None:
        X = Hx @ np.asarray(P_cross, dtype=float) @ np.swapaxes(Hm, -1, -2)
        C = C + X + np.swapaxes(X, -1, -2)
    return z_hat, Hx, Hm, 0.5 * (C + np.swapaxes(C, -1, -2))


def innovations(z: ArrayLike, z_hat: ArrayLike) -> FloatArray:
    """``ν[..., i, j, :] = z_i − ẑ_j`` with the bearing (component 1) wrapped.

    ``z`` (M, 2), ``z_hat`` (..., L, 2) → (..., M, L, 2).
    """
    z = np.asarray(z, dtype=float)
    zh = np.asarray(z_hat, dtype=float)
    nu = z[:, None, :] - zh[..., None, :, :]
    nu[..., 1] = wrap(nu[..., 1])
    return nu


def mahalanobis2(z: ArrayLike, z_hat: ArrayLike, S: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Individual compatibility of every measurement with every landmark.

    ``z`` (M, 2); ``z_hat`` (..., L, 2); ``S`` (..., L, 2, 2) (the innovation covariance
    ``C + R``, the same for every measurement) or (..., M, L, 2, 2).

    Returns
    -------
    D2 (..., M, L), logdet (..., M, L)
        ``νᵀ S⁻¹ ν`` and ``log det(2π S)``, by Cholesky (``EstimatorError`` naming the landmark
        when an S is not positive definite).

    The Cholesky factor is written out for 2×2 (``l₀₀ = √s₀₀``, ``l₁₀ = s₁₀ / l₀₀`` as a
    product with ``1 / l₀₀``, ``l₁₁ = √(s₁₁ − l₁₀²)``, the lower triangle read, as LAPACK's
    unblocked factorisation does it) on the components, broadcast rather than materialised
    over the measurements: ``np.linalg.cholesky`` on ``(N, M, L)`` stacks of 2×2 matrices spends
    most of its time per matrix. Non-finite entries give non-finite results, as there.
    """
    nu = innovations(z, z_hat)
    S = np.asarray(S, dtype=float)
    if S.ndim == nu.ndim:  # (..., L, 2, 2): the same for every measurement
        S = S[..., None, :, :, :]
    s00, s10, s11 = S[..., 0, 0], S[..., 1, 0], S[..., 1, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        l00 = np.sqrt(s00)
        l10 = s10 * (1.0 / l00)
        d11 = s11 - l10 * l10
        l11 = np.sqrt(d11)
    bad = (s00 <= 0) | (d11 <= 0)  # NaN compares False: left to propagate
    if bad.any():
        j = int(np.nonzero(bad)[-1][0])  # the last axis is the landmarks'
        raise EstimatorError(
            f"association: innovation covariance of landmark {j} is not positive definite"
        )
    # solve L y = ν for 2×2 lower-triangular L
    y0 = nu[..., 0] / l00
    y1 = (nu[..., 1] - l10 * y0) / l11
    D2 = y0**2 + y1**2
    logdet = 2.0 * np.log(l00 * l11) + 2.0 * np.log(2.0 * np.pi)
    if logdet.shape != D2.shape:  # S per landmark: one value for all the measurements
        logdet = np.broadcast_to(logdet, D2.shape).copy()
    return D2, logdet


def descriptor_d2(
    d: ArrayLike, d_hat: ArrayLike, var_hat: ArrayLike, sigma: float
) -> tuple[FloatArray, NDArray[np.bool_]]:  # fmt: skip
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
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Each particle's landmark descriptors from running sums: ``(d̂, var)`` ``(N, L)``, the mean
    of the ``desc_n`` values paired with a slot and ``σ² / n`` (NaN and ∞ where ``n = 0``), as
    :class:`DescriptorMeans` for one map."""
    n = np.asarray(desc_n, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (np.where(n > 0, np.asarray(desc_sum, dtype=float) / n, np.nan),
                np.where(n > 0, sigma**2 / n, np.inf))  # fmt: skip


def add_particle_descriptors(
    desc_sum: FloatArray, desc_n: IntArray, slots: IntArray, d: ArrayLike
) -> None:  # fmt: skip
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
    D2: FloatArray, logdet: FloatArray, D2_accept: FloatArray | None, logdet_R: FloatArray,
    d: ArrayLike, desc_sum: ArrayLike, desc_n: ArrayLike, sigma: float, accept_prob: float,
    new_prob: float, in_new_test: bool = True,
) -> MLDescriptorTests:  # fmt: skip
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
    logdet_d = np.where(both, np.log(2.0 * np.pi * (sigma**2 + var[:, None, :])),
                        np.where(has[:, None], as_new, 0.0))  # fmt: skip
    log_p0 = -0.5 * (n2 + logdet_R + np.where(has, as_new, 0.0))
    return MLDescriptorTests(
        D2 + Dd, logdet + logdet_d, None if D2_accept is None else D2_accept + Dd,
        None if in_new_test else D2, acc, new3 if in_new_test else n2, log_p0,
        -0.5 * (Dd + logdet_d),
    )  # fmt: skip


def descriptors_after_step(
    desc_sum: FloatArray, desc_n: IntArray, assoc: IntArray, d: ArrayLike
) -> tuple[FloatArray, IntArray]:  # fmt: skip
    """Copies of a particle set's descriptor sums with each paired row ``assoc (N, M) ≥ 0``
    folded in (:func:`add_particle_descriptors`)."""
    s, n = desc_sum.copy(), desc_n.copy()
    add_particle_descriptors(s, n, assoc, d)
    return s, n


def place_new_descriptors(
    desc_sum: FloatArray, desc_n: IntArray, n_i: IntArray, slot: IntArray, values: ArrayLike
) -> None:  # fmt: skip
    """New landmarks' descriptor sums (from :func:`place_new_landmarks`' particles and slots):
    the one value each was created from (none if NaN), in place."""
    v = np.asarray(values, dtype=float)
    desc_sum[n_i, slot] = np.where(np.isfinite(v), v, 0.0)
    desc_n[n_i, slot] = np.isfinite(v)


def descriptor_gates(
    both: NDArray[np.bool_], accept_prob: float, new_prob: float
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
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
    D2: FloatArray, D2_new: FloatArray | None, d: ArrayLike, means: DescriptorMeans,
    ids: Sequence[int], accept_prob: float, new_prob: float, in_new_test: bool = True,
) -> NNTests:  # fmt: skip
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
        for i, v in zip(np.asarray(ids).tolist(), np.asarray(values, dtype=float).tolist(),
                        strict=True):  # fmt: skip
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
        raise EstimatorError(f"{who} on '{log.name}': assoc_descriptor_sigma is set but the Log's "
                             "measurements have no descriptor")  # fmt: skip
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


# --------------------------------------------------------------------------------------------
# assignment


def greedy_assign(score: ArrayLike, allowed: ArrayLike) -> IntArray:
    """Exclusive assignment, best score first: each measurement gets at most one landmark and each
    landmark at most one measurement.

    ``score`` (..., M, L), lower is better; ``allowed`` (..., M, L) bool. Returns (..., M) landmark
    indices or −1 (unassigned). Vectorised over the leading axes; the loop runs M times.
    """
    s = np.array(score, dtype=float)
    ok = np.asarray(allowed, dtype=bool)
    lead, (M, L) = s.shape[:-2], s.shape[-2:]
    s = np.where(ok, s, np.inf).reshape(-1, M, L)
    out = np.full((s.shape[0], M), -1, np.int64)
    if L == 0 or M == 0:
        return out.reshape(*lead, M)
    rows = np.arange(s.shape[0])
    for _ in range(M):  # at most M pairs per particle
        flat = s.reshape(len(s), -1)
        best = flat.argmin(1)
        live = np.isfinite(flat[rows, best])
        if not live.any():
            break
        i, j = best // L, best % L
        r = rows[live]
        out[r, i[live]] = j[live]
        s[r, i[live], :] = np.inf
        s[r, :, j[live]] = np.inf
    return out.reshape(*lead, M)


def _decide(assigned: IntArray, D2: FloatArray, new_gate: float | ArrayLike) -> IntArray:
    """Unassigned measurements: NEW when beyond the new-landmark gate of every landmark, else
    REJECT."""
    far = (np.asarray(new_gate) < D2).all(-1) if D2.shape[-1] else np.ones(assigned.shape, bool)
    return np.where(assigned >= 0, assigned, np.where(far, NEW, REJECT)).astype(np.int64)


def nearest_neighbour(
    D2: ArrayLike, accept: float | ArrayLike, new: float | ArrayLike, exclusive: bool = True,
    D2_new: ArrayLike | None = None, score: ArrayLike | None = None,
) -> IntArray:  # fmt: skip
    """Nearest neighbour with a Mahalanobis gate and new-landmark creation.

    ``D2`` (..., M, L) from :func:`mahalanobis2`. Returns (..., M): landmark index, :data:`NEW`
    or :data:`REJECT`. With ``exclusive``, a landmark goes to its closest measurement and the
    others fall back to their next candidate (greedy by D²). ``D2_new`` (same shape): the D²
    the new-landmark test uses, when it is made at another R than the pairing
    (:attr:`AssociationConfig.accept_scale`); ``None``: ``D2``. ``accept`` and ``new`` are
    scalars or broadcast against ``D2`` (per-pair gates, :func:`descriptor_gates`). ``score``
    (same shape, lower is better): the ranking of the candidates inside the gate, when it is not
    ``D2`` (:attr:`NNTests.score`).
    """
    D2 = np.asarray(D2, dtype=float)
    D2n = D2 if D2_new is None else np.asarray(D2_new, dtype=float)
    rank = D2 if score is None else np.asarray(score, dtype=float)
    if D2n.shape != D2.shape or rank.shape != D2.shape:
        raise EstimatorError(f"nearest_neighbour: D2_new has shape {D2n.shape}, score "
                             f"{rank.shape}, D2 {D2.shape}")  # fmt: skip
    allowed = np.asarray(accept) >= D2
    if exclusive:
        a = greedy_assign(rank, allowed)
    elif D2.shape[-1] == 0:
        a = np.full(D2.shape[:-1], -1, np.int64)
    else:
        j = rank.argmin(-1)
        a = np.where(np.take_along_axis(allowed, j[..., None], -1)[..., 0], j, -1)
    return _decide(a, D2n, new)


def ml_per_particle(
    D2: ArrayLike, logdet: ArrayLike, accept: float | ArrayLike, new: float | ArrayLike,
    exclusive: bool = True, valid: ArrayLike | None = None, D2_accept: ArrayLike | None = None,
    D2_new: ArrayLike | None = None,
) -> tuple[IntArray, FloatArray]:  # fmt: skip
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
    D2a = D2 if D2_accept is None else np.asarray(D2_accept, dtype=float)
    D2n = D2 if D2_new is None else np.asarray(D2_new, dtype=float)
    if D2a.shape != D2.shape or D2n.shape != D2.shape:
        raise EstimatorError(f"ml_per_particle: D2_accept has shape {D2a.shape}, D2_new "
                             f"{D2n.shape}, D2 {D2.shape}")  # fmt: skip
    ll = -0.5 * (D2 + np.asarray(logdet, dtype=float))
    if valid is not None:
        v = np.asarray(valid, dtype=bool)[:, None, :]
        D2 = np.where(v, D2, np.inf)
        D2a = np.where(v, D2a, np.inf)
        D2n = np.where(v, D2n, np.inf)
        ll = np.where(v, ll, -np.inf)
    allowed = np.asarray(accept) >= D2a
    if exclusive:
        a = greedy_assign(-ll, allowed)
    elif D2.shape[-1] == 0:
        a = np.full(D2.shape[:-1], -1, np.int64)
    else:
        j = np.where(allowed, ll, -np.inf).argmax(-1)
        a = np.where(np.take_along_axis(allowed, j[..., None], -1)[..., 0], j, -1)
    out = _decide(a, D2n, new)
    chosen = np.take_along_axis(ll, np.maximum(out, 0)[..., None], -1)[..., 0] if ll.shape[-1] else (
        np.zeros(out.shape)
    )  # fmt: skip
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
    D2: FloatArray, logdet: FloatArray, D2_accept: FloatArray | None, R: FloatArray,
    valid: ArrayLike, accept_prob: float, new_prob: float, *,
    descriptors: ArrayLike | None = None, desc_sum: ArrayLike | None = None,
    desc_n: ArrayLike | None = None, descriptor_sigma: float | None = None,
    descriptor_new: bool = True, who: str = "ml_scan",
) -> MLScan:  # fmt: skip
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
            raise EstimatorError(f"{who}: descriptor_sigma needs descriptors and a particle set "
                                 "with desc_sum/desc_n")  # fmt: skip
        cue = ml_with_descriptor(D2, logdet, D2_accept, ld, descriptors, desc_sum, desc_n,
                                 descriptor_sigma, accept_prob, new_prob, descriptor_new)  # fmt: skip
        D2, logdet, D2_accept, D2n = cue.D2, cue.logdet, cue.D2_accept, cue.D2_new
        acc_g, new_g, log_p0 = cue.accept, cue.new, cue.log_p0
    assoc, _ = ml_per_particle(D2, logdet, acc_g, new_g, True, valid, D2_accept, D2n)
    return MLScan(assoc, D2, logdet, log_p0, cue)


def jcbb(
    z: ArrayLike,
    z_hat: ArrayLike,
    C_joint: ArrayLike,
    R: ArrayLike,
    accept_prob: float = 0.999,
    new_prob: float = 0.99999,
    max_nodes: int = 100_000,
    R_new: ArrayLike | None = None,
) -> IntArray:
    """Joint compatibility branch and bound (Neira & Tardós 2001).

    Finds the hypothesis ``H = (j_1 … j_M)`` (landmark or none per measurement) with the most
    pairings — ties broken by the smallest joint D² — whose joint innovation passes
    ``D²_H = ν_Hᵀ S_H⁻¹ ν_H ≤ χ²_{2k}(accept_prob)`` (k pairings), with
    ``S_H = C_joint[J, J] + blockdiag(R_i)``: the joint test sees the correlation every
    prediction shares through the robot pose, which individual gating ignores.

    Parameters
    ----------
    z : (M, 2)
    z_hat : (L, 2)
    C_joint : (2L, 2L)
        Joint covariance of the predicted measurements without R (``H P Hᵀ`` of the EKF, rows
        ``2j, 2j+1`` for landmark j).
    R : (2, 2) or (M, 2, 2)
    max_nodes : int
        Bound on the nodes visited; beyond it the best hypothesis so far is returned.
    R_new : (2, 2) or (M, 2, 2), optional
        The R of the individual new-landmark test when it differs from the pairing's ``R``
        (:attr:`AssociationConfig.accept_scale`); ``None``: ``R``.

    Returns
    -------
    (M,) landmark index, :data:`NEW` or :data:`REJECT` (unpaired measurements: NEW when outside the
    individual new-landmark gate of every landmark).
    """
    z = np.asarray(z, dtype=float)
    zh = np.asarray(z_hat, dtype=float)
    C = np.asarray(C_joint, dtype=float)
    M, L = len(z), len(zh)
    Rm = np.broadcast_to(np.asarray(R, dtype=float), (M, 2, 2))
    if C.shape != (2 * L, 2 * L):
        raise EstimatorError(f"jcbb: C_joint has shape {C.shape}, expected {(2 * L, 2 * L)}")
    if M == 0:
        return np.zeros(0, np.int64)
    diag = np.stack([C[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] for j in range(L)]) if L else (
        np.zeros((0, 2, 2))
    )  # fmt: skip
    S_ind = diag[None, :, :, :] + Rm[:, None, :, :]  # (M, L, 2, 2)
    D2, _ = mahalanobis2(z, zh, S_ind) if L else (np.zeros((M, 0)), None)
    acc1, new1 = gates(2, accept_prob, new_prob)
    nu_all = innovations(z, zh)  # (M, L, 2)
    thresholds = [0.0] + [float(chi2.ppf(accept_prob, 2 * k)) for k in range(1, M + 1)]
    order = np.argsort(D2, axis=1)
    cands = [[int(j) for j in order[i] if D2[i, j] <= acc1] for i in range(M)]

    best: dict[str, object] = {"pairs": 0, "d2": np.inf, "H": [-1] * M}
    nodes = 0

    def joint_d2(H: Sequence[int]) -> float:
        idx = [(i, j) for i, j in enumerate(H) if j >= 0]
        if not idx:
            return 0.0
        rows = np.concatenate([[2 * j, 2 * j + 1] for _, j in idx])
        S = C[np.ix_(rows, rows)].copy()
        for k, (i, _) in enumerate(idx):
            S[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] += Rm[i]
        nu = np.concatenate([nu_all[i, j] for i, j in idx])
        try:
            cf = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            return np.inf
        y = np.linalg.solve(cf, nu)
        return float(y @ y)

    def recurse(H: list[int], i: int, pairs: int) -> None:
        nonlocal nodes
        nodes += 1
        if nodes > max_nodes:
            return
        if i == M:
            d2 = joint_d2(H)
            if pairs > best["pairs"] or (pairs == best["pairs"] and d2 < best["d2"]):  # type: ignore[operator]
                best.update(pairs=pairs, d2=d2, H=list(H))
            return
        used = {j for j in H if j >= 0}
        for j in cands[i]:
            if j in used:
                continue
            H[i] = int(j)
            if joint_d2(H) <= thresholds[pairs + 1]:
                recurse(H, i + 1, pairs + 1)
            H[i] = -1
        if pairs + (M - i - 1) >= best["pairs"]:  # type: ignore[operator]
            recurse(H, i + 1, pairs)

    recurse([-1] * M, 0, 0)
    H = np.asarray(best["H"], dtype=np.int64)
    if R_new is not None and L:
        Rn = np.broadcast_to(np.asarray(R_new, dtype=float), (M, 2, 2))
        D2, _ = mahalanobis2(z, zh, diag[None, :, :, :] + Rn[:, None, :, :])
    return _decide(H, D2, new1)


# --------------------------------------------------------------------------------------------
# pruning


def predicted_visible(z_hat: ArrayLike, max_range: float, fov: float = np.pi) -> NDArray[np.bool_]:
    """Landmarks the sensor should see: predicted range ≤ ``max_range`` and |bearing| ≤ ``fov``."""
    zh = np.asarray(z_hat, dtype=float)
    return np.asarray((zh[..., 0] <= max_range) & (np.abs(zh[..., 1]) <= fov))


def update_counters(
    counts: ArrayLike, seen: ArrayLike, visible: ArrayLike, exists: ArrayLike | None = None
) -> tuple[IntArray, NDArray[np.bool_]]:
    """Montemerlo's feature elimination (2003 §4.3.4), vectorised over particles.

    ``counts`` (..., L) int; ``seen`` (..., L) landmarks paired with a measurement this scan;
    ``visible`` (..., L) those predicted inside the sensor's range and field of view. A seen
    landmark's counter goes up by one, a visible but unseen one's down by one.

    Returns
    -------
    counts (..., L), remove (..., L)
        The new counters and the (existing) landmarks whose counter dropped below zero.
    """
    c = np.asarray(counts, dtype=np.int64)
    s = np.asarray(seen, dtype=bool)
    v = np.asarray(visible, dtype=bool)
    c = c + s.astype(np.int64) - (v & ~s).astype(np.int64)
    remove = c < 0
    if exists is not None:
        remove &= np.asarray(exists, dtype=bool)
    return c, remove


# --------------------------------------------------------------------------------------------
# per-particle landmark bookkeeping after ML association (the FastSLAM family)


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


# --------------------------------------------------------------------------------------------
# an online front end with a global landmark list


@dataclass
class OnlineAssociator:
    """Association front end for an estimator that keeps one global landmark list (iSAM2 from its
    marginals, or an EKF): give it the current estimate, get global landmark ids back.

    Each call :meth:`associate` predicts every landmark with :func:`predict` (pose and landmark
    marginals, cross terms if the estimator has them), pairs by NN or JCBB (the joint
    covariance built from the shared pose marginal: ``C_jk = Hx_j Pxx Hx_kᵀ`` off the diagonal),
    allocates a new id for each :data:`NEW` measurement (``next_id`` onwards), and with
    ``config.prune`` updates the counters of the landmarks created from then on; :meth:`associate`
    returns the ids to remove as well. Ids are never reused.

    Parameters
    ----------
    sensor : BearingRangeSensor
    R : (2, 2)
        Measurement noise covariance.
    config : AssociationConfig
    max_range, fov : float
        For predicting which landmarks should have been seen (pruning).
    """

    sensor: BearingRangeSensor
    R: FloatArray
    config: AssociationConfig = field(default_factory=AssociationConfig)
    max_range: float = np.inf
    fov: float = np.pi
    next_id: int = 0
    counters: dict[int, int] = field(default_factory=dict)
    descriptor_means: DescriptorMeans | None = None

    def __post_init__(self) -> None:
        if self.config.descriptor_sigma is not None and self.descriptor_means is None:
            self.descriptor_means = DescriptorMeans(self.config.descriptor_sigma)

    def associate(
        self,
        z: ArrayLike,
        pose: ArrayLike,
        P_pose: ArrayLike,
        ids: Sequence[int],
        landmarks: ArrayLike,
        P_landmarks: ArrayLike,
        P_cross: ArrayLike | None = None,
        P_landmark_joint: ArrayLike | None = None,
        descriptors: ArrayLike | None = None,
    ) -> tuple[IntArray, list[int]]:
        """Global landmark id per measurement (a fresh id for a new landmark, −2 for rejected)
        and the ids whose counter fell below zero (to be removed by the caller).

        ``P_cross`` (L, 3, 2) pose-landmark and ``P_landmark_joint`` (L, L, 2, 2) landmark-landmark
        covariances, when the estimator has them (a joint marginal), make JCBB's joint
        prediction covariance exact: ``C_jk = Hx_j Pxx Hx_kᵀ + Hx_j Pxl_k Hm_kᵀ +
        Hm_j Plx_j Hx_kᵀ + Hm_j Pl_jl_k Hm_kᵀ`` (Neira & Tardós 2001 eq. 9); without them only the
        shared pose term is off the diagonal.

        ``descriptors`` (M,), the rows' measured descriptors, are needed when
        ``config.descriptor_sigma`` is set: each pair's test then includes :func:`descriptor_d2`
        against the landmark's mean so far (:attr:`descriptor_means`), which the paired and new
        rows update."""
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
        ids = [int(i) for i in ids]
        if self.config.method not in ("nn", "jcbb"):
            raise EstimatorError(
                f"OnlineAssociator: method must be 'nn' or 'jcbb', got {self.config.method!r}"
            )
        dm = self.descriptor_means
        desc = np.full(len(z), np.nan)
        if dm is not None:
            if descriptors is None:
                raise EstimatorError("OnlineAssociator: descriptor_sigma is set but no descriptors "
                                     "were passed")  # fmt: skip
            desc = np.asarray(descriptors, dtype=float).reshape(len(z))
        acc, new = gates(2, self.config.accept_prob, self.config.new_prob)
        local: IntArray
        z_hat = np.zeros((0, 2))
        if len(lm) == 0:
            local = np.full(len(z), NEW, np.int64)
        else:
            Pl = np.asarray(P_landmarks, dtype=float).reshape(-1, 2, 2)
            z_hat, Hx, _, Cd = predict(self.sensor, pose, lm, P_pose, Pl, P_cross)
            R_acc = self.config.accept_scale**2 * self.R
            if self.config.method == "nn":
                D2, _ = mahalanobis2(z, z_hat, Cd + R_acc)
                D2n = None if self.config.accept_scale == 1.0 else (
                    mahalanobis2(z, z_hat, Cd + self.R)[0])  # fmt: skip
                acc_g: float | FloatArray = acc
                new_g: float | FloatArray = new
                rank: FloatArray | None = None
                if dm is not None:
                    t = with_descriptor(D2, D2n, desc, dm, ids, self.config.accept_prob,
                                        self.config.new_prob, self.config.descriptor_new)  # fmt: skip
                    D2, D2n, acc_g, new_g, rank = t.D2, t.D2_new, t.accept, t.new, t.score
                local = nearest_neighbour(D2, acc_g, new_g, self.config.exclusive, D2n, rank)
            else:
                Pxx = np.asarray(P_pose, dtype=float)
                n2 = 2 * len(lm)
                Cj = np.einsum("jab,bc,kdc->jakd", Hx, Pxx, Hx)
                if P_cross is not None and P_landmark_joint is not None:
                    Pxl = np.asarray(P_cross, dtype=float)
                    Pll = np.asarray(P_landmark_joint, dtype=float)
                    _, _, Hm, _ = predict(self.sensor, pose, lm)
                    X = np.einsum("jab,kbc,kdc->jakd", Hx, Pxl, Hm)
                    Cj = Cj + X + np.einsum("jakd->kdja", X)
                    Cj = (Cj + np.einsum("jab,jkbc,kdc->jakd", Hm, Pll, Hm)).reshape(n2, n2)
                    Cj = 0.5 * (Cj + Cj.T)
                else:
                    Cj = Cj.reshape(n2, n2)
                    for j in range(len(lm)):  # diagonal blocks: the full marginal prediction
                        Cj[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = Cd[j]
                local = jcbb(z, z_hat, Cj, R_acc, self.config.accept_prob, self.config.new_prob,
                             R_new=None if self.config.accept_scale == 1.0 else self.R)  # fmt: skip
        out = np.full(len(z), REJECT, np.int64)
        for i, a in enumerate(local):  # per measurement of one scan
            if a >= 0:
                out[i] = ids[a]
            elif a == NEW:
                out[i] = self.next_id
                self.counters[self.next_id] = 0  # raised to 1 below: seen once
                self.next_id += 1
        if dm is not None:
            dm.add(out, desc)
        removed: list[int] = []
        if self.config.prune and self.counters and len(lm):
            tracked = [k for k, i in enumerate(ids) if i in self.counters]
            if tracked:
                seen = np.isin(np.asarray(ids)[tracked], out)
                vis = predicted_visible(z_hat[tracked], self.max_range, self.fov)
                c0 = np.array([self.counters[ids[k]] for k in tracked])
                c1, rm = update_counters(c0, seen, vis)
                for k, c, r in zip(tracked, c1, rm, strict=True):
                    self.counters[ids[k]] = int(c)
                    if r:
                        removed.append(ids[k])
                        del self.counters[ids[k]]
                        if dm is not None:
                            dm.remove(ids[k])
        for i in out[out >= 0]:  # the new ones are seen once
            if int(i) in self.counters and int(i) not in ids:
                self.counters[int(i)] += 1
        return out, removed


# --------------------------------------------------------------------------------------------
# hiding and scoring


def hide_associations(log: Log) -> Log:
    """The Log with every landmark id set to −1 and the true ids kept in ``truth.association``."""
    meas = log.measurements
    truth = log.truth
    true_ids = meas.landmark_id.copy()
    if truth is None:
        truth = Truth(np.zeros(0), np.zeros((0, 3)), source=log.name, association=true_ids)
    elif truth.association is None:
        truth = dataclasses.replace(truth, association=true_ids)
    hidden = dataclasses.replace(meas, landmark_id=np.full(len(meas), -1, np.int64))
    meta = {**log.meta, "associations_hidden": True}
    return log.replace(measurements=hidden, truth=truth, meta=meta)


@dataclass(frozen=True)
class AssociationScore:
    """How an association compares with the true ids.

    Estimated ids are matched one-to-one to true ids maximising the number of agreeing rows
    (Hungarian algorithm on the contingency table); ``accuracy`` is the fraction of all rows whose
    estimated id is matched to their true id (rejected rows count as wrong; ``accuracy_accepted``
    leaves them out).
    """

    n: int
    n_correct: int
    n_rejected: int
    accuracy: float
    accuracy_accepted: float
    n_landmarks_true: int
    n_landmarks_estimated: int


def _contingency(est: IntArray, tru: IntArray) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """Estimated and true ids of the rows both give (``≥ 0``), their contingency table and its
    one-to-one matching maximising agreeing rows (Hungarian): ``(e_u, t_u, table, pairs)``,
    ``pairs`` (P, 2) indices into ``e_u`` and ``t_u``."""
    from scipy.optimize import linear_sum_assignment

    ok = (est >= 0) & (tru >= 0)
    e_u, e_i = np.unique(est[ok], return_inverse=True)
    t_u, t_i = np.unique(tru[ok], return_inverse=True)
    table = np.zeros((len(e_u), len(t_u)), np.int64)
    np.add.at(table, (e_i, t_i), 1)
    r, c = linear_sum_assignment(-table)
    return e_u, t_u, table, np.column_stack([r, c]).astype(np.int64)


def _row_ids(estimated: ArrayLike, true_ids: ArrayLike, who: str) -> tuple[IntArray, IntArray]:
    est = np.asarray(estimated, dtype=np.int64)
    tru = np.asarray(true_ids, dtype=np.int64)
    if est.shape != tru.shape:
        raise EvaluationError(f"{who}: {len(est)} estimated ids but {len(tru)} true ids")
    return est, tru


def match_landmark_ids(estimated: ArrayLike, true_ids: ArrayLike) -> dict[int, int]:
    """The true landmark id of each estimated one, from the rows' ids: the one-to-one matching
    that maximises the rows on which they agree (as :func:`score_association` scores it).
    Estimated ids left unmatched (duplicates of a landmark, spurious ones) are not in the dict.
    Rows rejected (``< 0``) or without a true id (``< 0``) take no part."""
    est, tru = _row_ids(estimated, true_ids, "match_landmark_ids")
    e_u, t_u, table, pairs = _contingency(est, tru)
    return {int(e_u[r]): int(t_u[c]) for r, c in pairs if table[r, c] > 0}


def score_association(estimated: ArrayLike, true_ids: ArrayLike) -> AssociationScore:
    """Score per-row estimated landmark ids (``< 0`` = rejected) against the true ids."""
    est, tru = _row_ids(estimated, true_ids, "score_association")
    acc = est >= 0
    n_rej = int((~acc).sum())
    if not acc.any():
        return AssociationScore(len(est), 0, n_rej, 0.0, float("nan"), len(np.unique(tru)), 0)
    e_u, _, table, pairs = _contingency(est, tru)
    correct = int(table[pairs[:, 0], pairs[:, 1]].sum())
    return AssociationScore(
        n=len(est),
        n_correct=correct,
        n_rejected=n_rej,
        accuracy=correct / len(est),
        accuracy_accepted=correct / int(acc.sum()),
        n_landmarks_true=len(np.unique(tru)),
        n_landmarks_estimated=len(e_u),
    )


# --------------------------------------------------------------------------------------------
# association along given poses (isolates the association from the estimator)


def associate_known_poses(
    log: Log,
    poses: ArrayLike,
    config: AssociationConfig,
    *,
    pose_cov: ArrayLike | None = None,
    n_particles: int = 1,
    rng: np.random.Generator | None = None,
    max_landmarks: int | None = None,
) -> IntArray:
    """Associate a Log's measurements while mapping from given poses (e.g. the true ones).

    Landmarks are 2-D EKFs initialised by the inverse sensor model and updated with each paired
    measurement (R = ``log.R``). ``nn``/``jcbb`` keep one map; ``pose_cov`` (3, 3), if given, is
    the pose uncertainty entered into the prediction (the shared term JCBB exploits). ``ml``
    keeps ``n_particles`` maps, each particle at ``poses[k]`` plus its own draw from
    ``N(0, pose_cov)`` (``rng`` required then), vectorised over particles; the first particle's
    association is returned. Measurement ids of the Log are not read.

    Returns
    -------
    (M,) int
        Per measurement row, the id of the landmark it was assigned to (ids in order of creation)
        or :data:`REJECT`.
    """
    poses = np.asarray(poses, dtype=float)
    meas = log.measurements
    if len(poses) != log.num_poses:
        raise EstimatorError(f"associate_known_poses: {len(poses)} poses for {log.num_poses}")
    if config.method == "known":
        return meas.landmark_id.copy()
    sensor = BearingRangeSensor(log.sensor_offset)
    R = np.asarray(log.R(), dtype=float).reshape(-1, 2, 2)
    acc, new = gates(2, config.accept_prob, config.new_prob)
    N = n_particles if config.method == "ml" else 1
    Pp = None if pose_cov is None else np.asarray(pose_cov, dtype=float)
    if config.method == "ml" and N > 1 and Pp is not None and rng is None:
        raise EstimatorError("associate_known_poses: ml with pose_cov needs rng")
    cap = max_landmarks or max(16, len(meas))
    mu = np.zeros((N, 16, 2))
    P = np.tile(np.eye(2), (N, 16, 1, 1))
    n_lm = np.zeros(N, np.int64)
    out = np.full(len(meas), REJECT, np.int64)
    ks = np.unique(meas.pose_index)
    for k in ks:  # a recursion in time
        sl = meas.at_pose(int(k))
        z = np.column_stack([meas.range[sl], meas.bearing[sl]])
        Rk = R[0] if len(R) == 1 else R[sl][0]
        pose = np.broadcast_to(poses[k], (N, 3)).copy()
        if config.method == "ml" and Pp is not None and N > 1:
            pose += rng.multivariate_normal(np.zeros(3), Pp, size=N)  # type: ignore[union-attr]
        L = int(n_lm.max())
        if L:
            z_hat, _, _, C = predict(sensor, pose, mu[:, :L], Pp, P[:, :L])
            valid = np.arange(L)[None, :] < n_lm[:, None]
            s2 = config.accept_scale**2
            D2, logdet = mahalanobis2(z, z_hat, C + Rk)  # the new test and likelihoods: R
            D2 = np.where(valid[:, None, :], D2, np.inf)
            D2a = None if s2 == 1.0 else np.where(
                valid[:, None, :], mahalanobis2(z, z_hat, C + s2 * Rk)[0], np.inf)  # fmt: skip
            if config.method == "nn":
                a = nearest_neighbour(D2 if D2a is None else D2a, acc, new, config.exclusive, D2)
            elif config.method == "ml":
                a, _ = ml_per_particle(D2, logdet, acc, new, config.exclusive, valid, D2a)
            else:
                _, Hx, _, _ = predict(sensor, pose[0], mu[0, :L])
                Cj = np.zeros((2 * L, 2 * L))
                if Pp is not None:
                    Cj = np.einsum("jab,bc,kdc->jakd", Hx, Pp, Hx).reshape(2 * L, 2 * L)
                for j in range(L):
                    Cj[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = C[0, j]
                a = jcbb(z, z_hat[0], Cj, s2 * Rk, config.accept_prob, config.new_prob,
                         R_new=None if s2 == 1.0 else Rk)[None, :]  # fmt: skip
        else:
            a = np.full((N, len(z)), NEW, np.int64)
        # EKF update of the paired landmarks, vectorised over (particle, measurement)
        n_i, m_i = np.nonzero(a >= 0)
        if len(n_i):
            lj = a[n_i, m_i]
            zh = sensor.h(pose[n_i], mu[n_i, lj])
            _, Hm_ = sensor.jacobians(pose[n_i], mu[n_i, lj])
            Pj = P[n_i, lj]
            S = Hm_ @ Pj @ np.swapaxes(Hm_, -1, -2) + Rk
            K = Pj @ np.swapaxes(Hm_, -1, -2) @ np.linalg.inv(S)
            nu = sensor.residual(z[m_i], zh)
            mu[n_i, lj] = mu[n_i, lj] + (K @ nu[..., None])[..., 0]
            IKH = np.eye(2) - K @ Hm_
            Pn = IKH @ Pj @ np.swapaxes(IKH, -1, -2) + K @ Rk @ np.swapaxes(K, -1, -2)  # Joseph
            P[n_i, lj] = 0.5 * (Pn + np.swapaxes(Pn, -1, -2))
        # new landmarks, in measurement order per particle
        is_new = a == NEW
        count = is_new.sum(1)
        need = int((n_lm + count).max())
        if need > mu.shape[1]:
            grow = max(need, 2 * mu.shape[1])
            if grow > cap:
                raise EstimatorError(
                    f"associate_known_poses: more than {cap} landmarks at pose {k}"
                )
            mu = np.concatenate([mu, np.zeros((N, grow - mu.shape[1], 2))], 1)
            P = np.concatenate([P, np.tile(np.eye(2), (N, grow - P.shape[1], 1, 1))], 1)
        n_i, m_i = np.nonzero(is_new)
        if len(n_i):
            slot = n_lm[n_i] + (np.cumsum(is_new, 1) - 1)[n_i, m_i]
            mu[n_i, slot] = sensor.inverse(pose[n_i], z[m_i])
            _, Jz = sensor.inverse_jacobians(pose[n_i], z[m_i])
            P[n_i, slot] = Jz @ Rk @ np.swapaxes(Jz, -1, -2)
            a = a.copy()
            a[n_i, m_i] = slot
        n_lm = n_lm + count
        first = a[0]
        out[sl] = np.where(first >= 0, first, REJECT)
    return out


def pass_index(landmark_id: ArrayLike, times: ArrayLike, gap: float) -> tuple[IntArray, int]:
    """The *pass* of each row and the number of passes: a landmark's rows, in time order, split
    where consecutive ones are more than ``gap`` [s] apart. Passes are numbered in landmark,
    then time order (ties keep the rows' order)."""
    lid = np.asarray(landmark_id)
    t = np.asarray(times, dtype=float)
    order = np.lexsort((t, lid))  # by landmark, then in time (stable)
    t_o, l_o = t[order], lid[order]
    new = (
        np.r_[True, (l_o[1:] != l_o[:-1]) | (np.diff(t_o) > gap)] if len(lid) else np.zeros(0, bool)
    )
    out = np.empty(len(lid), np.int64)
    out[order] = np.cumsum(new) - 1
    return out, int(new.sum())

"""Range-only beacon start-up: 2D particle filters, vectorised over any leading axes, and the
one rule by which a beacon enters a filter's map.

A beacon filter is a cloud of ``B`` points ``(..., B, 2)`` with log-weights ``(..., B)``. The EKF
(Herranz et al. 2016, Alg. 1 lines 6-13) and the particle filters with landmark EKFs (FastSLAM,
UFastSLAM) keep one per beacon not yet in their map; range-only FastSLAM (Herranz et al. 2016,
Alg. 2 lines 12-17) keeps one per beacon per path particle, ``(N, L, B, 2)``.

- **Range model** ``r = a ‖m − s‖ + b + ε``, ``ε ~ N(0, σ²)``: ``b`` a known range bias and ``a``
  a known range scale (both default to the ideal 0 and 1). The CMU Plaza ranges follow
  ``a ≈ 1.07, b ≈ 0`` with residual σ ≈ 0.55 m on both runs (measured on the ground truth,
  ``benchmarks/bench_filters.py``): their "2.8 m bias" is a 7 % scale error.
- **Ring initialisation** from the first range ``r``: points at angles spread uniformly round the
  sensor (stratified, so the ring is covered evenly) and radii ``(r − b + σ_r ε) / a``.
- **Update** with a later range: ``log w += log N(r; a ‖m − s‖ + b, σ²)``; the filter's predictive
  likelihood ``p(r | past ranges) = Σ w_i N(r; a ‖m_i − s‖ + b, σ²)`` is returned as well, since it
  is the importance weight of a FastSLAM path particle (Herranz et al. 2016, Alg. 2 line 17).
- **Resampling** when ``N_eff < threshold · B``, systematic, followed by a Gaussian kernel jitter
  of bandwidth ``h = jitter · (4 / (B (d + 2)))^{1/(d+4)}`` times the cloud's Cholesky factor (the
  regularised particle filter of Musso, Oudjane & Le Gland 2001, Silverman's rule with d = 2):
  without it a static beacon's cloud collapses onto a few points after a few resamplings.
- **Convergence** (Herranz et al. 2016 §4.1): one cluster, and Mardia's multivariate skewness and
  kurtosis test does not reject normality.

The start-up (:func:`beacon_start_step`, one range at a time; :class:`BeaconInitOptions`) that
every filter starting beacons from ranges uses:

1. the first range rings a new filter round the sensor (Alg. 1 line 7);
2. the filter treats the sensor positions as known, so the range variance it uses also carries the
   position uncertainty accrued since it started (the drift: the largest eigenvalue of
   ``P_pp(now) − P_pp(start)``, a bound of ``uᵀ ΔP u``); the uncertainty the robot had already is
   common to all its ranges and moves the whole cloud with the robot, which the anchored entry
   (below) accounts for;
3. from ``beacon_min_updates`` ranges on, each range first tests convergence of the cloud so far
   (line 9); after ``beacon_confirm`` consecutive passes the beacon is **entered**, with
   ``beacon_refine`` only once the Gauss-Newton fit of the filter's ranges (:func:`refine_beacon`)
   beats the fit from the mirror image by ``beacon_mirror_gap`` — otherwise the entry is
   **rejected** and the count restarts; a beacon that is not entered takes the range (line 12);
4. the entered mean and covariance are the fit's (or the cloud's moments), relative to the robot:
   the filter enters it anchored to its current position (the EKF ``m = p + d``, ``Cov d = Σ``;
   FastSLAM ``μ^i = x̂^i + (m̂ − x̄)`` in every particle, :func:`shared_beacon_start`); the range
   of the entering step goes to the map's filter, none of the earlier ones does.

Herranz et al. 2016 as written are two settings of these options: Alg. 1's entry at the first
passed test, from the cloud's moments (:data:`FIRST_CONVERGENCE`), and Alg. 2's per-particle
rings on first sight (``ROFastSLAMConfig.beacon_init="ring"``, which starts no shared filter).

References
----------
F. Herranz, A. Llamazares, E. Molinos, M. Ocaña, M. A. Sotelo, "WiFi SLAM algorithms: an
experimental comparison", Robotica 34(4), 2016.
K. V. Mardia, "Measures of multivariate skewness and kurtosis with applications", Biometrika
57(3), 1970.
C. Musso, N. Oudjane, F. Le Gland, "Improving regularised particle filters", in *Sequential Monte
Carlo Methods in Practice*, Springer 2001.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering.common import (
    LOG_2PI,
    symmetrize,
    weighted_mean_cov,
    weighted_pose_mean_cov,
)
from slamkit.filtering.resampling import normalize_log_weights, systematic_from_uniforms
from slamkit.geometry import FloatArray
from slamkit.lazy import stats  # scipy.stats, imported at first use
from slamkit.models import RangeSensor
from slamkit.numerics import logsumexp
from slamkit.validation import Bound, check_bounds

__all__ = [
    "BEACON_INIT_BOUNDS",
    "BEACON_START_BYTES",
    "FIRST_CONVERGENCE",
    "BeaconFit",
    "BeaconInitOptions",
    "BeaconStart",
    "BeaconStep",
    "Decision",
    "MardiaResult",
    "SharedStart",
    "beacon_converged",
    "beacon_start_step",
    "mardia_test",
    "mirror_point",
    "refine_beacon",
    "resample_regularized",
    "ring_init",
    "shared_beacon_start",
    "single_cluster",
    "update_ranges",
]


@dataclass(frozen=True)
class BeaconInitOptions:
    """Options of the range-only beacon start-up (:func:`beacon_start_step`), one set with one
    set of defaults for every filter that starts beacons from ranges (the EKF, FastSLAM,
    UFastSLAM and the filters built on it, range-only FastSLAM's shared start-up): a particle
    filter per new beacon until its cloud is one cluster (Mardia's test), then the beacon enters
    the map.

    beacon_particles : int
        Particles per beacon start-up filter.
    beacon_alpha : float
        Level of Mardia's test; the cloud passes once neither statistic rejects at this level.
    beacon_separation : float
        One-cluster threshold of :func:`single_cluster`.
    beacon_min_updates : int
        Ranges a start-up filter must have used before its convergence is tested.
    beacon_confirm : int
        Consecutive convergence tests that must pass before the beacon enters (one pass at
        level α happens by chance on a cloud that is still moving along its ring).
    beacon_resample_threshold : float
        Resample a beacon filter when ``N_eff < threshold · B``.
    beacon_jitter : float
        Multiplier of the regularisation kernel's bandwidth after resampling.
    beacon_min_jitter : float
        Floor [m] of the kernel's spread (see :func:`resample_regularized`).
    beacon_refine : bool
        On convergence, refine the beacon (and its own range bias, where the filter estimates
        one) by Gauss-Newton on the ranges the filter used, from the cloud's mean
        (:func:`refine_beacon`), and enter that estimate and covariance instead of the cloud's
        moments.
    beacon_mirror_gap : float
        With ``beacon_refine``: the beacon enters only once the fit from the mirror image of the
        cloud's mean is worse by at least this much (twice the log-likelihood ratio; 13.8 is
        χ²₂'s 0.999 quantile), so a cloud that collapsed onto the wrong one of two mirror modes
        keeps waiting for ranges that tell them apart.
    """

    beacon_particles: int = 500
    beacon_alpha: float = 0.05
    beacon_separation: float = 8.0
    beacon_min_updates: int = 10
    beacon_confirm: int = 3
    beacon_resample_threshold: float = 0.5
    beacon_jitter: float = 1.0
    beacon_min_jitter: float = 0.05
    beacon_refine: bool = True
    beacon_mirror_gap: float = 13.8

    def __post_init__(self) -> None:
        check_bounds(self, BEACON_INIT_BOUNDS)


#: the bounds of :class:`BeaconInitOptions` (:func:`~slamkit.validation.check_bounds`)
BEACON_INIT_BOUNDS: dict[str, Bound] = {
    "beacon_particles": "count",
    "beacon_alpha": "probability",
    "beacon_separation": "positive",
    "beacon_min_updates": "count0",
    "beacon_confirm": "count",
    "beacon_resample_threshold": "fraction",
    "beacon_jitter": "nonnegative",
    "beacon_min_jitter": "nonnegative",
    "beacon_mirror_gap": "nonnegative",
}

#: the memory one particle of a beacon's start-up filter takes [bytes]: position and log-weight,
#: twice over (its resampling holds the old cloud and the new)
BEACON_START_BYTES = 2 * 3 * 8

#: Herranz et al. 2016 Alg. 1 line 9 as written: the beacon enters at its filter's first passed
#: convergence test, with the cloud's mean and covariance (no confirmation, no Gauss-Newton fit,
#: no mirror test); e.g. ``EKFConfig(**FIRST_CONVERGENCE)``
FIRST_CONVERGENCE: dict[str, Any] = {"beacon_confirm": 1, "beacon_refine": False}


def _normalized(lw: FloatArray) -> FloatArray:
    total = logsumexp(lw, axis=-1)
    if not np.isfinite(total).all():
        raise EstimatorError("beacon filter: every weight of a cloud is zero (or NaN)")
    return lw - total[..., None]


def ring_init(
    sensor_xy: ArrayLike,
    r: ArrayLike,
    sigma_r: float,
    n_points: int,
    rng: np.random.Generator,
    bias: ArrayLike = 0.0,
    bias_sigma: float | None = None,
    scale: float = 1.0,
) -> tuple[FloatArray, FloatArray]:
    """Points on the ring of radius ``(r − bias) / scale`` round ``sensor_xy`` ``(..., 2)`` with
    radial spread ``σ_r / scale``, and equal log-weights ``(..., B)``.

    With ``bias_sigma`` the filter also estimates the beacon's own range bias: each point is
    ``(x, y, b)`` ``(..., B, 3)`` with ``b ~ N(bias, bias_sigma²)`` drawn first and the point put
    at radius ``r − b + σ_r ε`` (the ring of that bias). Without it the points are ``(..., B, 2)``
    and ``bias`` is a known offset."""
    s = np.asarray(sensor_xy, dtype=float)
    lead = s.shape[:-1]
    b0 = np.broadcast_to(np.asarray(bias, dtype=float), lead)
    u = rng.random((*lead, n_points))
    angle = 2.0 * np.pi * (np.arange(n_points) + u) / n_points  # stratified round the ring
    b = np.broadcast_to(b0[..., None], (*lead, n_points))
    if bias_sigma is not None:
        b = b + bias_sigma * rng.standard_normal((*lead, n_points))
    r_eff = np.broadcast_to(np.asarray(r, dtype=float), lead)[..., None] - b
    radius = np.abs(r_eff + sigma_r * rng.standard_normal((*lead, n_points)))
    if scale != 1.0:
        radius = radius / scale
    cols = [s[..., None, 0] + radius * np.cos(angle), s[..., None, 1] + radius * np.sin(angle)]
    if bias_sigma is not None:
        cols.append(b)
    pts = np.stack(cols, -1)
    log_w = np.full((*lead, n_points), -np.log(n_points))
    return pts, log_w


def update_ranges(
    points: ArrayLike,
    log_w: ArrayLike,
    sensor_xy: ArrayLike,
    r: ArrayLike,
    var: ArrayLike,
    bias: ArrayLike = 0.0,
    scale: float = 1.0,
) -> tuple[FloatArray, FloatArray]:
    """Weight the clouds by a range; returns ``(normalised log-weights (..., B),
    predictive log-likelihood (...))``.

    ``var`` is the range variance σ² ``(...)`` (it may include the bias's variance). The
    predicted range is ``scale · ‖m − s‖ + bias``; points with a third column carry their own
    bias, added to ``bias``.
    """
    pts = np.asarray(points, dtype=float)
    s = np.asarray(sensor_xy, dtype=float)
    dx = pts[..., 0] - s[..., None, 0]
    dy = pts[..., 1] - s[..., None, 1]
    dist = np.sqrt(dx * dx + dy * dy)
    if scale != 1.0:
        dist = scale * dist
    pred = dist + np.asarray(bias, dtype=float)[..., None]
    if pts.shape[-1] == 3:
        pred = pred + pts[..., 2]
    var = np.asarray(var, dtype=float)[..., None]
    nu = np.asarray(r, dtype=float)[..., None] - pred
    loglik = -0.5 * (nu * nu / var + np.log(var) + LOG_2PI)
    lw = _normalized(np.asarray(log_w, dtype=float)) + loglik
    pred_ll = logsumexp(lw, axis=-1)
    if not np.isfinite(pred_ll).all():
        raise EstimatorError("beacon filter: every point has zero likelihood for a range")
    return lw - pred_ll[..., None], pred_ll


def resample_regularized(
    points: ArrayLike,
    log_w: ArrayLike,
    threshold: float,
    jitter: float,
    rng: np.random.Generator,
    min_sigma: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Resample (systematic) and jitter the clouds whose ``N_eff < threshold · B``; the others
    are returned unchanged. All clouds are processed in one vectorised pass.

    The kernel covariance is ``h² (Ĉ + min_sigma² I)`` with ``h`` Silverman's factor for the
    points' dimension ``d`` (2, or 3 with a bias column): the floor keeps a cloud that
    collapsed onto one point (very precise ranges) from staying collapsed."""
    pts_in = np.asarray(points, dtype=float)
    lw_in = np.asarray(log_w, dtype=float)
    B = lw_in.shape[-1]
    d = pts_in.shape[-1]
    pts = pts_in.reshape(-1, B, d)
    lw = lw_in.reshape(-1, B)
    w = np.exp(lw - lw.max(-1, keepdims=True))
    w /= w.sum(-1, keepdims=True)
    need = 1.0 / (w * w).sum(-1) < threshold * B
    if not need.any():
        return pts_in, lw_in
    sel_pts, sel_w = pts[need], w[need]  # (n, B, d), (n, B)
    idx = systematic_from_uniforms(sel_w, rng.random(len(sel_w)))
    new = np.take_along_axis(sel_pts, idx[..., None], axis=-2)
    if jitter > 0:
        mean = np.einsum("nb,nbi->ni", sel_w, sel_pts)
        c = sel_pts - mean[:, None]
        cov = np.einsum("nb,nbi,nbj->nij", sel_w, c, c)
        h = jitter * (4.0 / (B * (d + 2.0))) ** (1.0 / (d + 4.0))  # Silverman
        floor = np.full(d, min_sigma**2 + 1e-12)
        L = np.linalg.cholesky(cov + np.diag(floor))
        eps = rng.standard_normal(new.shape)
        new = new + h * np.einsum("nij,nbj->nbi", L, eps)
    out_pts = pts.copy()
    out_lw = lw.copy()
    out_pts[need] = new
    out_lw[need] = -np.log(B)
    return out_pts.reshape(pts_in.shape), out_lw.reshape(lw_in.shape)


@dataclass(frozen=True)
class MardiaResult:
    """Mardia's statistics of a weighted 2D cloud and their p-values."""

    skewness: float
    kurtosis: float
    p_skewness: float
    p_kurtosis: float
    n_eff: float

    def normal(self, alpha: float) -> bool:
        """Neither test rejects normality at level ``alpha``."""
        return self.p_skewness >= alpha and self.p_kurtosis >= alpha


def mardia_test(points: ArrayLike, log_w: ArrayLike | None = None) -> MardiaResult:
    """Mardia's multivariate skewness and kurtosis test (Mardia 1970) of one cloud ``(B, d)``.

    ``b₁ = Σ_ij w_i w_j (d_i ᵀ S⁻¹ d_j)³``, ``b₂ = Σ_i w_i (d_i ᵀ S⁻¹ d_i)²`` with ``S`` the
    weighted (biased) covariance; ``n b₁ / 6 ~ χ²_{d(d+1)(d+2)/6}`` and
    ``(b₂ − d(d+2)) / √(8 d(d+2) / n) ~ N(0, 1)`` under normality (two-sided). For weighted
    particles the sample size ``n`` is taken as ``N_eff`` (equal to ``B`` for equal weights).
    """
    p = np.asarray(points, dtype=float)
    B, d = p.shape
    lw = np.full(B, -np.log(B)) if log_w is None else normalize_log_weights(log_w)
    w = np.exp(lw)
    n = float(1.0 / np.sum(w**2))
    mean, cov = weighted_mean_cov(p, lw, axis=0)
    c = p - mean
    try:
        Sinv = np.linalg.inv(cov)
    except np.linalg.LinAlgError:
        return MardiaResult(np.inf, np.inf, 0.0, 0.0, n)
    # b₁ without the (B, B) matrix of inner products: with y = S^{-1/2} d,
    # Σ_ij w_i w_j (y_i·y_j)³ = ‖Σ_i w_i y_i ⊗ y_i ⊗ y_i‖²_F, O(B d³) instead of O(B² d)
    evals, evecs = np.linalg.eigh(cov)
    if evals[0] <= 0:
        return MardiaResult(np.inf, np.inf, 0.0, 0.0, n)
    y = (c @ evecs) / np.sqrt(evals)
    T = np.einsum("b,bi,bj,bk->ijk", w, y, y, y)
    b1 = float(np.sum(T * T))
    b2 = float(w @ np.einsum("bi,ij,bj->b", c, Sinv, c) ** 2)
    dof = d * (d + 1) * (d + 2) / 6.0
    skew_stat = n * b1 / 6.0
    kurt_z = (b2 - d * (d + 2)) / np.sqrt(8.0 * d * (d + 2) / n)
    p_skew = float(stats.chi2.sf(skew_stat, dof))
    p_kurt = float(2.0 * stats.norm.sf(abs(kurt_z)))
    return MardiaResult(b1, b2, p_skew, p_kurt, n)


def single_cluster(points: ArrayLike, log_w: ArrayLike, separation: float = 8.0) -> bool:
    """Whether a weighted 2D cloud forms one cluster.

    The cloud is split in two by 2-means along its principal axis (10 Lloyd iterations in 1D);
    it is one cluster unless the split's separation ``(c₁ − c₂)² / (σ₁² + σ₂²)`` exceeds
    ``separation``. For a Gaussian the statistic is ``(2·0.798)² / (2(1 − 2/π)) ≈ 3.5``; for two
    well-separated modes it grows without bound.
    """
    p = np.asarray(points, dtype=float)
    lw = normalize_log_weights(log_w)
    w = np.exp(lw)
    mean, cov = weighted_mean_cov(p, lw, axis=0)
    _, vecs = np.linalg.eigh(cov)
    t = (p - mean) @ vecs[:, -1]
    split = 0.0
    for _ in range(10):  # 1D Lloyd iterations
        left = t < split
        wl, wr = w[left].sum(), w[~left].sum()
        if wl <= 0 or wr <= 0:
            return True
        c1 = (w[left] @ t[left]) / wl
        c2 = (w[~left] @ t[~left]) / wr
        split = 0.5 * (c1 + c2)
    left = t < split
    wl, wr = w[left].sum(), w[~left].sum()
    if wl <= 0 or wr <= 0:
        return True
    c1 = (w[left] @ t[left]) / wl
    c2 = (w[~left] @ t[~left]) / wr
    v1 = (w[left] @ (t[left] - c1) ** 2) / wl
    v2 = (w[~left] @ (t[~left] - c2) ** 2) / wr
    stat = (c1 - c2) ** 2 / max(v1 + v2, 1e-300)
    return bool(stat <= separation)


def beacon_converged(
    points: ArrayLike, log_w: ArrayLike, alpha: float, separation: float = 8.0
) -> bool:
    """Herranz et al. 2016 §4.1: a single cluster, and Mardia's test does not reject normality at
    ``alpha``."""
    if not single_cluster(points, log_w, separation):
        return False
    return mardia_test(points, log_w).normal(alpha)


@dataclass(frozen=True)
class BeaconFit:
    """A beacon refined from its ranges (:func:`refine_beacon`): ``state`` ``(x, y[, b])``, its
    covariance, the weighted squared residual ``cost`` at the optimum, and ``gap``: how much
    worse (in the same units, a log-likelihood ratio × 2) the best fit from the mirror image of
    the start is; ``inf`` when the mirror start converges to the same point."""

    state: FloatArray
    cov: FloatArray
    cost: float
    gap: float


def _gauss_newton(
    s: FloatArray, r: FloatArray, w: FloatArray, x0: FloatArray, bias_sigma: float | None,
    iterations: int,
) -> tuple[FloatArray, FloatArray, float]:  # fmt: skip
    with_bias = bias_sigma is not None
    n = 3 if with_bias else 2
    x = np.zeros(n)
    x[:2] = x0[:2]
    prior = np.zeros((n, n))
    if bias_sigma is not None:
        prior[2, 2] = 1.0 / float(bias_sigma) ** 2
    info = prior
    for _ in range(iterations):  # Gauss-Newton iterations
        d = x[:2] - s
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        J = np.empty((len(r), n))
        J[:, :2] = d / dist[:, None]
        if with_bias:
            J[:, 2] = 1.0
        res = r - dist - (x[2] if with_bias else 0.0)
        info = J.T @ (w[:, None] * J) + prior
        grad = J.T @ (w * res) - prior @ x
        try:
            step = np.linalg.solve(info, grad)
        except np.linalg.LinAlgError:
            raise EstimatorError(
                "refine_beacon: the ranges do not constrain the beacon (singular normal equations)"
            ) from None
        x = x + step
        if float(np.abs(step).max()) < 1e-6:
            break
    d = x[:2] - s
    res = r - np.hypot(d[:, 0], d[:, 1]) - (x[2] if with_bias else 0.0)
    cost = float(w @ res**2 + x @ prior @ x)
    cov: FloatArray = np.asarray(np.linalg.inv(info), dtype=float)
    return x, cov, cost


def mirror_point(sensors: ArrayLike, m: ArrayLike) -> FloatArray:
    """The reflection of ``m`` across the line fitted (principal axis) to the sensor positions
    ``(n, 2)``: for ranges taken along a nearly straight path both points fit them equally well
    (the mirror ambiguity of range-only initialisation)."""
    s = np.asarray(sensors, dtype=float).reshape(-1, 2)
    c = s.mean(0)
    _, vecs = np.linalg.eigh(np.cov((s - c).T) + 1e-12 * np.eye(2))
    u = vecs[:, -1]
    d = np.asarray(m, dtype=float)[:2] - c
    out: FloatArray = c + 2.0 * (d @ u) * u - d
    return out


def refine_beacon(
    sensors: ArrayLike,
    ranges: ArrayLike,
    var: ArrayLike,
    m0: ArrayLike,
    bias_sigma: float | None = None,
    iterations: int = 10,
) -> BeaconFit:
    """Gauss-Newton refinement of a beacon from the ranges its particle filter used, with a test
    of the mirror ambiguity.

    Minimises ``Σ_i (r_i − ‖m − s_i‖ − b)² / σ_i² + b² / σ_b²`` over ``m`` (and the beacon's own
    range bias ``b`` when ``bias_sigma`` is given, with the prior ``N(0, σ_b²)``), once from the
    particle filter's mean ``m0`` and once from its mirror image (:func:`mirror_point`), and
    keeps the better fit. The particle filter finds the basin; a cloud that collapsed onto one
    of two mirror modes by chance is caught by ``gap`` (the other basin's extra cost), which the
    caller can require to be large before trusting the beacon. The covariance
    ``(JᵀWJ + prior)⁻¹`` at the optimum carries the position-bias correlation a 2D cloud
    cannot.
    """
    s = np.asarray(sensors, dtype=float).reshape(-1, 2)
    r = np.asarray(ranges, dtype=float).ravel()
    w = 1.0 / np.broadcast_to(np.asarray(var, dtype=float), r.shape)
    m0 = np.asarray(m0, dtype=float)
    x1, c1, cost1 = _gauss_newton(s, r, w, m0, bias_sigma, iterations)
    x2, c2, cost2 = _gauss_newton(s, r, w, mirror_point(s, m0), bias_sigma, iterations)
    if np.linalg.norm(x1[:2] - x2[:2]) < 1e-3 * (1.0 + np.linalg.norm(x1[:2])):
        return BeaconFit(x1, c1, cost1, np.inf)
    if cost2 < cost1:
        x1, c1, cost1, cost2 = x2, c2, cost2, cost1
    return BeaconFit(x1, c1, cost1, cost2 - cost1)


# ----------------------------------------------------------------------------- the start-up

#: what one range did to a beacon's start-up (:func:`beacon_start_step`): ``"starting"`` the
#: filter took it; ``"entered"`` the beacon is ready to enter the map (mean and covariance given;
#: the range is the map's to apply); ``"rejected"`` the cloud passed its convergence tests but
#: the Gauss-Newton fit did not exclude the mirror image (or the ranges did not constrain it), so
#: the entry was refused, the filter took the range and its count of passes restarts
Decision = Literal["starting", "entered", "rejected"]


@dataclass(frozen=True)
class BeaconStart:
    """The start-up filter of one beacon: its cloud ``points (B, 2)`` with ``log_w (B,)``, the
    sensor positions ``(n, 2)`` and geometric distances ``(r − b) / a`` ``(n,)`` of the ``n``
    ranges it used (for the Gauss-Newton fit), the sensor's position covariance when it started
    ``(2, 2)`` and its consecutive passed convergence tests."""

    points: FloatArray
    log_w: FloatArray
    sensors: FloatArray
    ranges: FloatArray
    P_start: FloatArray
    passes: int = 0

    @property
    def updates(self) -> int:
        """The ranges the filter has used, the first one (its ring) included."""
        return len(self.ranges)


@dataclass(frozen=True)
class BeaconStep:
    """The result of :func:`beacon_start_step`: the filter after the range (the one given when
    ``decision`` is ``"entered"``), the decision and, when entered, the beacon's mean and
    covariance relative to the robot — ``(x, y)``, or ``(x, y, b)`` with the beacon's own
    additive range bias ``b`` in range units when its bias was estimated."""

    state: BeaconStart
    decision: Decision
    mean: FloatArray | None = None
    cov: FloatArray | None = None


def beacon_start_step(
    state: BeaconStart | None,
    sensor_xy: ArrayLike,
    r: float,
    var: float,
    options: BeaconInitOptions,
    rng: np.random.Generator,
    *,
    P_pos: ArrayLike | None = None,
    bias: float = 0.0,
    bias_var: float = 0.0,
    bias_sigma: float | None = None,
    scale: float = 1.0,
) -> BeaconStep:
    """One range ``r`` (variance ``var``) to a beacon not yet in the map, from the sensor
    position ``sensor_xy (2,)``; the start-up rule of the module docstring.

    Parameters
    ----------
    state : BeaconStart or None
        The beacon's start-up filter; ``None`` for its first range (a new ring).
    options : BeaconInitOptions
        The start-up's options (any config that is one, e.g. ``EKFConfig``).
    P_pos : (2, 2), optional
        The sensor position's covariance now (the EKF's ``P_pp``, a particle cloud's spread);
        its growth since the filter started is added to the range variance (the drift).
        ``None``: the positions are exact.
    bias, bias_var : float
        The range model's additive bias ``b`` and the variance of its estimate, shared with the
        other beacons (a filter's global bias, or the spread of the particles' biases), taken as
        extra range noise.
    bias_sigma : float, optional
        The beacon's own additive bias is unknown, with prior ``N(bias, bias_sigma²)``: extra
        range noise for the cloud, estimated by the Gauss-Newton fit (with ``beacon_refine``;
        else the entry carries the prior) and entered as a third component.
    scale : float
        The range model's known scale ``a``.

    Cost: ``O(B)`` per range for the cloud, plus ``O(n)`` for the fit when it is tried.
    """
    s = np.asarray(sensor_xy, dtype=float)
    P_now = np.zeros((2, 2)) if P_pos is None else np.array(P_pos, dtype=float)
    P_start = P_now if state is None else state.P_start
    drift = max(float(np.linalg.eigvalsh(P_now - P_start)[-1]), 0.0)
    a = scale
    own = 0.0 if bias_sigma is None else bias_sigma**2
    var_pf = var + bias_var + own + a * a * drift  # a position variance is a² of range variance
    r_geo = (r - bias) / a  # the geometric distance the range implies
    if state is None:  # Herranz et al. 2016 Alg. 1 line 7
        pts, lw = ring_init(
            s, r, np.sqrt(var_pf), options.beacon_particles, rng, bias=bias, scale=a
        )
        return BeaconStep(BeaconStart(pts, lw, s[None, :2], np.array([r_geo]), P_now), "starting")
    ok = state.updates >= options.beacon_min_updates and beacon_converged(
        state.points, state.log_w, options.beacon_alpha, options.beacon_separation
    )
    passes = state.passes + 1 if ok else 0
    decision: Decision = "starting"
    if passes >= options.beacon_confirm:  # line 9
        mean, cov = weighted_mean_cov(state.points, state.log_w, axis=0)
        if options.beacon_refine:
            # the ranges' own noise, plus the drift, in the units of the stored distances
            try:
                fit: BeaconFit | None = refine_beacon(
                    state.sensors,
                    state.ranges,
                    var / (a * a) + drift,
                    mean,
                    None if bias_sigma is None else bias_sigma / a,
                )
            except EstimatorError:  # singular normal equations: the ranges do not fix it yet
                fit = None
            if fit is not None and fit.gap >= options.beacon_mirror_gap:
                return BeaconStep(
                    state, "entered", *_entry(fit.state, fit.cov, bias, bias_sigma, a)
                )
            passes, decision = 0, "rejected"  # the mirror image is not excluded yet
        else:
            return BeaconStep(state, "entered", *_entry(mean, cov, bias, bias_sigma, a, True))
    lw, _ = update_ranges(state.points, state.log_w, s, r, var_pf, bias, scale=a)  # line 12
    pts, lw = resample_regularized(
        state.points,
        lw,
        options.beacon_resample_threshold,
        options.beacon_jitter,
        rng,
        options.beacon_min_jitter,
    )
    new = BeaconStart(
        pts,
        lw,
        np.vstack([state.sensors, s[None, :2]]),
        np.append(state.ranges, r_geo),
        state.P_start,
        passes,
    )
    return BeaconStep(new, decision)


def _entry(
    mean: FloatArray,
    cov: FloatArray,
    bias: float,
    bias_sigma: float | None,
    a: float,
    prior: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """The entered beacon: with its own bias, a fit's ``(x, y, b')`` (``b'`` geometric, about
    ``bias``; ``prior``: the cloud's ``(x, y)`` and the bias prior) in range units, ``b = bias +
    a b'``."""
    if bias_sigma is None:
        return mean, cov
    if prior:  # no bias estimate from a cloud: the prior
        mean = np.append(mean, 0.0)
        cov = np.pad(cov, (0, 1))
        cov[2, 2] = (bias_sigma / a) ** 2
    T = np.diag([1.0, 1.0, a])
    mean = T @ mean
    mean[2] += bias
    out: FloatArray = T @ cov @ T
    return mean, out


@dataclass(frozen=True)
class SharedStart:
    """The result of :func:`shared_beacon_start`: which rows the particles' landmark filters
    process ``keep (J,)``, their landmark arrays with the beacons entered at this step
    installed (the arrays given when none entered), the start-up filters still running, by
    landmark slot, and the slots entered."""

    keep: np.ndarray
    mu: FloatArray
    Sigma: FloatArray
    seen: np.ndarray
    starts: dict[int, BeaconStart]
    entered: tuple[int, ...]


def shared_beacon_start(
    starts: Mapping[int, BeaconStart],
    cols: ArrayLike,
    ranges: ArrayLike,
    var: ArrayLike,
    poses: ArrayLike,
    log_w: ArrayLike,
    mu: FloatArray,
    Sigma: FloatArray,
    seen: np.ndarray,
    sensor: RangeSensor,
    options: BeaconInitOptions,
    rng: np.random.Generator,
    *,
    pose_covs: ArrayLike | None = None,
) -> SharedStart:
    """The start-up of range-only beacons for a particle filter with landmark EKFs (FastSLAM,
    UFastSLAM): one filter per new beacon, shared by all particles, on their weighted-mean pose
    (Blanco et al.'s suggestion, followed by Herranz et al. 2016 §4.2).

    ``cols (J,)`` are the landmark slots of the step's rows, ``ranges (J,)`` and ``var (J,)``
    their ranges (the known range model undone: geometric distances) and variances; ``poses
    (N, 3)`` the particles' poses the ranges were taken from (predicted to this step),
    ``log_w (N,)`` their weights, ``mu (N, L, 2)``, ``Sigma (N, L, 2, 2)``, ``seen (N, L)``
    their landmark filters. The spread of the poses is the position uncertainty of
    :func:`beacon_start_step`, plus ``Σ w_i P_i`` when the particles carry pose covariances
    ``pose_covs (N, 3, 3)`` (UFastSLAM). A row of a beacon every particle has keeps going to the
    landmark filters; a row of a new beacon goes to its start-up filter, and once that enters,
    every particle starts its EKF at its own position plus the estimate's offset from the mean
    position, ``μ^i = x̂^i + (m̂ − x̄)``, ``Σ^i = Σ_fit`` (the beacon relative to the robot), and
    the row goes to the landmark filters. Rows are taken in order (a few per step)."""
    x = np.asarray(poses, dtype=float)
    mean_pose, cov = weighted_pose_mean_cov(x, log_w)
    if pose_covs is not None:
        w = np.exp(normalize_log_weights(log_w))
        cov = symmetrize(cov + np.einsum("n,nij->ij", w, np.asarray(pose_covs, dtype=float)))
    s = sensor.sensor_pose(mean_pose)[:2]
    cols = np.asarray(cols, dtype=np.int64)
    r = np.asarray(ranges, dtype=float).reshape(len(cols))
    v = np.asarray(var, dtype=float).reshape(len(cols))
    keep = np.ones(len(cols), dtype=bool)
    out = dict(starts)
    entered: list[int] = []
    for j, c in enumerate(cols.tolist()):  # a few rows per step, in order
        if seen[:, c].all():
            continue
        keep[j] = False
        step = beacon_start_step(
            out.get(c), s, float(r[j]), float(v[j]), options, rng, P_pos=cov[:2, :2]
        )
        if step.decision != "entered":
            out[c] = step.state
            continue
        assert step.mean is not None and step.cov is not None
        if not entered:  # the caller's arrays stay as they were
            mu, Sigma, seen = mu.copy(), Sigma.copy(), seen.copy()
        mu[:, c] = x[:, :2] + (step.mean[:2] - mean_pose[:2])
        Sigma[:, c] = symmetrize(step.cov[:2, :2])
        seen[:, c] = True
        del out[c]
        entered.append(c)
        keep[j] = True
    return SharedStart(keep, mu, Sigma, seen, out, tuple(entered))

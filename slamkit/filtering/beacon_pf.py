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

The start-up that every filter starting beacons from ranges uses, on these primitives and
:class:`BeaconInitOptions`, is :mod:`slamkit.filtering.beacon_start`.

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

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering.common import (
    LOG_2PI,
    weighted_mean_cov,
)
from slamkit.filtering.resampling import normalize_log_weights, systematic_from_uniforms
from slamkit.geometry import FloatArray
from slamkit.lazy import stats  # scipy.stats, imported at first use
from slamkit.numerics import logsumexp
from slamkit.validation import Bound, check_bounds

__all__ = [
    "BEACON_INIT_BOUNDS",
    "BEACON_START_BYTES",
    "FIRST_CONVERGENCE",
    "BeaconFit",
    "BeaconInitOptions",
    "MardiaResult",
    "beacon_converged",
    "mardia_test",
    "mirror_point",
    "refine_beacon",
    "resample_regularized",
    "ring_init",
    "single_cluster",
    "update_ranges",
]


@dataclass(frozen=True)
class BeaconInitOptions:
    """Options of the range-only beacon start-up (:func:`~slamkit.filtering.beacon_start.beacon_start_step`), one set with one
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
    for _ in range(11):  # 10 1D Lloyd iterations, then the two means at the split they reach
        left = t < split
        wl, wr = w[left].sum(), w[~left].sum()
        if wl <= 0 or wr <= 0:
            return True
        c1 = (w[left] @ t[left]) / wl
        c2 = (w[~left] @ t[~left]) / wr
        split = 0.5 * (c1 + c2)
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
    s: FloatArray,
    r: FloatArray,
    w: FloatArray,
    x0: FloatArray,
    bias_sigma: float | None,
    iterations: int,
) -> tuple[FloatArray, FloatArray, float]:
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

"""Consistency: NEES per pose, ANEES over Monte Carlo runs with χ² bounds, the consistency index,
and the covariance of a weighted particle set (see docs/evaluation.md).

Covariances come from every family: an EKF's ``P``, the weighted sample covariance of particles
(:func:`weighted_covariance`), GTSAM marginals. A singular or missing covariance is not turned into
``inf`` or ``NaN`` silently: :func:`nees` marks each such pose invalid and the report counts them
and names the first.

References
----------
.. [H16] F. Herranz, A. Llamazares, E. Molinos, M. Ocaña, M. A. Sotelo, "WiFi SLAM algorithms: an
   experimental comparison", Robotica 34(4), 2016, eqs. 25-27 (NEES ``D² = (x − x̂)ᵀ P⁻¹ (x − x̂)``,
   the χ² test ``D² ≤ χ²_{r,1−α}`` and the consistency index ``CI = D² / χ²_{r,1−α}``).
.. [BS01] Y. Bar-Shalom, X. R. Li, T. Kirubarajan, *Estimation with Applications to Tracking and
   Navigation*, Wiley 2001, §5.4 (ANEES over M runs and its two-sided χ²_{Mn} interval).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EvaluationError
from slamkit.geometry import FloatArray, circular_mean, wrap
from slamkit.numerics import logsumexp

__all__ = [
    "NeesResult",
    "anees",
    "body_to_world_covariance",
    "chi2_bounds",
    "chi2_quantile",
    "chi2_upper",
    "consistency_index",
    "covariance_status",
    "nees",
    "weighted_covariance",
]

#: A covariance whose smallest eigenvalue is below this fraction of its largest is singular.
SINGULAR_RTOL = 1e-12


def chi2_bounds(runs: int, dof: int, alpha: float = 0.05) -> tuple[float, float]:
    """Two-sided ``1 − α`` interval of the ANEES over ``runs`` Monte Carlo runs of a
    ``dof``-dimensional state: ``(χ²_{Mn}(α/2) / M, χ²_{Mn}(1 − α/2) / M)`` ([BS01] §5.4).

    ``chi2_bounds(50, 3)`` is ``(2.360, 3.716)`` to the printed precision (see docs/evaluation.md).
    """
    if runs < 1 or dof < 1:
        raise EvaluationError(f"chi2_bounds: need runs ≥ 1 and dof ≥ 1, got {runs}, {dof}")
    if not 0 < alpha < 1:
        raise EvaluationError(f"chi2_bounds: alpha must be in (0, 1), got {alpha}")
    k = runs * dof
    return float(chi2_quantile(alpha / 2, k) / runs), float(chi2_quantile(1 - alpha / 2, k) / runs)


def chi2_upper(dof: ArrayLike, alpha: float = 0.05) -> FloatArray:
    """``χ²_{r,1−α}``, the one-sided threshold of the NEES test (Herranz et al. 2016, eq. 26), per
    entry of ``dof``."""
    return chi2_quantile(1 - alpha, dof)


#: The quantiles scoring any one run asks for at the default α = 0.05 — the two-sided NEES
#: bounds and the one-sided threshold of a 1-, 2- or 3-dimensional state — as
#: :func:`chi2_quantile` computes them (``tests/test_lazy.py`` checks each against
#: ``scipy.stats.chi2.ppf`` to the bit): with them a run is scored without importing
#: :mod:`scipy.special`, a tenth of a second and more than the scoring itself.
_TABULATED: dict[tuple[float, int], float] = {
    (0.05 / 2, 1): 0.0009820691171752555,
    (0.05 / 2, 2): 0.05063561596857975,
    (0.05 / 2, 3): 0.21579528262389785,
    (1 - 0.05 / 2, 1): 5.023886187314888,
    (1 - 0.05 / 2, 2): 7.377758908227871,
    (1 - 0.05 / 2, 3): 9.348403604496148,
    (1 - 0.05, 1): 3.841458820694124,
    (1 - 0.05, 2): 5.991464547107979,
    (1 - 0.05, 3): 7.814727903251179,
}


def chi2_quantile(p: ArrayLike, dof: ArrayLike) -> FloatArray:
    """The ``p`` quantile of χ² with ``dof`` degrees of freedom, ``2 P⁻¹(dof/2, p)`` with ``P``
    the regularised lower incomplete gamma function: ``scipy.stats.chi2.ppf`` to the bit, without
    importing :mod:`scipy.stats` (a third of a second); the quantiles every run's scoring needs
    are tabulated (:data:`_TABULATED`). NaN where ``dof ≤ 0`` or ``p`` is outside ``[0, 1]``."""
    p, dof = np.asarray(p, dtype=float), np.asarray(dof)
    if p.ndim == 0 and dof.size and np.all(dof == np.round(dof)):
        keys = {int(k): (float(p), int(k)) for k in np.unique(dof)}
        if all(key in _TABULATED for key in keys.values()):
            out = np.empty(dof.shape)
            for k, key in keys.items():
                out[dof == k] = _TABULATED[key]
            return out
    from scipy.special import gammaincinv

    valid = (dof > 0) & (p >= 0) & (p <= 1)
    out = np.where(valid, 2 * gammaincinv(np.where(valid, dof, 1) / 2, p), np.nan)
    return np.asarray(out, dtype=float)


def covariance_status(cov: ArrayLike) -> np.ndarray:
    """Per matrix of a stack ``(..., n, n)``: 0 usable, 1 missing (non-finite), 2 singular or not
    positive definite (smallest eigenvalue ≤ ``SINGULAR_RTOL`` × largest)."""
    P = np.asarray(cov, dtype=float)
    finite = np.isfinite(P).all(axis=(-1, -2))
    status = np.where(finite, 0, 1)
    if finite.any():
        w = np.linalg.eigvalsh(np.where(finite[..., None, None], P, np.eye(P.shape[-1])))
        bad = (w[..., 0] <= SINGULAR_RTOL * np.abs(w[..., -1])) | (w[..., -1] <= 0)
        status = np.where(finite & bad, 2, status)
    return status


@dataclass(frozen=True, eq=False)
class NeesResult:
    """NEES per pose.

    ``values[k]`` is ``e_kᵀ P_k⁻¹ e_k`` where ``valid[k]``, NaN elsewhere (and only there: the
    invalid poses are counted in :attr:`n_missing` and :attr:`n_singular`); ``dof[k]`` is 3 for the
    pose form, 2 for the position form.
    """

    values: FloatArray
    dof: np.ndarray
    status: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return self.status == 0

    @property
    def n_missing(self) -> int:
        return int((self.status == 1).sum())

    @property
    def n_singular(self) -> int:
        return int((self.status == 2).sum())

    @property
    def first_invalid(self) -> int | None:
        bad = np.flatnonzero(~self.valid)
        return int(bad[0]) if bad.size else None


def nees(errors: ArrayLike, covariances: ArrayLike) -> NeesResult:
    """NEES ``ε_k = e_kᵀ P_k⁻¹ e_k`` (Herranz et al. 2016, eq. 25) for a stack of errors and
    covariances.

    Parameters
    ----------
    errors : (N, n) array
        ``e = (Δx, Δy, wrap Δθ)`` (n = 3) or ``(Δx, Δy)`` (n = 2); wrap headings before calling
        (:func:`slamkit.geometry.pose_residual`).
    covariances : (N, n, n) array
        Missing entries may be NaN; singular matrices are allowed: both are reported in
        ``status`` rather than producing ``inf``.
    """
    e = np.asarray(errors, dtype=float)
    P = np.asarray(covariances, dtype=float)
    if e.ndim != 2 or P.shape != (*e.shape, e.shape[1]):
        raise EvaluationError(
            f"nees: need errors (N, n) and covariances (N, n, n); got {e.shape}, {P.shape}"
        )
    status = covariance_status(P)
    status = np.where(np.isfinite(e).all(axis=1), status, 1)
    out = np.full(len(e), np.nan)
    ok = status == 0
    if ok.any():
        sol = np.linalg.solve(P[ok], e[ok][..., None])[..., 0]
        out[ok] = np.einsum("ki,ki->k", e[ok], sol)
    return NeesResult(values=out, dof=np.full(len(e), e.shape[1]), status=status)


def consistency_index(nees_values: ArrayLike, dof: ArrayLike, alpha: float = 0.05) -> FloatArray:
    """``CI = D² / χ²_{r,1−α}`` per pose (Herranz et al. 2016, eq. 27): < 1 consistent, > 1
    optimistic."""
    return np.asarray(nees_values, dtype=float) / chi2_upper(dof, alpha)


def anees(nees_runs: ArrayLike) -> FloatArray:
    """Per-step ANEES ``(1/M) Σ_m ε_k^(m)`` over M Monte Carlo runs ([BS01] §5.4).

    Parameters
    ----------
    nees_runs : (M, K) array
        NEES of run m at step k; every entry must be finite (a run with an invalid covariance at a
        step cannot be averaged there).
    """
    a = np.asarray(nees_runs, dtype=float)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise EvaluationError(f"anees: need an (M, K) array of NEES values, got shape {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        m, k = (int(v) for v in np.argwhere(bad)[0])
        raise EvaluationError(
            f"anees: {int(bad.sum())} NEES values are missing (first: run {m}, step {k}); "
            "a run without a usable covariance there cannot be averaged"
        )
    return a.mean(axis=0)


def weighted_covariance(
    particles: ArrayLike, log_weights: ArrayLike, angle_index: int | None = 2
) -> tuple[FloatArray, FloatArray]:
    """Weighted mean and covariance of a particle set, the heading handled on the circle.

    Parameters
    ----------
    particles : (N, d) array
        States (default ``(x, y, θ)``).
    log_weights : (N,) array
        Unnormalised log weights (normalised here by log-sum-exp).
    angle_index : int or None
        The component that is an angle: its mean is the weighted circular mean and its residuals
        are wrapped before forming ``Σ_i w_i r_i r_iᵀ``.

    Returns
    -------
    mean : (d,) array
    cov : (d, d) array
        The weighted (biased, ``Σ w = 1``) sample covariance, symmetrised.
    """
    x = np.asarray(particles, dtype=float)
    lw = np.asarray(log_weights, dtype=float)
    if x.ndim != 2 or lw.shape != (len(x),) or len(x) == 0:
        raise EvaluationError(
            f"weighted_covariance: need particles (N, d) and log_weights (N,), got {x.shape}, "
            f"{lw.shape}"
        )
    if not np.isfinite(x).all() or np.isnan(lw).any() or not np.isfinite(lw).any():
        raise EvaluationError("weighted_covariance: non-finite particles or no finite log weight")
    w = np.exp(lw - logsumexp(lw))
    mean = w @ x
    r = x - mean
    if angle_index is not None:
        mean[angle_index] = circular_mean(x[:, angle_index], w)
        r[:, angle_index] = wrap(x[:, angle_index] - mean[angle_index])
    cov = (r * w[:, None]).T @ r
    return mean, 0.5 * (cov + cov.T)


def body_to_world_covariance(poses: ArrayLike, covariances: ArrayLike) -> FloatArray:
    """Pose covariances in the body (tangent) frame → the world-frame ``(Δx, Δy, Δθ)`` of NEES.

    GTSAM's ``Marginals.marginalCovariance`` of a ``Pose2`` is in the pose's local coordinates:
    the position part is expressed along the robot's own axes. The NEES error here is taken in the
    world frame, so ``P_world = J P_body Jᵀ`` with ``J = blockdiag(R(θ), 1)`` (first order, the
    Jacobian of ``x ⊕ ξ`` with respect to ``ξ`` at ``ξ = 0``).

    Parameters
    ----------
    poses : (..., 3) array
    covariances : (..., 3, 3) array
    """
    p = np.asarray(poses, dtype=float)
    P = np.asarray(covariances, dtype=float)
    if p.shape[-1] != 3 or P.shape != (*p.shape, 3):
        raise EvaluationError(
            f"body_to_world_covariance: need poses (..., 3) and covariances (..., 3, 3), got "
            f"{p.shape}, {P.shape}"
        )
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    J = np.zeros((*p.shape[:-1], 3, 3))
    J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1], J[..., 2, 2] = c, -s, s, c, 1.0
    out = J @ P @ np.swapaxes(J, -1, -2)
    return 0.5 * (out + np.swapaxes(out, -1, -2))

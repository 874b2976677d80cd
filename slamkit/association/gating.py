"""Prediction and individual compatibility: ``ẑ`` and ``S`` of each landmark, the Mahalanobis
distance of every measurement to every landmark, and the χ² gates that decide between pairing,
a new landmark and rejection.

Measurements are ``z = (range, bearing)``; R is the measurement noise covariance. Every function
vectorises over leading axes (particles), so it does not care where the predictions came from
(an EKF's joint state, one particle's landmark EKFs, iSAM2's marginals).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import ArrayLike

from slamkit.association.config import NEW, REJECT
from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, wrap
from slamkit.lazy import chi2  # scipy.stats.chi2, imported at first use
from slamkit.models.sensors import BearingRangeSensor
from slamkit.types import IntArray

__all__ = ["gates", "innovations", "like_d2", "mahalanobis2", "new_or_reject", "predict"]


@functools.lru_cache(maxsize=64)
def gates(dof: int, accept_prob: float = 0.999, new_prob: float = 0.99999) -> tuple[float, float]:
    """``(accept, new)`` χ² thresholds for a ``dof``-dimensional innovation (cached: the front
    ends ask once per scan, and ``chi2.ppf`` costs more than the rest of a small scan's test)."""
    return float(chi2.ppf(accept_prob, dof)), float(chi2.ppf(new_prob, dof))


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


def new_or_reject(assigned: IntArray, D2: FloatArray, new_gate: float | ArrayLike) -> IntArray:
    """Unassigned measurements (``assigned < 0``): :data:`NEW` when beyond the new-landmark gate
    of every landmark, else :data:`REJECT`; the assigned ones keep their landmark."""
    far = (np.asarray(new_gate) < D2).all(-1) if D2.shape[-1] else np.ones(assigned.shape, bool)
    return np.where(assigned >= 0, assigned, np.where(far, NEW, REJECT)).astype(np.int64)


def like_d2(who: str, D2: FloatArray, **others: ArrayLike | None) -> list[FloatArray]:
    """Each of ``others`` (a test's D² made at another R, a ranking) as a float array of
    ``D2``'s shape, ``D2`` itself where it is None; ``EstimatorError`` naming one of another
    shape."""
    out = []
    for name, value in others.items():
        a = D2 if value is None else np.asarray(value, dtype=float)
        if a.shape != D2.shape:
            raise EstimatorError(f"{who}: {name} has shape {a.shape}, D2 {D2.shape}")
        out.append(a)
    return out

"""The EKF's equations on a dense state ``x (n,)``, ``P (n, n)`` (pose first, then the map):
prediction, an update whose Jacobian touches a few columns (Joseph form at O(n² m)), and the
two ways a landmark enters the state (by inverse observation, or anchored to the robot's
position as a range-only beacon from its start-up filter). Pure functions, no state:
:class:`~slamkit.filtering.ekf.EKFSlam` runs them (Herranz et al. 2016, Alg. 1)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering.common import symmetrize
from slamkit.geometry import FloatArray
from slamkit.models import MotionModel

__all__ = ["augment_anchored", "augment_inverse", "ekf_predict", "ekf_update"]


def ekf_predict(
    x: FloatArray, P: FloatArray, model: MotionModel, u: ArrayLike, Q: ArrayLike, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Prediction (Herranz et al. 2016 Alg. 1 lines 3-4): ``x⁻ = f(x, u)``,
    ``P⁻ = F P Fᵀ + G Q Gᵀ`` on the pose block, ``P⁻_x· = F P_x·``; the map is static. Cost
    O(n)."""
    pose = x[:3]
    F, G = model.jacobians(pose, u, dt)
    x_new = x.copy()
    x_new[:3] = model.predict(pose, u, dt)
    P_new = P.copy()
    P_new[:3, :] = F @ P[:3, :]
    P_new[:, :3] = P_new[:, :3] @ F.T
    P_new[:3, :3] += G @ np.asarray(Q, dtype=float) @ G.T
    return x_new, symmetrize(P_new)


def ekf_update(
    x: FloatArray,
    P: FloatArray,
    cols: ArrayLike,
    Hc: FloatArray,
    nu: FloatArray,
    R: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Measurement update whose Jacobian is non-zero only on the state columns ``cols``.

    ``H`` is ``Hc`` ``(m, len(cols))`` on ``cols`` and 0 elsewhere. ``S = H P Hᵀ + R``,
    ``K = P Hᵀ S⁻¹`` (Herranz et al. 2016 Alg. 1 lines 15-16, 18-19) and the Joseph form
    ``P⁺ = (I − KH) P (I − KH)ᵀ + K R Kᵀ`` expanded as
    ``P − K (HP) − (HP)ᵀ Kᵀ + K (H P Hᵀ + R) Kᵀ`` so it costs O(n² m), not O(n³).
    Returns ``(x⁺, P⁺, S)``.
    """
    cols = np.asarray(cols)
    PHt = P[:, cols] @ Hc.T  # (n, m)
    HPHt = Hc @ PHt[cols, :]
    S = symmetrize(HPHt + R)
    try:
        K = np.linalg.solve(S, PHt.T).T  # (n, m)
    except np.linalg.LinAlgError:
        raise EstimatorError("EKF update: innovation covariance is singular") from None
    KHP = K @ PHt.T
    P_new = P - KHP - KHP.T + K @ S @ K.T
    return x + K @ nu, symmetrize(P_new), S


def augment_inverse(
    x: FloatArray, P: FloatArray, m: FloatArray, Gx: FloatArray, Gz: FloatArray, R: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Append a landmark ``m = g(pose, z)``: ``P_mm = Gx P_pp Gxᵀ + Gz R Gzᵀ``,
    ``P_m· = Gx P_p·`` (``Gx (k, 3)`` by the pose, ``Gz (k, k)`` by the measurement; k = 2, or
    3 for a beacon entered with its own range bias)."""
    n = len(x)
    k = len(m)  # 2, or 3 for a beacon with its own range bias
    P_new = np.zeros((n + k, n + k))
    P_new[:n, :n] = P
    cross = Gx @ P[:3, :]
    P_new[n:, :n] = cross
    P_new[:n, n:] = cross.T
    P_new[n:, n:] = Gx @ P[:3, :3] @ Gx.T + Gz @ R @ Gz.T
    return np.concatenate([x, m]), symmetrize(P_new)


def augment_anchored(
    x: FloatArray, P: FloatArray, m: FloatArray, sigma_rel: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Append a beacon anchored to the current position: ``m = p + d``, ``Cov d = sigma_rel``
    independent of the state, so ``P_mm = P_pp + sigma_rel`` and ``P_m· = P_p·``."""
    Gx = np.zeros((2, 3))
    Gx[0, 0] = Gx[1, 1] = 1.0
    return augment_inverse(x, P, m, Gx, np.eye(2), sigma_rel)

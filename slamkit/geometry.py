"""SE(2) geometry, vectorised over leading axes.

A pose is ``(x, y, theta)`` in a float array whose last axis has length 3; every function here
accepts any number of leading axes (particles, sigma points, time) and broadcasts them.
Headings are wrapped to ``[-pi, pi)``. Angles are not vectors: residuals and means of states with a
heading go through :func:`wrap`, :func:`pose_residual` and :func:`circular_mean`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import SlamkitError

FloatArray = NDArray[np.float64]

__all__ = [
    "SE2Alignment",
    "align_se2",
    "between",
    "circular_mean",
    "compose",
    "inverse",
    "pose_residual",
    "rotation",
    "transform_points",
    "wrap",
]


def wrap(angle: ArrayLike) -> FloatArray:
    """Wrap angles to ``[-pi, pi)``."""
    a = np.asarray(angle, dtype=float)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def rotation(theta: ArrayLike) -> FloatArray:
    """Rotation matrices ``R(theta)`` with shape ``theta.shape + (2, 2)``."""
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def compose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Pose composition ``a ⊕ b``: ``b`` expressed in ``a``'s frame, mapped to the world."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap(a[..., 2] + b[..., 2])], -1)


def inverse(a: ArrayLike) -> FloatArray:
    """Pose inverse ``a⁻¹`` so that ``compose(a, inverse(a))`` is the identity."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap(-a[..., 2])], -1)


def between(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Relative pose ``a⁻¹ ⊕ b`` (``b`` seen from ``a``)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx = b[..., 0] - a[..., 0]
    dy = b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap(b[..., 2] - a[..., 2])], -1)


def transform_points(pose: ArrayLike, points: ArrayLike) -> FloatArray:
    """Map body-frame points ``(..., 2)`` to the world through ``pose`` ``(..., 3)``."""
    pose = np.asarray(pose, dtype=float)
    points = np.asarray(points, dtype=float)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    x = pose[..., 0] + c * points[..., 0] - s * points[..., 1]
    y = pose[..., 1] + s * points[..., 0] + c * points[..., 1]
    return np.stack([x, y], -1)


def pose_residual(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Component-wise difference ``a - b`` of poses with the heading wrapped.

    This is the error vector ``e = (Δx, Δy, wrap Δθ)`` of the NEES (see docs/evaluation.md), not the
    group-theoretic ``between``.
    """
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d[..., 2] = wrap(d[..., 2])
    return d


def circular_mean(
    angles: ArrayLike, weights: ArrayLike | None = None, axis: int = -1
) -> FloatArray:
    """Weighted circular mean ``atan2(Σ w sin θ, Σ w cos θ)`` along ``axis``."""
    th = np.asarray(angles, dtype=float)
    w = (
        np.ones_like(th)
        if weights is None
        else np.broadcast_to(np.asarray(weights, float), th.shape)
    )
    return np.arctan2((w * np.sin(th)).sum(axis), (w * np.cos(th)).sum(axis))


@dataclass(frozen=True)
class SE2Alignment:
    """A rigid motion of the plane, ``p ↦ R(theta) p + t`` (no scale)."""

    theta: float
    t: tuple[float, float]

    @classmethod
    def identity(cls) -> SE2Alignment:
        return cls(0.0, (0.0, 0.0))

    @property
    def as_pose(self) -> FloatArray:
        return np.array([self.t[0], self.t[1], self.theta])

    def apply_points(self, points: ArrayLike) -> FloatArray:
        """Apply to positions ``(..., 2)``."""
        return transform_points(self.as_pose, points)

    def apply_poses(self, poses: ArrayLike) -> FloatArray:
        """Apply to poses ``(..., 3)`` (``alignment ⊕ pose``)."""
        return compose(self.as_pose, poses)

    def apply_covariances(self, cov: ArrayLike) -> FloatArray:
        """Rotate pose covariances ``(..., 3, 3)`` or position covariances ``(..., 2, 2)``."""
        cov = np.asarray(cov, dtype=float)
        n = cov.shape[-1]
        J = np.eye(n)
        J[:2, :2] = rotation(self.theta)
        return J @ cov @ J.T


def align_se2(
    estimated: ArrayLike, true: ArrayLike, weights: ArrayLike | None = None
) -> SE2Alignment:
    """Least-squares rigid alignment of ``estimated`` positions onto ``true`` positions.

    Minimises ``Σ w_k ‖R p̂_k + t − p_k‖²`` over rotations ``R`` and translations ``t`` (no scale):
    the closed form of Umeyama (1991), eqs. 34-42, with ``c = 1`` and ``S`` guarding reflections.

    Parameters
    ----------
    estimated, true : array_like, shape (N, 2)
        Corresponding positions; N ≥ 2 and the points must not all coincide.
    weights : array_like, shape (N,), optional
        Non-negative weights (default all ones).

    References
    ----------
    S. Umeyama, "Least-squares estimation of transformation parameters between two point
    patterns", IEEE TPAMI 13(4), 1991.
    """
    p = np.asarray(estimated, dtype=float)
    q = np.asarray(true, dtype=float)
    if p.shape != q.shape or p.ndim != 2 or p.shape[1] != 2:
        raise SlamkitError(
            f"align_se2: need two (N, 2) arrays of equal shape, got {p.shape}, {q.shape}"
        )
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=float)
    if len(p) < 2 or w.sum() <= 0:
        raise SlamkitError("align_se2: need at least two weighted correspondences")
    w = w / w.sum()
    mp = w @ p
    mq = w @ q
    # Cross-covariance Σ_qp (Umeyama eq. 38), its SVD and the reflection guard S (eq. 39-40).
    sigma = (q - mq).T @ ((p - mp) * w[:, None])
    U, _, Vt = np.linalg.svd(sigma)
    S = np.diag([1.0, np.sign(np.linalg.det(U) * np.linalg.det(Vt)) or 1.0])
    R = U @ S @ Vt
    theta = float(np.arctan2(R[1, 0], R[0, 0]))
    t = mq - R @ mp  # eq. 41 with c = 1
    return SE2Alignment(theta, (float(t[0]), float(t[1])))

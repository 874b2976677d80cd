"""Motion models, vectorised over a leading axis, with analytic Jacobians.

Every model maps a pose ``(..., 3)``, a control ``(..., c)`` and a step duration to the next pose,
broadcasting all leading axes (particles, sigma points). ``jacobians`` returns ``F = ∂f/∂x``
``(..., 3, 3)`` and ``G = ∂f/∂u`` ``(..., 3, c)``, so the propagated covariance of a step is
``F P Fᵀ + G Q Gᵀ`` with Q the control noise (the project's convention, see :mod:`slamkit.types`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from slamkit.geometry import FloatArray, between, compose, wrap
from slamkit.types import MotionSpec

__all__ = [
    "AckermannModel",
    "MotionModel",
    "OdometryModel",
    "UnicycleModel",
    "cumulative_compose",
    "motion_model",
]


def cumulative_compose(x0: ArrayLike, delta: ArrayLike) -> FloatArray:
    """Poses ``(K+1, 3)``: ``x_0 = x0``, ``x_{k+1} = x_k ⊕ δ_k``, by cumulative sums.

    The heading before step ``k`` is ``θ_0 + Σ_{i<k} δθ_i`` (wrapped at the end only); the
    position adds ``R(θ_k) δp_k`` with a cumulative sum, the same additions in the same order as
    the recursion. Equal to composing step by step to rounding.
    """
    x0 = np.asarray(x0, dtype=float)
    delta = np.asarray(delta, dtype=float)
    K = len(delta)
    theta = np.empty(K + 1)
    theta[0] = x0[2]
    np.cumsum(delta[:, 2], out=theta[1:])
    theta[1:] += x0[2]
    c, s = np.cos(theta[:-1]), np.sin(theta[:-1])
    out = np.empty((K + 1, 3))
    out[0, :2] = x0[:2]
    out[1:, 0] = c * delta[:, 0] - s * delta[:, 1]
    out[1:, 1] = s * delta[:, 0] + c * delta[:, 1]
    np.cumsum(out[:, 0], out=out[:, 0])
    np.cumsum(out[:, 1], out=out[:, 1])
    out[:, 2] = wrap(theta)
    return out


def _broadcast(pose: ArrayLike, u: ArrayLike, c: int) -> tuple[FloatArray, FloatArray]:
    pose = np.asarray(pose, dtype=float)
    u = np.asarray(u, dtype=float)
    lead = np.broadcast_shapes(pose.shape[:-1], u.shape[:-1])
    return np.broadcast_to(pose, (*lead, 3)), np.broadcast_to(u, (*lead, c))


class MotionModel(ABC):
    """``x_{k+1} = f(x_k, u_k, dt_k)``; the noise enters through the control."""

    kind: ClassVar[str]
    control_dim: ClassVar[int]

    @abstractmethod
    def predict(self, pose: ArrayLike, u: ArrayLike, dt: ArrayLike = 1.0) -> FloatArray:
        """The next pose(s)."""

    @abstractmethod
    def jacobians(
        self, pose: ArrayLike, u: ArrayLike, dt: ArrayLike = 1.0
    ) -> tuple[FloatArray, FloatArray]:
        """``(F, G)``: derivatives of :meth:`predict` by the pose and by the control."""

    def integrate(self, x0: ArrayLike, controls: ArrayLike, dt: ArrayLike) -> FloatArray:
        """Dead reckoning: poses ``(K+1, 3)`` from ``x0`` through ``controls`` ``(K, c)``."""
        controls = np.asarray(controls, dtype=float)
        dt = np.broadcast_to(np.asarray(dt, dtype=float), controls.shape[:1])
        out = np.empty((len(controls) + 1, 3))
        out[0] = x0
        for k in range(len(controls)):  # a recursion in time; not a loop over particles
            out[k + 1] = self.predict(out[k], controls[k], dt[k])
        return out

    def integrate_cumulative(self, x0: ArrayLike, controls: ArrayLike, dt: ArrayLike) -> FloatArray:
        """:meth:`integrate` without the per-step loop: equal to it to rounding.

        Every model here is invariant to where it starts, ``f(x, u, dt) = x ⊕ f(0, u, dt)``
        (the step is a body-frame increment rotated by the current heading), so dead reckoning
        is one cumulative composition of the increments ``δ_k = f(0, u_k, dt_k)``, computed for
        all steps at once: ``θ_k = θ_0 + Σ_{i<k} δθ_i`` and ``p_{k+1} = p_k + R(θ_k) δp_k`` by
        cumulative sums (:func:`cumulative_compose`). The headings are summed unwrapped and
        wrapped once, so they differ from the stepwise recursion only by rounding (~1e-12 rad
        over 10⁴ steps).
        """
        controls = np.asarray(controls, dtype=float)
        dt = np.broadcast_to(np.asarray(dt, dtype=float), controls.shape[:1])
        delta = self.predict(np.zeros((len(controls), 3)), controls, dt)
        return cumulative_compose(np.asarray(x0, dtype=float), delta)


class OdometryModel(MotionModel):
    """Body-frame increments ``u = (dx, dy, dθ)``: ``x_{k+1} = x_k ⊕ u`` (``dt`` is ignored).

    Wheel odometry that reports travelled distance and heading change ``(d, dθ)``, like the CMU
    datasets' ``DR``, is ``u = (d, 0, dθ)``: the first-order (Euler) step the datasets' own dead
    reckoning uses.
    """

    kind = "odometry"
    control_dim = 3

    def predict(self, pose: ArrayLike, u: ArrayLike, dt: ArrayLike = 1.0) -> FloatArray:
        return compose(pose, u)

    def jacobians(
        self, pose: ArrayLike, u: ArrayLike, dt: ArrayLike = 1.0
    ) -> tuple[FloatArray, FloatArray]:
        x, u = _broadcast(pose, u, 3)
        c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
        F = np.zeros((*x.shape[:-1], 3, 3))
        F[..., 0, 0] = F[..., 1, 1] = F[..., 2, 2] = 1.0
        F[..., 0, 2] = -s * u[..., 0] - c * u[..., 1]
        F[..., 1, 2] = c * u[..., 0] - s * u[..., 1]
        G = np.zeros_like(F)
        G[..., 0, 0], G[..., 0, 1] = c, -s
        G[..., 1, 0], G[..., 1, 1] = s, c
        G[..., 2, 2] = 1.0
        return F, G

    @staticmethod
    def control_between(a: ArrayLike, b: ArrayLike) -> FloatArray:
        """Inverse model: the increment that takes pose ``a`` to pose ``b``."""
        return between(a, b)


class UnicycleModel(MotionModel):
    """Unicycle ``u = (v, ω)`` held over ``dt``, first-order step (as PythonRobotics' simulations):
    ``x += v dt cos θ``, ``y += v dt sin θ``, ``θ += ω dt``."""

    kind = "velocity"
    control_dim = 2

    def predict(self, pose: ArrayLike, u: ArrayLike, dt: ArrayLike = 1.0) -> FloatArray:
        x, u = _broadcast(pose, u, 2)
        dt = np.asarray(dt, dtype=float)
        d = u[..., 0] * dt
        return np.stack(
            [
                x[..., 0] + d * np.cos(x[..., 2]),
                x[..., 1] + d * np.sin(x[..., 2]),
                wrap(x[..., 2] + u[..., 1] * dt),
            ],
            -1,
        )

    def jacobians(
        self, pose: ArrayLike, u: ArrayLike, dt: ArrayLike = 1.0
    ) -> tuple[FloatArray, FloatArray]:
        x, u = _broadcast(pose, u, 2)
        dt = np.broadcast_to(np.asarray(dt, dtype=float), x.shape[:-1])
        c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
        F = np.zeros((*x.shape[:-1], 3, 3))
        F[..., 0, 0] = F[..., 1, 1] = F[..., 2, 2] = 1.0
        F[..., 0, 2] = -u[..., 0] * dt * s
        F[..., 1, 2] = u[..., 0] * dt * c
        G = np.zeros((*x.shape[:-1], 3, 2))
        G[..., 0, 0] = dt * c
        G[..., 1, 0] = dt * s
        G[..., 2, 1] = dt
        return F, G

    @staticmethod
    def control_between(a: ArrayLike, b: ArrayLike, dt: ArrayLike) -> FloatArray:
        """Inverse model: ``(v, ω)`` whose first-order step from ``a`` reaches ``b``'s position
        along ``a``'s heading (the lateral part of the displacement cannot be produced)."""
        rel = between(a, b)
        dt = np.asarray(dt, dtype=float)
        return np.stack([rel[..., 0] / dt, rel[..., 2] / dt], -1)


class AckermannModel(MotionModel):
    """Car-like vehicle ``u = (v_e, α)``: measured speed and steering angle (the Hf SLAM paper,
    eqs. 59-61).

    The tracked point is at ``(a, b)`` in the body frame (``a`` forward of the rear axle, ``b`` to
    the left), e.g. the laser of the Victoria Park and Car Park vehicles. With ``ω = v tan α / L``,

    ``x += dt (v cos θ − ω (a sin θ + b cos θ))``,
    ``y += dt (v sin θ + ω (a cos θ − b sin θ))``,
    ``θ += dt ω``  (the Hf SLAM paper, eq. 60),

    where the rear-axle-centre speed ``v = v_e / (1 − (H/L) tan α)`` corrects a speed measured on a
    wheel ``H`` to the side of the centre line (eq. 61; ``H = 0`` means ``v = v_e``).

    References
    ----------
    J. Guivant, E. Nebot, "Optimization of the simultaneous localization and map-building
    algorithm for real-time implementation", IEEE T-RA 17(3), 2001 (the Victoria Park model).
    """

    kind = "ackermann"
    control_dim = 2

    def __init__(self, wheelbase: float, H: float = 0.0, a: float = 0.0, b: float = 0.0) -> None:
        if wheelbase <= 0:
            raise ValueError("wheelbase must be positive")
        self.L = float(wheelbase)
        self.H = float(H)
        self.a = float(a)
        self.b = float(b)

    def _terms(self, u: FloatArray) -> tuple[FloatArray, ...]:
        ta = np.tan(u[..., 1])
        g = 1.0 / (1.0 - self.H / self.L * ta)
        v = u[..., 0] * g  # eq. 61
        w = v * ta / self.L
        return ta, g, v, w

    def yaw_rate(self, u: ArrayLike) -> FloatArray:
        """``ω = v tan α / L`` for controls ``u = (v_e, α)`` (``(..., 2)``), ``v`` the eq. 61
        rear-axle speed."""
        return self._terms(np.asarray(u, dtype=float))[3]

    def predict(self, pose: ArrayLike, u: ArrayLike, dt: ArrayLike = 1.0) -> FloatArray:
        x, u = _broadcast(pose, u, 2)
        dt = np.asarray(dt, dtype=float)
        _, _, v, w = self._terms(u)
        c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
        a, b = self.a, self.b
        return np.stack(
            [
                x[..., 0] + dt * (v * c - w * (a * s + b * c)),
                x[..., 1] + dt * (v * s + w * (a * c - b * s)),
                wrap(x[..., 2] + dt * w),
            ],
            -1,
        )

    def jacobians(
        self, pose: ArrayLike, u: ArrayLike, dt: ArrayLike = 1.0
    ) -> tuple[FloatArray, FloatArray]:
        x, u = _broadcast(pose, u, 2)
        dt = np.broadcast_to(np.asarray(dt, dtype=float), x.shape[:-1])
        ta, g, v, w = self._terms(u)
        c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
        a, b, L, H = self.a, self.b, self.L, self.H
        F = np.zeros((*x.shape[:-1], 3, 3))
        F[..., 0, 0] = F[..., 1, 1] = F[..., 2, 2] = 1.0
        F[..., 0, 2] = dt * (-v * s - w * (a * c - b * s))
        F[..., 1, 2] = dt * (v * c + w * (-a * s - b * c))
        sec2 = 1.0 + ta**2
        dv = np.stack([g, v * g * H / L * sec2], -1)  # ∂v/∂(v_e, α)
        dw = (dv * ta[..., None] + np.stack([np.zeros_like(v), v * sec2], -1)) / L
        G = np.empty((*x.shape[:-1], 3, 2))
        G[..., 0, :] = dt[..., None] * (dv * c[..., None] - dw * (a * s + b * c)[..., None])
        G[..., 1, :] = dt[..., None] * (dv * s[..., None] + dw * (a * c - b * s)[..., None])
        G[..., 2, :] = dt[..., None] * dw
        return F, G


def motion_model(spec: MotionSpec) -> MotionModel:
    """The model object a :class:`~slamkit.types.MotionSpec` names."""
    if spec.kind == "odometry":
        return OdometryModel()
    if spec.kind == "velocity":
        return UnicycleModel()
    p = spec.params
    return AckermannModel(p["wheelbase"], p.get("H", 0.0), p.get("a", 0.0), p.get("b", 0.0))

"""Sensor models (range, bearing-range), vectorised over a leading axis, with analytic Jacobians
and inverse models for landmark initialisation.

The sensor sits at ``offset`` (a pose in the body frame), so it is at ``pose ⊕ offset`` in the
world. A bearing is measured from the sensor's heading, counter-clockwise, wrapped to [-π, π).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from slamkit.geometry import FloatArray, compose, wrap

__all__ = ["BearingRangeSensor", "RangeSensor", "SensorModel"]


class SensorModel(ABC):
    """``z = h(pose, landmark) + v``, ``v ~ N(0, R)``."""

    dim: ClassVar[int]

    def __init__(self, offset: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        self.offset = np.asarray(offset, dtype=float).reshape(3)

    def sensor_pose(self, pose: ArrayLike) -> FloatArray:
        """World pose of the sensor, ``pose ⊕ offset``."""
        return compose(pose, self.offset)

    def _delta(self, pose: ArrayLike, landmark: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Sensor pose and the landmark's offset from it, broadcast together."""
        sp = self.sensor_pose(pose)
        lm = np.asarray(landmark, dtype=float)
        d = lm - sp[..., :2]
        return np.broadcast_to(sp, (*d.shape[:-1], 3)), d

    def _dsensor_dpose(self, pose: FloatArray) -> FloatArray:
        """∂(sensor x, y)/∂θ of the body: the offset's lever arm ``(..., 2)``."""
        c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
        ox, oy = self.offset[0], self.offset[1]
        return np.stack([-s * ox - c * oy, c * ox - s * oy], -1)

    @abstractmethod
    def h(self, pose: ArrayLike, landmark: ArrayLike) -> FloatArray:
        """Predicted measurement ``(..., dim)``."""

    @abstractmethod
    def jacobians(self, pose: ArrayLike, landmark: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(H_x (..., dim, 3), H_m (..., dim, 2))``: derivatives of :meth:`h`."""

    def h_and_jacobians(
        self, pose: ArrayLike, landmark: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(ẑ, H_x, H_m)``: :meth:`h` and :meth:`jacobians` in one call (the subclasses share
        the sensor pose and the offset to the landmark between the three)."""
        return (self.h(pose, landmark), *self.jacobians(pose, landmark))

    def residual(self, z: ArrayLike, z_hat: ArrayLike) -> FloatArray:
        """Innovation ``z − ẑ`` (angles wrapped)."""
        return np.asarray(z, dtype=float) - np.asarray(z_hat, dtype=float)

    def _terms(
        self, pose: ArrayLike, landmark: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Componentwise ``(Δx, Δy, θ_s, lever_x, lever_y)``: the landmark's offset from the
        sensor, the sensor heading and the offset's lever arm ∂(s_x, s_y)/∂θ, each with the
        pose's or the broadcast leading shape (no stacked temporaries)."""
        pose = np.asarray(pose, dtype=float)
        lm = np.asarray(landmark, dtype=float)
        th = pose[..., 2]
        c, s = np.cos(th), np.sin(th)
        ox, oy, ot = self.offset
        lx, ly = -s * ox - c * oy, c * ox - s * oy  # ∂(s_x, s_y)/∂θ
        dx = lm[..., 0] - (pose[..., 0] + ly)  # s_x = x + c ox − s oy = x + lever_y
        dy = lm[..., 1] - (pose[..., 1] - lx)  # s_y = y + s ox + c oy = y − lever_x
        return dx, dy, th + ot, lx, ly


class RangeSensor(SensorModel):
    """Range-only sensor: ``h = ‖m − s‖`` with ``s`` the sensor position (``dim = 1``)."""

    dim = 1

    def h(self, pose: ArrayLike, landmark: ArrayLike) -> FloatArray:
        _, d = self._delta(pose, landmark)
        return np.hypot(d[..., 0], d[..., 1])[..., None]

    def jacobians(self, pose: ArrayLike, landmark: ArrayLike) -> tuple[FloatArray, FloatArray]:
        pose = np.asarray(pose, dtype=float)
        _, d = self._delta(pose, landmark)
        r = np.hypot(d[..., 0], d[..., 1])
        u = d / r[..., None]  # unit vector sensor → landmark
        Hm = u[..., None, :]
        lever = self._dsensor_dpose(np.broadcast_to(pose, (*d.shape[:-1], 3)))
        Hx = np.concatenate([-u, -(u * lever).sum(-1, keepdims=True)], -1)[..., None, :]
        return Hx, Hm

    def h_and_jacobians(
        self, pose: ArrayLike, landmark: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        dx, dy, _, lx, ly = self._terms(pose, landmark)
        r = np.sqrt(dx * dx + dy * dy)
        ux, uy = dx / r, dy / r
        Hx = np.empty((*r.shape, 1, 3))
        Hx[..., 0, 0], Hx[..., 0, 1], Hx[..., 0, 2] = -ux, -uy, -(ux * lx + uy * ly)
        Hm = np.stack([ux, uy], -1)[..., None, :]
        return r[..., None], Hx, Hm

    def inverse(self, pose: ArrayLike, r: ArrayLike, angle: ArrayLike) -> FloatArray:
        """Points at range ``r`` and world-frame direction ``angle`` from the sensor: the ring a
        range-only beacon lies on, parametrised by ``angle``."""
        sp = self.sensor_pose(pose)
        r = np.asarray(r, dtype=float)
        angle = np.asarray(angle, dtype=float)
        return np.stack([sp[..., 0] + r * np.cos(angle), sp[..., 1] + r * np.sin(angle)], -1)


class BearingRangeSensor(SensorModel):
    """Range and bearing: ``h = (‖m − s‖, wrap(atan2(Δy, Δx) − θ_s))`` (``dim = 2``)."""

    dim = 2

    def h(self, pose: ArrayLike, landmark: ArrayLike) -> FloatArray:
        sp, d = self._delta(pose, landmark)
        r = np.hypot(d[..., 0], d[..., 1])
        b = wrap(np.arctan2(d[..., 1], d[..., 0]) - sp[..., 2])
        return np.stack([r, b], -1)

    def jacobians(self, pose: ArrayLike, landmark: ArrayLike) -> tuple[FloatArray, FloatArray]:
        pose = np.asarray(pose, dtype=float)
        _, d = self._delta(pose, landmark)
        q = d[..., 0] ** 2 + d[..., 1] ** 2
        r = np.sqrt(q)
        Hm = np.empty((*d.shape[:-1], 2, 2))
        Hm[..., 0, 0] = d[..., 0] / r
        Hm[..., 0, 1] = d[..., 1] / r
        Hm[..., 1, 0] = -d[..., 1] / q
        Hm[..., 1, 1] = d[..., 0] / q
        lever = self._dsensor_dpose(np.broadcast_to(pose, (*d.shape[:-1], 3)))
        Hx = np.empty((*d.shape[:-1], 2, 3))
        Hx[..., :, :2] = -Hm
        Hx[..., :, 2] = -(Hm @ lever[..., None])[..., 0]
        Hx[..., 1, 2] -= 1.0
        return Hx, Hm

    def h_and_jacobians(
        self, pose: ArrayLike, landmark: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        dx, dy, th_s, lx, ly = self._terms(pose, landmark)
        q = dx * dx + dy * dy
        r = np.sqrt(q)
        lead = r.shape
        z_hat = np.empty((*lead, 2))
        z_hat[..., 0] = r
        z_hat[..., 1] = wrap(np.arctan2(dy, dx) - th_s)
        a, b, c, d = dx / r, dy / r, -dy / q, dx / q  # H_m = [[a, b], [c, d]]
        Hm = np.empty((*lead, 2, 2))
        Hm[..., 0, 0], Hm[..., 0, 1], Hm[..., 1, 0], Hm[..., 1, 1] = a, b, c, d
        Hx = np.empty((*lead, 2, 3))
        Hx[..., 0, 0], Hx[..., 0, 1], Hx[..., 0, 2] = -a, -b, -(a * lx + b * ly)
        Hx[..., 1, 0], Hx[..., 1, 1], Hx[..., 1, 2] = -c, -d, -(c * lx + d * ly) - 1.0
        return z_hat, Hx, Hm

    def residual(self, z: ArrayLike, z_hat: ArrayLike) -> FloatArray:
        d = np.asarray(z, dtype=float) - np.asarray(z_hat, dtype=float)
        d[..., 1] = wrap(d[..., 1])
        return d

    def inverse(self, pose: ArrayLike, z: ArrayLike) -> FloatArray:
        """Landmark position ``(..., 2)`` from a pose and a measurement ``(r, b)``."""
        sp = self.sensor_pose(pose)
        z = np.asarray(z, dtype=float)
        a = sp[..., 2] + z[..., 1]
        return np.stack(
            [sp[..., 0] + z[..., 0] * np.cos(a), sp[..., 1] + z[..., 0] * np.sin(a)], -1
        )

    def inverse_jacobians(self, pose: ArrayLike, z: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(∂m/∂pose (..., 2, 3), ∂m/∂z (..., 2, 2))`` of :meth:`inverse`."""
        pose = np.asarray(pose, dtype=float)
        z = np.asarray(z, dtype=float)
        sp = self.sensor_pose(pose)
        a = sp[..., 2] + z[..., 1]
        ca, sa = np.cos(a), np.sin(a)
        lead = np.broadcast_shapes(pose.shape[:-1], z.shape[:-1])
        lever = np.broadcast_to(self._dsensor_dpose(pose), (*lead, 2))
        Jx = np.zeros((*lead, 2, 3))
        Jx[..., 0, 0] = Jx[..., 1, 1] = 1.0
        Jx[..., 0, 2] = lever[..., 0] - z[..., 0] * sa
        Jx[..., 1, 2] = lever[..., 1] + z[..., 0] * ca
        Jz = np.empty((*lead, 2, 2))
        Jz[..., 0, 0], Jz[..., 0, 1] = ca, -z[..., 0] * sa
        Jz[..., 1, 0], Jz[..., 1, 1] = sa, z[..., 0] * ca
        return Jx, Jz

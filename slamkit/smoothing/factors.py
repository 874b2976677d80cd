"""The GTSAM factors of a :class:`~slamkit.smoothing.problem.GraphProblem`
(:class:`FactorFactory`; the graph of Herranz et al. 2016, eq. 16).

- **Prior**: ``log.initial_pose`` with ``log.initial_cov`` (world frame, turned into GTSAM's
  body-frame tangent).
- **Odometry**: between factors from :func:`slamkit.smoothing.odometry.odometry_factors`.
- **Ranges** are taken from ``pose ⊕ log.sensor_offset``: GTSAM's ``RangeFactor2D`` when the
  offset is zero, ``RangeFactorWithTransform2D`` otherwise; with a range-bias variable,
  ``RangeFactorWithTransformBias2D`` (error ``‖m − s‖ + b − z``), with a scale error
  :func:`range_scale_factor` (error ``(1 + ε)·‖m − s‖ − z``). A calibrated ``range_scale``
  divides the ranges, and their σ, before they enter.
- **Bearing-range**: ``BearingRangeFactor2D`` with zero offset, a ``CustomFactor`` on
  :class:`~slamkit.models.BearingRangeSensor` (analytic Jacobians,
  :func:`bearing_range_offset_factor`) otherwise.
- **Robust kernels** (Huber, Cauchy, Tukey) wrap the measurement factors, never the odometry.
- **Passes**: a row of pass ``p`` observes that pass's variable ``o_p``, tied to its landmark by
  ``o_p − l ~ N(0, σ² I)`` (:meth:`FactorFactory.pass_link`).
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, P, X

from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, rotation
from slamkit.models import BearingRangeSensor
from slamkit.noise import known_scale
from slamkit.smoothing.options import GraphOptions
from slamkit.smoothing.problem import X_TAG, GraphProblem

__all__ = [
    "ROBUST_DEFAULT_K",
    "FactorFactory",
    "bearing_range_offset_factor",
    "range_scale_factor",
    "world_to_body",
]


#: Default tuning constants: 95 % efficiency under Gaussian noise.
ROBUST_DEFAULT_K = {"huber": 1.345, "cauchy": 2.3849, "tukey": 4.6851}


def _robust(options: GraphOptions, base: gtsam.noiseModel.Base) -> gtsam.noiseModel.Base:
    if options.robust == "none":
        return base
    k = options.robust_k or ROBUST_DEFAULT_K[options.robust]
    kernels: dict[str, Any] = {
        "huber": gtsam.noiseModel.mEstimator.Huber,
        "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
        "tukey": gtsam.noiseModel.mEstimator.Tukey,
    }
    est = kernels[options.robust].Create(k)
    return gtsam.noiseModel.Robust.Create(est, base)


def _body_jacobian(H_world: FloatArray, theta: float) -> FloatArray:
    """∂h/∂δ for GTSAM's right perturbation ``x ⊕ δ`` from the world-frame ``∂h/∂(x, y, θ)``."""
    J = np.eye(3)
    J[:2, :2] = rotation(theta)
    return H_world @ J


def bearing_range_offset_factor(
    pose_key: int,
    point_key: int,
    z: FloatArray,
    R: FloatArray,
    offset: FloatArray,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:
    """Bearing-range factor measured from ``pose ⊕ offset`` (error ``z_hat − z``, range first)."""
    sensor = BearingRangeSensor(offset)
    z = np.asarray(z, dtype=float)

    def error(
        this: gtsam.CustomFactor, values: gtsam.Values, H: list[FloatArray] | None
    ) -> FloatArray:
        pose = values.atPose2(this.keys()[0])
        m = values.atPoint2(this.keys()[1])
        x = np.array([pose.x(), pose.y(), pose.theta()])
        zh = sensor.h(x, m)
        e = zh - z
        e[1] = (e[1] + np.pi) % (2 * np.pi) - np.pi
        if H is not None:
            Hx, Hm = sensor.jacobians(x, m)
            H[0] = _body_jacobian(Hx, x[2])
            H[1] = Hm
        return e

    del R
    return gtsam.CustomFactor(noise, [pose_key, point_key], error)


def range_scale_factor(
    pose_key: int,
    point_key: int,
    scale_key: int,
    z: float,
    offset: FloatArray,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:
    """Range with a scale-error variable: error ``(1 + ε)·‖m − s(x)‖ − z``, ``s = x ⊕ offset``.

    Analytic Jacobians for GTSAM's body-frame pose perturbation: with ``u = (m − s)/‖m − s‖``,
    ``∂e/∂δ_xy = −(1 + ε) uᵀ R(θ)``, ``∂e/∂δ_θ = −(1 + ε) uᵀ R(θ) J o`` (``J`` the 90° turn,
    ``o`` the offset's translation), ``∂e/∂m = (1 + ε) uᵀ``, ``∂e/∂ε = ‖m − s‖``.
    """
    o = np.asarray(offset, dtype=float)[:2]
    Jo = np.array([-o[1], o[0]])

    def error(
        this: gtsam.CustomFactor, values: gtsam.Values, H: list[FloatArray] | None
    ) -> FloatArray:
        keys = this.keys()
        pose = values.atPose2(keys[0])
        m = np.asarray(values.atPoint2(keys[1]), dtype=float)
        k = 1.0 + values.atDouble(keys[2])
        Rt = rotation(pose.theta())
        sensor = np.array([pose.x(), pose.y()]) + Rt @ o
        diff = m - sensor
        d = float(np.hypot(diff[0], diff[1]))
        if H is not None:
            u = diff / max(d, 1e-12)
            uR = u @ Rt
            H[0] = -k * np.array([[uR[0], uR[1], uR @ Jo]])
            H[1] = k * u[None, :]
            H[2] = np.array([[d]])
        return np.array([k * d - z])

    return gtsam.CustomFactor(noise, [pose_key, point_key, scale_key], error)


class FactorFactory:
    """Builds the GTSAM factors of a :class:`GraphProblem`, one piece at a time (for iSAM2) or
    all at once (:func:`build_graph`)."""

    def __init__(self, problem: GraphProblem) -> None:
        self.p = problem
        off = problem.log.sensor_offset
        self.offset = gtsam.Pose2(float(off[0]), float(off[1]), float(off[2]))
        self.zero_offset = not np.any(off)
        # one noise model per distinct covariance (per-step odometry noise repeats while the
        # robot stands still; range σ is usually one value): built once, shared by the factors
        self._noise: dict[tuple[str, bytes], gtsam.noiseModel.Base] = {}
        self._odo_keys: list[int] | None = None
        self._odo_delta: list[list[float]] = []
        sigma = problem.options.pass_offset_sigma
        self._pass_noise = gtsam.noiseModel.Isotropic.Sigma(2, sigma) if sigma > 0 else None
        self._entered: set[int] = set()  # passes already in a growing graph (entering_pass)

    def _gaussian(self, cov: FloatArray, robust: bool) -> gtsam.noiseModel.Base:
        cov = np.ascontiguousarray(cov, dtype=float)
        key = ("r" if robust else "g", cov.tobytes())
        noise = self._noise.get(key)
        if noise is None:
            noise = gtsam.noiseModel.Gaussian.Covariance(cov)
            if robust:
                noise = _robust(self.p.options, noise)
            self._noise[key] = noise
        return noise

    def _range_noise(self, sigma: float) -> gtsam.noiseModel.Base:
        key = ("s", np.float64(sigma).tobytes())
        noise = self._noise.get(key)
        if noise is None:
            noise = _robust(self.p.options, gtsam.noiseModel.Isotropic.Sigma(1, sigma))
            self._noise[key] = noise
        return noise

    def prior(self) -> list[gtsam.NonlinearFactor]:
        log = self.p.log
        x0 = log.initial_pose
        out: list[gtsam.NonlinearFactor] = [
            gtsam.PriorFactorPose2(
                X(0),
                gtsam.Pose2(*map(float, x0)),
                # the prior's covariance is in the world frame; GTSAM's tangent is the body frame
                gtsam.noiseModel.Gaussian.Covariance(world_to_body(log.initial_cov, x0[2])),
            )
        ]
        sigma = self.p.options.bias_prior_sigma
        mean = float(self.p.options.bias_prior_mean)
        for key in self.p.bias_keys:
            noise = gtsam.noiseModel.Isotropic.Sigma(1, sigma)
            out.append(gtsam.PriorFactorDouble(key, mean, noise))
        return out

    def odometry(self, i: int) -> gtsam.BetweenFactorPose2:
        # every step's covariance differs (rotated by its own Δθ): no noise model to share
        o = self.p.odometry
        if self._odo_keys is None:  # Python ints and floats once, not per factor
            self._odo_keys = (X_TAG | o.kept.astype(np.uint64)).tolist()
            self._odo_delta = o.delta.tolist()
        keys = self._odo_keys
        return gtsam.BetweenFactorPose2(
            keys[i],
            keys[i + 1],
            gtsam.Pose2(*self._odo_delta[i]),
            gtsam.noiseModel.Gaussian.Covariance(o.cov[i]),
        )

    def measurement(self, j: int) -> gtsam.NonlinearFactor:
        """Factor of used row ``j`` (an index into ``problem.rows``); on its pass's variable
        when the problem has passes."""
        p = self.p
        row = int(p.rows[j])
        lid = int(p.log.measurements.landmark_id[row])
        pass_ = None if p.row_pass is None else int(p.row_pass[j])
        return self.factor(row, lid, int(p.row_pose[j]), p.R[j], bool(p.range_only[j]), pass_)

    def entering_pass(self, j: int) -> int | None:
        """The pass of used row ``j`` if the row is its pass's first to enter a growing graph
        (the caller then adds :meth:`pass_link` and a start for ``P(pass)``), else ``None``."""
        if self.p.row_pass is None:
            return None
        pass_ = int(self.p.row_pass[j])
        if pass_ in self._entered:
            return None
        self._entered.add(pass_)
        return pass_

    def pass_link(self, pass_: int, lid: int) -> gtsam.NonlinearFactor:
        """``o_p − l ~ N(0, σ² I)``: pass ``pass_``'s variable tied to its landmark ``lid``
        (:attr:`GraphOptions.pass_offset_sigma`)."""
        if self._pass_noise is None:
            raise EstimatorError("pass_link: the problem has no passes (pass_offset_sigma = 0)")
        return gtsam.BetweenFactorPoint2(
            L(int(lid)), P(int(pass_)), gtsam.Point2(0.0, 0.0), self._pass_noise
        )

    def factor(
        self,
        row: int,
        lid: int,
        pose: int,
        R: FloatArray,
        range_only: bool,
        pass_: int | None = None,
    ) -> gtsam.NonlinearFactor:
        """Factor of measurement ``row`` of the Log on pose ``pose`` and landmark ``lid`` (the id
        given here, e.g. by a data-association front end, not read from the Log), or on pass
        ``pass_``'s variable of that landmark."""
        p = self.p
        meas = p.log.measurements
        xk = X(int(pose))
        lk = L(int(lid)) if pass_ is None else P(int(pass_))
        z = float(meas.range[row])
        if range_only:
            # a calibrated scale s: z / s = d + n / s (see GraphOptions.range_scale)
            s = known_scale(p.options.range_scale)
            z /= s
            sigma = float(np.sqrt(R[0, 0])) / s
            noise = self._range_noise(sigma)
            bk = p.bias_key(lid)
            if bk is not None and p.options.range_bias == "scale":
                return range_scale_factor(xk, lk, bk, z, p.log.sensor_offset, noise)
            if bk is not None:
                return gtsam.RangeFactorWithTransformBias2D(xk, lk, bk, z, noise, self.offset)
            if self.zero_offset:
                return gtsam.RangeFactor2D(xk, lk, z, noise)
            return gtsam.RangeFactorWithTransform2D(xk, lk, z, noise, self.offset)
        b = float(meas.bearing[row])
        if self.zero_offset:
            Rbr = R[::-1, ::-1]  # GTSAM orders (bearing, range)
            noise = self._gaussian(Rbr, robust=True)
            return gtsam.BearingRangeFactor2D(xk, lk, gtsam.Rot2(b), z, noise)
        noise = self._gaussian(R, robust=True)
        return bearing_range_offset_factor(xk, lk, np.array([z, b]), R, p.log.sensor_offset, noise)


def world_to_body(P: FloatArray, theta: float) -> FloatArray:
    """A world-frame ``(Δx, Δy, Δθ)`` pose covariance in GTSAM's body-frame tangent at heading
    ``theta`` (the inverse of :func:`slamkit.smoothing.solution.body_to_world`)."""
    J = np.eye(3)
    J[:2, :2] = rotation(theta).T
    S = J @ P @ J.T
    return 0.5 * (S + S.T)

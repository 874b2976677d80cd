"""Motion and sensor models: every Jacobian against numerical derivatives, vectorised = per item,
inverse models invert the forward ones, and the Ackermann model's closed forms (the Hf SLAM paper,
eqs. 60-61)."""

from __future__ import annotations

import numpy as np
import pytest

from slamkit.geometry import wrap
from slamkit.models import (
    AckermannModel,
    BearingRangeSensor,
    OdometryModel,
    RangeSensor,
    UnicycleModel,
    motion_model,
)
from slamkit.types import MotionSpec

MOTION = [
    OdometryModel(),
    UnicycleModel(),
    AckermannModel(2.83, 0.76, 3.78, 0.5),
    AckermannModel(4.0),
]
SENSORS = [
    RangeSensor(),
    RangeSensor((0.3, -0.2, 0.4)),
    BearingRangeSensor(),
    BearingRangeSensor((3.78, 0.5, 0.0)),
]


def numerical_jacobian(f, x, eps=1e-6):
    """Central differences of ``f`` at ``x`` (1-D). Callers make ``f`` return angle outputs as
    wrapped differences from the nominal value, so no difference straddles the ±π cut."""
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = eps
        diff = f(x + d) - f(x - d)
        cols.append(diff / (2 * eps))
    return np.stack(cols, -1)


@pytest.mark.parametrize("model", MOTION, ids=lambda m: f"{type(m).__name__}")
def test_motion_jacobians_match_numerical(model, rng):
    for _ in range(25):
        x = rng.normal(size=3) * [5, 5, 2]
        u = rng.normal(size=model.control_dim) * 0.4
        dt = rng.uniform(0.01, 0.5)
        F, G = model.jacobians(x, u, dt)

        def fx(v):
            out = model.predict(v, u, dt)
            out[2] = wrap(out[2] - model.predict(x, u, dt)[2])
            return out

        def fu(v):
            out = model.predict(x, v, dt)
            out[2] = wrap(out[2] - model.predict(x, u, dt)[2])
            return out

        np.testing.assert_allclose(F, numerical_jacobian(fx, x), atol=1e-6)
        np.testing.assert_allclose(G, numerical_jacobian(fu, u), atol=1e-6)


@pytest.mark.parametrize("model", MOTION, ids=lambda m: f"{type(m).__name__}")
def test_motion_vectorised_equals_per_item(model, rng):
    x = rng.normal(size=(7, 3))
    u = rng.normal(size=(7, model.control_dim)) * 0.3
    dt = rng.uniform(0.05, 0.2, size=7)
    out = model.predict(x, u, dt)
    F, G = model.jacobians(x, u, dt)
    for i in range(7):
        np.testing.assert_allclose(out[i], model.predict(x[i], u[i], dt[i]), atol=1e-14)
        Fi, Gi = model.jacobians(x[i], u[i], dt[i])
        np.testing.assert_allclose(F[i], Fi, atol=1e-14)
        np.testing.assert_allclose(G[i], Gi, atol=1e-14)


@pytest.mark.parametrize("sensor", SENSORS, ids=lambda s: f"{type(s).__name__}{tuple(s.offset)}")
def test_sensor_jacobians_match_numerical(sensor, rng):
    for _ in range(25):
        x = rng.normal(size=3) * [5, 5, 2]
        m = x[:2] + rng.uniform(3, 20) * np.array(
            [np.cos(a := rng.uniform(-np.pi, np.pi)), np.sin(a)]
        )
        Hx, Hm = sensor.jacobians(x, m)
        z0 = sensor.h(x, m)

        def rel(z):
            return sensor.residual(z, z0)

        np.testing.assert_allclose(
            Hx, numerical_jacobian(lambda v: rel(sensor.h(v, m)), x), atol=1e-6
        )
        np.testing.assert_allclose(
            Hm, numerical_jacobian(lambda v: rel(sensor.h(x, v)), m), atol=1e-6
        )


def test_sensor_vectorised_over_particles_and_landmarks(rng):
    sensor = BearingRangeSensor((0.5, 0.1, 0.2))
    x = rng.normal(size=(6, 1, 3))
    m = rng.normal(size=(1, 4, 2)) * 10
    z = sensor.h(x, m)
    Hx, Hm = sensor.jacobians(x, m)
    assert z.shape == (6, 4, 2) and Hx.shape == (6, 4, 2, 3) and Hm.shape == (6, 4, 2, 2)
    np.testing.assert_allclose(z[3, 2], sensor.h(x[3, 0], m[0, 2]))
    np.testing.assert_allclose(Hx[3, 2], sensor.jacobians(x[3, 0], m[0, 2])[0])


def test_bearing_range_inverse_inverts_h(rng):
    sensor = BearingRangeSensor((3.78, 0.5, 0.1))
    x = rng.normal(size=(50, 3)) * [10, 10, 3]
    m = rng.normal(size=(50, 2)) * 20
    np.testing.assert_allclose(sensor.inverse(x, sensor.h(x, m)), m, atol=1e-9)
    Jx, Jz = sensor.inverse_jacobians(x[0], sensor.h(x[0], m[0]))
    z = sensor.h(x[0], m[0])
    np.testing.assert_allclose(
        Jx, numerical_jacobian(lambda v: sensor.inverse(v, z), x[0]), atol=1e-6
    )
    np.testing.assert_allclose(
        Jz, numerical_jacobian(lambda v: sensor.inverse(x[0], v), z), atol=1e-6
    )


def test_range_inverse_is_the_ring(rng):
    sensor = RangeSensor((0.2, 0.0, 0.0))
    x = np.array([1.0, 2.0, 0.5])
    angles = np.linspace(-np.pi, np.pi, 37)
    ring = sensor.inverse(x, 7.5, angles)
    np.testing.assert_allclose(sensor.h(x, ring)[:, 0], 7.5, atol=1e-12)


def test_odometry_control_between_inverts_predict(rng):
    a = rng.normal(size=(10, 3))
    u = rng.normal(size=(10, 3))
    b = OdometryModel().predict(a, u)
    np.testing.assert_allclose(
        OdometryModel.control_between(a, b), np.c_[u[:, :2], wrap(u[:, 2])], atol=1e-12
    )


def test_ackermann_closed_forms():
    """Straight driving moves the tracked point by v·dt whatever (a, b); eq. 61 scales the speed by
    1/(1 − H/L tan α); with a = b = H = 0 the model is the rear-axle bicycle."""
    m = AckermannModel(2.83, H=0.76, a=3.78, b=0.5)
    out = m.predict([1.0, 2.0, 0.3], [2.0, 0.0], 0.1)
    np.testing.assert_allclose(out, [1.0 + 0.2 * np.cos(0.3), 2.0 + 0.2 * np.sin(0.3), 0.3])
    alpha = 0.2
    v = 2.0 / (1 - 0.76 / 2.83 * np.tan(alpha))
    out = m.predict([0.0, 0.0, 0.0], [2.0, alpha], 0.1)
    assert out[2] == pytest.approx(0.1 * v * np.tan(alpha) / 2.83)
    assert m.yaw_rate([2.0, alpha]) == pytest.approx(v * np.tan(alpha) / 2.83)
    np.testing.assert_allclose(m.yaw_rate([[2.0, alpha], [2.0, 0.0]]), [out[2] / 0.1, 0.0])
    bike = AckermannModel(2.0)
    out = bike.predict([0.0, 0.0, 0.7], [3.0, 0.1], 0.05)
    np.testing.assert_allclose(
        out, [0.15 * np.cos(0.7), 0.15 * np.sin(0.7), 0.7 + 0.05 * 3 * np.tan(0.1) / 2]
    )


def test_motion_model_from_spec():
    assert isinstance(motion_model(MotionSpec("odometry")), OdometryModel)
    assert isinstance(motion_model(MotionSpec("velocity")), UnicycleModel)
    car = motion_model(MotionSpec("ackermann", {"wheelbase": 2.83, "H": 0.76, "a": 3.78, "b": 0.5}))
    assert isinstance(car, AckermannModel) and (car.L, car.H, car.a, car.b) == (
        2.83,
        0.76,
        3.78,
        0.5,
    )

"""SE(2) geometry: group identities, wrapping, and the closed-form rigid alignment."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slamkit.errors import SlamkitError
from slamkit.geometry import (
    align_se2,
    between,
    circular_mean,
    compose,
    inverse,
    pose_residual,
    rotation,
    transform_points,
    wrap,
)

coord = st.floats(-1e3, 1e3, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)
poses = st.tuples(coord, coord, angle).map(np.array)


@given(poses, poses)
def test_between_inverts_compose(a, b):
    np.testing.assert_allclose(between(a, compose(a, b)), np.r_[b[:2], wrap(b[2])], atol=1e-8)


@given(poses)
def test_inverse_is_identity(a):
    np.testing.assert_allclose(compose(a, inverse(a)), np.zeros(3), atol=1e-9)
    np.testing.assert_allclose(compose(inverse(a), a), np.zeros(3), atol=1e-9)


@given(poses, poses, poses)
@settings(max_examples=50)
def test_compose_is_associative(a, b, c):
    lhs = compose(compose(a, b), c)
    rhs = compose(a, compose(b, c))
    np.testing.assert_allclose(pose_residual(lhs, rhs), np.zeros(3), atol=1e-7)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_range_and_equivalence(a):
    w = wrap(a)
    assert -np.pi <= w < np.pi
    assert np.isclose(np.cos(w), np.cos(a), atol=1e-9) and np.isclose(
        np.sin(w), np.sin(a), atol=1e-9
    )


def test_functions_broadcast_over_leading_axes(rng):
    a = rng.normal(size=(4, 5, 3))
    b = rng.normal(size=(5, 3))
    out = compose(a, b)
    assert out.shape == (4, 5, 3)
    np.testing.assert_allclose(out[2, 3], compose(a[2, 3], b[3]))
    heading_only = np.concatenate([np.zeros((4, 5, 2)), a[..., 2:]], axis=-1)
    np.testing.assert_allclose(
        transform_points(heading_only, np.ones(2)), rotation(a[..., 2]) @ np.ones(2)
    )


def test_align_se2_recovers_a_rigid_motion_exactly(rng):
    p = rng.uniform(-50, 50, size=(200, 2))
    theta, t = 1.234, np.array([3.0, -7.5])
    q = p @ rotation(theta).T + t
    al = align_se2(p, q)
    assert al.theta == pytest.approx(theta, abs=1e-12)
    np.testing.assert_allclose(al.t, t, atol=1e-10)
    np.testing.assert_allclose(al.apply_points(p), q, atol=1e-10)


def test_align_se2_never_reflects(rng):
    p = rng.uniform(-5, 5, size=(50, 2))
    q = p * np.array([1.0, -1.0])  # a mirror image: the best rotation, not the reflection
    al = align_se2(p, q)
    R = rotation(al.theta)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_align_se2_is_least_squares(rng):
    """Perturbing the optimum in any direction raises the squared error."""
    p = rng.uniform(-20, 20, size=(100, 2))
    q = p @ rotation(0.3).T + [1.0, 2.0] + rng.normal(scale=0.5, size=p.shape)
    al = align_se2(p, q)

    def cost(x):
        return np.sum((transform_points(x, p) - q) ** 2)

    best = cost(al.as_pose)
    for d in np.eye(3) * 1e-4:
        assert cost(al.as_pose + d) > best and cost(al.as_pose - d) > best


def test_align_se2_rejects_bad_input():
    with pytest.raises(SlamkitError, match="at least two"):
        align_se2(np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(SlamkitError, match="equal shape"):
        align_se2(np.zeros((3, 2)), np.zeros((4, 2)))


def test_circular_mean_across_the_cut():
    assert abs(wrap(circular_mean(np.array([np.pi - 0.1, -np.pi + 0.1])) - np.pi)) < 1e-12
    assert circular_mean(np.array([0.0, 1.0]), np.array([1.0, 0.0])) == pytest.approx(0.0)

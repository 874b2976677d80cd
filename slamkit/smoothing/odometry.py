"""Odometry factors from a :class:`~slamkit.types.Log`: the increment between two kept poses and
its covariance, propagated from the control noise through the motion model.

Every motion model in :mod:`slamkit.models` is invariant to where it starts,
``f(x, u, dt) = x ⊕ f(0, u, dt)``, so the body-frame increment of a step is ``f(0, u, dt)``. A run of
steps ``k..j`` (one factor when poses are decimated) is the composition of its increments. Its
covariance is propagated like dead reckoning from the identity,

``P ← F P Fᵀ + G Q_k Gᵀ`` with ``(F, G)`` the model's Jacobians at the running pose (see
docs/architecture.md),

which gives the covariance of the composed increment in the frame of pose ``k`` (additive in
``(x, y, θ)``). GTSAM's ``BetweenFactor<Pose2>`` puts the noise on the right,
``measured ⊕ e``, i.e. in the frame at the end of the increment, so the covariance handed to GTSAM
is ``Σ_e = J P Jᵀ`` with ``J = ∂ between(Δ, y)/∂y |_{y=Δ} = blockdiag(R(θ_Δ)ᵀ, 1)``.

Motion models with fewer control components than 3 (unicycle, Ackermann) give a rank-deficient
``G Q Gᵀ`` for a single step; a floor variance (``floor_sigma²`` on the diagonal) keeps the factor's
information finite and is reported in the estimate's parameters.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from slamkit.geometry import FloatArray, between, rotation
from slamkit.models import motion_model
from slamkit.types import IntArray, Log

__all__ = ["OdometryFactors", "compose_covariance", "odometry_factors", "step_increments"]


def step_increments(log: Log) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per-step body-frame increments and their Jacobians by the control.

    Returns
    -------
    delta : (K, 3)
        ``f(0, u_k, dt_k)``.
    G : (K, 3, c)
        ``∂f/∂u`` at the identity, so ``G Q Gᵀ`` is the step's covariance in pose ``k``'s frame.
    Q : (K, c, c)
        The control noise covariance of every step.
    """
    model = motion_model(log.motion)
    K = log.num_steps
    zero = np.zeros((K, 3))
    delta = model.predict(zero, log.controls, log.dt)
    _, G = model.jacobians(zero, log.controls, log.dt)
    Q = np.broadcast_to(log.control_cov, (K, log.motion.control_dim, log.motion.control_dim))
    return delta, G, Q


def compose_covariance(
    log: Log, starts: ArrayLike, ends: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Composed increments of the step runs ``starts[i]..ends[i]-1`` and their covariance.

    Vectorised over the runs; the loop runs over the position inside a run (a recursion).

    Returns
    -------
    delta : (n, 3)
        ``x_{start}⁻¹ ⊕ x_{end}`` by the model.
    P : (n, 3, 3)
        Covariance of the composed increment, additive in ``(x, y, θ)`` in the start pose's frame.
    """
    starts = np.asarray(starts, dtype=np.int64)
    ends = np.asarray(ends, dtype=np.int64)
    model = motion_model(log.motion)
    n = len(starts)
    lengths = ends - starts
    pose = np.zeros((n, 3))
    P = np.zeros((n, 3, 3))
    Q_all = np.broadcast_to(
        log.control_cov, (log.num_steps, log.motion.control_dim, log.motion.control_dim)
    )
    for j in range(int(lengths.max(initial=0))):
        act = lengths > j
        k = starts[act] + j
        F, G = model.jacobians(pose[act], log.controls[k], log.dt[k])
        Pj = F @ P[act] @ np.swapaxes(F, -1, -2) + G @ Q_all[k] @ np.swapaxes(G, -1, -2)
        P[act] = 0.5 * (Pj + np.swapaxes(Pj, -1, -2))
        pose[act] = model.predict(pose[act], log.controls[k], log.dt[k])
    return pose, P


def _to_right_perturbation(delta: FloatArray, P: FloatArray) -> FloatArray:
    """``J P Jᵀ`` with ``J = blockdiag(R(θ_Δ)ᵀ, 1)`` (see the module docstring)."""
    J = np.zeros((*delta.shape[:-1], 3, 3))
    J[..., :2, :2] = np.swapaxes(rotation(delta[..., 2]), -1, -2)
    J[..., 2, 2] = 1.0
    S = J @ P @ np.swapaxes(J, -1, -2)
    return 0.5 * (S + np.swapaxes(S, -1, -2))


class OdometryFactors:
    """Between factors of a (possibly decimated) pose chain.

    Attributes
    ----------
    kept : (n+1,) int array
        The pose indices kept as variables (always 0 and K).
    delta : (n, 3)
        Increment from ``kept[i]`` to ``kept[i+1]``.
    cov : (n, 3, 3)
        Its covariance as GTSAM's between factor reads it (noise on the right).
    """

    def __init__(self, kept: IntArray, delta: FloatArray, cov: FloatArray) -> None:
        self.kept = kept
        self.delta = delta
        self.cov = cov

    def __len__(self) -> int:
        return len(self.delta)


def odometry_factors(log: Log, kept: ArrayLike, floor_sigma: float = 0.0) -> OdometryFactors:
    """Increments and right-perturbation covariances between consecutive kept poses.

    Parameters
    ----------
    log : Log
    kept : (n+1,) int array
        Strictly increasing pose indices, starting at 0.
    floor_sigma : float
        Added as ``floor_sigma²`` to the diagonal of each covariance (see the module docstring).
    """
    kept = np.asarray(kept, dtype=np.int64)
    delta, P = compose_covariance(log, kept[:-1], kept[1:])
    cov = _to_right_perturbation(delta, P) + floor_sigma**2 * np.eye(3)
    return OdometryFactors(kept, delta, cov)


def relative_dead_reckoning(log: Log) -> FloatArray:
    """Dead-reckoned poses ``(K+1, 3)`` from the identity (for composing skipped poses)."""
    delta, _, _ = step_increments(log)
    model = motion_model(log.motion)
    if not len(delta):
        return np.zeros((1, 3))
    return model.integrate_cumulative(np.zeros(3), log.controls, log.dt)  # = integrate, rounding


def compose_from_anchor(
    anchor_poses: FloatArray, anchor_index: IntArray, dead_reckoning: FloatArray
) -> FloatArray:
    """``x̂_a ⊕ (D_a⁻¹ ⊕ D_k)`` for every pose ``k`` with anchor ``a = anchor_index[k]``.

    ``anchor_poses`` holds ``x̂_a`` per pose (already gathered), ``dead_reckoning`` is ``D``.
    """
    from slamkit.geometry import compose

    rel = between(dead_reckoning[anchor_index], dead_reckoning)
    return compose(anchor_poses, rel)

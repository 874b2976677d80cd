"""FastSLAM 1.0 and 2.0's per-step maths over a leading particle axis (Montemerlo et al. 2002,
2003): the motion draw, the 2.0 proposal, and the landmark EKFs' start and update. The filter
over a run is :mod:`slamkit.filtering.fastslam`, which documents the equations.

Particles are :class:`ParticleSet` arrays: poses ``(N, 3)`` and the landmark arrays of
:class:`~slamkit.filtering.particle_core.LandmarkParticles`. One step is one numpy expression per
stage over all particles and all landmarks observed at that step; there is no Python loop over
particles.

References: Montemerlo et al. 2002 (FastSLAM), 2003 (FastSLAM 2.0), in full in
:mod:`slamkit.filtering.fastslam`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.filtering.common import (
    LOG_2PI,
    gaussian_logpdf,
    inv2,
    symmetrize,
    unique_batches,
)
from slamkit.filtering.particle_core import (
    LandmarkParticles,
    MLOptions,
    MLStepResult,
    landmark_fields,
    ml_update,
)
from slamkit.geometry import FloatArray, wrap
from slamkit.models import BearingRangeSensor, MotionModel
from slamkit.models.sensors import SensorModel

__all__ = [
    "MotionNoise",
    "ParticleSet",
    "StepDraws",
    "Variant",
    "fastslam_observe",
    "fastslam_predict",
    "fastslam_step",
    "fastslam_step_ml",
    "psd_sqrt",
]

Variant = Literal["1.0", "2.0"]
MotionNoise = Literal["control", "pose"]


@dataclass(frozen=True)
class ParticleSet(LandmarkParticles):
    """FastSLAM's particles: a sampled pose each, ``poses (N, 3)``, and the landmark arrays
    (``mu``, ``Sigma``, ``seen``, ``log_w`` and the options' arrays, keyword arguments;
    :class:`~slamkit.filtering.particle_core.LandmarkParticles`)."""

    poses: FloatArray  # (N, 3)

    @classmethod
    def initial(cls, pose: ArrayLike, n: int, n_landmarks: int) -> ParticleSet:
        """``n`` particles at ``pose`` with ``n_landmarks`` empty slots and equal weights."""
        return cls(
            np.tile(np.asarray(pose, dtype=float), (n, 1)), **landmark_fields(n, n_landmarks)
        )


@dataclass(frozen=True)
class StepDraws:
    """The random numbers of one step, drawn up front so a reference implementation can be fed
    the same ones: ``motion (N, c)`` and ``proposal (N, 3)`` standard normals, and with a
    control offset its random-walk step ``bias (N, c)`` (drawn last, so the others' stream is
    the same without one)."""

    motion: FloatArray
    proposal: FloatArray
    bias: FloatArray | None = None

    @classmethod
    def draw(cls, rng: np.random.Generator, n: int, c: int, bias: bool = False) -> StepDraws:
        motion, proposal = rng.standard_normal((n, c)), rng.standard_normal((n, 3))
        return cls(motion, proposal, rng.standard_normal((n, c)) if bias else None)


def psd_sqrt(P: ArrayLike) -> FloatArray:
    """A square root ``A`` with ``A Aᵀ = P`` of PSD matrices ``(..., n, n)`` (eigen-decomposition,
    so singular ones such as ``G Q Gᵀ`` of a 2-input model, and the FastSLAM 2.0 proposal
    covariance built from it, work; a Cholesky factor is not defined for them)."""
    vals, vecs = np.linalg.eigh(symmetrize(P))
    return vecs * np.sqrt(np.clip(vals, 0.0, None))[..., None, :]


@lru_cache(maxsize=8)
def _sqrt_cached(key: bytes, n: int) -> FloatArray:
    out = psd_sqrt(np.frombuffer(key).reshape(n, n))
    out.flags.writeable = False
    return out


def _control_sqrt(Q: ArrayLike) -> FloatArray:
    """:func:`psd_sqrt` of a control covariance ``(c, c)``, memoised: Q is usually the same at
    every step, and an eigen-decomposition per step is a noticeable share of a step's time."""
    Q = np.ascontiguousarray(Q, dtype=float)
    return _sqrt_cached(Q.tobytes(), Q.shape[-1])


def _gain(PHt: FloatArray, S: FloatArray) -> FloatArray:
    """``K = P Hᵀ S⁻¹`` for stacks; explicit inverse for m ≤ 2 (no np.linalg on tiny matrices)."""
    m = S.shape[-1]
    if m == 1:
        return PHt / S[..., 0:1, 0:1]
    if m == 2:
        return PHt @ inv2(S)
    return np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)


def fastslam_predict(
    poses: FloatArray,
    model: MotionModel,
    u: ArrayLike,
    Q: ArrayLike,
    dt: float,
    eps: FloatArray,
    motion_noise: MotionNoise = "control",
    predicted: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Draw from the motion model with standard normals ``eps (N, c)`` (``u`` one control
    ``(c,)`` or one per particle ``(N, c)``): ``"control"``:
    ``x^i = f(x^i, u + ε^i)``, ``ε^i = chol(Q) eps^i``; ``"pose"``: ``x^i = f(x^i, u) + A^i eps^i``,
    ``A^i = G^i chol(Q)``, the additive Gaussian model ``N(f(x, u), G Q Gᵀ)``.
    ``predicted``: ``(f(x, u), G)`` when the step has them already (:func:`_predicted`)."""
    root = _control_sqrt(Q)
    if motion_noise == "control":
        return model.predict(poses, np.asarray(u, dtype=float) + eps @ root.T, dt)
    x_hat, G = _predicted(poses, model, u, dt) if predicted is None else predicted
    out = x_hat + (G @ root @ np.asarray(eps)[..., None])[..., 0]
    out[:, 2] = wrap(out[:, 2])
    return out


def _predicted(
    poses: FloatArray, model: MotionModel, u: ArrayLike, dt: float
) -> tuple[FloatArray, FloatArray]:
    """``(f(x, u), G)``: the noise-free prediction of every particle and the motion model's
    Jacobian in the control, which a step's motion draw, association and proposal share."""
    return model.predict(poses, u, dt), model.jacobians(poses, u, dt)[1]


def _init_landmarks(
    ps: ParticleSet, cols: np.ndarray, z: FloatArray, R: FloatArray, sensor: BearingRangeSensor
) -> ParticleSet:
    """Start the EKFs of landmarks ``cols`` (J,) from measurements ``z (J, 2)`` in every particle
    that has not seen them (inverse model; ``Σ = G_z R G_zᵀ``)."""
    new = ~ps.seen[:, cols]  # (N, J)
    if not new.any():
        return ps
    m = sensor.inverse(ps.poses[:, None, :], z[None])  # (N, J, 2)
    _, Gz = sensor.inverse_jacobians(ps.poses[:, None, :], z[None])
    S0 = Gz @ R[None] @ np.swapaxes(Gz, -1, -2)
    new = ~ps.seen[:, cols]  # (N, J)
    mu, Sigma, seen = ps.mu.copy(), ps.Sigma.copy(), ps.seen.copy()
    mu[:, cols] = np.where(new[..., None], m, ps.mu[:, cols])
    Sigma[:, cols] = np.where(new[..., None, None], S0, ps.Sigma[:, cols])
    seen[:, cols] = True
    return replace(ps, mu=mu, Sigma=Sigma, seen=seen)


def _sandwich2(
    Hm: FloatArray, Sig: FloatArray, R: FloatArray
) -> tuple[tuple[FloatArray, ...], tuple[FloatArray, FloatArray, FloatArray]]:
    """``P = Σ H_mᵀ`` (components ``p00, p01, p10, p11``) and ``S = H_m Σ H_mᵀ + R`` (``S00,
    S01, S11``) of stacks of 2×2 matrices in explicit algebra: stacked ``np.matmul`` on
    ``(N, J, 2, 2)`` costs ten to forty elementwise operations of the same arrays."""
    h00, h01, h10, h11 = Hm[..., 0, 0], Hm[..., 0, 1], Hm[..., 1, 0], Hm[..., 1, 1]
    s00, s01, s11 = Sig[..., 0, 0], Sig[..., 0, 1], Sig[..., 1, 1]
    p00, p01 = s00 * h00 + s01 * h01, s00 * h10 + s01 * h11
    p10, p11 = s01 * h00 + s11 * h01, s01 * h10 + s11 * h11
    S00 = h00 * p00 + h01 * p10 + R[..., 0, 0]
    S01 = h00 * p01 + h01 * p11 + R[..., 0, 1]
    S11 = h10 * p01 + h11 * p11 + R[..., 1, 1]
    return (p00, p01, p10, p11), (S00, S01, S11)


def _logpdf2(
    n0: FloatArray,
    n1: FloatArray,
    S00: FloatArray,
    S01: FloatArray,
    S11: FloatArray,
    det: FloatArray,
) -> FloatArray:
    """``log N(ν; 0, S)`` of 2-vectors from components (``det = det S``)."""
    q = (S11 * n0 * n0 - 2.0 * S01 * n0 * n1 + S00 * n1 * n1) / det
    return -0.5 * (q + np.log(det)) - LOG_2PI


def _ekf_update2(
    mu: FloatArray, Sig: FloatArray, Hm: FloatArray, nu: FloatArray, R: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Landmark EKF update for 2-D measurements in explicit 2×2 algebra: ``S = H_m Σ H_mᵀ + R``,
    ``K = Σ H_mᵀ S⁻¹``, ``μ⁺ = μ + K ν``, ``Σ⁺ = Σ − K (Σ H_mᵀ)ᵀ`` (Herranz et al. 2016,
    Alg. 1 lines 15-19; Montemerlo et al. 2002, eqs. 7-9). Returns ``(μ⁺, Σ⁺, log N(ν; 0, S))``;
    Σ⁺ is exactly symmetric (one off-diagonal component)."""
    (p00, p01, p10, p11), (S00, S01, S11) = _sandwich2(Hm, Sig, R)
    det = S00 * S11 - S01 * S01
    i00, i01, i11 = S11 / det, -S01 / det, S00 / det
    K00, K01 = p00 * i00 + p01 * i01, p00 * i01 + p01 * i11
    K10, K11 = p10 * i00 + p11 * i01, p10 * i01 + p11 * i11
    n0, n1 = nu[..., 0], nu[..., 1]
    mu_new = np.empty_like(mu)
    mu_new[..., 0] = mu[..., 0] + K00 * n0 + K01 * n1
    mu_new[..., 1] = mu[..., 1] + K10 * n0 + K11 * n1
    Sig_new = np.empty_like(Sig)
    Sig_new[..., 0, 0] = Sig[..., 0, 0] - (K00 * p00 + K01 * p01)
    Sig_new[..., 0, 1] = Sig_new[..., 1, 0] = Sig[..., 0, 1] - (K00 * p10 + K01 * p11)
    Sig_new[..., 1, 1] = Sig[..., 1, 1] - (K10 * p10 + K11 * p11)
    return mu_new, Sig_new, _logpdf2(n0, n1, S00, S01, S11, det)


def _update_landmarks(
    ps: ParticleSet,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    weight: bool,
) -> ParticleSet:
    """EKF update of the already-seen landmarks ``cols`` (distinct) at the particles' poses;
    add ``log N(ν; 0, H_m Σ H_mᵀ + R)`` to the weights when ``weight`` (FastSLAM 1.0)."""
    pose = ps.poses[:, None, :]
    mu = ps.mu[:, cols]  # (N, J, 2)
    Sig = ps.Sigma[:, cols]
    z_hat, _, Hm = sensor.h_and_jacobians(pose, mu)  # (N, J, m), (N, J, m, 2)
    nu = sensor.residual(z[None], z_hat)
    if sensor.dim == 2:  # bearing-range: explicit 2×2 algebra
        mu_new, Sig_new, ll = _ekf_update2(mu, Sig, Hm, nu, R)
    else:
        HmT = np.swapaxes(Hm, -1, -2)
        PHt = Sig @ HmT
        S = symmetrize(Hm @ PHt + R[None])
        K = _gain(PHt, S)  # (N, J, 2, m)
        # Σ − K S Kᵀ = Σ − K (Σ Hᵀ)ᵀ for the optimal gain (one product instead of the Joseph
        # form's four; the 2×2 landmark covariances stay well conditioned, R > 0)
        Sig_new = symmetrize(Sig - K @ np.swapaxes(PHt, -1, -2))
        mu_new = mu + (K @ nu[..., None])[..., 0]
        ll = gaussian_logpdf(nu, S)
    seen = ps.seen[:, cols]  # (N, J): only update landmarks this particle has
    mu_all, Sig_all = ps.mu.copy(), ps.Sigma.copy()
    all_seen = bool(seen.all())
    if all_seen:  # the usual case: every particle has every observed landmark
        mu_all[:, cols] = mu_new
        Sig_all[:, cols] = Sig_new
    else:
        mu_all[:, cols] = np.where(seen[..., None], mu_new, mu)
        Sig_all[:, cols] = np.where(seen[..., None, None], Sig_new, Sig)
    log_w = ps.log_w
    if weight:
        log_w = log_w + (ll if all_seen else np.where(seen, ll, 0.0)).sum(-1)
    return replace(ps, mu=mu_all, Sigma=Sig_all, log_w=log_w)


def _proposal_draw(A: FloatArray, Minv: FloatArray, normal: FloatArray) -> FloatArray:
    """``A L ε`` with ``L Lᵀ = M⁻¹`` (Cholesky; ``M ⪰ I``): a draw from ``N(0, A M⁻¹ Aᵀ)``, the
    proposal covariance, from the first ``c`` of the step's proposal normals (no
    eigen-decomposition of the singular 3×3 covariance when ``c < 3``)."""
    c = A.shape[-1]
    Lc = np.linalg.cholesky(symmetrize(Minv))
    return (A @ (Lc @ normal[:, :c, None]))[..., 0]


def _proposal(
    ps: ParticleSet,
    model: MotionModel,
    u: ArrayLike,
    Q: FloatArray,
    dt: float,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    normal: FloatArray,
    predicted: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """FastSLAM 2.0 proposal (Montemerlo 2003 eqs. 11-13, 16) over the stacked observations of
    ``cols`` that each particle has mapped. Returns ``(drawn poses, log-weight increments,
    particles with at least one mapped observation)``. ``predicted``: ``(f(x, u), G)`` when the
    step has them already (:func:`_predicted`).

    With ``P_x = A Aᵀ``, ``A = G chol(Q)`` ``(N, 3, c)``, the proposal covariance is
    ``Σ = P_x − K S Kᵀ = A M⁻¹ Aᵀ``, ``M = I + Bᵀ Q_z⁻¹ B``, ``B = H_x A`` (matrix inversion
    lemma), and the pose is drawn as ``x = μ + A L ε``, ``L Lᵀ = M⁻¹``, ``ε`` the first ``c``
    proposal normals of the step.
    """
    N = len(ps.poses)
    J = len(cols)
    m = sensor.dim
    x_hat, G = _predicted(ps.poses, model, u, dt) if predicted is None else predicted  # (N, 3)
    A = G @ _control_sqrt(Q)  # (N, 3, c)
    c = A.shape[-1]
    pose = x_hat[:, None, :]
    mu = ps.mu[:, cols]
    Sig = ps.Sigma[:, cols]
    z_hat, Hx, Hm = sensor.h_and_jacobians(pose, mu)  # (N, J, m), (N, J, m, 3), (N, J, m, 2)
    seen = ps.seen[:, cols]  # (N, J)
    any_seen = seen.any(1)
    all_seen = bool(seen.all())
    if len(set(cols.tolist())) == J:
        # Distinct landmarks: Q_z = blockdiag(D_j), D_j = H_m,j Σ_j H_m,jᵀ + R_j, and the
        # stacked update becomes sums over the rows of c×c terms (one expression for all rows,
        # no loop): M = I + Σ_j B_jᵀ D_j⁻¹ B_j, b = Σ_j B_jᵀ D_j⁻¹ ν_j; μ = x̂ + A M⁻¹ b,
        # Σ = A M⁻¹ Aᵀ, and (determinant lemma)
        # log N(ν; 0, S) = Σ_j log N(ν_j; 0, D_j) + ½ bᵀ M⁻¹ b − ½ log det M.
        # M ⪰ I, so M⁻¹ is well conditioned even where P_x is singular (c < 3).
        nu0 = sensor.residual(z[None], z_hat)  # (N, J, m)
        if m == 2 and c == 2:
            return _proposal_2x2(x_hat, A, Hx, Hm, Sig, nu0, R, seen, all_seen, normal)
        Qzj = symmetrize(Hm @ Sig @ np.swapaxes(Hm, -1, -2) + R[None])  # (N, J, m, m)
        Dinv = 1.0 / Qzj if m == 1 else inv2(Qzj)
        B = np.where(seen[..., None, None], Hx, 0.0) @ A[:, None]  # (N, J, m, c)
        W = Dinv @ B  # D_j⁻¹ B_j
        Mx = np.eye(c) + (np.swapaxes(B, -1, -2) @ W).sum(1)  # (N, c, c)
        b = (np.swapaxes(W, -1, -2) @ nu0[..., None]).sum(1)  # (N, c, 1)
        if c == 2:
            Minv = inv2(Mx)
            logdet_M = np.log(Mx[:, 0, 0] * Mx[:, 1, 1] - Mx[:, 0, 1] * Mx[:, 1, 0])
        else:
            Minv = np.linalg.inv(Mx)
            logdet_M = np.linalg.slogdet(Mx)[1]
        mux = x_hat + (A @ Minv @ b)[..., 0]
        quad = (np.swapaxes(b, -1, -2) @ Minv @ b)[:, 0, 0]
        ll = np.where(seen, gaussian_logpdf(nu0, Qzj), 0.0).sum(1)
        dlogw = np.where(any_seen, ll + 0.5 * quad - 0.5 * logdet_M, 0.0)
        drawn = mux + _proposal_draw(A, Minv, normal)
        drawn[:, 2] = wrap(drawn[:, 2])
        return drawn, dlogw, np.asarray(any_seen)
    nu = np.where(seen[..., None], sensor.residual(z[None], z_hat), 0.0).reshape(N, J * m)
    Hx = np.where(seen[..., None, None], Hx, 0.0).reshape(N, J * m, 3)
    # Q_z: R_j on the diagonal blocks, H_m,i Σ_l H_m,jᵀ where rows i, j observe the same l.
    same = (cols[:, None] == cols[None, :]).astype(float)  # (J, J)
    HmS = Hm @ Sig  # (N, J, m, 2)
    cross = np.einsum("nimk,njpk->nimjp", HmS, Hm) * same[None, :, None, :, None]
    Qz = cross.reshape(N, J * m, J * m)
    Rb = np.zeros((J * m, J * m))
    for j in range(J):  # block-diagonal R (J observations, not particles)
        Rb[j * m : (j + 1) * m, j * m : (j + 1) * m] = R[j]
    # Unmapped rows: unit variance and zero innovation and Jacobian, so they contribute nothing.
    unseen_rows = np.repeat(~seen, m, axis=1)  # (N, J m)
    Qz = Qz + Rb[None]
    Qz = np.where(unseen_rows[:, :, None] | unseen_rows[:, None, :], 0.0, Qz)
    Qz = Qz + np.eye(J * m)[None] * unseen_rows[:, :, None]
    Px = symmetrize(A @ np.swapaxes(A, -1, -2))  # (N, 3, 3) = G Q Gᵀ
    PHt = Px @ np.swapaxes(Hx, -1, -2)  # (N, 3, J m)
    S = symmetrize(Hx @ PHt + Qz)
    K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)  # (N, 3, J m)
    mux = x_hat + (K @ nu[..., None])[..., 0]
    B = Hx @ A  # (N, J m, c)
    Mx = np.eye(c) + np.swapaxes(B, -1, -2) @ np.linalg.solve(Qz, B)
    drawn = mux + _proposal_draw(A, np.asarray(np.linalg.inv(Mx), float), normal)
    drawn[:, 2] = wrap(drawn[:, 2])
    # log N(ν; 0, S) over the mapped rows only: the unmapped ones are N(0; 0, 1) factors.
    dlogw = gaussian_logpdf(nu, S) + 0.5 * unseen_rows.sum(1) * np.log(2 * np.pi)
    return drawn, np.where(any_seen, dlogw, 0.0), np.asarray(any_seen)


def _proposal_2x2(
    x_hat: FloatArray,
    A: FloatArray,
    Hx: FloatArray,
    Hm: FloatArray,
    Sig: FloatArray,
    nu: FloatArray,
    R: FloatArray,
    seen: np.ndarray,
    all_seen: bool,
    normal: FloatArray,
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """:func:`_proposal` for distinct landmarks, 2-D measurements and 2 controls (bearing-range
    data with a unicycle or Ackermann model) in explicit 2×2 algebra: the same ``M``, ``b``,
    mean, draw and weight as the matrix form, elementwise over ``(N, J)`` components, so that
    a step costs a few dozen array operations and no stacked ``np.matmul``."""
    _, (D00, D01, D11) = _sandwich2(Hm, Sig, R)  # D_j = H_m Σ H_mᵀ + R_j
    det = D00 * D11 - D01 * D01
    i00, i01, i11 = D11 / det, -D01 / det, D00 / det  # D_j⁻¹
    a = [[A[:, r, k, None] for k in range(2)] for r in range(3)]  # (N, 1) components of A
    hx = [[Hx[..., i, r] for r in range(3)] for i in range(2)]
    if not all_seen:  # rows of unmapped landmarks contribute nothing
        hx = [[np.where(seen, h, 0.0) for h in row] for row in hx]
    # B_j = H_x,j A, W_j = D_j⁻¹ B_j
    B = [
        [hx[i][0] * a[0][k] + hx[i][1] * a[1][k] + hx[i][2] * a[2][k] for k in range(2)]
        for i in range(2)
    ]
    W = [
        [i00 * B[0][k] + i01 * B[1][k] for k in range(2)],
        [i01 * B[0][k] + i11 * B[1][k] for k in range(2)],
    ]
    n0, n1 = nu[..., 0], nu[..., 1]
    M00 = 1.0 + (B[0][0] * W[0][0] + B[1][0] * W[1][0]).sum(1)  # M = I + Σ_j B_jᵀ D_j⁻¹ B_j
    M01 = (B[0][0] * W[0][1] + B[1][0] * W[1][1]).sum(1)
    M11 = 1.0 + (B[0][1] * W[0][1] + B[1][1] * W[1][1]).sum(1)
    b0 = (W[0][0] * n0 + W[1][0] * n1).sum(1)  # b = Σ_j B_jᵀ D_j⁻¹ ν_j
    b1 = (W[0][1] * n0 + W[1][1] * n1).sum(1)
    detM = M00 * M11 - M01 * M01
    m00, m01, m11 = M11 / detM, -M01 / detM, M00 / detM  # M⁻¹
    g0, g1 = m00 * b0 + m01 * b1, m01 * b0 + m11 * b1  # M⁻¹ b
    ll = _logpdf2(n0, n1, D00, D01, D11, det)
    ll = (ll if all_seen else np.where(seen, ll, 0.0)).sum(1)
    any_seen = seen.any(1)
    dlogw = np.where(any_seen, ll + 0.5 * (b0 * g0 + b1 * g1) - 0.5 * np.log(detM), 0.0)
    # x = x̂ + A (M⁻¹ b + L ε), L Lᵀ = M⁻¹ (2×2 Cholesky)
    L00 = np.sqrt(m00)
    L10 = m01 / L00
    L11 = np.sqrt(m11 - L10 * L10)
    e0 = g0 + L00 * normal[:, 0]
    e1 = g1 + L10 * normal[:, 0] + L11 * normal[:, 1]
    drawn = x_hat + A[..., 0] * e0[:, None] + A[..., 1] * e1[:, None]
    drawn[:, 2] = wrap(drawn[:, 2])
    return drawn, dlogw, np.asarray(any_seen)


def fastslam_observe(
    ps: ParticleSet,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    weight: bool,
) -> ParticleSet:
    """Apply the observations ``z (J, m)`` of landmark slots ``cols (J,)``: start the unseen
    landmarks (bearing-range), update the seen ones, in batches of distinct landmarks."""
    for b in unique_batches(cols):
        c, zb, Rb = cols[b], z[b], R[b]
        ps = _update_landmarks(ps, c, zb, Rb, sensor, weight)
        if isinstance(sensor, BearingRangeSensor):
            ps = _init_landmarks(ps, c, zb, Rb, sensor)
    return ps


def fastslam_step(
    ps: ParticleSet,
    model: MotionModel,
    sensor: SensorModel,
    u: ArrayLike,
    Q: FloatArray,
    dt: float,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    variant: Variant,
    draws: StepDraws,
    motion_noise: MotionNoise = "control",
) -> ParticleSet:
    """One predict-and-update step of FastSLAM 1.0 or 2.0 (no resampling)."""
    if variant == "1.0" or len(cols) == 0:
        sampled = fastslam_predict(ps.poses, model, u, Q, dt, draws.motion, motion_noise)
        ps = replace(ps, poses=sampled)
        return fastslam_observe(ps, cols, z, R, sensor, weight=True)
    pred = _predicted(ps.poses, model, u, dt)
    drawn, dlogw, any_seen = _proposal(
        ps, model, u, Q, dt, cols, z, R, sensor, draws.proposal, pred
    )
    if any_seen.all():  # every particle drew from the proposal (the motion draws go unused)
        poses = drawn
    else:
        sampled = fastslam_predict(ps.poses, model, u, Q, dt, draws.motion, motion_noise, pred)
        poses = np.where(any_seen[:, None], drawn, sampled)
    ps = replace(ps, poses=poses, log_w=ps.log_w + dlogw)
    return fastslam_observe(ps, cols, z, R, sensor, weight=False)


def fastslam_step_ml(
    ps: ParticleSet,
    model: MotionModel,
    sensor: BearingRangeSensor,
    u: ArrayLike,
    Q: FloatArray,
    dt: float,
    z: FloatArray,
    R: FloatArray,
    variant: Variant,
    draws: StepDraws,
    *,
    next_id: int,
    options: MLOptions | None = None,
    motion_noise: MotionNoise = "control",
    descriptors: FloatArray | None = None,
) -> MLStepResult[ParticleSet]:
    """One FastSLAM step with per-particle maximum-likelihood association (Montemerlo et al.
    2003 §4.3; :func:`~slamkit.filtering.particle_core.ml_update`), vectorised over particles:
    no resampling. ``ps`` carries ``counts`` and ``ids``; ``z (M, 2)``, ``R (M, 2, 2)``.

    FastSLAM 2.0 associates at the predicted pose with its uncertainty ``G Q Gᵀ``, 1.0 at the
    sampled pose, which is exact for the particle. The paired rows go through the same proposal
    and landmark updates as with known ids; a new landmark starts from the inverse model at the
    drawn pose, ``Σ = G_z R G_zᵀ``. Rows beyond ``options.max_range`` are left out of the scan
    (rejected, as the iSAM2 front end does).
    """
    options = options or MLOptions()
    if options.max_range is not None and (np.asarray(z)[:, 0] > options.max_range).any():
        use = np.asarray(z)[:, 0] <= options.max_range
        res = fastslam_step_ml(
            ps,
            model,
            sensor,
            u,
            Q,
            dt,
            z[use],
            R[use],
            variant,
            draws,
            next_id=next_id,
            options=options,
            motion_noise=motion_noise,
            descriptors=None if descriptors is None else descriptors[use],
        )
        return res.widen(use)
    N, M = len(ps.poses), len(z)
    pred = _predicted(ps.poses, model, u, dt) if M and variant == "2.0" else None
    sampled = fastslam_predict(ps.poses, model, u, Q, dt, draws.motion, motion_noise, pred)
    if M == 0:
        empty = np.zeros((N, 0), np.int64)
        return MLStepResult(replace(ps, poses=sampled), empty, empty, next_id)
    Px: FloatArray | None
    if pred is not None:  # 2.0: associate at the predicted pose with its uncertainty G Q Gᵀ
        pose_a, G = pred
        Px = symmetrize(G @ Q @ np.swapaxes(G, -1, -2))
    else:  # 1.0: at the sampled pose, which is exact for the particle
        pose_a, Px = sampled, None

    def correct(g: ParticleSet, rows: np.ndarray, z: FloatArray, R: FloatArray) -> ParticleSet:
        if variant == "2.0":
            drawn, dlogw, any_seen = _proposal(
                g, model, u, Q, dt, rows, z, R, sensor, draws.proposal, pred
            )
            g = replace(g, poses=np.where(any_seen[:, None], drawn, sampled), log_w=g.log_w + dlogw)
        else:
            g = replace(g, poses=sampled)
        return _update_landmarks(g, rows, z, R, sensor, weight=variant == "1.0")

    def new_landmarks(
        out: ParticleSet, g: ParticleSet, n_i: np.ndarray, m_i: np.ndarray
    ) -> tuple[FloatArray, FloatArray]:
        pose_n = out.poses[n_i]
        _, Gz = sensor.inverse_jacobians(pose_n, z[m_i])
        return sensor.inverse(pose_n, z[m_i]), symmetrize(Gz @ R[m_i] @ np.swapaxes(Gz, -1, -2))

    return ml_update(
        ps,
        z,
        R,
        sensor,
        pose_a,
        Px,
        correct,
        new_landmarks,
        next_id=next_id,
        options=options,
        descriptors=descriptors,
        who="fastslam_step_ml",
    )

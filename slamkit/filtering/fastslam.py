"""FastSLAM 1.0 and 2.0, vectorised over particles (seed 002; Montemerlo et al. 2002, 2003).

Particles are arrays with a leading particle axis: poses ``(N, 3)``, landmark means
``(N, L, 2)``, covariances ``(N, L, 2, 2)``, a seen mask ``(N, L)`` and log-weights ``(N,)``
(:class:`ParticleSet`). One step is one numpy expression per stage over all particles and all
landmarks observed at that step; there is no Python loop over particles.

- **FastSLAM 1.0**: sample the pose from the motion model (noise drawn on the control,
  ``u + ε``, ``ε ~ N(0, Q)``); update each observed landmark's EKF; weight
  ``w ∝ Π_j N(ν_j; 0, H_m Σ H_mᵀ + R)`` (Montemerlo 2002 eq. 7-9; seed 002 §2).
- **FastSLAM 2.0**: sample the pose from the proposal that includes the observations
  (Montemerlo 2003 eqs. 11-13): around the predicted pose ``x̂ = f(x, u)`` with
  ``P_x = G Q Gᵀ``, the observations of already-mapped landmarks, stacked into one measurement
  ``z = (z_1 … z_J)`` with covariance ``Q_z = blockdiag(R_j) + [H_{m,i} Σ H_{m,j}ᵀ]_{l_i = l_j}``,
  give ``K = P_x H_xᵀ S⁻¹``, ``S = H_x P_x H_xᵀ + Q_z``, ``μ = x̂ + K ν``,
  ``Σ = (I − K H_x) P_x (…)ᵀ + K Q_z Kᵀ``; draw ``x ~ N(μ, Σ)``; weight by the linearised
  marginal ``w ∝ N(ν; 0, S)`` (eq. 16), then update the landmark EKFs at the drawn pose. A
  particle with no mapped landmark observed in the step is drawn from the motion model as in 1.0.
- New landmarks: bearing-range ones from the inverse model, ``Σ = G_z R G_zᵀ``; no weight change.
- Resampling when ``N_eff < resample_threshold · N`` with the configured scheme.

Range-only data: a landmark EKF needs a first estimate that one range cannot give. As Blanco et
al. suggest (seed 003 §4.2), a 2D particle filter for the new beacon runs on the weighted-mean
pose until it converges (one cluster, Mardia's test; :mod:`slamkit.filtering.beacon_pf`), then
every particle starts its EKF at its own position plus the filter's offset from the mean position,
``μ^i = p^i + (m̂ − p̄)``, ``Σ^i = Σ_pf``. The full per-particle treatment is
:mod:`slamkit.filtering.ro_fastslam`.

Estimate read-out: pose per step = weighted mean (heading circular) and weighted sample
covariance of the particles *before* resampling; landmark = weighted mean over particles of the
landmark means, covariance = the mixture's ``Σ w_i (Σ_i + (μ_i − μ̄)(μ_i − μ̄)ᵀ)``.

References
----------
M. Montemerlo, S. Thrun, D. Koller, B. Wegbreit, "FastSLAM: a factored solution to the
simultaneous localization and mapping problem", AAAI 2002.
M. Montemerlo, S. Thrun, D. Koller, B. Wegbreit, "FastSLAM 2.0: an improved particle filtering
algorithm for simultaneous localization and mapping that provably converges", IJCAI 2003.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering.beacon_pf import (
    beacon_converged,
    resample_regularized,
    ring_init,
    update_ranges,
)
from slamkit.filtering.common import (
    gaussian_logpdf,
    noise_overrides,
    symmetrize,
    weighted_mean_cov,
    weighted_pose_mean_cov,
)
from slamkit.filtering.resampling import (
    ResamplingScheme,
    effective_sample_size,
    normalize_log_weights,
    resample,
)
from slamkit.geometry import FloatArray, wrap
from slamkit.models import BearingRangeSensor, MotionModel, RangeSensor, motion_model
from slamkit.models.sensors import SensorModel
from slamkit.types import Estimate, Log

__all__ = [
    "FastSLAM",
    "FastSLAMConfig",
    "ParticleSet",
    "StepDraws",
    "fastslam_observe",
    "fastslam_predict",
    "landmark_estimates",
    "psd_sqrt",
    "run_fastslam",
]

Variant = Literal["1.0", "2.0"]


@dataclass(frozen=True)
class FastSLAMConfig:
    """Options of :func:`run_fastslam`.

    particles : int
        Number of path particles ``N`` (``--particles``).
    variant : {"1.0", "2.0"}
    resampling : {"multinomial", "systematic", "stratified", "residual"}
    resample_threshold : float
        Resample when ``N_eff < resample_threshold · N`` (1 = every step, 0 = never).
    control_sigmas, range_sigma, bearing_sigma : optional
        Override the log's Q and R.
    beacon_* : range-only beacon initialisation (see :class:`~slamkit.filtering.ekf.EKFConfig`).
    """

    particles: int = 100
    variant: Variant = "1.0"
    resampling: ResamplingScheme = "systematic"
    resample_threshold: float = 0.5
    control_sigmas: tuple[float, ...] | None = None
    range_sigma: float | None = None
    bearing_sigma: float | None = None
    beacon_particles: int = 500
    beacon_alpha: float = 0.05
    beacon_separation: float = 8.0
    beacon_min_updates: int = 3
    beacon_resample_threshold: float = 0.5
    beacon_jitter: float = 1.0


@dataclass(frozen=True)
class ParticleSet:
    """The particle state (arrays with a leading particle axis ``N``; ``L`` landmark slots)."""

    poses: FloatArray  # (N, 3)
    mu: FloatArray  # (N, L, 2)
    Sigma: FloatArray  # (N, L, 2, 2)
    seen: np.ndarray  # (N, L) bool
    log_w: FloatArray  # (N,)

    @classmethod
    def initial(cls, pose: ArrayLike, n: int, n_landmarks: int) -> ParticleSet:
        return cls(
            np.tile(np.asarray(pose, dtype=float), (n, 1)),
            np.zeros((n, n_landmarks, 2)),
            np.tile(np.eye(2), (n, n_landmarks, 1, 1)),
            np.zeros((n, n_landmarks), dtype=bool),
            np.full(n, -np.log(n)),
        )

    def take(self, idx: np.ndarray) -> ParticleSet:
        """The particles ``idx`` (resampling), with equal weights."""
        n = len(idx)
        return ParticleSet(self.poses[idx], self.mu[idx], self.Sigma[idx], self.seen[idx],
                           np.full(n, -np.log(n)))  # fmt: skip


@dataclass(frozen=True)
class StepDraws:
    """The random numbers of one step, drawn up front so a reference implementation can be fed
    the same ones: ``motion (N, c)`` and ``proposal (N, 3)`` standard normals."""

    motion: FloatArray
    proposal: FloatArray

    @classmethod
    def draw(cls, rng: np.random.Generator, n: int, c: int) -> StepDraws:
        return cls(rng.standard_normal((n, c)), rng.standard_normal((n, 3)))


def psd_sqrt(P: ArrayLike) -> FloatArray:
    """A square root ``A`` with ``A Aᵀ = P`` of PSD matrices ``(..., n, n)`` (eigen-decomposition,
    so singular ones such as ``G Q Gᵀ`` of a 2-input model, and the FastSLAM 2.0 proposal
    covariance built from it, work; a Cholesky factor is not defined for them)."""
    vals, vecs = np.linalg.eigh(symmetrize(P))
    return vecs * np.sqrt(np.clip(vals, 0.0, None))[..., None, :]


def _inv2(S: FloatArray) -> FloatArray:
    """Inverses of 2×2 matrices ``(..., 2, 2)`` by the explicit formula."""
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    det = a * d - b * c
    out = np.empty_like(S)
    out[..., 0, 0] = d / det
    out[..., 0, 1] = -b / det
    out[..., 1, 0] = -c / det
    out[..., 1, 1] = a / det
    return out


def _gain(PHt: FloatArray, S: FloatArray) -> FloatArray:
    """``K = P Hᵀ S⁻¹`` for stacks; explicit inverse for m ≤ 2 (no np.linalg on tiny matrices)."""
    m = S.shape[-1]
    if m == 1:
        return PHt / S[..., 0:1, 0:1]
    if m == 2:
        return PHt @ _inv2(S)
    return np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)


# ----------------------------------------------------------------------------- pure core


def fastslam_predict(
    poses: FloatArray,
    model: MotionModel,
    u: ArrayLike,
    Q: ArrayLike,
    dt: float,
    eps: FloatArray,
) -> FloatArray:
    """Sample ``x^i = f(x^i, u + ε^i)``, ``ε^i = chol(Q) eps^i`` (the motion-model proposal)."""
    u_noisy = np.asarray(u, dtype=float) + eps @ psd_sqrt(Q).T
    return model.predict(poses, u_noisy, dt)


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
    return ParticleSet(ps.poses, mu, Sigma, seen, ps.log_w)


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
    z_hat = sensor.h(pose, mu)  # (N, J, m)
    _, Hm = sensor.jacobians(pose, mu)  # (N, J, m, 2)
    nu = sensor.residual(z[None], z_hat)
    HmT = np.swapaxes(Hm, -1, -2)
    PHt = Sig @ HmT
    S = symmetrize(Hm @ PHt + R[None])
    K = _gain(PHt, S)  # (N, J, 2, m)
    # Σ − K S Kᵀ = Σ − K (Σ Hᵀ)ᵀ for the optimal gain (one product instead of the Joseph form's
    # four; the 2×2 landmark covariances stay well conditioned, R > 0)
    Sig_new = symmetrize(Sig - K @ np.swapaxes(PHt, -1, -2))
    mu_new = mu + (K @ nu[..., None])[..., 0]
    seen = ps.seen[:, cols]  # (N, J): only update landmarks this particle has
    mu_all, Sig_all = ps.mu.copy(), ps.Sigma.copy()
    mu_all[:, cols] = np.where(seen[..., None], mu_new, mu)
    Sig_all[:, cols] = np.where(seen[..., None, None], Sig_new, Sig)
    log_w = ps.log_w
    if weight:
        log_w = log_w + np.where(seen, gaussian_logpdf(nu, S), 0.0).sum(-1)
    return ParticleSet(ps.poses, mu_all, Sig_all, ps.seen, log_w)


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
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """FastSLAM 2.0 proposal (Montemerlo 2003 eqs. 11-13, 16) over the stacked observations of
    ``cols`` that each particle has mapped. Returns ``(drawn poses, log-weight increments,
    particles with at least one mapped observation)``."""
    N = len(ps.poses)
    J = len(cols)
    m = sensor.dim
    x_hat = model.predict(ps.poses, u, dt)  # (N, 3)
    _, G = model.jacobians(ps.poses, u, dt)
    Px = symmetrize(G @ Q @ np.swapaxes(G, -1, -2))  # (N, 3, 3)
    pose = x_hat[:, None, :]
    mu = ps.mu[:, cols]
    Sig = ps.Sigma[:, cols]
    z_hat = sensor.h(pose, mu)  # (N, J, m)
    Hx, Hm = sensor.jacobians(pose, mu)  # (N, J, m, 3), (N, J, m, 2)
    seen = ps.seen[:, cols]  # (N, J)
    any_seen = seen.any(1)
    if len(np.unique(cols)) == J:
        # Distinct landmarks: Q_z is block-diagonal, so the stacked update equals J sequential
        # m-dimensional updates with the Jacobians fixed at x̂ (the chain rule of the Gaussian
        # marginal, N(ν; 0, S) = Π_j N(ν_j − H_j (μ_{j−1} − x̂); 0, S_j)); only 2×2 algebra.
        nu0 = sensor.residual(z[None], z_hat)  # (N, J, m)
        Qzj = symmetrize(Hm @ Sig @ np.swapaxes(Hm, -1, -2) + R[None])  # (N, J, m, m)
        mux, Sx = x_hat, Px
        dlogw = np.zeros(N)
        for j in range(J):  # observations of this step, not particles
            H = np.where(seen[:, j, None, None], Hx[:, j], 0.0)  # (N, m, 3)
            innov = nu0[:, j] - (H @ (mux - x_hat)[..., None])[..., 0]
            PHt = Sx @ np.swapaxes(H, -1, -2)  # (N, 3, m)
            S = symmetrize(H @ PHt + Qzj[:, j])
            K = _gain(PHt, S)
            Sx = Sx - K @ np.swapaxes(PHt, -1, -2)  # P − K S Kᵀ; symmetrised below
            mux = mux + (K @ innov[..., None])[..., 0]
            dlogw = dlogw + np.where(seen[:, j], gaussian_logpdf(innov, S), 0.0)
        drawn = mux + (psd_sqrt(Sx) @ normal[..., None])[..., 0]  # psd_sqrt symmetrises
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
    PHt = Px @ np.swapaxes(Hx, -1, -2)  # (N, 3, J m)
    S = symmetrize(Hx @ PHt + Qz)
    K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)  # (N, 3, J m)
    IKH = np.eye(3) - K @ Hx
    Sx = symmetrize(IKH @ Px @ np.swapaxes(IKH, -1, -2) + K @ Qz @ np.swapaxes(K, -1, -2))
    mux = x_hat + (K @ nu[..., None])[..., 0]
    drawn = mux + (psd_sqrt(Sx) @ normal[..., None])[..., 0]
    drawn[:, 2] = wrap(drawn[:, 2])
    # log N(ν; 0, S) over the mapped rows only: the unmapped ones are N(0; 0, 1) factors.
    dlogw = gaussian_logpdf(nu, S) + 0.5 * unseen_rows.sum(1) * np.log(2 * np.pi)
    return drawn, np.where(any_seen, dlogw, 0.0), np.asarray(any_seen)


def _unique_batches(cols: np.ndarray) -> list[np.ndarray]:
    """Split row indices into consecutive batches in which no landmark repeats."""
    batches: list[list[int]] = [[]]
    used: set[int] = set()
    for i, c in enumerate(cols.tolist()):
        if c in used:
            batches.append([])
            used = set()
        batches[-1].append(i)
        used.add(c)
    return [np.asarray(b, dtype=np.int64) for b in batches if b]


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
    for b in _unique_batches(cols):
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
) -> ParticleSet:
    """One predict-and-update step of FastSLAM 1.0 or 2.0 (no resampling)."""
    sampled = fastslam_predict(ps.poses, model, u, Q, dt, draws.motion)
    if variant == "1.0" or len(cols) == 0:
        ps = replace(ps, poses=sampled)
        return fastslam_observe(ps, cols, z, R, sensor, weight=True)
    drawn, dlogw, any_seen = _proposal(ps, model, u, Q, dt, cols, z, R, sensor, draws.proposal)
    poses = np.where(any_seen[:, None], drawn, sampled)
    ps = replace(ps, poses=poses, log_w=ps.log_w + dlogw)
    return fastslam_observe(ps, cols, z, R, sensor, weight=False)


def landmark_estimates(
    ps: ParticleSet, log_w: FloatArray | None = None
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Weighted mean of the landmark means ``(L, 2)``, mixture covariance ``(L, 2, 2)`` and
    which slots any particle has seen ``(L,)``."""
    lw = normalize_log_weights(ps.log_w if log_w is None else log_w)
    w = np.exp(lw)
    mean = np.einsum("n,nlk->lk", w, ps.mu)
    d = ps.mu - mean[None]
    cov = np.einsum("n,nlij->lij", w, ps.Sigma) + np.einsum("n,nli,nlj->lij", w, d, d)
    return mean, symmetrize(cov), np.asarray(ps.seen.any(0))


# ----------------------------------------------------------------------------- stateful wrapper


@dataclass
class _SharedBeacon:
    points: FloatArray
    log_w: FloatArray
    updates: int


@dataclass
class FastSLAM:
    """Online FastSLAM: :meth:`step` per control with the measurements at the new pose."""

    motion: MotionModel
    sensor: SensorModel
    config: FastSLAMConfig
    rng: np.random.Generator
    particles: ParticleSet
    index: dict[int, int] = field(default_factory=dict)
    beacons: dict[int, _SharedBeacon] = field(default_factory=dict)
    resample_count: int = 0

    @classmethod
    def create(
        cls,
        motion: MotionModel,
        sensor: SensorModel,
        x0: ArrayLike,
        config: FastSLAMConfig,
        rng: np.random.Generator,
        landmark_ids: list[int] | None = None,
    ) -> FastSLAM:
        ids = list(landmark_ids or [])
        ps = ParticleSet.initial(x0, config.particles, max(len(ids), 1))
        return cls(motion, sensor, config, rng, ps, {lid: i for i, lid in enumerate(ids)})

    def _slot(self, lid: int) -> int:
        if lid < 0:
            raise EstimatorError(
                "FastSLAM needs known data association; got landmark id -1 "
                "(unknown association is not supported yet)"
            )
        if lid not in self.index:
            L = self.particles.mu.shape[1]
            if len(self.index) >= L:  # grow the landmark axis (doubling)
                ps = self.particles
                N = len(ps.poses)
                self.particles = ParticleSet(
                    ps.poses,
                    np.concatenate([ps.mu, np.zeros((N, L, 2))], 1),
                    np.concatenate([ps.Sigma, np.tile(np.eye(2), (N, L, 1, 1))], 1),
                    np.concatenate([ps.seen, np.zeros((N, L), bool)], 1),
                    ps.log_w,
                )
            self.index[lid] = len(self.index)
        return self.index[lid]

    def step(
        self, u: ArrayLike, Q: FloatArray, dt: float, ids: ArrayLike, z: FloatArray, R: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Predict, update with the measurements ``z (J, m)`` of landmarks ``ids``, and resample
        if needed. Returns the pose estimate (weighted mean, covariance) before resampling."""
        ids = np.asarray(ids, dtype=np.int64)
        z = np.asarray(z, dtype=float).reshape(len(ids), self.sensor.dim)
        R = np.asarray(R, dtype=float).reshape(len(ids), self.sensor.dim, self.sensor.dim)
        cols = np.array([self._slot(int(i)) for i in ids], dtype=np.int64)
        draws = StepDraws.draw(self.rng, len(self.particles.poses), self.motion.control_dim)
        if isinstance(self.sensor, RangeSensor):
            keep = self._range_only_init(cols, z, R, u, Q, dt)
            cols, z, R = cols[keep], z[keep], R[keep]
        self.particles = fastslam_step(self.particles, self.motion, self.sensor, u, Q, dt, cols,
                                       z, R, self.config.variant, draws)  # fmt: skip
        return self.finish()

    def finish(self) -> tuple[FloatArray, FloatArray]:
        """Normalise the weights, read out the pose estimate, resample if ``N_eff`` is low."""
        ps = replace(self.particles, log_w=normalize_log_weights(self.particles.log_w))
        mean, cov = weighted_pose_mean_cov(ps.poses, ps.log_w)
        n = len(ps.poses)
        if effective_sample_size(ps.log_w) < self.config.resample_threshold * n:
            idx = resample(self.config.resampling, np.exp(ps.log_w), self.rng)
            ps = ps.take(idx)
            self.resample_count += 1
        self.particles = ps
        return mean, cov

    def _range_only_init(
        self, cols: np.ndarray, z: FloatArray, R: FloatArray, u: ArrayLike, Q: FloatArray,
        dt: float,
    ) -> np.ndarray:  # fmt: skip
        """Shared beacon filters for range-only data (see the module docstring); returns the rows
        the landmark EKFs should process."""
        cfg = self.config
        ps = self.particles
        keep = np.ones(len(cols), dtype=bool)
        mean_pose, _ = weighted_pose_mean_cov(
            self.motion.predict(ps.poses, u, dt), ps.log_w
        )  # the predicted mean pose
        s = self.sensor.sensor_pose(mean_pose)[:2]
        for j, c in enumerate(cols.tolist()):  # a few measurements per step
            if ps.seen[:, c].all():
                continue
            keep[j] = False
            r, var = float(z[j, 0]), float(R[j, 0, 0])
            bf = self.beacons.get(c)
            if bf is None:
                pts, lw = ring_init(s, r, np.sqrt(var), cfg.beacon_particles, self.rng)
                self.beacons[c] = _SharedBeacon(pts, lw, 1)
                continue
            if bf.updates >= cfg.beacon_min_updates and beacon_converged(
                bf.points, bf.log_w, cfg.beacon_alpha, cfg.beacon_separation
            ):
                m, cov = weighted_mean_cov(bf.points, bf.log_w, axis=0)
                offset = m - mean_pose[:2]
                mu, Sig, seen = ps.mu.copy(), ps.Sigma.copy(), ps.seen.copy()
                mu[:, c] = ps.poses[:, :2] + offset
                Sig[:, c] = cov
                seen[:, c] = True
                ps = ParticleSet(ps.poses, mu, Sig, seen, ps.log_w)
                self.particles = ps
                del self.beacons[c]
                keep[j] = True
                continue
            lw, _ = update_ranges(bf.points, bf.log_w, s, r, var)
            pts, lw = resample_regularized(
                bf.points, lw, cfg.beacon_resample_threshold, cfg.beacon_jitter, self.rng
            )
            self.beacons[c] = _SharedBeacon(pts, lw, bf.updates + 1)
        return keep


def run_fastslam(
    log: Log, rng: np.random.Generator, config: FastSLAMConfig | None = None
) -> Estimate:
    """Run FastSLAM 1.0 or 2.0 over a whole log."""
    config = config or FastSLAMConfig()
    if config.particles < 1:
        raise EstimatorError(f"FastSLAM needs at least one particle, got {config.particles}")
    Q, R = noise_overrides(log, config.control_sigmas, config.range_sigma, config.bearing_sigma)
    meas = log.measurements
    ro = meas.range_only
    if len(meas) and ro.any() and not ro.all():
        raise EstimatorError(
            f"FastSLAM on '{log.name}': mixed range-only and bearing-range measurements are not "
            "supported"
        )
    range_only = bool(len(meas) and ro.all())
    sensor: SensorModel = (
        RangeSensor(log.sensor_offset) if range_only else BearingRangeSensor(log.sensor_offset)
    )
    if range_only:
        zall = meas.range[:, None]
        Rall = R[:, :1, :1]
    else:
        zall = np.column_stack([meas.range, meas.bearing])
        Rall = R
    known = [i for i in meas.landmark_ids]
    f = FastSLAM.create(motion_model(log.motion), sensor, log.initial_pose, config, rng, known)
    n = log.num_poses
    poses = np.empty((n, 3))
    covs = np.empty((n, 3, 3))
    secs = np.empty(n - 1)
    dt = log.dt
    # Measurements at pose 0: map them from the initial particles (no motion).
    sl = meas.at_pose(0)
    if sl.stop > sl.start:
        cols = np.array([f._slot(int(i)) for i in meas.landmark_id[sl]], dtype=np.int64)
        if not range_only:
            f.particles = fastslam_observe(f.particles, cols, zall[sl], Rall[sl], sensor, True)
    poses[0], covs[0] = f.finish()
    for k in range(n - 1):  # recursion in time
        t0 = time.perf_counter()
        sl = meas.at_pose(k + 1)
        poses[k + 1], covs[k + 1] = f.step(
            log.controls[k], Q[k], dt[k], meas.landmark_id[sl], zall[sl], Rall[sl]
        )
        secs[k] = time.perf_counter() - t0
    mean, cov, seen = landmark_estimates(f.particles)
    lms = {lid: mean[c] for lid, c in f.index.items() if seen[c]}
    lcovs = {lid: cov[c] for lid, c in f.index.items() if seen[c]}
    params = dict(config.__dict__)
    params["resample_count"] = f.resample_count
    params["beacons_not_converged"] = sorted(lid for lid, c in f.index.items() if c in f.beacons)
    return Estimate(
        times=log.times, poses=poses, method=f"fastslam{config.variant[0]}",
        pose_covariances=covs, landmarks=lms, landmark_covariances=lcovs, online_poses=poses,
        step_seconds=secs, params=params,
    )  # fmt: skip

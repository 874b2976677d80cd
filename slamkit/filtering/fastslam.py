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
  particle with no mapped landmark observed in the step is drawn from the motion model.
- **The motion model's noise** (``motion_noise``): ``"control"`` draws it on the control and
  pushes the draw through ``f`` (as above); ``"pose"`` draws ``x = f(x, u) + w``,
  ``w ~ N(0, G Q Gᵀ)`` (seed 002 §2's additive model, with the state-space covariance the
  2.0 proposal linearises to, so a 2.0 step with and without observations assumes the same
  motion model). The two agree to first order in the noise; where ``f`` is curved in the
  control (the Ackermann yaw rate in the steering angle) the control draws' mean moves off
  ``f(x, u)`` by ``½ tr(∇²_u f_i Q)`` in each component ``i`` per step, and the pose draws'
  does not.
  Computed in information form (:func:`_proposal`): with ``P_x = A Aᵀ``, ``Σ = A M⁻¹ Aᵀ`` and
  the draw is ``μ + A L ε``, ``L Lᵀ = M⁻¹``; for bearing-range data and two controls, in
  explicit 2×2 algebra over ``(N, J)`` component arrays (stacked ``np.matmul`` of 2×2 matrices
  costs more than the arithmetic).
- **Control offset** (``control_bias_sigmas``, default off; not in seeds 000-002): each
  particle carries an offset ``b`` on the controls that walks at random,
  ``b_k = b_{k−1} + σ_b √Δt ε``, and every step of that particle (motion draw, proposal,
  association) uses ``u + b`` instead of ``u``. The offset is part of the particle's path
  (sampled from its random-walk prior, so the weights are unchanged; resampling selects the
  offsets that explain the observations). It models a slowly drifting calibration error, such as
  the steering offset whose turn drifts over the Victoria run (docs/design.md, issue 7, session
  9), which white per-step noise cannot represent. ``params["control_bias_mean"]`` holds its
  weighted mean at every step. With ``control_bias_tau`` set the offset is a first-order
  Gauss-Markov process instead (it decorrelates within ``τ`` and stays within ``σ_b √(τ/2)``).
- New landmarks: bearing-range ones from the inverse model, ``Σ = G_z R G_zᵀ``; no weight change.
- Resampling when ``N_eff < resample_threshold · N`` with the configured scheme.

Range-only data: a landmark EKF needs a first estimate that one range cannot give. As Blanco et
al. suggest (seed 003 §4.2), a 2D particle filter for the new beacon runs on the weighted-mean
pose until it converges (one cluster, Mardia's test; :mod:`slamkit.filtering.beacon_pf`) on
``beacon_confirm`` consecutive ranges and the Gauss-Newton fit of its ranges excludes the mirror
image (the EKF's start-up rule, with the particle cloud's position covariance for the pose
uncertainty), then every particle starts its EKF at its own position plus the estimate's offset
from the mean position, ``μ^i = x̂^i + (m̂ − x̄)``, ``Σ^i = Σ_fit``. The full per-particle
treatment is :mod:`slamkit.filtering.ro_fastslam`.

Unknown data association (``association="ml"``, bearing-range data; Montemerlo 2003 §4.3):
each particle associates on its own. Landmark arrays have a fixed capacity ``L`` with an existence
mask (``seen``), so particles may hold different maps; the capacity doubles when a particle needs
more slots. Per scan and per particle the predicted measurements of all its landmarks give
``D²`` and ``log N(z; ẑ, S)`` with ``S = H_x P_x H_xᵀ + H_m Σ H_mᵀ + R`` (``P_x = G Q Gᵀ`` around
the predicted pose for 2.0, 0 at the sampled pose for 1.0), and
:func:`~slamkit.association.ml_per_particle` picks the most likely landmark inside the gate
(exclusive within the scan). The paired rows then go through the same proposal and landmark
updates as with known ids, gathered per particle (``take_along_axis``); a row outside the
new-landmark gate of every landmark starts a new landmark in a free slot and weighs the particle by
Montemerlo's ``p₀``, here the density at the new-landmark gate, ``log p₀ = −½ (χ²_new +
log det 2πR)``; a rejected (ambiguous) row weighs it by its best candidate's likelihood. A
counter per landmark per particle (+1 seen, −1 predicted visible and not seen, removed below 0;
Montemerlo 2003 §4.3.4) prunes spurious landmarks. The estimate's map is that of the most likely
particle, with ids unique over the run, and ``params["association_ids"]`` that particle's
association of every row, traced back through its resampling ancestry.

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
from functools import lru_cache
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit import association as da
from slamkit.errors import EstimatorError
from slamkit.filtering.beacon_pf import (
    BEACON_INIT_BOUNDS,
    BeaconInitOptions,
    beacon_converged,
    refine_beacon,
    resample_regularized,
    ring_init,
    update_ranges,
)
from slamkit.filtering.common import (
    FILTER_ASSOCIATION_BOUNDS,
    LANDMARK_SLOT_FILL,
    LOG_2PI,
    ControlBiasOptions,
    ControlNoiseUnit,
    FilterAssociationOptions,
    ParticleArrays,
    check_control_bias,
    filter_noise,
    gaussian_logpdf,
    initial_control_bias,
    inv2,
    symmetrize,
    unique_batches,
    validate_association_options,
    walk_control_bias,
    weighted_mean_cov,
    weighted_pose_mean_cov,
)
from slamkit.filtering.resampling import (
    ResamplingScheme,
    effective_sample_size,
    normalize_log_weights,
    resample,
)
from slamkit.geometry import FloatArray, circular_mean, wrap
from slamkit.models import BearingRangeSensor, MotionModel, RangeSensor, motion_model
from slamkit.models.sensors import SensorModel
from slamkit.progress import steps
from slamkit.types import Estimate, Log
from slamkit.validation import check_bounds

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
MotionNoise = Literal["control", "pose"]
FastSLAMAssociation = Literal["known", "ml"]
FASTSLAM_ASSOCIATIONS: tuple[str, ...] = ("known", "ml")


@dataclass(frozen=True)
class FastSLAMConfig(FilterAssociationOptions, BeaconInitOptions, ControlBiasOptions):
    """Options of :func:`run_fastslam`.

    particles : int
        Number of path particles ``N`` (``--particles``).
    variant : {"1.0", "2.0"}
    resampling : {"multinomial", "systematic", "stratified", "residual"}
    resample_threshold : float
        Resample when ``N_eff < resample_threshold · N`` (1 = every step, 0 = never).
    control_sigmas, range_sigma, bearing_sigma : optional
        Override the log's Q and R.
    control_noise_unit, control_floor_sigmas : ``"metre"``: ``control_sigmas`` are per metre
        travelled, plus the floor in quadrature (as the EKF's and ro-fastslam's options;
        :func:`~slamkit.filtering.common.control_noise_per_metre`).
    range_scale, range_bias_mean : float
        A known range model ``r = a ‖m − s‖ + b + ε`` (a calibration, e.g. from another run, as
        the EKF's options of these names; no online bias estimate): the filter uses the
        geometric range ``(r − b) / a`` with variance ``σ_r² / a²``, the same likelihood up to
        a factor common to all particles.
    beacon_* : range-only beacon initialisation
        (:class:`~slamkit.filtering.beacon_pf.BeaconInitOptions`).
    motion_noise : {"control", "pose"}
        Where the motion model's noise is drawn (module docstring): on the control, through
        ``f`` (default), or additive in the pose with covariance ``G Q Gᵀ``.
    control_bias_* : a control offset every particle carries and samples (module docstring,
        "Control offset"; :class:`~slamkit.filtering.common.ControlBiasOptions`).
    association : {"known", "ml"}
        ``known`` reads the Log's ids; ``ml`` is per-particle maximum likelihood (module
        docstring), for bearing-range data.
    assoc_descriptor_sigma : float or None
        σ of the Log's measured descriptor (Victoria: trunk diameter [m]); set, each particle
        keeps every landmark's mean descriptor, and its ML association and weights include the
        descriptor's likelihood (:func:`fastslam_step_ml`). Not in the papers; None (default):
        unused.
    assoc_* : the gates, pruning and sensor range of the association
        (:class:`~slamkit.filtering.common.FilterAssociationOptions`).
    """

    particles: int = 100
    variant: Variant = "1.0"
    resampling: ResamplingScheme = "systematic"
    resample_threshold: float = 0.5
    control_sigmas: tuple[float, ...] | None = None
    range_sigma: float | None = None
    bearing_sigma: float | None = None
    control_noise_unit: ControlNoiseUnit = "step"
    control_floor_sigmas: tuple[float, ...] | None = None
    motion_noise: MotionNoise = "control"
    range_scale: float = 1.0
    range_bias_mean: float = 0.0
    association: FastSLAMAssociation = "known"

    def __post_init__(self) -> None:
        validate_association_options(self, FASTSLAM_ASSOCIATIONS, "nn/jcbb are the EKF's")
        if self.motion_noise not in ("control", "pose"):
            raise EstimatorError(f"FastSLAMConfig: motion_noise must be 'control' or 'pose', "
                                 f"got {self.motion_noise!r}")  # fmt: skip
        check_control_bias(self.control_bias_sigmas, "FastSLAMConfig", self.control_bias_tau)
        check_bounds(self, {**FILTER_ASSOCIATION_BOUNDS, **BEACON_INIT_BOUNDS,
                            "particles": "count", "resample_threshold": "fraction",
                            "range_scale": "positive", "range_sigma": "positive",
                            "bearing_sigma": "positive"})  # fmt: skip


@dataclass(frozen=True)
class ParticleSet(ParticleArrays):
    """The particle state (arrays with a leading particle axis ``N``; ``L`` landmark slots)."""

    SLOT_FILL: ClassVar[dict[str, Any]] = LANDMARK_SLOT_FILL

    poses: FloatArray  # (N, 3)
    mu: FloatArray  # (N, L, 2)
    Sigma: FloatArray  # (N, L, 2, 2)
    seen: np.ndarray  # (N, L) bool
    log_w: FloatArray  # (N,)
    #: unknown association only: pruning counters (N, L) and landmark ids unique over the run
    counts: np.ndarray | None = None
    ids: np.ndarray | None = None
    #: ``control_bias_sigmas`` only: each particle's control offset (N, c)
    bias: FloatArray | None = None
    #: ``assoc_descriptor_sigma`` only: per slot, the sum and the number of the descriptors
    #: paired with it (N, L)
    desc_sum: FloatArray | None = None
    desc_n: np.ndarray | None = None

    @classmethod
    def initial(cls, pose: ArrayLike, n: int, n_landmarks: int) -> ParticleSet:
        return cls(
            np.tile(np.asarray(pose, dtype=float), (n, 1)),
            np.zeros((n, n_landmarks, 2)),
            np.tile(np.eye(2), (n, n_landmarks, 1, 1)),
            np.zeros((n, n_landmarks), dtype=bool),
            np.full(n, -np.log(n)),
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


# ----------------------------------------------------------------------------- pure core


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
    ``A^i = G^i chol(Q)``, the additive Gaussian model ``N(f(x, u), G Q Gᵀ)`` (seed 002 §2).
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
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """``(f(x, u), G)``: the noise-free prediction of every particle and the motion model's
    Jacobian in the control, which a step's motion draw, association and proposal share."""
    return model.predict(poses, u, dt), model.jacobians(poses, u, dt)[1]


def walk_bias(
    ps: ParticleSet, u: ArrayLike, dt: float, sigmas: ArrayLike, normal: FloatArray,
    tau: float | None = None,
) -> tuple[ParticleSet, FloatArray]:  # fmt: skip
    """One step of the particles' control offsets (:func:`~slamkit.filtering.common
    .walk_control_bias`: a random walk, or Gauss-Markov with correlation time ``tau``), and the
    controls ``u + b (N, c)`` the step then uses in every motion draw, proposal and
    association."""
    assert ps.bias is not None
    b, u = walk_control_bias(ps.bias, u, dt, sigmas, normal, tau)
    return replace(ps, bias=b), u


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
    n0: FloatArray, n1: FloatArray, S00: FloatArray, S01: FloatArray, S11: FloatArray,
    det: FloatArray,
) -> FloatArray:  # fmt: skip
    """``log N(ν; 0, S)`` of 2-vectors from components (``det = det S``)."""
    q = (S11 * n0 * n0 - 2.0 * S01 * n0 * n1 + S00 * n1 * n1) / det
    return -0.5 * (q + np.log(det)) - LOG_2PI


def _ekf_update2(
    mu: FloatArray, Sig: FloatArray, Hm: FloatArray, nu: FloatArray, R: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Landmark EKF update for 2-D measurements in explicit 2×2 algebra: ``S = H_m Σ H_mᵀ + R``,
    ``K = Σ H_mᵀ S⁻¹``, ``μ⁺ = μ + K ν``, ``Σ⁺ = Σ − K (Σ H_mᵀ)ᵀ`` (seed 003 Alg. 1 lines
    15-19; Montemerlo 2002 eq. 7-9). Returns ``(μ⁺, Σ⁺, log N(ν; 0, S))``; Σ⁺ is exactly
    symmetric (one off-diagonal component)."""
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
    B = [[hx[i][0] * a[0][k] + hx[i][1] * a[1][k] + hx[i][2] * a[2][k] for k in range(2)]
         for i in range(2)]  # fmt: skip
    W = [[i00 * B[0][k] + i01 * B[1][k] for k in range(2)],
         [i01 * B[0][k] + i11 * B[1][k] for k in range(2)]]  # fmt: skip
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
    drawn, dlogw, any_seen = _proposal(ps, model, u, Q, dt, cols, z, R, sensor, draws.proposal,
                                       pred)  # fmt: skip
    if any_seen.all():  # every particle drew from the proposal (the motion draws go unused)
        poses = drawn
    else:
        sampled = fastslam_predict(ps.poses, model, u, Q, dt, draws.motion, motion_noise, pred)
        poses = np.where(any_seen[:, None], drawn, sampled)
    ps = replace(ps, poses=poses, log_w=ps.log_w + dlogw)
    return fastslam_observe(ps, cols, z, R, sensor, weight=False)


@dataclass(frozen=True)
class MLStepResult:
    """Result of :func:`fastslam_step_ml`: the particles (not resampled), the landmark id every
    row went to in every particle ``(N, M)`` (−2 rejected), the per-particle association among
    the slots before the step ``(N, M)`` (slot, NEW or REJECT), and the next free landmark id."""

    particles: ParticleSet
    rows: np.ndarray
    assoc: np.ndarray
    next_id: int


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
    accept_prob: float = 0.999,
    new_prob: float = 0.99999,
    accept_scale: float = 1.0,
    max_range: float | None = None,
    fov: float = float(np.pi),
    prune: bool = True,
    motion_noise: MotionNoise = "control",
    descriptors: FloatArray | None = None,
    descriptor_sigma: float | None = None,
    descriptor_new: bool = True,
) -> MLStepResult:
    """One FastSLAM step with per-particle maximum-likelihood association (module docstring;
    Montemerlo 2003 §4.3), vectorised over particles: no resampling.

    ``ps`` must carry ``counts`` and ``ids`` (see :meth:`FastSLAM.create` with
    ``unknown=True``); ``z (M, 2)``, ``R (M, 2, 2)``.

    With ``descriptor_sigma`` (``ps`` then carries ``desc_sum``/``desc_n``), ``descriptors (M,)``
    are a third measured component, independent of range and bearing, of variance ``σ_d²``
    about the landmark's value: each pair's ``D²`` gains :func:`~slamkit.association
    .descriptor_d2` against the particle's mean of that landmark (variance ``σ_d² / n``), its
    gates a degree of freedom, its likelihood the descriptor's density; a new landmark's
    ``p₀`` is taken at the 3-dof gate with ``σ_d²`` in the volume, so paired and new rows weigh
    in the same units. ``descriptor_new=False`` keeps the new-landmark test on range and bearing.
    """
    if ps.counts is None or ps.ids is None:
        raise EstimatorError("fastslam_step_ml: the particle set has no counters/ids")
    N, L = ps.seen.shape
    if max_range is not None and (np.asarray(z)[:, 0] > max_range).any():
        # rows beyond the association range are rejected (as the iSAM2 front end does)
        use = np.asarray(z)[:, 0] <= max_range
        res = fastslam_step_ml(ps, model, sensor, u, Q, dt, z[use], R[use], variant, draws,
                               next_id=next_id, accept_prob=accept_prob, new_prob=new_prob,
                               accept_scale=accept_scale, max_range=max_range, fov=fov,
                               prune=prune, motion_noise=motion_noise,
                               descriptors=None if descriptors is None else descriptors[use],
                               descriptor_sigma=descriptor_sigma,
                               descriptor_new=descriptor_new)  # fmt: skip
        rows = np.full((N, len(z)), da.REJECT, np.int64)
        assoc = np.full((N, len(z)), da.REJECT, np.int64)
        rows[:, use], assoc[:, use] = res.rows, res.assoc
        return MLStepResult(res.particles, rows, assoc, res.next_id)
    M = len(z)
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
    valid = ps.seen
    # empty slots are parked far away (their values are never used, only kept finite)
    lm = np.where(valid[..., None], ps.mu, pose_a[:, None, :2] + np.array([1e6, 0.0]))
    z_hat, _, _, C = da.predict(sensor, pose_a, lm, Px, ps.Sigma)  # (N, L, 2), (N, L, 2, 2)
    D2, logdet = da.mahalanobis2(z, z_hat, C[:, None] + R[None, :, None])  # (N, M, L)
    D2a = None if accept_scale == 1.0 else (
        da.mahalanobis2(z, z_hat, C[:, None] + accept_scale**2 * R[None, :, None])[0])  # fmt: skip
    scan = da.ml_scan(D2, logdet, D2a, R, valid, accept_prob, new_prob, descriptors=descriptors,
                      desc_sum=ps.desc_sum, desc_n=ps.desc_n, descriptor_sigma=descriptor_sigma,
                      descriptor_new=descriptor_new, who="fastslam_step_ml")  # fmt: skip
    assoc, D2, logdet, log_p0, cue = scan.assoc, scan.D2, scan.logdet, scan.log_p0, scan.cue
    ll = np.where(valid[:, None, :], -0.5 * (D2 + logdet), -np.inf)
    # the paired rows, gathered per particle: row j of particle n is landmark assoc[n, j]
    mapped = assoc >= 0
    cols = np.maximum(assoc, 0)
    mu_g = np.take_along_axis(ps.mu, cols[..., None], 1)
    Sig_g = np.take_along_axis(ps.Sigma, cols[..., None, None], 1)
    filler = sensor.inverse(pose_a[:, None, :], z[None])  # finite stand-ins for unpaired rows
    mu_g = np.where(mapped[..., None], mu_g, filler)
    Sig_g = np.where(mapped[..., None, None], Sig_g, np.eye(2))
    rows_j = np.arange(M)
    g = ParticleSet(ps.poses, mu_g, Sig_g, mapped, ps.log_w)
    if variant == "2.0":
        drawn, dlogw, any_seen = _proposal(g, model, u, Q, dt, rows_j, z, R, sensor,
                                           draws.proposal, pred)  # fmt: skip
        g = replace(g, poses=np.where(any_seen[:, None], drawn, sampled), log_w=g.log_w + dlogw)
    else:
        g = replace(g, poses=sampled)
    g = _update_landmarks(g, rows_j, z, R, sensor, weight=variant == "1.0")
    # rows not paired: p₀ for a new landmark, the best candidate's likelihood for a rejected one
    best = ll.max(-1) if L else np.full((N, M), -np.inf)
    extra = np.where(assoc == da.NEW, log_p0[None], np.where(assoc == da.REJECT, best, 0.0))
    if cue is not None:  # a paired row's weight: its descriptor's likelihood too
        extra = extra + cue.paired(assoc)
    log_w = g.log_w + extra.sum(1)
    # scatter the updated landmark EKFs back, counters (Montemerlo 2003 §4.3.4)
    assert ps.counts is not None and ps.ids is not None
    pl = da.scatter_paired(ps.mu, ps.Sigma, ps.seen, ps.counts, ps.ids, assoc, g.mu, g.Sigma,
                           prune=prune, z_hat=z_hat, valid=valid, max_range=max_range, fov=fov)  # fmt: skip
    rows = pl.rows
    desc_sum, desc_n = ps.desc_sum, ps.desc_n
    if cue is not None:
        assert desc_sum is not None and desc_n is not None and descriptors is not None
        desc_sum, desc_n = da.descriptors_after_step(desc_sum, desc_n, assoc, descriptors)
    out = ParticleSet(g.poses, pl.mu, pl.Sigma, pl.seen, log_w, pl.counts, pl.ids, ps.bias,
                      desc_sum, desc_n)  # fmt: skip
    # new landmarks into free slots (growing the capacity when a particle has too few)
    is_new = assoc == da.NEW
    short = int((is_new.sum(1) - (~pl.seen).sum(1)).max())
    if short > 0:
        out = out.add_slots(max(L, short))
    assert out.counts is not None and out.ids is not None
    n_i, m_i, slot, next_id = da.place_new_landmarks(out.seen, out.counts, out.ids, rows, is_new,
                                                     next_id)  # fmt: skip
    if len(n_i):
        pose_n = out.poses[n_i]
        _, Gz = sensor.inverse_jacobians(pose_n, z[m_i])
        out.mu[n_i, slot] = sensor.inverse(pose_n, z[m_i])
        out.Sigma[n_i, slot] = symmetrize(Gz @ R[m_i] @ np.swapaxes(Gz, -1, -2))
        if out.desc_sum is not None and out.desc_n is not None and descriptors is not None:
            da.place_new_descriptors(out.desc_sum, out.desc_n, n_i, slot, descriptors[m_i])
    return MLStepResult(out, rows, assoc, next_id)


def _pose_mean_cov_batch(poses: FloatArray, log_w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`~slamkit.filtering.common.weighted_pose_mean_cov` of many particle sets at once:
    ``poses (K, N, 3)``, ``log_w (K, N)`` → means ``(K, 3)`` and covariances ``(K, 3, 3)``."""
    w = np.exp(log_w - log_w.max(-1, keepdims=True))
    w /= w.sum(-1, keepdims=True)
    mean = np.empty((len(poses), 3))
    mean[:, :2] = (w[:, None, :] @ poses[..., :2])[:, 0]
    mean[:, 2] = circular_mean(poses[..., 2], w, axis=-1)
    d = poses - mean[:, None]
    d[..., 2] = wrap(d[..., 2])
    cov = np.swapaxes(w[..., None] * d, -1, -2) @ d
    return mean, symmetrize(cov)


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
    """The shared start-up filter of one range-only beacon: its cloud, how many ranges it used,
    consecutive passed convergence tests, the sensor positions and ranges (for the Gauss-Newton
    refinement) and the position covariance of the particles when it started."""

    points: FloatArray
    log_w: FloatArray
    updates: int
    passes: int = 0
    sensors: list[FloatArray] = field(default_factory=list)
    ranges: list[float] = field(default_factory=list)
    P_start: FloatArray = field(default_factory=lambda: np.zeros((2, 2)))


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
    #: unknown association: next landmark id, sensor range for pruning
    next_id: int = 0
    max_range: float | None = None
    #: resampling indices of the last :meth:`finish` (None: not resampled) and the normalised
    #: log-weights it resampled from
    last_resample: np.ndarray | None = None
    last_log_w: FloatArray | None = None
    #: with a control offset: its weighted mean over the particles at every :meth:`finish`
    bias_means: list[FloatArray] = field(default_factory=list)

    @classmethod
    def create(
        cls,
        motion: MotionModel,
        sensor: SensorModel,
        x0: ArrayLike,
        config: FastSLAMConfig,
        rng: np.random.Generator,
        landmark_ids: list[int] | None = None,
        *,
        unknown: bool = False,
        capacity: int = 16,
    ) -> FastSLAM:
        """``unknown=True``: maps per particle for :meth:`step_unknown` (``capacity`` initial
        landmark slots, counters and ids)."""
        ids = list(landmark_ids or [])
        n = config.particles
        ps = ParticleSet.initial(x0, n, capacity if unknown else max(len(ids), 1))
        if config.walks_bias:
            ps = replace(ps, bias=initial_control_bias(config.control_bias_sigmas, n,
                                                       motion.control_dim, "FastSLAM"))  # fmt: skip
        if unknown:
            ps = replace(ps, counts=np.zeros((n, capacity), np.int64),
                         ids=np.full((n, capacity), -1, np.int64))  # fmt: skip
            if config.assoc_descriptor_sigma is not None:
                ps = replace(ps, desc_sum=np.zeros((n, capacity)),
                             desc_n=np.zeros((n, capacity), np.int64))  # fmt: skip
            return cls(motion, sensor, config, rng, ps)
        return cls(motion, sensor, config, rng, ps, {lid: i for i, lid in enumerate(ids)})

    def _draw_step(self, u: ArrayLike, dt: float) -> tuple[StepDraws, ArrayLike]:
        """The step's random numbers and the controls it uses: ``u``, or with a control offset
        ``u + b`` per particle after the offset's step (:func:`walk_bias`)."""
        draws = StepDraws.draw(self.rng, len(self.particles.poses), self.motion.control_dim,
                               bias=self.config.walks_bias)  # fmt: skip
        if draws.bias is None:
            return draws, u
        self.particles, u = walk_bias(self.particles, u, dt, self.config.control_bias_sigmas or (),
                                      draws.bias, self.config.control_bias_tau)  # fmt: skip
        return draws, u

    def _slot(self, lid: int) -> int:
        if lid < 0:
            raise EstimatorError(
                "FastSLAM needs known data association; got landmark id -1 "
                "(set association='ml' to associate unknown ids)"
            )
        if lid not in self.index:
            L = self.particles.mu.shape[1]
            if len(self.index) >= L:  # grow the landmark axis (doubling)
                self.particles = self.particles.add_slots(L)
            self.index[lid] = len(self.index)
        return self.index[lid]

    def step(
        self, u: ArrayLike, Q: FloatArray, dt: float, ids: ArrayLike, z: FloatArray, R: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Predict, update with the measurements ``z (J, m)`` of landmarks ``ids``, and resample
        if needed. Returns the pose estimate (weighted mean, covariance) before resampling."""
        self._advance(u, Q, dt, ids, z, R)
        return self.finish()

    def _advance(
        self, u: ArrayLike, Q: FloatArray, dt: float, ids: ArrayLike, z: FloatArray, R: FloatArray
    ) -> None:
        """:meth:`step` without the weight normalisation, read-out and resampling."""
        ids = np.asarray(ids, dtype=np.int64)
        z = np.asarray(z, dtype=float).reshape(len(ids), self.sensor.dim)
        R = np.asarray(R, dtype=float).reshape(len(ids), self.sensor.dim, self.sensor.dim)
        cols = np.array([self._slot(int(i)) for i in ids], dtype=np.int64)
        draws, u = self._draw_step(u, dt)
        if isinstance(self.sensor, RangeSensor):
            keep = self._range_only_init(cols, z, R, u, Q, dt)
            cols, z, R = cols[keep], z[keep], R[keep]
        self.particles = fastslam_step(self.particles, self.motion, self.sensor, u, Q, dt, cols,
                                       z, R, self.config.variant, draws,
                                       self.config.motion_noise)  # fmt: skip

    def finish(self) -> tuple[FloatArray, FloatArray]:
        """Normalise the weights, read out the pose estimate, resample if ``N_eff`` is low."""
        poses, log_w = self._finish_particles()
        return weighted_pose_mean_cov(poses, log_w)

    def _finish_particles(self) -> tuple[FloatArray, FloatArray]:
        """:meth:`finish` without the read-out: the poses and normalised log-weights it would
        read the estimate from (for a read-out of a whole run in one call,
        :func:`_pose_mean_cov_batch`)."""
        ps = replace(self.particles, log_w=normalize_log_weights(self.particles.log_w))
        poses, log_w = ps.poses, ps.log_w
        n = len(ps.poses)
        self.last_log_w = ps.log_w
        self.last_resample = None
        if ps.bias is not None:
            self.bias_means.append(np.exp(ps.log_w) @ ps.bias)
        if effective_sample_size(ps.log_w) < self.config.resample_threshold * n:
            idx = resample(self.config.resampling, np.exp(ps.log_w), self.rng)
            ps = ps.take(idx)
            self.resample_count += 1
            self.last_resample = idx
        self.particles = ps
        return poses, log_w

    def step_unknown(
        self, u: ArrayLike, Q: FloatArray, dt: float, z: FloatArray, R: FloatArray,
        descriptors: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:  # fmt: skip
        """:meth:`step` with per-particle ML association (:func:`fastslam_step_ml`); returns the
        pose estimate and the landmark id of every row in every particle ``(N, M)`` (before
        resampling; :attr:`last_resample` maps the new particles to these rows).
        ``descriptors (M,)``: the rows' descriptors, with ``assoc_descriptor_sigma``."""
        if not isinstance(self.sensor, BearingRangeSensor):
            raise EstimatorError("FastSLAM association='ml' needs bearing-range measurements")
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        R = np.asarray(R, dtype=float).reshape(len(z), 2, 2)
        draws, u = self._draw_step(u, dt)
        cfg = self.config
        res = fastslam_step_ml(
            self.particles, self.motion, self.sensor, u, Q, dt, z, R, cfg.variant, draws,
            next_id=self.next_id, accept_prob=cfg.assoc_accept_prob,
            new_prob=cfg.assoc_new_prob, accept_scale=cfg.assoc_accept_scale,
            max_range=self.max_range, fov=cfg.assoc_fov,
            prune=cfg.assoc_prune, motion_noise=cfg.motion_noise, descriptors=descriptors,
            descriptor_sigma=cfg.assoc_descriptor_sigma, descriptor_new=cfg.assoc_descriptor_new,
        )  # fmt: skip
        self.particles, self.next_id = res.particles, res.next_id
        mean, cov = self.finish()
        return mean, cov, res.rows

    def _range_only_init(
        self, cols: np.ndarray, z: FloatArray, R: FloatArray, u: ArrayLike, Q: FloatArray,
        dt: float,
    ) -> np.ndarray:  # fmt: skip
        """Shared beacon filters for range-only data (see the module docstring); returns the rows
        the landmark EKFs should process.

        The same start-up as the EKF's and ro-fastslam's ``beacon_init="shared"`` (seed 003
        §4.1-4.2): the filter treats the particles' weighted-mean pose as known, so its range
        variance also carries the position uncertainty accrued since it started (largest
        eigenvalue of the particle cloud's ``P_pp(now) − P_pp(start)``); the beacon enters after
        ``beacon_confirm`` consecutive passed convergence tests, and with ``beacon_refine`` only
        once the Gauss-Newton fit of its ranges excludes the mirror image by
        ``beacon_mirror_gap`` (:func:`~slamkit.filtering.beacon_pf.refine_beacon`). Every
        particle then starts its EKF at its own predicted position plus the estimate's offset
        from the mean, ``μ^i = x̂^i + (m̂ − x̄)``, ``Σ^i = Σ_fit`` (the beacon relative to the
        robot)."""
        cfg = self.config
        ps = self.particles
        keep = np.ones(len(cols), dtype=bool)
        pred = self.motion.predict(ps.poses, u, dt)
        mean_pose, cov = weighted_pose_mean_cov(pred, ps.log_w)  # the predicted mean pose
        s = self.sensor.sensor_pose(mean_pose)[:2]
        for j, c in enumerate(cols.tolist()):  # a few measurements per step
            if ps.seen[:, c].all():
                continue
            keep[j] = False
            r, var = float(z[j, 0]), float(R[j, 0, 0])
            bf = self.beacons.get(c)
            P_start = cov[:2, :2] if bf is None else bf.P_start
            drift = max(float(np.linalg.eigvalsh(cov[:2, :2] - P_start)[-1]), 0.0)
            var_pf = var + drift
            if bf is None:  # seed 003 Alg. 1 line 7
                pts, lw = ring_init(s, r, np.sqrt(var_pf), cfg.beacon_particles, self.rng)
                self.beacons[c] = _SharedBeacon(pts, lw, 1, 0, [s], [r], cov[:2, :2].copy())
                continue
            ok = bf.updates >= cfg.beacon_min_updates and beacon_converged(
                bf.points, bf.log_w, cfg.beacon_alpha, cfg.beacon_separation
            )
            passes = bf.passes + 1 if ok else 0
            if passes >= cfg.beacon_confirm:
                m, Sig0 = weighted_mean_cov(bf.points, bf.log_w, axis=0)
                if cfg.beacon_refine:
                    fit = refine_beacon(np.array(bf.sensors), np.array(bf.ranges), var_pf, m)
                    m, Sig0 = fit.state[:2], fit.cov[:2, :2]
                    if fit.gap < cfg.beacon_mirror_gap:  # the mirror image is not excluded yet
                        passes = 0
                if passes:  # enter (lines 9-10), then update with this range
                    mu, Sig, seen = ps.mu.copy(), ps.Sigma.copy(), ps.seen.copy()
                    mu[:, c] = pred[:, :2] + (m - mean_pose[:2])
                    Sig[:, c] = symmetrize(Sig0)
                    seen[:, c] = True
                    ps = replace(ps, mu=mu, Sigma=Sig, seen=seen)
                    self.particles = ps
                    del self.beacons[c]
                    keep[j] = True
                    continue
            lw, _ = update_ranges(bf.points, bf.log_w, s, r, var_pf)  # line 12
            pts, lw = resample_regularized(bf.points, lw, cfg.beacon_resample_threshold,
                                           cfg.beacon_jitter, self.rng, cfg.beacon_min_jitter)  # fmt: skip
            self.beacons[c] = _SharedBeacon(pts, lw, bf.updates + 1, passes, [*bf.sensors, s],
                                            [*bf.ranges, r], bf.P_start)  # fmt: skip
        return keep


def _geometric_ranges(
    config: FastSLAMConfig, z: FloatArray, R: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Measurements ``z (M, m)`` (range first) and ``R (M, m, m)`` with the known range model
    undone: ``r' = (r − b) / a``, ``R' = T R T``, ``T = diag(1/a, 1, …)``."""
    a, b = config.range_scale, config.range_bias_mean
    if a == 1.0 and b == 0.0:
        return z, R
    z = z.copy()
    z[:, 0] = (z[:, 0] - b) / a
    t = np.ones(z.shape[1])
    t[0] = 1.0 / a
    return z, R * t[None, :, None] * t[None, None, :]


def run_fastslam(
    log: Log, rng: np.random.Generator, config: FastSLAMConfig | None = None
) -> Estimate:
    """Run FastSLAM 1.0 or 2.0 over a whole log."""
    config = config or FastSLAMConfig()
    if config.particles < 1:
        raise EstimatorError(f"FastSLAM needs at least one particle, got {config.particles}")
    if config.association == "ml":
        return _run_fastslam_ml(log, rng, config)
    if (log.measurements.landmark_id < 0).any():
        raise EstimatorError(
            f"FastSLAM on '{log.name}' with association='known' needs known data association; "
            "the log has landmark id -1 rows (use association='ml')"
        )
    Q, R = filter_noise(log, config.control_sigmas, config.range_sigma, config.bearing_sigma,
                        config.control_noise_unit, config.control_floor_sigmas)  # fmt: skip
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
    zall, Rall = _geometric_ranges(config, zall, Rall)
    known = [i for i in meas.landmark_ids]
    f = FastSLAM.create(motion_model(log.motion), sensor, log.initial_pose, config, rng, known)
    n = log.num_poses
    secs = np.empty(n - 1)
    dt = log.dt
    # Measurements at pose 0: map them from the initial particles (no motion).
    sl = meas.at_pose(0)
    if sl.stop > sl.start:
        cols = np.array([f._slot(int(i)) for i in meas.landmark_id[sl]], dtype=np.int64)
        if range_only:  # into the beacons' start-up filters (zero control, no motion)
            c = log.motion.control_dim
            f._range_only_init(cols, zall[sl], Rall[sl], np.zeros(c), np.zeros((c, c)), 0.0)
        else:
            f.particles = fastslam_observe(f.particles, cols, zall[sl], Rall[sl], sensor, True)
    # the particles and weights of every step, read out in one call at the end (the same weighted
    # mean and covariance per step as FastSLAM.step returns)
    P = np.empty((n, config.particles, 3))
    LW = np.empty((n, config.particles))
    P[0], LW[0] = f._finish_particles()
    for k in steps(n - 1, f"fastslam{config.variant[0]}"):  # recursion in time
        t0 = time.perf_counter()
        sl = meas.at_pose(k + 1)
        f._advance(log.controls[k], Q[k], dt[k], meas.landmark_id[sl], zall[sl], Rall[sl])
        P[k + 1], LW[k + 1] = f._finish_particles()
        secs[k] = time.perf_counter() - t0
    t0 = time.perf_counter()
    poses, covs = _pose_mean_cov_batch(P, LW)
    secs += (time.perf_counter() - t0) / max(n - 1, 1)  # the read-out's share of every step
    mean, cov, seen = landmark_estimates(f.particles)
    lms = {lid: mean[c] for lid, c in f.index.items() if seen[c]}
    lcovs = {lid: cov[c] for lid, c in f.index.items() if seen[c]}
    params = dict(config.__dict__)
    params["resample_count"] = f.resample_count
    if f.bias_means:
        params["control_bias_mean"] = np.array(f.bias_means).tolist()
    params["beacons_not_converged"] = sorted(lid for lid, c in f.index.items() if c in f.beacons)
    return Estimate(
        times=log.times, poses=poses, method=f"fastslam{config.variant[0]}",
        pose_covariances=covs, landmarks=lms, landmark_covariances=lcovs, online_poses=poses,
        online_pose_covariances=covs, step_seconds=secs, params=params,
    )  # fmt: skip


def _run_fastslam_ml(log: Log, rng: np.random.Generator, config: FastSLAMConfig) -> Estimate:
    """:func:`run_fastslam` with ``association="ml"`` (module docstring)."""
    Q, R = filter_noise(log, config.control_sigmas, config.range_sigma, config.bearing_sigma,
                        config.control_noise_unit, config.control_floor_sigmas)  # fmt: skip
    meas = log.measurements
    if len(meas) and meas.range_only.any():
        raise EstimatorError(
            f"FastSLAM on '{log.name}': association='ml' needs bearing-range measurements "
            "(range-only rows need known ids)"
        )
    sensor = BearingRangeSensor(log.sensor_offset)
    zall, R = _geometric_ranges(config, np.column_stack([meas.range, meas.bearing]), R)
    desc = da.descriptors_for(config.assoc_descriptor_sigma, log, "FastSLAM")
    f = FastSLAM.create(motion_model(log.motion), sensor, log.initial_pose, config, rng,
                        unknown=True)  # fmt: skip
    f.max_range = da.ml_max_range(config.assoc_max_range, log)
    n = log.num_poses
    poses = np.empty((n, 3))
    covs = np.empty((n, 3, 3))
    secs = np.empty(n - 1)
    dt = log.dt
    # per step: the rows' ids in every particle and the resampling that followed (for tracing
    # the chosen particle's association back through its ancestry)
    history: list[da.StepAssociation] = []
    sl = meas.at_pose(0)
    if sl.stop > sl.start:  # measurements at pose 0: zero control over zero time (no motion)
        c = log.motion.control_dim
        zero = np.zeros((config.particles, c))
        draws = StepDraws(zero, np.zeros((config.particles, 3)))
        res = fastslam_step_ml(
            f.particles, f.motion, sensor, np.zeros(c), np.zeros((c, c)), 0.0,
            zall[sl], R[sl], "1.0", draws, next_id=0, accept_prob=config.assoc_accept_prob,
            new_prob=config.assoc_new_prob, accept_scale=config.assoc_accept_scale,
            max_range=f.max_range, fov=config.assoc_fov,
            prune=config.assoc_prune, descriptors=None if desc is None else desc[sl],
            descriptor_sigma=config.assoc_descriptor_sigma,
            descriptor_new=config.assoc_descriptor_new,
        )  # fmt: skip
        f.particles, f.next_id = res.particles, res.next_id
        poses[0], covs[0] = f.finish()
        history.append((sl, res.rows, f.last_resample))
    else:
        poses[0], covs[0] = f.finish()
    for k in steps(n - 1, f"fastslam{config.variant[0]}"):  # recursion in time
        t0 = time.perf_counter()
        sl = meas.at_pose(k + 1)
        poses[k + 1], covs[k + 1], rows = f.step_unknown(
            log.controls[k], Q[k], dt[k], zall[sl], R[sl], None if desc is None else desc[sl]
        )
        if sl.stop > sl.start or f.last_resample is not None:
            history.append((sl, rows, f.last_resample))
        secs[k] = time.perf_counter() - t0
    # the most likely particle: by the weights of the last step (through the last resampling)
    assert f.last_log_w is not None
    parent_w = f.last_log_w if f.last_resample is None else f.last_log_w[f.last_resample]
    best = int(np.argmax(parent_w))
    ps = f.particles
    assert ps.ids is not None
    assoc = da.trace_associations(history, len(meas), best)
    keep = np.nonzero(ps.seen[best])[0]
    lms = {int(ps.ids[best, j]): ps.mu[best, j] for j in keep}
    lcovs = {int(ps.ids[best, j]): ps.Sigma[best, j] for j in keep}
    params = dict(config.__dict__)
    params["resample_count"] = f.resample_count
    if f.bias_means:
        params["control_bias_mean"] = np.array(f.bias_means).tolist()
    params["association_ids"] = assoc.tolist()
    params["landmarks_created"] = f.next_id
    params["rows_rejected"] = int((assoc == da.REJECT).sum())
    params["assoc_max_range_used"] = f.max_range
    params["map"] = "most likely particle"
    return Estimate(
        times=log.times, poses=poses, method=f"fastslam{config.variant[0]}",
        pose_covariances=covs, landmarks=lms, landmark_covariances=lcovs, online_poses=poses,
        online_pose_covariances=covs, step_seconds=secs, params=params,
    )  # fmt: skip

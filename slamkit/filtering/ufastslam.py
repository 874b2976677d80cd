"""UFastSLAM (seed 000 §2.3; Kim et al. 2008) and IUFastSLAM (seed 001; Yan et al. 2011),
vectorised over particles and sigma points.

Every particle carries a pose mean ``x (N, 3)`` and covariance ``P (N, 3, 3)``, landmark means
``μ (N, L, 2)`` and covariances ``Σ (N, L, 2, 2)``, a seen mask ``(N, L)`` and a log-weight.
One step:

1. **Prediction** (seed 000 eqs. 21-25): augmented state ``[x; q]`` with covariance
   ``blockdiag(P, Q)``; ``2n+1`` sigma points (``n = 3 + c``) through ``f(x_i, u + q_i)``; the mean
   (heading on the circle) and covariance of the transformed points. Between observations the
   prediction repeats and ``P`` grows ("several prediction steps and one update step compose one
   modified UKF loop", seed 001 §II.A); a particle whose pose was just sampled has ``P = 0``.
2. **Proposal** (eqs. 27-29), repeated per observed (already mapped) landmark, each update starting
   from the previous one's mean and covariance: sigma points of ``N(x, P)``, ``ζ_i = h(x_i, μ)``,
   ``P_vv = Σ w_c (ζ_i − ẑ)(ζ_i − ẑ)ᵀ + R_v``, ``P_xv``, ``K = P_xv P_vv⁻¹``, ``x += K ν``,
   ``P −= K P_vv Kᵀ``. By option ``proposal_noise``, the sigma points are drawn either over the
   pose alone with the landmark at its mean (the paper's literal eq. 27, ``"R"``) or (default,
   ``"landmark"``) jointly over ``[pose; landmark]`` with covariance ``blockdiag(P, Σ)``, so that
   ``P_vv`` also holds the landmark's own uncertainty (seed 001 eqs. 18, 23): with ``R`` alone a
   freshly mapped landmark pulls the pose as if it were known exactly (FastSLAM 2.0 uses the same
   ``Q_z = R + H_m Σ H_mᵀ``). The sigma points of each update are drawn from the current
   ``(x, P)``; for the first update the paper reuses the propagated points, which have the same
   mean and covariance.
3. **Sampling** (eq. 30): ``x ~ N(x, P)``, then ``P = 0``.
4. **Weight** (eq. 37 / seed 001 eqs. 22-23): ``w ∝ Π_j N(ν_j; 0, L_j)`` with
   ``L_j = P_xvᵀ P⁻¹ P_xv + P_zz`` — computed as ``P_vv`` above, i.e.
   ``Σ w_c (ζ_i − ẑ)(ζ_i − ẑ)ᵀ`` (which equals ``P_xvᵀ P⁻¹ P_xv`` for a linear ``h`` and needs no
   inverse of a possibly singular ``P``) plus the landmark-marginalised ``P_zz``. The sequential
   product is the chain rule ``p(z_1 … z_J | x_{t−1}) = Π_j p(z_j | z_<j)``; for a linear-Gaussian
   model it equals the ratio ``p(z|x) p(x|x_{t−1}, u) / q(x)`` of eq. 37 at any sampled ``x``.
5. **Landmark update** (eqs. 31-35) at the sampled pose, batched over the step's landmarks.
6. **Landmark initialisation** (eq. 36): sigma points of ``N(z, R)`` through the inverse model.
7. **Resampling** when ``N_eff < resample_threshold · N``.

With ``control_bias_sigmas`` (not in seeds 000/001) every particle also carries a control offset
that walks at random (or, with ``control_bias_tau``, a Gauss-Markov one), and step 1 of that
particle predicts with ``u + b``, as FastSLAM's (:mod:`slamkit.filtering.fastslam`, "Control
offset").

**IUFastSLAM** (seed 001 eqs. 24-30, restated in DESIGN §4): the path and landmark updates are
iterated like an iterated EKF. From ``x_0 = x_{t|t−1}``: sigma points around ``x_i`` with covariance
``P_{t|t−1}``, ``n̂``, ``P_xn``, ``P_nn``; ``K = P_xn (P_nn + R)⁻¹``;
``x_{i+1} = x_{t|t−1} + K (z − n̂ − P_xnᵀ P_{t|t−1}⁻¹ (x_{t|t−1} − x_i))``; after the last iteration
``P = P_{t|t−1} − K (P_nn + R) Kᵀ``. One iteration is the UKF. ``P_{t|t−1}⁻¹`` is the
pseudo-inverse (``P`` can be singular). The landmark update is iterated the same way (seed 001 eq.
30). The weight uses the first iteration's innovation (the marginal likelihood at the prior mean).

References
----------
C. Kim, R. Sakthivel, W. K. Chung, "Unscented FastSLAM: a robust and efficient solution to the
SLAM problem", IEEE T-RO 24(4), 2008.
X. Yan, C. Zhao, J. Xiao, "A novel FastSLAM algorithm based on iterated unscented Kalman filter",
ROBIO 2011.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit import association as da
from slamkit.errors import EstimatorError
from slamkit.filtering import _ukf_kernels as kern
from slamkit.filtering.beacon_pf import (
    BEACON_INIT_BOUNDS,
    beacon_converged,
    resample_regularized,
    ring_init,
    update_ranges,
)
from slamkit.filtering.common import (
    FILTER_ASSOCIATION_BOUNDS,
    LANDMARK_SLOT_FILL,
    LOG_2PI,
    ControlBiasOptions,
    FilterAssociationOptions,
    ParticleArrays,
    check_control_bias,
    gaussian_logpdf,
    initial_control_bias,
    inv2,
    noise_overrides,
    symmetrize,
    unique_batches,
    validate_association_options,
    walk_control_bias,
    weighted_mean_cov,
)
from slamkit.filtering.resampling import (
    ResamplingScheme,
    effective_sample_size,
    normalize_log_weights,
    resample,
)
from slamkit.filtering.unscented import (
    PSD_JITTER,
    PSD_PIVOT_TOL,
    SigmaWeights,
    SqrtMethod,
    cholesky_psd_fast,
    matrix_sqrt,
    sigma_weights,
    unscented_mean,
)
from slamkit.geometry import FloatArray, circular_mean, compose, wrap
from slamkit.models import BearingRangeSensor, MotionModel, RangeSensor, motion_model
from slamkit.models.sensors import SensorModel
from slamkit.progress import steps
from slamkit.types import Estimate, Log
from slamkit.validation import check_bounds

__all__ = [
    "BACKENDS",
    "Backend",
    "Iterate",
    "MLStepResult",
    "ProposalMode",
    "ProposalNoise",
    "UFastSLAMConfig",
    "UParticles",
    "UnscentedSet",
    "init_landmarks",
    "landmark_update",
    "make_runner",
    "ml_gate",
    "ml_step",
    "pose_mean_cov",
    "pose_update",
    "pose_update_joint",
    "predict",
    "run_filter_ml",
    "run_ufastslam",
    "sample_poses",
    "ufastslam_correct",
    "ufastslam_step",
]

ProposalNoise = Literal["landmark", "R"]
ProposalMode = Literal["sequential", "joint"]
Iterate = Literal["both", "path", "landmark"]
Backend = Literal["numba", "numpy"]
BACKENDS: tuple[str, ...] = ("numba", "numpy")
UAssociation = Literal["known", "ml"]
U_ASSOCIATIONS: tuple[str, ...] = ("known", "ml")


#: the beacon-initialisation options UFastSLAM has (a subset of BeaconInitOptions')
_BEACON_OPTIONS = ("beacon_particles", "beacon_alpha", "beacon_separation",
                   "beacon_min_updates", "beacon_resample_threshold", "beacon_jitter")  # fmt: skip


@dataclass(frozen=True)
class UFastSLAMConfig(FilterAssociationOptions, ControlBiasOptions):
    """Options of :func:`run_ufastslam`.

    particles : int
        Number of path particles ``N`` (``--particles``).
    iterations : int
        IUKF iterations of the updates (1 = UFastSLAM; IUFastSLAM uses 3, seed 001 §III.A).
    iterate : {"both", "path", "landmark"}
        Which updates are iterated when ``iterations > 1`` (seed 001 §IV.C allows either).
    alpha, beta, kappa : float
        Scaled-UT parameters (seed 000 eq. 26); the defaults α = 1, β = 2, κ = 0 keep every
        covariance weight positive.
    sqrt_method : {"cholesky-psd", "clip", "cholesky"}
        Square root of the covariances (see :func:`~slamkit.filtering.unscented.matrix_sqrt`):
        ``"cholesky-psd"`` (default) the Cholesky factor of ``P + 10⁻¹² max_i P_ii I``, which
        exists for the singular (rank-2) pose covariance after a prediction from a sampled pose,
        and is continuous in ``P``; ``"clip"`` the eigen root with eigenvalues clipped at zero
        (the default before; a batched 3 × 3 ``eigh`` costs about three times the factor, and the
        order and signs of eigenvectors make it jump); ``"cholesky"`` raises on a matrix that is
        not positive definite, naming the particle and the step.
    proposal_noise : {"landmark", "R"}
        The measurement covariance in the proposal (see the module docstring).
    proposal_mode : {"sequential", "joint"}
        The paper's update per observed landmark (default), or one stacked update per batch of
        distinct landmarks (equal for a linear model; faster with many observations per step).
    resampling, resample_threshold
        Scheme, and resample when ``N_eff < resample_threshold · N``.
    control_sigmas, range_sigma, bearing_sigma : optional
        Override the log's Q and R.
    control_bias_* : a control offset every particle carries and samples, as FastSLAM's
        (:class:`~slamkit.filtering.common.ControlBiasOptions`).
    meas_cov_scale : float
        Multiply R by this factor (misspecified-noise experiments).
    beacon_* : range-only beacon initialisation, as FastSLAM's (a shared 2D particle filter per
        new beacon on the weighted-mean pose until it converges, then every particle's landmark
        starts at its own position plus the filter's offset; see
        :mod:`slamkit.filtering.fastslam`): eq. 36 needs a bearing.
    association : {"known", "ml"}
        ``known`` reads the Log's ids; ``ml`` is per-particle maximum-likelihood association
        (see :func:`ml_step`), bearing-range data only.
    assoc_descriptor_sigma, assoc_descriptor_new
        The measured descriptor (Victoria: trunk diameter [m]) as an association cue, as
        :class:`~slamkit.filtering.fastslam.FastSLAMConfig`'s (:func:`ml_step`). Not in the
        papers; None (default): unused.
    assoc_* : the gates, pruning and sensor range of the association
        (:class:`~slamkit.filtering.common.FilterAssociationOptions`).
    backend : {"numba", "numpy"}
        The bearing-range sequential proposal and landmark update either in the compiled
        per-particle kernels of :mod:`slamkit.filtering._ukf_kernels` (default; used with
        ``sqrt_method="cholesky-psd"``, else numpy) or in the vectorised numpy code, the
        reference they are tested equal to.
    """

    particles: int = 100
    iterations: int = 1
    iterate: Iterate = "both"
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    sqrt_method: SqrtMethod = "cholesky-psd"
    proposal_noise: ProposalNoise = "landmark"
    proposal_mode: ProposalMode = "sequential"
    resampling: ResamplingScheme = "systematic"
    resample_threshold: float = 0.5
    control_sigmas: tuple[float, ...] | None = None
    range_sigma: float | None = None
    bearing_sigma: float | None = None
    meas_cov_scale: float = 1.0
    beacon_particles: int = 500
    beacon_alpha: float = 0.05
    beacon_separation: float = 8.0
    beacon_min_updates: int = 3
    beacon_resample_threshold: float = 0.5
    beacon_jitter: float = 1.0
    association: UAssociation = "known"
    backend: Backend = "numba"

    def __post_init__(self) -> None:
        validate_association_options(self, U_ASSOCIATIONS, "nn/jcbb are the EKF's")
        if self.backend not in BACKENDS:
            raise EstimatorError(
                f"UFastSLAM: unknown backend {self.backend!r}; known: {', '.join(BACKENDS)}"
            )
        check_control_bias(self.control_bias_sigmas, "UFastSLAMConfig", self.control_bias_tau)
        beacon = {k: BEACON_INIT_BOUNDS[k] for k in _BEACON_OPTIONS}
        check_bounds(self, {**FILTER_ASSOCIATION_BOUNDS, **beacon, "particles": "count",
                            "iterations": "count", "alpha": "positive",
                            "resample_threshold": "fraction", "meas_cov_scale": "positive",
                            "range_sigma": "positive", "bearing_sigma": "positive"})  # fmt: skip


@dataclass(frozen=True)
class UParticles(ParticleArrays):
    """The particle state (leading particle axis ``N``; ``L`` landmark slots)."""

    SLOT_FILL: ClassVar[dict[str, Any]] = LANDMARK_SLOT_FILL

    x: FloatArray  # (N, 3) pose means
    P: FloatArray  # (N, 3, 3) pose covariances (0 right after sampling)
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
    def initial(
        cls, pose: ArrayLike, n: int, n_landmarks: int, P0: ArrayLike | None = None
    ) -> UParticles:
        P = np.zeros((3, 3)) if P0 is None else np.asarray(P0, dtype=float)
        return cls(
            np.tile(np.asarray(pose, dtype=float), (n, 1)),
            np.tile(P, (n, 1, 1)),
            np.zeros((n, n_landmarks, 2)),
            np.tile(np.eye(2), (n, n_landmarks, 1, 1)),
            np.zeros((n, n_landmarks), dtype=bool),
            np.full(n, -np.log(n)),
        )


@dataclass(frozen=True)
class UnscentedSet:
    """The sigma-point weights a filter needs: augmented prediction, pose, landmark/measurement."""

    aug: SigmaWeights
    pose: SigmaWeights
    joint: SigmaWeights
    lm: SigmaWeights
    method: SqrtMethod = "cholesky-psd"
    backend: Backend = "numba"

    @classmethod
    def create(
        cls, c: int, alpha: float, beta: float, kappa: float, method: SqrtMethod,
        backend: Backend = "numba",
    ) -> UnscentedSet:  # fmt: skip
        return cls(
            sigma_weights(3 + c, alpha, beta, kappa),
            sigma_weights(3, alpha, beta, kappa),
            sigma_weights(5, alpha, beta, kappa),
            sigma_weights(2, alpha, beta, kappa),
            method,
            backend,
        )

    @property
    def compiled(self) -> bool:
        """Whether the bearing-range updates run in the compiled kernels."""
        return self.backend == "numba" and self.method == "cholesky-psd"


# ----------------------------------------------------------------------------- small helpers


def _wsum_outer(w: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """``Σ_s w_s a_s b_sᵀ`` over the sigma axis (second to last): ``(..., S, p), (..., S, q)``."""
    return np.swapaxes(a * w[:, None], -1, -2) @ b


def _inv_small(S: FloatArray) -> FloatArray:
    """Inverse of ``(..., m, m)`` with m ≤ 2 in closed form (else ``np.linalg.inv``)."""
    m = S.shape[-1]
    if m == 1:
        return 1.0 / S
    if m == 2:
        return inv2(S)
    return np.asarray(np.linalg.inv(S), dtype=float)


def _logpdf(nu: FloatArray, S: FloatArray, Sinv: FloatArray) -> FloatArray:
    """``log N(ν; 0, S)`` with ``S⁻¹`` given (m ≤ 2)."""
    m = nu.shape[-1]
    q = np.einsum("...i,...ij,...j->...", nu, Sinv, nu)
    det = S[..., 0, 0] if m == 1 else S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
    return -0.5 * (q + np.log(det) + m * LOG_2PI)


def _zdims(sensor: SensorModel) -> tuple[int, ...]:
    return (1,) if isinstance(sensor, BearingRangeSensor) else ()


def _z_stats(
    Z: FloatArray, w: SigmaWeights, sensor: SensorModel
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean ``ẑ``, residuals ``ζ_i − ẑ`` and covariance of predicted measurements ``(…, S, m)``."""
    zhat = unscented_mean(Z, w.wm, _zdims(sensor))
    dZ = sensor.residual(Z, zhat[..., None, :])
    return zhat, dZ, _wsum_outer(w.wc, dZ, dZ)


# ----------------------------------------------------------------------------- pure core


def predict(
    st: UParticles,
    model: MotionModel,
    u: ArrayLike,
    Q_root: FloatArray,
    dt: float,
    us: UnscentedSet,
) -> UParticles:
    """Augmented-state UKF prediction of every particle's pose (seed 000 eqs. 21-25).

    ``Q_root (c, c)`` is a square root of the control noise Q; the augmented root is
    ``blockdiag(√P, √Q)`` (a zero ``P`` gives a zero block). ``u`` is one control ``(c,)`` or one
    per particle ``(N, c)`` (a control offset).
    """
    N = len(st.x)
    c = Q_root.shape[-1]
    w = us.aug
    root = np.zeros((N, 3 + c, 3 + c))
    if st.P.any():
        root[:, :3, :3] = matrix_sqrt(st.P, us.method, "UFastSLAM prediction: pose covariance")
    root[:, 3:, 3:] = Q_root
    cols = w.gamma * np.swapaxes(root, -1, -2)  # (N, n, n)
    xa = np.concatenate([st.x, np.zeros((N, c))], 1)[:, None, :]
    X = np.concatenate([xa, xa + cols, xa - cols], 1)  # (N, 2n+1, n): eq. 22
    u = np.asarray(u, dtype=float)
    Xp = model.predict(X[..., :3], (u[:, None] if u.ndim == 2 else u) + X[..., 3:], dt)  # eq. 24
    x = unscented_mean(Xp, w.wm, (2,))  # eq. 25
    d = Xp - x[:, None, :]
    d[..., 2] = wrap(d[..., 2])
    return replace(st, x=x, P=symmetrize(_wsum_outer(w.wc, d, d)))


def _iukf_pose_mean(
    x: FloatArray,
    xi: FloatArray,
    K: FloatArray,
    nu: FloatArray,
    Pxz: FloatArray,
    Pinv: FloatArray | None,
    first: bool,
) -> FloatArray:
    """The pose mean after one (I)UKF pass: seed 000 eq. 29 on the first pass, then seed 001
    eq. 29 (DESIGN §4) ``x + K (ν − P_xzᵀ P⁻¹ (x − x_i))``."""
    if first:
        return x + (K @ nu[..., None])[..., 0]
    dx = x - xi
    dx[:, 2] = wrap(dx[:, 2])
    corr = np.swapaxes(Pxz, -1, -2) @ (Pinv @ dx[..., None])  # type: ignore[operator]
    return x + (K @ (nu[..., None] - corr))[..., 0]


def _pose_posterior(
    xi: FloatArray, P: FloatArray, K: FloatArray, Pvv: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The updated pose (heading wrapped) and ``P − K P_vv Kᵀ``, symmetrised."""
    xi = xi.copy()
    xi[:, 2] = wrap(xi[:, 2])
    return xi, symmetrize(P - K @ Pvv @ np.swapaxes(K, -1, -2))


def pose_update(
    x: FloatArray,
    P: FloatArray,
    mu: FloatArray,
    R: FloatArray,
    z: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int = 1,
    lm_root: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One (iterated) UKF update of pose means ``x (N, 3)``, covariances ``P (N, 3, 3)`` by one
    observation ``z (m,)`` of landmarks at ``mu (N, 2)`` with measurement covariance ``R (m, m)``
    (seed 000 eqs. 27-29; seed 001 eqs. 24-29 when ``iterations > 1``).

    With ``lm_root (N, 2, 2)``, a square root of the landmark covariance Σ, the sigma points are
    drawn jointly over ``[pose; landmark]`` with covariance ``blockdiag(P, Σ)`` (``n = 5``), so
    ``P_vv`` holds the landmark's uncertainty as well (``proposal_noise="landmark"``, seed 001
    eq. 23); without it, over the pose alone with the landmark at its mean (``"R"``).

    Returns ``(x⁺, P⁺, log N(ν_0; 0, P_vv,0))``, the last being the weight factor (eq. 37).
    A bearing-range sensor goes through :func:`_pose_update_br` (the same update in explicit
    algebra); any other sensor through the general code below.
    """
    if isinstance(sensor, BearingRangeSensor):
        A = _root(P, us.method, "UFastSLAM proposal: pose covariance")
        if lm_root is None:
            return _pose_update_br(x, P, A, mu, None, R, z, sensor, us.pose, iterations)
        lc = us.joint.gamma * np.swapaxes(lm_root, -1, -2)
        dl = np.concatenate([lc, -lc], 1)
        return _pose_update_br(x, P, A, mu, dl, R, z, sensor, us.joint, iterations)
    return _pose_update_general(x, P, mu, R, z, sensor, us, iterations, lm_root)


def _pose_update_general(
    x: FloatArray,
    P: FloatArray,
    mu: FloatArray,
    R: FloatArray,
    z: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int = 1,
    lm_root: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`pose_update` for any sensor model, on stacked sigma points (and the reference the
    bearing-range path is tested against)."""
    N = len(x)
    Pinv = None
    if us.method == "clip":  # one eigen-decomposition gives the root and the pseudo-inverse
        vals, vecs = np.linalg.eigh(symmetrize(P))
        vals = np.clip(vals, 0.0, None)
        A = vecs * np.sqrt(vals)[..., None, :]
        if iterations > 1:
            tol = 1e-12 * vals.max(-1, keepdims=True) + 1e-300
            inv = np.where(vals > tol, 1.0 / np.where(vals > tol, vals, 1.0), 0.0)
            Pinv = (vecs * inv[..., None, :]) @ np.swapaxes(vecs, -1, -2)
    else:
        A = matrix_sqrt(P, us.method, "UFastSLAM proposal: pose covariance")
        if iterations > 1:  # P may be singular with "cholesky-psd"
            Pinv = np.linalg.inv(P) if us.method == "cholesky" else np.linalg.pinv(P)
    if lm_root is None:
        w = us.pose
        cols = w.gamma * np.swapaxes(A, -1, -2)  # (N, 3, 3)
        cols_m = np.zeros((N, 3, 2))
    else:
        w = us.joint
        cols = np.zeros((N, 5, 3))
        cols_m = np.zeros((N, 5, 2))
        cols[:, :3] = w.gamma * np.swapaxes(A, -1, -2)
        cols_m[:, 3:] = w.gamma * np.swapaxes(lm_root, -1, -2)
    m0 = mu[:, None, :]
    M = np.concatenate([m0, m0 + cols_m, m0 - cols_m], 1)
    dX = np.concatenate([np.zeros((N, 1, 3)), cols, -cols], 1)
    xi = x
    logw = np.zeros(N)
    for it in range(iterations):  # IUKF iterations (a few), not a loop over particles
        X = xi[:, None, :] + dX  # eq. 22 around x_i
        zhat, dZ, Pzz = _z_stats(sensor.h(X, M), w, sensor)  # eq. 27
        Pxz = _wsum_outer(w.wc, dX, dZ)  # eq. 28
        Pvv = Pzz + R
        Pvv_inv = _inv_small(Pvv)
        K = Pxz @ Pvv_inv
        nu = sensor.residual(z, zhat)
        if it == 0:
            logw = _logpdf(nu, Pvv, Pvv_inv)
        xi = _iukf_pose_mean(x, xi, K, nu, Pxz, Pinv, first=it == 0)
    return (*_pose_posterior(xi, P, K, Pvv), logw)


#: joint sigma points [centre, pose ± (6), landmark ± (4)]: the heading of each (the landmark
#: points sit at the centre pose)
_JOINT_HEADING = np.array([0, 1, 2, 3, 4, 5, 6, 0, 0, 0, 0])


_TWO_PI = 2.0 * np.pi


def _wrap_residual(a: FloatArray) -> FloatArray:
    """``a`` wrapped to ``[−π, π]`` as ``a − 2π rint(a / 2π)`` (the same angle as
    :func:`~slamkit.geometry.wrap`, ±π aside; three times faster than its ``%``), for residuals
    that only enter squares and products."""
    return a - _TWO_PI * np.rint(a * (1.0 / _TWO_PI))


def _root(P: FloatArray, method: SqrtMethod, where: str) -> FloatArray:
    """A square root of covariances that are already symmetric (the filter symmetrises every
    covariance it produces)."""
    if method == "cholesky-psd":
        return cholesky_psd_fast(P, where=where)
    return matrix_sqrt(P, method, where)


def _pose_update_br(
    x: FloatArray,
    P: FloatArray,
    A: FloatArray,
    mu: FloatArray,
    dl: FloatArray | None,
    R: FloatArray,
    z: FloatArray,
    sensor: BearingRangeSensor,
    w: SigmaWeights,
    iterations: int,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`pose_update` for a bearing-range sensor in explicit small-matrix algebra: the same
    sigma points (reordered: centre, pose ±, landmark ±) and the same equations, written on the
    components of the 2 × 2 ``P_vv`` so that one update is a few dozen array operations.

    ``A (N, 3, 3)`` is a square root of ``P``; ``dl (N, 4, 2)`` the landmark sigma offsets
    ``±γ √Σ`` (joint points, ``w`` the 5-dimensional weights) or None (pose points only). With
    ``P_xz = A G``, ``G = γ w_c (Δζ⁺ − Δζ⁻)`` (3 × 2, one row per column of ``A``), the IUKF
    correction ``P_xzᵀ P⁻¹ (x − x_i)`` of seed 001 eq. 29 is ``−Gᵀ y_i`` where ``x_i = x + A y_i``:
    the iterate is carried as ``y`` and ``P`` is never inverted (equal to the pseudo-inverse form
    when ``P`` is singular: a zero column of ``A`` has a zero row of ``G``).
    """
    N = len(x)
    g, wm, wc = w.gamma, w.wm, w.wc
    gw = g * float(wc[1])
    C = g * np.swapaxes(A, -1, -2)  # row k: γ A_k
    dX = np.empty((N, 7, 3))
    dX[:, 0] = 0.0
    dX[:, 1:4] = C
    np.negative(C, out=dX[:, 4:7])
    offset = sensor.offset if sensor.offset.any() else None
    r00, r01, r11 = float(R[0, 0]), float(R[0, 1]), float(R[1, 1])
    y: FloatArray | None = None
    logw = np.zeros(N)
    a = b = d = det = Gr = Gb = np.zeros(0)
    Dx0 = Dy0 = th0 = np.zeros(0)
    for it in range(iterations):  # IUKF iterations (a few), not a loop over particles
        if y is not None and offset is None:  # the points moved rigidly by A y (no lever arm)
            shift = (A @ y[..., None])[..., 0]
            Dx, Dy = Dx0 - shift[:, 0:1], Dy0 - shift[:, 1:2]
            th = th0 + shift[:, 2:]
        else:
            xc = x if y is None else x + (A @ y[..., None])[..., 0]
            X = xc[:, None, :] + dX  # eq. 22 around x_i
            if offset is not None:
                X = compose(X, offset)  # sensor poses
            Dx, Dy = mu[:, 0:1] - X[..., 0], mu[:, 1:2] - X[..., 1]  # landmark − sensor
            th = X[..., 2]
            if dl is not None:
                Dx = np.concatenate([Dx, Dx[:, :1] + dl[..., 0]], 1)
                Dy = np.concatenate([Dy, Dy[:, :1] + dl[..., 1]], 1)
                th = th[:, _JOINT_HEADING]
            Dx0, Dy0, th0 = Dx, Dy, th
        r = np.hypot(Dx, Dy)  # eq. 27: ζ_i = h(χ_i)
        br = np.arctan2(Dy, Dx) - th
        rh = r @ wm
        bh = np.arctan2(np.sin(br) @ wm, np.cos(br) @ wm)  # bearing mean on the circle
        dr = r - rh[:, None]
        db = _wrap_residual(br - bh[:, None])
        a = (dr * dr) @ wc + r00  # P_vv = P_zz + R (eq. 27)
        b = (dr * db) @ wc + r01
        d = (db * db) @ wc + r11
        det = a * d - b * b
        Gr = gw * (dr[:, 1:4] - dr[:, 4:7])  # P_xz = A G (eq. 28)
        Gb = gw * (db[:, 1:4] - db[:, 4:7])
        er = z[0] - rh  # ν (+ Gᵀ y on later iterations, seed 001 eq. 29)
        eb = _wrap_residual(z[1] - bh)
        if y is not None:
            er = er + (Gr * y).sum(1)
            eb = eb + (Gb * y).sum(1)
        sr = (d * er - b * eb) / det  # P_vv⁻¹ e
        sb = (a * eb - b * er) / det
        if it == 0:
            logw = -0.5 * (er * sr + eb * sb + np.log(det) + 2.0 * LOG_2PI)
        y = Gr * sr[:, None] + Gb * sb[:, None]  # x_{i+1} = x + A y (eq. 29)
    assert y is not None
    xn = x + (A @ y[..., None])[..., 0]
    xn[:, 2] = wrap(xn[:, 2])
    Gir = (Gr * d[:, None] - Gb * b[:, None]) / det[:, None]  # G P_vv⁻¹
    Gib = (Gb * a[:, None] - Gr * b[:, None]) / det[:, None]
    H = Gir[:, :, None] * Gr[:, None, :] + Gib[:, :, None] * Gb[:, None, :]
    Pn = P - A @ H @ np.swapaxes(A, -1, -2)  # P − K P_vv Kᵀ (eq. 29)
    return xn, symmetrize(Pn), logw


def _c(a: ArrayLike) -> FloatArray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _w(a: ArrayLike) -> FloatArray:
    """A writable contiguous copy (small arrays: one compiled signature whatever their flags)."""
    return np.array(a, dtype=np.float64, order="C")


def _psd_roots(S: FloatArray, where: str) -> FloatArray:
    """The ``"cholesky-psd"`` roots of ``S (..., n, n)`` by :func:`~._ukf_kernels.psd_roots`
    (:func:`~slamkit.filtering.unscented.cholesky_psd_fast`'s semantics)."""
    shape = S.shape
    flat = _c(S).reshape(-1, shape[-1], shape[-1])
    out = np.empty_like(flat)
    bad = kern.psd_roots(flat, out, PSD_JITTER, PSD_PIVOT_TOL)
    if bad >= 0:
        idx = tuple(int(i) for i in np.unravel_index(bad, shape[:-2]))
        raise EstimatorError(f"{where}: matrix at index {idx} has non-finite entries")
    return out.reshape(shape)


def _proposal_kernel(
    st: UParticles,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: BearingRangeSensor,
    us: UnscentedSet,
    iterations: int,
    proposal_noise: ProposalNoise,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`proposal` (sequential, bearing-range) in the compiled kernel
    :func:`~._ukf_kernels.proposal_br`: the same updates as :func:`_pose_update_br` in the same
    order, one particle at a time."""
    N, J = len(st.x), len(cols)
    mu = _c(st.mu[:, cols])
    use_lm = proposal_noise == "landmark"
    if use_lm:  # Σ does not change during the proposal: roots once
        roots = _psd_roots(st.Sigma[:, cols], "landmark covariance")
        w = us.joint
    else:
        roots = np.zeros((N, J, 2, 2))
        w = us.pose
    offset = _w(sensor.offset)
    x, P, dlogw, bad, row = kern.proposal_br(
        _c(st.x), _c(st.P), mu, roots, use_lm, np.ascontiguousarray(st.seen[:, cols]), _c(z),
        _c(R), offset, bool(offset.any()), _w(w.wm), _w(w.wc), float(w.gamma), int(iterations),
        PSD_JITTER, PSD_PIVOT_TOL,
    )  # fmt: skip
    if bad >= 0:
        raise EstimatorError(
            f"UFastSLAM proposal: pose covariance of particle {bad} has non-finite entries "
            f"(before the update by row {row})"
        )
    return x, P, dlogw


def _landmark_update_kernel(
    x: FloatArray,
    mu: FloatArray,
    Sigma: FloatArray,
    z: FloatArray,
    R: FloatArray,
    sensor: BearingRangeSensor,
    us: UnscentedSet,
    iterations: int = 1,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`_landmark_update_br` in the compiled kernel :func:`~._ukf_kernels.landmark_update_br`."""
    w = us.lm
    offset = _w(sensor.offset)
    Sigma = _c(Sigma)
    mu_new, Sig_new, nu0, S0, bad = kern.landmark_update_br(
        _c(x), _c(mu), Sigma, _c(z), _c(R), offset, bool(offset.any()), _w(w.wm), _w(w.wc),
        float(w.gamma), int(iterations), PSD_JITTER, PSD_PIVOT_TOL,
    )  # fmt: skip
    if bad >= 0:
        idx = tuple(int(i) for i in np.unravel_index(bad, Sigma.shape[:2]))
        raise EstimatorError(f"landmark covariance: matrix at index {idx} has non-finite entries")
    return mu_new, Sig_new, nu0, S0


def sample_poses(x: FloatArray, P: FloatArray, normal: FloatArray, us: UnscentedSet) -> FloatArray:
    """Draw ``x ~ N(x, P)`` from standard normals ``(N, 3)`` (eq. 30)."""
    A = matrix_sqrt(P, us.method, "UFastSLAM sampling: pose covariance")
    out = x + (A @ normal[..., None])[..., 0]
    out[:, 2] = wrap(out[:, 2])
    return out


def landmark_update(
    x: FloatArray,
    mu: FloatArray,
    Sigma: FloatArray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int = 1,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(Iterated) UKF update of landmarks ``N(μ, Σ)`` ``(N, J, 2)`` seen from poses ``x (N, 3)``
    by measurements ``z (J, m)`` with covariance ``R (J, m, m)`` (seed 000 eqs. 31-35; seed 001
    eq. 30). Returns ``(μ⁺, Σ⁺, ν, S)``, the innovation and its covariance at the prior mean.
    A bearing-range sensor goes through :func:`_landmark_update_br` (the same in explicit
    algebra)."""
    if isinstance(sensor, BearingRangeSensor):
        if us.compiled:
            return _landmark_update_kernel(x, mu, Sigma, z, R, sensor, us, iterations)
        return _landmark_update_br(x, mu, Sigma, z, R, sensor, us, iterations)
    return _landmark_update_general(x, mu, Sigma, z, R, sensor, us, iterations)


def _landmark_update_br(
    x: FloatArray,
    mu: FloatArray,
    Sigma: FloatArray,
    z: FloatArray,
    R: FloatArray,
    sensor: BearingRangeSensor,
    us: UnscentedSet,
    iterations: int = 1,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`landmark_update` for a bearing-range sensor in explicit 2 × 2 algebra, as
    :func:`_pose_update_br`: with ``P_mz = B G`` (``B`` the root of Σ), the iterate of seed 001
    eq. 30 is carried as ``μ_i = μ + B y_i`` and Σ is never inverted."""
    w = us.lm
    wm, wc = w.wm, w.wc
    gw = w.gamma * float(wc[1])
    B = _root(Sigma, us.method, "landmark covariance")  # (N, J, 2, 2)
    C = w.gamma * np.swapaxes(B, -1, -2)  # row k: γ B_k
    dM = np.concatenate([C, -C], -2)  # (N, J, 4, 2): eq. 31 offsets
    sp = x if not sensor.offset.any() else compose(x, sensor.offset)
    s_xy, s_th = sp[:, None, :2], sp[:, None, None, 2]
    r00, r01, r11 = R[:, 0, 0], R[:, 0, 1], R[:, 1, 1]
    y: FloatArray | None = None
    nu0 = S0 = None
    a = b = d = det = Gr = Gb = np.zeros(0)
    for it in range(iterations):  # IUKF iterations (a few)
        mc = mu if y is None else mu + (B @ y[..., None])[..., 0]
        D0 = (mc - s_xy)[..., None, :]  # (N, J, 1, 2)
        D = np.concatenate([D0, D0 + dM], -2)  # (N, J, 5, 2)
        r = np.hypot(D[..., 0], D[..., 1])  # eq. 32
        br = np.arctan2(D[..., 1], D[..., 0]) - s_th
        rh = r @ wm
        bh = np.arctan2(np.sin(br) @ wm, np.cos(br) @ wm)
        dr = r - rh[..., None]
        db = _wrap_residual(br - bh[..., None])
        a = (dr * dr) @ wc + r00  # S = P_zz + R (eq. 33)
        b = (dr * db) @ wc + r01
        d = (db * db) @ wc + r11
        det = a * d - b * b
        Gr = gw * (dr[..., 1:3] - dr[..., 3:5])  # P_mz = B G (eq. 33)
        Gb = gw * (db[..., 1:3] - db[..., 3:5])
        er = z[:, 0] - rh
        eb = _wrap_residual(z[:, 1] - bh)
        if it == 0:
            nu0 = np.empty((*er.shape, 2))
            nu0[..., 0], nu0[..., 1] = er, eb
            S0 = np.empty((*er.shape, 2, 2))
            S0[..., 0, 0], S0[..., 1, 1] = a, d
            S0[..., 0, 1] = S0[..., 1, 0] = b
        if y is not None:  # seed 001 eq. 30: ν − P_mzᵀ Σ⁻¹ (μ − μ_i) = ν + Gᵀ y
            er = er + (Gr * y).sum(-1)
            eb = eb + (Gb * y).sum(-1)
        sr = (d * er - b * eb) / det
        sb = (a * eb - b * er) / det
        y = Gr * sr[..., None] + Gb * sb[..., None]  # μ_{i+1} = μ + B y (eq. 34)
    assert y is not None and nu0 is not None and S0 is not None
    mu_new = mu + (B @ y[..., None])[..., 0]
    Gir = (Gr * d[..., None] - Gb * b[..., None]) / det[..., None]  # G S⁻¹
    Gib = (Gb * a[..., None] - Gr * b[..., None]) / det[..., None]
    H = Gir[..., :, None] * Gr[..., None, :] + Gib[..., :, None] * Gb[..., None, :]
    Sig_new = symmetrize(Sigma - B @ H @ np.swapaxes(B, -1, -2))  # eq. 35
    return mu_new, Sig_new, nu0, S0


def _landmark_update_general(
    x: FloatArray,
    mu: FloatArray,
    Sigma: FloatArray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int = 1,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`landmark_update` for any sensor model, on stacked sigma points."""
    w = us.lm
    cols = w.gamma * np.swapaxes(matrix_sqrt(Sigma, us.method, "landmark covariance"), -1, -2)
    pose = x[:, None, None, :]
    Sinv_prior = _inv_small(Sigma) if iterations > 1 else None
    mi = mu
    nu0 = S0 = None
    for it in range(iterations):
        m0 = mi[..., None, :]
        chi = np.concatenate([m0, m0 + cols, m0 - cols], -2)  # eq. 31: (N, J, 5, 2)
        zhat, dZ, Pzz = _z_stats(sensor.h(pose, chi), w, sensor)  # eq. 32
        dM = np.concatenate([np.zeros_like(m0), cols, -cols], -2)
        Pmz = _wsum_outer(w.wc, dM, dZ)  # eq. 33
        S = Pzz + R[None]
        S_inv = _inv_small(S)
        K = Pmz @ S_inv
        nu = sensor.residual(z[None], zhat)
        if it == 0:
            nu0, S0 = nu, S
            mi = mu + (K @ nu[..., None])[..., 0]  # eq. 34
        else:  # seed 001 eq. 30
            corr = np.swapaxes(Pmz, -1, -2) @ (Sinv_prior @ (mu - mi)[..., None])  # type: ignore[operator]
            mi = mu + (K @ (nu[..., None] - corr))[..., 0]
    Sig_new = symmetrize(Sigma - K @ S @ np.swapaxes(K, -1, -2))  # eq. 35
    assert nu0 is not None and S0 is not None
    return mi, Sig_new, nu0, S0


def init_landmarks(
    x: FloatArray, z: FloatArray, R: FloatArray, sensor: BearingRangeSensor, us: UnscentedSet
) -> tuple[FloatArray, FloatArray]:
    """Landmarks from measurements ``z (J, 2)``, ``R (J, 2, 2)`` at poses ``x (N, 3)`` through the
    inverse model (seed 000 eq. 36): means and covariances ``(N, J, 2)``, ``(N, J, 2, 2)``."""
    w = us.lm
    cols = w.gamma * np.swapaxes(matrix_sqrt(R, us.method, "measurement covariance R"), -1, -2)
    z0 = z[:, None, :]
    psi = np.concatenate([z0, z0 + cols, z0 - cols], 1)  # (J, 5, 2)
    M = sensor.inverse(x[:, None, None, :], psi[None])  # (N, J, 5, 2)
    mean = np.einsum("s,...sd->...d", w.wm, M)
    d = M - mean[..., None, :]
    return mean, symmetrize(_wsum_outer(w.wc, d, d))


@dataclass(frozen=True)
class StepInnovations:
    """What the landmark updates of one step saw, per batch: slots, rows, ``ν (N, J, m)``,
    ``S (N, J, m, m)`` and which particles had each landmark ``(N, J)``."""

    rows: list[np.ndarray] = field(default_factory=list)
    nu: list[FloatArray] = field(default_factory=list)
    S: list[FloatArray] = field(default_factory=list)
    had: list[np.ndarray] = field(default_factory=list)


def pose_update_joint(
    x: FloatArray,
    P: FloatArray,
    mu: FloatArray,
    Sigma: FloatArray,
    has: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int = 1,
    proposal_noise: ProposalNoise = "landmark",
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One (iterated) UKF pose update by the stacked observations ``z (J, m)`` of ``J`` distinct
    landmarks ``N(μ, Σ)`` ``(N, J, 2)`` at once (``proposal_mode="joint"``): pose sigma points,
    ``ẑ`` of all ``J``, ``P_vv = P_zz + blockdiag(R_v,j)`` with ``R_v,j`` the landmark-marginalised
    covariance of each (or ``R``). For a linear model this equals the sequential updates exactly;
    it costs one ``Jm × Jm`` solve instead of ``J`` small updates. Rows a particle has not mapped
    (``has`` false) get zero innovation, cross-covariance and unit noise, and do not count in the
    weight. Returns ``(x⁺, P⁺, Δ log w)``."""
    N, J = has.shape
    m = sensor.dim
    vals, vecs = np.linalg.eigh(symmetrize(P))
    vals = np.clip(vals, 0.0, None)
    if us.method == "cholesky":
        A = matrix_sqrt(P, "cholesky", "UFastSLAM proposal: pose covariance")
    else:
        A = vecs * np.sqrt(vals)[..., None, :]
    Pinv = None
    if iterations > 1:
        tol = 1e-12 * vals.max(-1, keepdims=True) + 1e-300
        inv = np.where(vals > tol, 1.0 / np.where(vals > tol, vals, 1.0), 0.0)
        Pinv = (vecs * inv[..., None, :]) @ np.swapaxes(vecs, -1, -2)
    w = us.pose
    cols = w.gamma * np.swapaxes(A, -1, -2)
    dX = np.concatenate([np.zeros((N, 1, 3)), cols, -cols], 1)  # (N, 7, 3)
    if proposal_noise == "landmark":
        wl = us.lm
        lc = wl.gamma * np.swapaxes(matrix_sqrt(Sigma, us.method, "landmark covariance"), -1, -2)
        m0 = mu[..., None, :]
        chi = np.concatenate([m0, m0 + lc, m0 - lc], -2)  # (N, J, 5, 2)
        _, _, Plm = _z_stats(sensor.h(x[:, None, None, :], chi), wl, sensor)
        noise = Plm + R[None]  # (N, J, m, m)
    else:
        noise = np.broadcast_to(R[None], (N, J, m, m))
    noise = np.where(has[..., None, None], noise, np.eye(m))
    Rb5 = np.zeros((N, J, m, J, m))
    Rb5[:, np.arange(J), :, np.arange(J), :] = np.moveaxis(noise, 1, 0)
    Rb = Rb5.reshape(N, J * m, J * m)
    rows = np.repeat(has, m, axis=1)  # (N, J m)
    xi = x
    logw = np.zeros(N)
    for it in range(iterations):  # IUKF iterations (a few), not a loop over particles
        X = xi[:, None, :] + dX
        Z = sensor.h(X[:, :, None, :], mu[:, None])  # (N, 7, J, m)
        zhat = unscented_mean(np.moveaxis(Z, 1, 2), w.wm, _zdims(sensor))  # (N, J, m)
        dZ = sensor.residual(Z, zhat[:, None]).reshape(N, 2 * 3 + 1, J * m) * rows[:, None, :]
        Pzz = _wsum_outer(w.wc, dZ, dZ)
        Pxz = _wsum_outer(w.wc, dX, dZ)  # (N, 3, J m)
        Pvv = symmetrize(Pzz + Rb)
        K = np.swapaxes(np.linalg.solve(Pvv, np.swapaxes(Pxz, -1, -2)), -1, -2)
        nu = sensor.residual(z[None], zhat).reshape(N, J * m) * rows
        if it == 0:
            logw = gaussian_logpdf(nu, Pvv) + 0.5 * (~rows).sum(1) * LOG_2PI
        xi = _iukf_pose_mean(x, xi, K, nu, Pxz, Pinv, first=it == 0)
    return (*_pose_posterior(xi, P, K, Pvv), logw)


def proposal(
    st: UParticles,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int,
    proposal_noise: ProposalNoise,
    mode: ProposalMode = "sequential",
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """UKF pose updates over the step's observations of mapped landmarks: one after the other
    (``"sequential"``, eqs. 27-29, "repeated per observed landmark") or stacked per batch of
    distinct landmarks (``"joint"``, :func:`pose_update_joint`). Returns ``(x, P, Δ log w)``."""
    x, P = st.x, st.P
    dlogw = np.zeros(len(x))
    if mode == "joint":
        for b in unique_batches(cols):
            c = cols[b]
            has = st.seen[:, c]
            if not has.any():
                continue
            xn, Pn, lw = pose_update_joint(x, P, st.mu[:, c], st.Sigma[:, c], has, z[b], R[b],
                                           sensor, us, iterations, proposal_noise)  # fmt: skip
            anyh = np.asarray(has.any(1))
            x = np.where(anyh[:, None], xn, x)
            P = np.where(anyh[:, None, None], Pn, P)
            dlogw = dlogw + np.where(anyh, lw, 0.0)
        return x, P, dlogw
    fast = isinstance(sensor, BearingRangeSensor)
    if fast and us.compiled:
        assert isinstance(sensor, BearingRangeSensor)
        return _proposal_kernel(st, cols, z, R, sensor, us, iterations, proposal_noise)
    roots = None
    if proposal_noise == "landmark":  # Σ does not change during the proposal: roots once
        roots = _root(st.Sigma[:, cols], us.method, "landmark covariance")
    if fast and roots is not None:  # landmark sigma offsets ±γ √Σ of every row at once
        lc = us.joint.gamma * np.swapaxes(roots, -1, -2)  # (N, J, 2, 2)
        dl_all = np.concatenate([lc, -lc], 2)  # (N, J, 4, 2)
    seen = st.seen[:, cols]
    every = np.asarray(seen.all(0))
    for j, c in enumerate(cols.tolist()):  # the observations of one step, in order
        has = seen[:, j]
        if not every[j] and not has.any():
            continue
        mu = st.mu[:, c]
        if fast:
            assert isinstance(sensor, BearingRangeSensor)
            A = _root(P, us.method, "UFastSLAM proposal: pose covariance")
            if roots is None:
                xn, Pn, lw = _pose_update_br(x, P, A, mu, None, R[j], z[j], sensor, us.pose,
                                             iterations)  # fmt: skip
            else:
                xn, Pn, lw = _pose_update_br(x, P, A, mu, dl_all[:, j], R[j], z[j], sensor,
                                             us.joint, iterations)  # fmt: skip
        else:
            lm_root = None if roots is None else roots[:, j]
            xn, Pn, lw = pose_update(x, P, mu, R[j], z[j], sensor, us, iterations, lm_root)
        if every[j]:  # every particle has the landmark: no masking
            x, P, dlogw = xn, Pn, dlogw + lw
        else:
            x = np.where(has[:, None], xn, x)
            P = np.where(has[:, None, None], Pn, P)
            dlogw = dlogw + np.where(has, lw, 0.0)
    return x, P, dlogw


def observe_landmarks(
    st: UParticles,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int,
) -> tuple[UParticles, StepInnovations]:
    """Update the mapped landmarks observed (eqs. 31-35) and initialise the new ones (eq. 36) at
    the particles' (sampled) poses ``st.x``, in batches of distinct landmarks."""
    inn = StepInnovations()
    for b in unique_batches(cols):
        c, zb, Rb = cols[b], z[b], R[b]
        had = st.seen[:, c]  # (N, J)
        mu, Sig = st.mu.copy(), st.Sigma.copy()
        every = bool(had.all())
        if every or had.any():
            m_new, S_new, nu, S = landmark_update(
                st.x, st.mu[:, c], st.Sigma[:, c], zb, Rb, sensor, us, iterations
            )
            if every:  # no masking needed
                mu[:, c], Sig[:, c] = m_new, S_new
            else:
                mu[:, c] = np.where(had[..., None], m_new, st.mu[:, c])
                Sig[:, c] = np.where(had[..., None, None], S_new, st.Sigma[:, c])
            inn.rows.append(b)
            inn.nu.append(nu)
            inn.S.append(S)
            inn.had.append(had)
        seen = st.seen
        if isinstance(sensor, BearingRangeSensor) and not every:
            m0, S0 = init_landmarks(st.x, zb, Rb, sensor, us)
            mu[:, c] = np.where(had[..., None], mu[:, c], m0)
            Sig[:, c] = np.where(had[..., None, None], Sig[:, c], S0)
            seen = st.seen.copy()
            seen[:, c] = True
        st = replace(st, mu=mu, Sigma=Sig, seen=seen)
    return st, inn


def ufastslam_step(
    st: UParticles,
    model: MotionModel,
    sensor: SensorModel,
    u: ArrayLike,
    Q_root: FloatArray,
    dt: float,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    us: UnscentedSet,
    normal: FloatArray,
    iterations_path: int = 1,
    iterations_landmark: int = 1,
    proposal_noise: ProposalNoise = "landmark",
    proposal_mode: ProposalMode = "sequential",
) -> UParticles:
    """One UFastSLAM/IUFastSLAM step without resampling: predict; with observations, propose,
    sample (``normal (N, 3)`` standard normals), weight and update the map."""
    st = predict(st, model, u, Q_root, dt, us)
    if len(cols) == 0:
        return st
    st, _ = ufastslam_correct(st, cols, z, R, sensor, us, normal, iterations_path,
                              iterations_landmark, proposal_noise, proposal_mode)  # fmt: skip
    return st


def ufastslam_correct(
    st: UParticles,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    normal: FloatArray,
    iterations_path: int = 1,
    iterations_landmark: int = 1,
    proposal_noise: ProposalNoise = "landmark",
    proposal_mode: ProposalMode = "sequential",
) -> tuple[UParticles, StepInnovations]:
    """The update half of a step on predicted particles: UKF proposal over the mapped landmarks
    ``cols`` (eqs. 27-29), sampling (eq. 30, ``normal (N, 3)``), weight (eq. 37), landmark update
    and initialisation (eqs. 31-36)."""
    x, P, dlogw = proposal(st, cols, z, R, sensor, us, iterations_path, proposal_noise,
                           proposal_mode)  # fmt: skip
    xs = sample_poses(x, P, normal, us)
    st = replace(st, x=xs, P=np.zeros_like(P), log_w=st.log_w + dlogw)
    return observe_landmarks(st, cols, z, R, sensor, us, iterations_landmark)


# ----------------------------------------------------------------------------- unknown association


Correct = Callable[[UParticles, np.ndarray, FloatArray, FloatArray],
                   tuple[UParticles, StepInnovations]]  # fmt: skip


@dataclass(frozen=True)
class MLStepResult:
    """Result of :func:`ml_step`: the particles (not resampled), the landmark id every row went to
    in every particle ``(N, M)`` (−2 rejected), the association among the slots before the step
    ``(N, M)`` (slot, NEW or REJECT), the next free landmark id and the landmark-update
    innovations of the gathered rows (for Hf SLAM's adaptation)."""

    particles: UParticles
    rows: np.ndarray
    assoc: np.ndarray
    next_id: int
    innovations: StepInnovations


def ml_gate(
    st: UParticles, z: FloatArray, R: FloatArray, sensor: BearingRangeSensor,
    accept_scale: float = 1.0,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray | None]:  # fmt: skip
    """Individual compatibility of rows ``z (M, 2)`` with every particle's landmarks, at the
    predicted pose mean ``st.x`` with its UKF covariance ``st.P``.

    The gate is *linearised* (stated choice): ``S = H_x P H_xᵀ + H_m Σ H_mᵀ + R`` at the means,
    as FastSLAM 2.0's and the EKF's; the sigma-point ``P_vv`` of eq. 27 per candidate would cost
    ``2n+1`` sensor evaluations for each of the ``N × L`` pairs at every step, and the gate only
    ranks candidates (the chosen rows then go through the unscented updates). Empty slots are
    parked far away. Returns ``ẑ (N, L, 2)``, ``D² (N, M, L)``, ``log det 2πS (N, M, L)`` and,
    when ``accept_scale ≠ 1``, the acceptance test's D² with ``accept_scale² R`` (else None).
    """
    lm = np.where(st.seen[..., None], st.mu, st.x[:, None, :2] + np.array([1e6, 0.0]))
    z_hat, _, _, C = da.predict(sensor, st.x, lm, st.P, st.Sigma)  # (N, L, 2), (N, L, 2, 2)
    D2, logdet = da.mahalanobis2(z, z_hat, C[:, None] + R[None, :, None])
    D2a = None if accept_scale == 1.0 else (
        da.mahalanobis2(z, z_hat, C[:, None] + accept_scale**2 * R[None, :, None])[0])  # fmt: skip
    return z_hat, D2, logdet, D2a


def ml_step(
    st: UParticles,
    z: FloatArray,
    R: FloatArray,
    sensor: BearingRangeSensor,
    correct: Correct,
    *,
    next_id: int,
    accept_prob: float = 0.999,
    new_prob: float = 0.99999,
    accept_scale: float = 1.0,
    max_range: float | None = None,
    fov: float = float(np.pi),
    prune: bool = True,
    descriptors: FloatArray | None = None,
    descriptor_sigma: float | None = None,
    descriptor_new: bool = True,
) -> MLStepResult:
    """The update half of a step with per-particle maximum-likelihood association (Montemerlo 2003
    §4.3; seed 000 §2.3 for the updates), vectorised over particles.

    With ``descriptor_sigma`` (``st`` then carries ``desc_sum``/``desc_n``) the rows'
    ``descriptors (M,)`` enter each pair's test, likelihood and weight, and a new row's ``p₀``,
    as in :func:`slamkit.filtering.fastslam.fastslam_step_ml`
    (:func:`~slamkit.association.ml_with_descriptor`).

    ``st`` are predicted particles (:func:`predict`) with ``counts`` and ``ids``. Per particle,
    each row ``z_j`` goes to ``argmax_l log N(z_j; ẑ_l, S_l)`` inside the acceptance gate
    (:func:`ml_gate`, exclusive within the scan, :func:`~slamkit.association.ml_per_particle`);
    rows beyond ``max_range`` are rejected. The paired landmarks are gathered per particle into
    ``M`` slots (``take_along_axis``) and ``correct`` (UFastSLAM's :func:`ufastslam_correct` or Hf
    SLAM's) runs on them exactly as with known ids: unpaired rows are "not mapped" there, so they
    neither move the proposal nor weigh the particle, and get an eq. 36 initialisation at the
    sampled pose. Then: a NEW row weighs the particle by Montemerlo's ``p₀``, the density at the
    new-landmark gate, ``log p₀ = −½ (χ²_new + log det 2πR)``, and its landmark goes into a free
    slot (capacity doubles when short); a rejected (ambiguous) row weighs it by its best
    candidate's likelihood; the updated landmarks are scattered back; counters (+1 paired, −1
    predicted visible and not paired, removed below 0; Montemerlo 2003 §4.3.4) when ``prune`` and
    ``max_range`` are set.
    """
    if st.counts is None or st.ids is None:
        raise EstimatorError("UFastSLAM ml_step: the particle set has no counters/ids")
    L = st.seen.shape[1]
    M = len(z)
    valid = st.seen
    z_hat, D2, logdet, D2a = ml_gate(st, z, R, sensor, accept_scale)
    scan = da.ml_scan(D2, logdet, D2a, R, valid, accept_prob, new_prob, descriptors=descriptors,
                      desc_sum=st.desc_sum, desc_n=st.desc_n, descriptor_sigma=descriptor_sigma,
                      descriptor_new=descriptor_new, who="UFastSLAM ml_step")  # fmt: skip
    assoc, D2, logdet, log_p0, cue = scan.assoc, scan.D2, scan.logdet, scan.log_p0, scan.cue
    far = np.zeros(M, bool) if max_range is None else z[:, 0] > max_range
    assoc[:, far] = da.REJECT
    ll = np.where(valid[:, None, :], -0.5 * (D2 + logdet), -np.inf)
    mapped = assoc >= 0
    cols = np.maximum(assoc, 0)
    mu_g = np.take_along_axis(st.mu, cols[..., None], 1)  # (N, M, 2)
    Sig_g = np.take_along_axis(st.Sigma, cols[..., None, None], 1)
    filler = sensor.inverse(st.x[:, None, :], z[None])  # finite stand-ins for unpaired rows
    mu_g = np.where(mapped[..., None], mu_g, filler)
    Sig_g = np.where(mapped[..., None, None], Sig_g, np.eye(2))
    g = UParticles(st.x, st.P, mu_g, Sig_g, mapped, st.log_w)
    g, inn = correct(g, np.arange(M), z, R)
    best = ll.max(-1)  # finite for every REJECT row that is not beyond max_range
    rej = (assoc == da.REJECT) & ~far[None]
    extra = np.where(assoc == da.NEW, log_p0[None], np.where(rej, best, 0.0))
    if cue is not None:  # a paired row's weight: its descriptor's likelihood too
        extra = extra + cue.paired(assoc)
    log_w = g.log_w + extra.sum(1)
    assert st.counts is not None and st.ids is not None
    pl = da.scatter_paired(st.mu, st.Sigma, st.seen, st.counts, st.ids, assoc, g.mu, g.Sigma,
                           prune=prune, z_hat=z_hat, valid=valid, max_range=max_range, fov=fov)  # fmt: skip
    rows = pl.rows
    desc_sum, desc_n = st.desc_sum, st.desc_n
    if cue is not None:
        assert desc_sum is not None and desc_n is not None and descriptors is not None
        desc_sum, desc_n = da.descriptors_after_step(desc_sum, desc_n, assoc, descriptors)
    out = UParticles(g.x, g.P, pl.mu, pl.Sigma, pl.seen, log_w, pl.counts, pl.ids, st.bias,
                     desc_sum, desc_n)  # fmt: skip
    is_new = assoc == da.NEW
    short = int((is_new.sum(1) - (~pl.seen).sum(1)).max())
    if short > 0:
        out = out.add_slots(max(L, short))
    assert out.counts is not None and out.ids is not None
    n_i, m_i, slot, next_id = da.place_new_landmarks(out.seen, out.counts, out.ids, rows, is_new,
                                                     next_id)  # fmt: skip
    # eq. 36 at the sampled pose (in ``correct``)
    out.mu[n_i, slot] = g.mu[n_i, m_i]
    out.Sigma[n_i, slot] = g.Sigma[n_i, m_i]
    if out.desc_sum is not None and out.desc_n is not None and descriptors is not None:
        da.place_new_descriptors(out.desc_sum, out.desc_n, n_i, slot, descriptors[m_i])
    return MLStepResult(out, rows, assoc, next_id, inn)


def pose_mean_cov(st: UParticles) -> tuple[FloatArray, FloatArray]:
    """Weighted mean pose (heading circular) and the mixture covariance
    ``Σ w_i (P_i + (x_i − x̄)(x_i − x̄)ᵀ)``."""
    lw = normalize_log_weights(st.log_w)
    w = np.exp(lw)
    mean = np.empty(3)
    mean[:2] = w @ st.x[:, :2]
    mean[2] = circular_mean(st.x[:, 2], w)
    d = st.x - mean
    d[:, 2] = wrap(d[:, 2])
    cov = (w[:, None] * d).T @ d + np.einsum("n,nij->ij", w, st.P)
    return mean, symmetrize(cov)


def landmark_mean_cov(st: UParticles) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Weighted landmark means ``(L, 2)``, mixture covariances ``(L, 2, 2)``, seen by any."""
    w = np.exp(normalize_log_weights(st.log_w))
    mean = np.einsum("n,nlk->lk", w, st.mu)
    d = st.mu - mean[None]
    cov = np.einsum("n,nlij->lij", w, st.Sigma) + np.einsum("n,nli,nlj->lij", w, d, d)
    return mean, symmetrize(cov), np.asarray(st.seen.any(0))


# ----------------------------------------------------------------------------- runner


@dataclass
class _Beacon:
    points: FloatArray
    log_w: FloatArray
    updates: int


@dataclass
class UFastSLAMRunner:
    """Online UFastSLAM/IUFastSLAM: :meth:`step` per control with the measurements at the new
    pose. Subclasses (Hf SLAM) override :meth:`update`."""

    motion: MotionModel
    sensor: SensorModel
    config: UFastSLAMConfig
    rng: np.random.Generator
    particles: UParticles
    us: UnscentedSet
    index: dict[int, int] = field(default_factory=dict)
    resample_count: int = 0
    k: int = 0
    beacons: dict[int, _Beacon] = field(default_factory=dict)
    #: unknown association: next landmark id, sensor range (gating and pruning)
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
        config: UFastSLAMConfig,
        rng: np.random.Generator,
        landmark_ids: list[int] | None = None,
        P0: ArrayLike | None = None,
        *,
        unknown: bool = False,
        capacity: int = 16,
    ) -> UFastSLAMRunner:
        """``unknown=True``: maps per particle for :meth:`step_unknown` (``capacity`` initial
        landmark slots, counters and ids)."""
        if config.particles < 1:
            raise EstimatorError(f"UFastSLAM needs at least one particle, got {config.particles}")
        if config.iterations < 1:
            raise EstimatorError(f"UFastSLAM: iterations must be ≥ 1, got {config.iterations}")
        ids = list(landmark_ids or [])
        us = UnscentedSet.create(
            motion.control_dim, config.alpha, config.beta, config.kappa, config.sqrt_method,
            config.backend,
        )  # fmt: skip
        n = config.particles
        st = UParticles.initial(x0, n, capacity if unknown else max(len(ids), 1), P0)
        if config.walks_bias:
            st = replace(st, bias=initial_control_bias(config.control_bias_sigmas, n,
                                                       motion.control_dim, "UFastSLAM"))  # fmt: skip
        if unknown:
            st = replace(st, counts=np.zeros((n, capacity), np.int64),
                         ids=np.full((n, capacity), -1, np.int64))  # fmt: skip
            if config.assoc_descriptor_sigma is not None:
                st = replace(st, desc_sum=np.zeros((n, capacity)),
                             desc_n=np.zeros((n, capacity), np.int64))  # fmt: skip
            return cls(motion, sensor, config, rng, st, us)
        return cls(motion, sensor, config, rng, st, us, {lid: i for i, lid in enumerate(ids)})

    def walk(self, u: ArrayLike, dt: float) -> ArrayLike:
        """The controls of this step: ``u``, or with a control offset ``u + b`` per particle
        after the offset's step (random walk or Gauss-Markov; its normals drawn first in the
        step)."""
        st = self.particles
        if not self.config.walks_bias:
            return u
        assert st.bias is not None, "the particles lost their control offsets"
        normal = self.rng.standard_normal(st.bias.shape)
        cfg = self.config
        b, u = walk_control_bias(st.bias, u, dt, cfg.control_bias_sigmas or (), normal,
                                 cfg.control_bias_tau)  # fmt: skip
        self.particles = replace(st, bias=b)
        return u

    @property
    def iterations_path(self) -> int:
        c = self.config
        return c.iterations if c.iterate in ("both", "path") else 1

    @property
    def iterations_landmark(self) -> int:
        c = self.config
        return c.iterations if c.iterate in ("both", "landmark") else 1

    def slot(self, lid: int) -> int:
        if lid < 0:
            raise EstimatorError(
                "UFastSLAM with association='known' needs known data association; got "
                f"landmark id -1 at step {self.k} (set association='ml')"
            )
        if lid not in self.index:
            L = self.particles.mu.shape[1]
            if len(self.index) >= L:
                self.particles = self.particles.add_slots(L)
            self.index[lid] = len(self.index)
        return self.index[lid]

    def update(
        self, u: ArrayLike, Q_root: FloatArray, dt: float, cols: np.ndarray, z: FloatArray,
        R: FloatArray,
    ) -> UParticles:  # fmt: skip
        """The filter's step without resampling (UFastSLAM; Hf SLAM overrides)."""
        normal = self.rng.standard_normal((len(self.particles.x), 3))
        return ufastslam_step(
            self.particles, self.motion, self.sensor, u, Q_root, dt, cols, z, R, self.us,
            normal, self.iterations_path, self.iterations_landmark, self.config.proposal_noise,
            self.config.proposal_mode,
        )  # fmt: skip

    def prepare_R(self, R: FloatArray) -> FloatArray:
        """The measurement covariance the step uses (UFastSLAM: the log's; Hf SLAM: adapted)."""
        return R

    def after_step(self) -> None:
        """Hook at the end of every step (Hf SLAM records its R)."""

    def correct(
        self, st: UParticles, cols: np.ndarray, z: FloatArray, R: FloatArray
    ) -> tuple[UParticles, StepInnovations]:
        """The update half of a step on predicted particles (:func:`ufastslam_correct`)."""
        normal = self.rng.standard_normal((len(st.x), 3))
        return ufastslam_correct(
            st, cols, z, R, self.sensor, self.us, normal, self.iterations_path,
            self.iterations_landmark, self.config.proposal_noise, self.config.proposal_mode,
        )  # fmt: skip

    def step_unknown(
        self, u: ArrayLike, Q_root: FloatArray, dt: float, z: FloatArray, R: FloatArray,
        descriptors: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:  # fmt: skip
        """:meth:`step` with per-particle ML association (:func:`ml_step`); returns the pose
        estimate and the landmark id of every row in every particle ``(N, M)`` (before
        resampling; :attr:`last_resample` maps the new particles to these rows).
        ``descriptors (M,)``: the rows' descriptors, with ``assoc_descriptor_sigma``."""
        self.k += 1
        cfg = self.config
        u = self.walk(u, dt)
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        R = self.prepare_R(np.asarray(R, dtype=float).reshape(len(z), 2, 2))
        try:
            st = predict(self.particles, self.motion, u, Q_root, dt, self.us)
            rows = np.zeros((len(st.x), 0), np.int64)
            if len(z):
                assert isinstance(self.sensor, BearingRangeSensor)
                res = ml_step(
                    st, z, R, self.sensor, self.correct, next_id=self.next_id,
                    accept_prob=cfg.assoc_accept_prob, new_prob=cfg.assoc_new_prob,
                    accept_scale=cfg.assoc_accept_scale, max_range=self.max_range,
                    fov=cfg.assoc_fov, prune=cfg.assoc_prune, descriptors=descriptors,
                    descriptor_sigma=cfg.assoc_descriptor_sigma,
                    descriptor_new=cfg.assoc_descriptor_new,
                )  # fmt: skip
                st, rows, self.next_id = res.particles, res.rows, res.next_id
        except EstimatorError as exc:
            raise EstimatorError(f"{type(self).__name__} at step {self.k}: {exc}") from None
        self.particles = st
        self.after_step()
        mean, cov = self.finish(resample_now=len(z) > 0)
        return mean, cov, rows

    def step(
        self, u: ArrayLike, Q_root: FloatArray, dt: float, ids: ArrayLike, z: FloatArray,
        R: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
        """Predict, update with ``z (J, m)`` of landmarks ``ids`` and resample if needed; returns
        the pose estimate (weighted mean, covariance) before resampling."""
        self.k += 1
        u = self.walk(u, dt)
        ids = np.asarray(ids, dtype=np.int64)
        cols = np.array([self.slot(int(i)) for i in ids], dtype=np.int64)
        if isinstance(self.sensor, RangeSensor) and len(cols):
            keep = self._range_only_init(cols, z, R, u, dt)
            cols, z, R = cols[keep], z[keep], R[keep]
        try:
            self.particles = self.update(u, Q_root, dt, cols, z, R)
        except EstimatorError as exc:
            raise EstimatorError(f"{type(self).__name__} at step {self.k}: {exc}") from None
        return self.finish(resample_now=len(cols) > 0)

    def _range_only_init(
        self, cols: np.ndarray, z: FloatArray, R: FloatArray, u: ArrayLike, dt: float
    ) -> np.ndarray:
        """Shared beacon filters for range-only data (as FastSLAM's); returns the rows the
        landmark filters process."""
        cfg = self.config
        st = self.particles
        keep = np.ones(len(cols), dtype=bool)
        mean_pose, _ = pose_mean_cov(replace(st, x=self.motion.predict(st.x, u, dt)))
        s = self.sensor.sensor_pose(mean_pose)[:2]
        for j, c in enumerate(cols.tolist()):  # a few measurements per step
            if st.seen[:, c].all():
                continue
            keep[j] = False
            r, var = float(z[j, 0]), float(R[j, 0, 0])
            bf = self.beacons.get(c)
            if bf is None:
                pts, lw = ring_init(s, r, np.sqrt(var), cfg.beacon_particles, self.rng)
                self.beacons[c] = _Beacon(pts, lw, 1)
                continue
            if bf.updates >= cfg.beacon_min_updates and beacon_converged(
                bf.points, bf.log_w, cfg.beacon_alpha, cfg.beacon_separation
            ):
                m, cov = weighted_mean_cov(bf.points, bf.log_w, axis=0)
                mu, Sig, seen = st.mu.copy(), st.Sigma.copy(), st.seen.copy()
                mu[:, c] = st.x[:, :2] + (m - mean_pose[:2])
                Sig[:, c] = cov
                seen[:, c] = True
                st = replace(st, mu=mu, Sigma=Sig, seen=seen)
                self.particles = st
                del self.beacons[c]
                keep[j] = True
                continue
            lw, _ = update_ranges(bf.points, bf.log_w, s, r, var)
            pts, lw = resample_regularized(
                bf.points, lw, cfg.beacon_resample_threshold, cfg.beacon_jitter, self.rng
            )
            self.beacons[c] = _Beacon(pts, lw, bf.updates + 1)
        return keep

    def finish(self, resample_now: bool = True) -> tuple[FloatArray, FloatArray]:
        """Normalise the weights, read out the pose, resample if ``N_eff`` is low (only after an
        observation: between observations the particles carry their predicted ``P``)."""
        st = replace(self.particles, log_w=normalize_log_weights(self.particles.log_w))
        mean, cov = pose_mean_cov(st)
        n = len(st.x)
        self.last_log_w = st.log_w
        self.last_resample = None
        if st.bias is not None:
            self.bias_means.append(np.exp(st.log_w) @ st.bias)
        if resample_now and effective_sample_size(st.log_w) < self.config.resample_threshold * n:
            idx = resample(self.config.resampling, np.exp(st.log_w), self.rng)
            st = st.take(idx)
            self.resample_count += 1
            self.last_resample = idx
        self.particles = st
        return mean, cov


def prepare(
    log: Log, config: UFastSLAMConfig
) -> tuple[SensorModel, FloatArray, FloatArray, FloatArray]:
    """Sensor, square roots of Q per step ``(K, c, c)``, measurements ``(M, m)`` and R
    ``(M, m, m)`` of a log with the config's overrides."""
    Q, R = noise_overrides(log, config.control_sigmas, config.range_sigma, config.bearing_sigma)
    R = R * config.meas_cov_scale
    meas = log.measurements
    ro = meas.range_only
    if len(meas) and ro.any() and not ro.all():
        raise EstimatorError(
            f"UFastSLAM on '{log.name}': mixed range-only and bearing-range measurements are "
            "not supported"
        )
    sensor: SensorModel
    if len(meas) and ro.all():
        sensor = RangeSensor(log.sensor_offset)
        zall = meas.range[:, None]
        R = R[:, :1, :1]
    else:
        sensor = BearingRangeSensor(log.sensor_offset)
        zall = np.column_stack([meas.range, meas.bearing])
    # Q is one matrix per step; take roots only of the distinct ones.
    if (Q[:1] == Q).all():
        Qr = np.broadcast_to(matrix_sqrt(Q[0], config.sqrt_method, "control noise Q"), Q.shape)
    else:
        Qr = matrix_sqrt(Q, config.sqrt_method, "control noise Q")
    return sensor, Qr, zall, R


def run_filter(
    log: Log,
    runner: UFastSLAMRunner,
    zall: FloatArray,
    R: FloatArray,
    Q_root: FloatArray,
    method: str,
    params: dict[str, object],
) -> Estimate:
    """Run an unscented filter over a whole log and package the :class:`Estimate`
    (:func:`run_filter_ml` when the config's ``association`` is ``"ml"``)."""
    if runner.config.association == "ml":
        return run_filter_ml(log, runner, zall, R, Q_root, method, params)
    meas = log.measurements
    n = log.num_poses
    poses = np.empty((n, 3))
    covs = np.empty((n, 3, 3))
    secs = np.empty(n - 1)
    dt = log.dt
    sl = meas.at_pose(0)
    if sl.stop > sl.start and isinstance(runner.sensor, BearingRangeSensor):
        # map the landmarks seen at pose 0 from the initial particles
        cols = np.array([runner.slot(int(i)) for i in meas.landmark_id[sl]], dtype=np.int64)
        st, _ = observe_landmarks(runner.particles, cols, zall[sl], R[sl], runner.sensor,
                                  runner.us, runner.iterations_landmark)  # fmt: skip
        runner.particles = st
    poses[0], covs[0] = runner.finish(resample_now=False)
    for k in steps(n - 1, method):  # recursion in time
        t0 = time.perf_counter()
        sl = meas.at_pose(k + 1)
        poses[k + 1], covs[k + 1] = runner.step(
            log.controls[k], Q_root[k], dt[k], meas.landmark_id[sl], zall[sl], R[sl]
        )
        secs[k] = time.perf_counter() - t0
    mean, cov, seen = landmark_mean_cov(runner.particles)
    lms = {lid: mean[c] for lid, c in runner.index.items() if seen[c]}
    lcovs = {lid: cov[c] for lid, c in runner.index.items() if seen[c]}
    params = dict(params)
    params["resample_count"] = runner.resample_count
    if runner.bias_means:
        params["control_bias_mean"] = np.array(runner.bias_means).tolist()
    return Estimate(
        times=log.times, poses=poses, method=method, pose_covariances=covs, landmarks=lms,
        landmark_covariances=lcovs, online_poses=poses, online_pose_covariances=covs,
        step_seconds=secs, params=params,
    )  # fmt: skip


def run_filter_ml(
    log: Log,
    runner: UFastSLAMRunner,
    zall: FloatArray,
    R: FloatArray,
    Q_root: FloatArray,
    method: str,
    params: dict[str, object],
) -> Estimate:
    """:func:`run_filter` with per-particle ML association (``runner`` made with
    ``unknown=True``). The map is the most likely particle's (ids unique over the run) and
    ``params["association_ids"]`` that particle's association of every row, traced back through
    its resampling ancestry (as :mod:`slamkit.filtering.fastslam`'s)."""
    meas = log.measurements
    if not isinstance(runner.sensor, BearingRangeSensor):
        raise EstimatorError(
            f"{method} on '{log.name}': association='ml' needs bearing-range measurements "
            "(range-only rows need known ids)"
        )
    cfg = runner.config
    runner.max_range = da.ml_max_range(cfg.assoc_max_range, log)
    desc = da.descriptors_for(cfg.assoc_descriptor_sigma, log, method)
    n = log.num_poses
    poses = np.empty((n, 3))
    covs = np.empty((n, 3, 3))
    secs = np.empty(n - 1)
    dt = log.dt
    history: list[da.StepAssociation] = []
    sl = meas.at_pose(0)
    if sl.stop > sl.start:  # pose 0: map the rows from the initial particles (no proposal)
        sensor, us, it_lm = runner.sensor, runner.us, runner.iterations_landmark
        res = ml_step(
            runner.particles, zall[sl], R[sl], sensor,
            lambda g, c, z, Rr: observe_landmarks(g, c, z, Rr, sensor, us, it_lm),
            next_id=0, accept_prob=cfg.assoc_accept_prob, new_prob=cfg.assoc_new_prob,
            accept_scale=cfg.assoc_accept_scale, max_range=runner.max_range, fov=cfg.assoc_fov,
            prune=cfg.assoc_prune, descriptors=None if desc is None else desc[sl],
            descriptor_sigma=cfg.assoc_descriptor_sigma, descriptor_new=cfg.assoc_descriptor_new,
        )  # fmt: skip
        runner.particles, runner.next_id = res.particles, res.next_id
        poses[0], covs[0] = runner.finish(resample_now=False)
        history.append((sl, res.rows, None))
    else:
        poses[0], covs[0] = runner.finish(resample_now=False)
    for k in steps(n - 1, method):  # recursion in time
        t0 = time.perf_counter()
        sl = meas.at_pose(k + 1)
        poses[k + 1], covs[k + 1], rows = runner.step_unknown(
            log.controls[k],
            Q_root[k],
            dt[k],
            zall[sl],
            R[sl],
            None if desc is None else desc[sl],
        )
        if sl.stop > sl.start or runner.last_resample is not None:
            history.append((sl, rows, runner.last_resample))
        secs[k] = time.perf_counter() - t0
    assert runner.last_log_w is not None
    lw = runner.last_log_w
    parent_w = lw if runner.last_resample is None else lw[runner.last_resample]
    best = int(np.argmax(parent_w))
    st = runner.particles
    assert st.ids is not None
    assoc = da.trace_associations(history, len(meas), best)
    keep = np.nonzero(st.seen[best])[0]
    params = dict(params)
    params.update(
        resample_count=runner.resample_count, association_ids=assoc.tolist(),
        landmarks_created=runner.next_id, rows_rejected=int((assoc == da.REJECT).sum()),
        assoc_max_range_used=runner.max_range, map="most likely particle",
    )  # fmt: skip
    if runner.bias_means:
        params["control_bias_mean"] = np.array(runner.bias_means).tolist()
    return Estimate(
        times=log.times, poses=poses, method=method, pose_covariances=covs,
        landmarks={int(st.ids[best, j]): st.mu[best, j] for j in keep},
        landmark_covariances={int(st.ids[best, j]): st.Sigma[best, j] for j in keep},
        online_poses=poses, online_pose_covariances=covs, step_seconds=secs, params=params,
    )  # fmt: skip


def make_runner(
    log: Log, rng: np.random.Generator, config: UFastSLAMConfig, sensor: SensorModel
) -> UFastSLAMRunner:
    """The runner for a log: known ids from the log, or empty per-particle maps for ``ml``."""
    return UFastSLAMRunner.create(
        motion_model(log.motion), sensor, log.initial_pose, config, rng,
        log.measurements.landmark_ids, log.initial_cov, unknown=config.association == "ml",
    )  # fmt: skip


def run_ufastslam(
    log: Log, rng: np.random.Generator, config: UFastSLAMConfig | None = None
) -> Estimate:
    """Run UFastSLAM (``iterations = 1``) or IUFastSLAM (``iterations > 1``) over a whole log,
    with known ids or (``association="ml"``) per-particle ML association."""
    config = config or UFastSLAMConfig()
    sensor, Qr, zall, R = prepare(log, config)
    runner = make_runner(log, rng, config, sensor)
    name = "ufastslam" if config.iterations == 1 else "iufastslam"
    return run_filter(log, runner, zall, R, Qr, name, dict(config.__dict__))

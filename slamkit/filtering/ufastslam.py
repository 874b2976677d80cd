"""UFastSLAM (Kim et al. 2008) and IUFastSLAM (Yan et al. 2011), vectorised over particles and
sigma points. Equation numbers are those of the Hf SLAM paper's restatement of UFastSLAM (§2.3,
eqs. 18-37), Yan et al.'s where named.

Every particle carries a pose mean ``x (N, 3)`` and covariance ``P (N, 3, 3)``, landmark means
``μ (N, L, 2)`` and covariances ``Σ (N, L, 2, 2)``, a seen mask ``(N, L)`` and a log-weight
(:class:`~slamkit.filtering.ufastslam_updates.UParticles`). The per-step maths is
:mod:`slamkit.filtering.ufastslam_updates`; what the filters of the FastSLAM family share is
:mod:`slamkit.filtering.particle_core` (state, resampling, the unknown-association step) and
:mod:`slamkit.filtering.particle_filter` (slots, the run).
One step:

1. **Prediction** (eqs. 21-25): augmented state ``[x; q]`` with covariance
   ``blockdiag(P, Q)``; ``2n+1`` sigma points (``n = 3 + c``) through ``f(x_i, u + q_i)``; the mean
   (heading on the circle) and covariance of the transformed points. Between observations the
   prediction repeats and ``P`` grows ("several prediction steps and one update step compose one
   modified UKF loop", Yan et al. 2011 §II.A); a particle whose pose was just sampled has
   ``P = 0``.
2. **Proposal** (eqs. 27-29), repeated per observed (already mapped) landmark, each update starting
   from the previous one's mean and covariance: sigma points of ``N(x, P)``, ``ζ_i = h(x_i, μ)``,
   ``P_vv = Σ w_c (ζ_i − ẑ)(ζ_i − ẑ)ᵀ + R_v``, ``P_xv``, ``K = P_xv P_vv⁻¹``, ``x += K ν``,
   ``P −= K P_vv Kᵀ``. By option ``proposal_noise``, the sigma points are drawn either over the
   pose alone with the landmark at its mean (the paper's literal eq. 27, ``"R"``) or (default,
   ``"landmark"``) jointly over ``[pose; landmark]`` with covariance ``blockdiag(P, Σ)``, so that
   ``P_vv`` also holds the landmark's own uncertainty (Yan et al. 2011, eqs. 18, 23): with ``R``
   alone a freshly mapped landmark pulls the pose as if it were known exactly (FastSLAM 2.0 uses
   the same ``Q_z = R + H_m Σ H_mᵀ``). The sigma points of each update are drawn from the current
   ``(x, P)``; for the first update the paper reuses the propagated points, which have the same
   mean and covariance.
3. **Sampling** (eq. 30): ``x ~ N(x, P)``, then ``P = 0``.
4. **Weight** (eq. 37 / Yan et al. 2011, eqs. 22-23): ``w ∝ Π_j N(ν_j; 0, L_j)`` with
   ``L_j = P_xvᵀ P⁻¹ P_xv + P_zz`` — computed as ``P_vv`` above, i.e.
   ``Σ w_c (ζ_i − ẑ)(ζ_i − ẑ)ᵀ`` (which equals ``P_xvᵀ P⁻¹ P_xv`` for a linear ``h`` and needs no
   inverse of a possibly singular ``P``) plus the landmark-marginalised ``P_zz``. The sequential
   product is the chain rule ``p(z_1 … z_J | x_{t−1}) = Π_j p(z_j | z_<j)``; for a linear-Gaussian
   model it equals the ratio ``p(z|x) p(x|x_{t−1}, u) / q(x)`` of eq. 37 at any sampled ``x``.
5. **Landmark update** (eqs. 31-35) at the sampled pose, batched over the step's landmarks.
6. **Landmark initialisation** (eq. 36): sigma points of ``N(z, R)`` through the inverse model.
7. **Resampling** when ``N_eff < resample_threshold · N``.

With ``control_bias_sigmas`` (not in the papers) every particle also carries a control offset
that walks at random (or, with ``control_bias_tau``, a Gauss-Markov one), and step 1 of that
particle predicts with ``u + b``, as FastSLAM's (:mod:`slamkit.filtering.fastslam`, "Control
offset").

**IUFastSLAM** (Yan et al. 2011, eqs. 24-30; ``iterations > 1``, :class:`IUFastSLAMConfig`):
the path and landmark updates are iterated like an iterated EKF. From ``x_0 = x_{t|t−1}``: sigma
points around ``x_i`` with covariance ``P_{t|t−1}``, ``n̂``, ``P_xn``, ``P_nn``;
``K = P_xn (P_nn + R)⁻¹``;
``x_{i+1} = x_{t|t−1} + K (z − n̂ − P_xnᵀ P_{t|t−1}⁻¹ (x_{t|t−1} − x_i))``; after the last
iteration ``P = P_{t|t−1} − K (P_nn + R) Kᵀ``. One iteration is the UKF. ``P_{t|t−1}⁻¹`` is the
pseudo-inverse (``P`` can be singular). The landmark update is iterated the same way (Yan et al.
2011, eq. 30). The weight uses the first iteration's innovation (the marginal likelihood at the
prior mean).

References
----------
C. Kim, R. Sakthivel, W. K. Chung, "Unscented FastSLAM: a robust and efficient solution to the
SLAM problem", IEEE T-RO 24(4), 2008.
X. Yan, C. Zhao, J. Xiao, "A novel FastSLAM algorithm based on iterated unscented Kalman filter",
ROBIO 2011.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering.beacon_pf import BEACON_INIT_BOUNDS, BEACON_START_BYTES, BeaconInitOptions
from slamkit.filtering.common import (
    CONTROL_BIAS_BOUNDS,
    FILTER_ASSOCIATION_BOUNDS,
    ControlBiasOptions,
    FilterAssociationOptions,
    check_control_bias,
    check_particle_memory,
    noise_overrides,
    symmetrize,
    validate_association_options,
)
from slamkit.filtering.particle_core import MLOptions, MLStepResult, ml_update, option_fields
from slamkit.filtering.particle_filter import (
    ParticleFilter,
    StepInput,
    measurement_rows,
    run_particle_filter,
)
from slamkit.filtering.resampling import ResamplingScheme, normalize_log_weights
from slamkit.filtering.ufastslam_updates import (
    BACKENDS,
    Backend,
    ProposalMode,
    ProposalNoise,
    StepInnovations,
    UnscentedSet,
    UParticles,
    init_landmarks,
    landmark_update,
    observe_landmarks,
    pose_update,
    pose_update_joint,
    predict,
    proposal,
    sample_poses,
    ufastslam_correct,
    ufastslam_step,
)
from slamkit.filtering.unscented import SqrtMethod, matrix_sqrt
from slamkit.geometry import FloatArray, circular_mean, wrap
from slamkit.models import BearingRangeSensor, MotionModel, RangeSensor, motion_model
from slamkit.models.sensors import SensorModel
from slamkit.types import Estimate, Log
from slamkit.validation import check_bounds

__all__ = [
    "BACKENDS",
    "Backend",
    "IUFastSLAMConfig",
    "Iterate",
    "MLStepResult",
    "ProposalMode",
    "ProposalNoise",
    "UFastSLAMConfig",
    "UFastSLAMRunner",
    "UParticles",
    "UnscentedSet",
    "init_landmarks",
    "landmark_update",
    "make_runner",
    "matrix_sqrt",
    "ml_step",
    "observe_landmarks",
    "pose_mean_cov",
    "pose_update",
    "pose_update_joint",
    "predict",
    "prepare",
    "proposal",
    "run_ufastslam",
    "sample_poses",
    "ufastslam_correct",
    "ufastslam_step",
]

Iterate = Literal["both", "path", "landmark"]

UAssociation = Literal["known", "ml"]
U_ASSOCIATIONS: tuple[str, ...] = ("known", "ml")


@dataclass(frozen=True)
class UFastSLAMConfig(FilterAssociationOptions, BeaconInitOptions, ControlBiasOptions):
    """Options of :func:`run_ufastslam`.

    particles : int
        Number of path particles ``N`` (``--particles``).
    iterations : int
        IUKF iterations of the updates (1 = UFastSLAM; IUFastSLAM uses 3, Yan et al. 2011 §III.A).
    iterate : {"both", "path", "landmark"}
        Which updates are iterated when ``iterations > 1`` (Yan et al. 2011 §IV.C allows either).
    alpha, beta, kappa : float
        Scaled-UT parameters (eq. 26); the defaults α = 1, β = 2, κ = 0 keep every
        covariance weight positive.
    sqrt_method : {"cholesky-psd", "clip", "cholesky"}
        Square root of the covariances (see :func:`~slamkit.filtering.unscented.matrix_sqrt`):
        ``"cholesky-psd"`` (default) the Cholesky factor of ``P + 10⁻¹² max_i P_ii I``, which
        exists for the singular (rank-2) pose covariance after a prediction from a sampled pose,
        and is continuous in ``P``; ``"clip"`` the eigen root with eigenvalues clipped at zero
        (a batched 3 × 3 ``eigh`` costs about three times the factor, and the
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
    beacon_* : range-only beacon initialisation, FastSLAM's
        (:class:`~slamkit.filtering.beacon_pf.BeaconInitOptions`,
        :func:`~slamkit.filtering.beacon_start.shared_beacon_start`): eq. 36 needs a bearing.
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
    association: UAssociation = "known"
    backend: Backend = "numba"

    def __post_init__(self) -> None:
        check_bounds(
            self,
            {
                **FILTER_ASSOCIATION_BOUNDS,
                **BEACON_INIT_BOUNDS,
                **CONTROL_BIAS_BOUNDS,
                "particles": "count",
                "iterations": "count",
                "alpha": "unit",
                "resample_threshold": "fraction",
                "meas_cov_scale": "sigma",
                "range_sigma": "sigma",
                "bearing_sigma": "sigma",
                "control_sigmas": "sigma",
            },
        )
        validate_association_options(self, U_ASSOCIATIONS, "nn/jcbb are the EKF's")
        if self.backend not in BACKENDS:
            raise EstimatorError(
                f"UFastSLAM: unknown backend {self.backend!r}; known: {', '.join(BACKENDS)}"
            )
        check_control_bias(self.control_bias_sigmas, "UFastSLAMConfig", self.control_bias_tau)


@dataclass(frozen=True)
class IUFastSLAMConfig(UFastSLAMConfig):
    """IUFastSLAM options: UFastSLAM with 3 IUKF iterations (Yan, Zhao & Xiao 2011, §III.A).

    iterations : int
        Iterations of the iterated UKF path and landmark updates (1 = UFastSLAM).
    """

    iterations: int = 3


# ----------------------------------------------------------------------------- unknown association


#: The update half of a step on gathered particles, ``(st, cols, z, R) -> (st, innovations)``
#: (UFastSLAM's :func:`ufastslam_correct`, Hf SLAM's :meth:`~slamkit.filtering.hfslam
#: .HfSLAMRunner.correct`).
Correct = Callable[
    [UParticles, np.ndarray, FloatArray, FloatArray], tuple[UParticles, StepInnovations]
]


def ml_step(
    st: UParticles,
    z: FloatArray,
    R: FloatArray,
    sensor: BearingRangeSensor,
    correct: Correct,
    *,
    next_id: int,
    options: MLOptions | None = None,
    descriptors: FloatArray | None = None,
) -> MLStepResult[UParticles]:
    """The update half of a step with per-particle maximum-likelihood association on predicted
    particles (:func:`predict`) with ``counts`` and ``ids``
    (:func:`~slamkit.filtering.particle_core.ml_update`).

    The gate is linearised at the predicted pose mean ``st.x`` with its UKF covariance ``st.P``
    (stated choice: the sigma-point ``P_vv`` of eq. 27 per candidate would cost ``2n+1`` sensor
    evaluations for each of the ``N × L`` pairs at every step, and the gate only ranks
    candidates). ``correct`` runs on the gathered rows exactly as with known ids: unpaired rows
    are "not mapped" there, so they neither move the proposal nor weigh the particle, and get an
    eq. 36 initialisation at the sampled pose, which is where a new landmark starts. A row
    beyond ``options.max_range`` takes part in the scan and is rejected after it.
    """
    return ml_update(
        st,
        z,
        R,
        sensor,
        st.x,
        st.P,
        lambda g, c, zz, RR: correct(g, c, zz, RR)[0],
        lambda out, g, n_i, m_i: (g.mu[n_i, m_i], g.Sigma[n_i, m_i]),
        next_id=next_id,
        options=options or MLOptions(),
        descriptors=descriptors,
        who="UFastSLAM ml_step",
    )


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


# ----------------------------------------------------------------------------- the filter


@dataclass
class UFastSLAMRunner(ParticleFilter[UParticles, UFastSLAMConfig]):
    """Online UFastSLAM/IUFastSLAM: :meth:`step` per control with the measurements at the new
    pose (the bookkeeping is :class:`~slamkit.filtering.particle_filter.ParticleFilter`'s).
    Subclasses (Hf SLAM) override :meth:`update`, :meth:`correct`, :meth:`prepare_R`,
    :meth:`after_step` and :meth:`associated`."""

    #: the sigma-point weights (from the config)
    us: UnscentedSet = field(init=False)

    NAME: ClassVar[str] = "UFastSLAM"
    #: between observations the particles carry their predicted ``P``: resample only after one
    RESAMPLE_FIRST: ClassVar[bool] = False

    def __post_init__(self) -> None:
        c = self.config
        self.us = UnscentedSet.create(
            self.motion.control_dim, c.alpha, c.beta, c.kappa, c.sqrt_method, c.backend
        )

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
        n = config.particles
        L = capacity if unknown else max(len(ids), 1)
        c = motion.control_dim
        one = replace(
            UParticles.initial(x0, 1, L, P0), **option_fields(config, 1, L, c, unknown, "UFastSLAM")
        )
        sigma_points = 8 * (2 * (3 + c) + 1) * (3 + c + 3)  # the prediction's, and propagated
        starts = len(ids) * config.beacon_particles if isinstance(sensor, RangeSensor) else 0
        what = f"UFastSLAM with {n} particles × {L} landmark slots"
        check_particle_memory(one, n, what, sigma_points, BEACON_START_BYTES * starts)
        extra = option_fields(config, n, L, c, unknown, "UFastSLAM")
        st = replace(UParticles.initial(x0, n, L, P0), **extra)
        index = {} if unknown else {lid: i for i, lid in enumerate(ids)}
        return cls(motion, sensor, config, rng, st, index)

    @property
    def iterations_path(self) -> int:
        c = self.config
        return c.iterations if c.iterate in ("both", "path") else 1

    @property
    def iterations_landmark(self) -> int:
        c = self.config
        return c.iterations if c.iterate in ("both", "landmark") else 1

    def _walk(self, u: ArrayLike, dt: float) -> ArrayLike:
        """The controls of this step (with a control offset, its normals drawn first)."""
        if not self.config.walks_bias:
            return u
        bias = self.particles.bias
        assert bias is not None, "the particles lost their control offsets"
        return self.walk(u, dt, self.rng.standard_normal(bias.shape))

    def update(
        self,
        u: ArrayLike,
        Q_root: FloatArray,
        dt: float,
        cols: np.ndarray,
        z: FloatArray,
        R: FloatArray,
    ) -> UParticles:
        """The filter's step without resampling (UFastSLAM; Hf SLAM overrides): predict, and
        with observations :meth:`correct` (the sampling normals drawn at every step)."""
        normal = self.rng.standard_normal((len(self.particles.x), 3))
        st = predict(self.particles, self.motion, u, Q_root, dt, self.us)
        return self._correct(st, cols, z, R, normal)[0] if len(cols) else st

    def prepare_R(self, R: FloatArray) -> FloatArray:
        """The measurement covariance the step uses (UFastSLAM: the log's; Hf SLAM: adapted)."""
        return R

    def after_step(self) -> None:
        """Hook at the end of every step (Hf SLAM records its R)."""

    def associated(self, st: UParticles, rows: np.ndarray) -> None:
        """Hook after the update of an ML step: the particles and each row's landmark id per
        particle ``(N, M)`` (Hf SLAM adapts R on the step's innovations here)."""

    def correct(
        self, st: UParticles, cols: np.ndarray, z: FloatArray, R: FloatArray
    ) -> tuple[UParticles, StepInnovations]:
        """The update half of a step on predicted particles (:func:`ufastslam_correct`)."""
        return self._correct(st, cols, z, R, self.rng.standard_normal((len(st.x), 3)))

    def _correct(
        self, st: UParticles, cols: np.ndarray, z: FloatArray, R: FloatArray, normal: FloatArray
    ) -> tuple[UParticles, StepInnovations]:
        c = self.config
        its = self.iterations_path, self.iterations_landmark
        return ufastslam_correct(
            st, cols, z, R, self.sensor, self.us, normal, *its, c.proposal_noise, c.proposal_mode
        )

    def advance(self, s: StepInput, cols: np.ndarray) -> bool:
        u = self._walk(s.u, s.dt)
        z, R = s.z, s.R
        if isinstance(self.sensor, RangeSensor) and len(cols):
            keep = self._range_only_init(cols, z, R, u, s.dt)
            cols, z, R = cols[keep], z[keep], R[keep]
        try:
            self.particles = self.update(u, s.Q, s.dt, cols, z, R)
        except EstimatorError as exc:
            raise EstimatorError(f"{type(self).__name__} at step {self.k}: {exc}") from None
        return len(cols) > 0

    def advance_unknown(self, s: StepInput) -> tuple[np.ndarray, bool]:
        u = self._walk(s.u, s.dt)
        R = self.prepare_R(s.R)
        try:
            st = predict(self.particles, self.motion, u, s.Q, s.dt, self.us)
            rows = np.zeros((len(st.x), 0), np.int64)
            if len(s.z):
                assert isinstance(self.sensor, BearingRangeSensor)
                res = ml_step(
                    st,
                    s.z,
                    R,
                    self.sensor,
                    self.correct,
                    next_id=self.next_id,
                    options=self.ml_options,
                    descriptors=s.descriptors,
                )
                st, rows, self.next_id = res.particles, res.rows, res.next_id
                self.associated(st, rows)
        except EstimatorError as exc:
            raise EstimatorError(f"{type(self).__name__} at step {self.k}: {exc}") from None
        self.particles = st
        self.after_step()
        return rows, len(s.z) > 0

    def observe_first(self, ids: np.ndarray, z: FloatArray, R: FloatArray) -> None:
        """Map the bearing-range rows of the first pose (eq. 36); range-only rows go into the
        beacons' start-up filters (no motion), as FastSLAM's."""
        cols = np.array([self.slot(int(i)) for i in ids], dtype=np.int64)
        if isinstance(self.sensor, RangeSensor):
            self._range_only_init(cols, z, R, np.zeros(self.motion.control_dim), 0.0)
        elif isinstance(self.sensor, BearingRangeSensor):
            self.particles, _ = observe_landmarks(
                self.particles, cols, z, R, self.sensor, self.us, self.iterations_landmark
            )

    def observe_first_unknown(
        self, z: FloatArray, R: FloatArray, descriptors: FloatArray | None
    ) -> np.ndarray:
        """The ML association of the first pose's rows, mapped from the initial particles (no
        proposal)."""
        sensor, us, it_lm = self.sensor, self.us, self.iterations_landmark
        assert isinstance(sensor, BearingRangeSensor)
        res = ml_step(
            self.particles,
            z,
            R,
            sensor,
            lambda g, c, zz, RR: observe_landmarks(g, c, zz, RR, sensor, us, it_lm),
            next_id=self.next_id,
            options=self.ml_options,
            descriptors=descriptors,
        )
        self.particles, self.next_id = res.particles, res.next_id
        return res.rows

    def readout(self, st: UParticles) -> tuple[FloatArray, FloatArray]:
        return pose_mean_cov(st)

    def _range_only_init(
        self, cols: np.ndarray, z: FloatArray, R: FloatArray, u: ArrayLike, dt: float
    ) -> np.ndarray:
        """The seam of the range-only beacon start-up, FastSLAM's: a step's rows (slots
        ``cols``, ranges ``z``, ``R``) go to :meth:`start_beacons` from the particles' pose
        means predicted with the step's controls ``u`` over ``dt``, their covariances ``P``
        adding to the cloud's spread; returns which rows the landmark filters process."""
        st = self.particles
        return self.start_beacons(cols, z, R, self.motion.predict(st.x, u, dt), st.P)


def prepare(
    log: Log, config: UFastSLAMConfig
) -> tuple[SensorModel, FloatArray, FloatArray, FloatArray]:
    """Sensor, square roots of Q per step ``(K, c, c)``, measurements ``(M, m)`` and R
    ``(M, m, m)`` of a log with the config's overrides."""
    Q, R = noise_overrides(log, config.control_sigmas, config.range_sigma, config.bearing_sigma)
    sensor, zall, R = measurement_rows(log, R * config.meas_cov_scale, "UFastSLAM")
    # Q is one matrix per step; take roots only of the distinct ones.
    if (Q[:1] == Q).all():
        Qr = np.broadcast_to(matrix_sqrt(Q[0], config.sqrt_method, "control noise Q"), Q.shape)
    else:
        Qr = matrix_sqrt(Q, config.sqrt_method, "control noise Q")
    return sensor, Qr, zall, R


def make_runner(
    log: Log, rng: np.random.Generator, config: UFastSLAMConfig, sensor: SensorModel
) -> UFastSLAMRunner:
    """The runner for a log: known ids from the log, or empty per-particle maps for ``ml``."""
    return UFastSLAMRunner.create(
        motion_model(log.motion),
        sensor,
        log.initial_pose,
        config,
        rng,
        log.measurements.landmark_ids,
        log.initial_cov,
        unknown=config.association == "ml",
    )


def run_ufastslam(
    log: Log, rng: np.random.Generator, config: UFastSLAMConfig | None = None
) -> Estimate:
    """Run UFastSLAM (``iterations = 1``) or IUFastSLAM (``iterations > 1``) over a whole log,
    with known ids or (``association="ml"``) per-particle ML association
    (:func:`~slamkit.filtering.particle_filter.run_particle_filter`)."""
    config = config or UFastSLAMConfig()
    sensor, Qr, zall, R = prepare(log, config)
    runner = make_runner(log, rng, config, sensor)
    name = "ufastslam" if config.iterations == 1 else "iufastslam"
    return run_particle_filter(log, runner, zall, R, Qr, name, dict(config.__dict__))

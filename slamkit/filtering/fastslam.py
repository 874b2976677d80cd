"""FastSLAM 1.0 and 2.0, vectorised over particles (Montemerlo et al. 2002, 2003).

Particles are arrays with a leading particle axis: poses ``(N, 3)``, landmark means
``(N, L, 2)``, covariances ``(N, L, 2, 2)``, a seen mask ``(N, L)`` and log-weights ``(N,)``
(:class:`~slamkit.filtering.fastslam_updates.ParticleSet`). One step is one numpy expression per
stage over all particles and all landmarks observed at that step; there is no Python loop over
particles. The per-step maths is :mod:`slamkit.filtering.fastslam_updates`; what the filters of
the family share is :mod:`slamkit.filtering.particle_core` (state, resampling, the
unknown-association step) and :mod:`slamkit.filtering.particle_filter` (slots, the run).

- **FastSLAM 1.0**: sample the pose from the motion model (noise drawn on the control,
  ``u + ε``, ``ε ~ N(0, Q)``); update each observed landmark's EKF; weight
  ``w ∝ Π_j N(ν_j; 0, H_m Σ H_mᵀ + R)`` (Montemerlo et al. 2002, eqs. 7-9).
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
  ``w ~ N(0, G Q Gᵀ)`` (the additive model, with the state-space covariance the
  2.0 proposal linearises to, so a 2.0 step with and without observations assumes the same
  motion model). The two agree to first order in the noise; where ``f`` is curved in the
  control (the Ackermann yaw rate in the steering angle) the control draws' mean moves off
  ``f(x, u)`` by ``½ tr(∇²_u f_i Q)`` in each component ``i`` per step, and the pose draws'
  does not.
  Computed in information form (:func:`_proposal`): with ``P_x = A Aᵀ``, ``Σ = A M⁻¹ Aᵀ`` and
  the draw is ``μ + A L ε``, ``L Lᵀ = M⁻¹``; for bearing-range data and two controls, in
  explicit 2×2 algebra over ``(N, J)`` component arrays (stacked ``np.matmul`` of 2×2 matrices
  costs more than the arithmetic).
- **Control offset** (``control_bias_sigmas``, default off; not in the papers): each
  particle carries an offset ``b`` on the controls that walks at random,
  ``b_k = b_{k−1} + σ_b √Δt ε``, and every step of that particle (motion draw, proposal,
  association) uses ``u + b`` instead of ``u``. The offset is part of the particle's path
  (sampled from its random-walk prior, so the weights are unchanged; resampling selects the
  offsets that explain the observations). It models a slowly drifting calibration error, such as
  the steering offset whose turn drifts over the Victoria run, which white per-step noise
  cannot represent. ``params["control_bias_mean"]`` holds its weighted mean at every step. With
  ``control_bias_tau`` set the offset is a first-order Gauss-Markov process instead (it
  decorrelates within ``τ`` and stays within ``σ_b √(τ/2)``).
- New landmarks: bearing-range ones from the inverse model, ``Σ = G_z R G_zᵀ``; no weight change.
- Resampling when ``N_eff < resample_threshold · N`` with the configured scheme.

Range-only data: a landmark EKF needs a first estimate that one range cannot give. As Blanco et al.
suggest (Herranz et al. 2016, §4.2), a 2D particle filter for the new beacon runs on the
weighted-mean pose until it converges (one cluster, Mardia's test;
:mod:`slamkit.filtering.beacon_pf`) on ``beacon_confirm`` consecutive ranges and the Gauss-Newton
fit of its ranges excludes the mirror image (the EKF's start-up rule, with the particle cloud's
position covariance for the pose uncertainty), then every particle starts its EKF at its own
position plus the estimate's offset from the mean position, ``μ^i = x̂^i + (m̂ − x̄)``, ``Σ^i =
Σ_fit``. The full per-particle treatment is :mod:`slamkit.filtering.ro_fastslam`.

Unknown data association (``association="ml"``, bearing-range data; Montemerlo et al. 2003 §4.3;
:func:`~slamkit.filtering.particle_core.ml_update`): each particle associates on its own. Landmark
arrays have a fixed capacity ``L`` with an existence mask (``seen``), so particles may hold
different maps; the capacity doubles when a particle needs more slots. Per scan and per particle the
predicted measurements of all its landmarks give ``D²`` and ``log N(z; ẑ, S)`` with ``S = H_x P_x
H_xᵀ + H_m Σ H_mᵀ + R`` (``P_x = G Q Gᵀ`` around the predicted pose for 2.0, 0 at the sampled pose
for 1.0), and :func:`~slamkit.association.ml_per_particle` picks the most likely landmark inside the
gate (exclusive within the scan). The paired rows then go through the same proposal and landmark
updates as with known ids, gathered per particle (``take_along_axis``); a row outside the
new-landmark gate of every landmark starts a new landmark in a free slot and weighs the particle by
Montemerlo's ``p₀``, here the density at the new-landmark gate, ``log p₀ = −½ (χ²_new + log det
2πR)``; a rejected (ambiguous) row weighs it by its best candidate's likelihood. A counter per
landmark per particle (+1 seen, −1 predicted visible and not seen, removed below 0; Montemerlo et
al. 2003 §4.3.4) prunes spurious landmarks. The estimate's map is that of the most likely particle,
with ids unique over the run, and ``params["association_ids"]`` that particle's association of every
row, traced back through its resampling ancestry.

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

from dataclasses import dataclass, replace
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering.beacon_pf import BEACON_INIT_BOUNDS, BEACON_START_BYTES, BeaconInitOptions
from slamkit.filtering.common import (
    CONTROL_BIAS_BOUNDS,
    FILTER_ASSOCIATION_BOUNDS,
    NOISE_OVERRIDE_BOUNDS,
    ControlBiasOptions,
    ControlNoiseUnit,
    FilterAssociationOptions,
    check_control_bias,
    check_particle_memory,
    filter_noise,
    symmetrize,
    validate_association_options,
    weighted_pose_mean_cov,
    with_log_range_scale,
)
from slamkit.filtering.fastslam_updates import (
    MotionNoise,
    ParticleSet,
    StepDraws,
    Variant,
    fastslam_observe,
    fastslam_predict,
    fastslam_step,
    fastslam_step_ml,
    psd_sqrt,
)
from slamkit.filtering.particle_core import MLStepResult, option_fields, walk_bias
from slamkit.filtering.particle_filter import (
    ParticleFilter,
    StepInput,
    measurement_rows,
    run_particle_filter,
)
from slamkit.filtering.resampling import ResamplingScheme
from slamkit.geometry import FloatArray, circular_mean, wrap
from slamkit.models import BearingRangeSensor, MotionModel, RangeSensor, motion_model
from slamkit.models.sensors import SensorModel
from slamkit.noise import known_scale
from slamkit.types import Estimate, Log
from slamkit.validation import check_bounds

__all__ = [
    "FastSLAM",
    "FastSLAMConfig",
    "MLStepResult",
    "ParticleSet",
    "StepDraws",
    "fastslam_observe",
    "fastslam_predict",
    "fastslam_step",
    "fastslam_step_ml",
    "psd_sqrt",
    "run_fastslam",
    "walk_bias",
]

FastSLAMAssociation = Literal["known", "ml"]
FASTSLAM_ASSOCIATIONS: tuple[str, ...] = ("known", "ml")


@dataclass(frozen=True)
class FastSLAMConfig(FilterAssociationOptions, BeaconInitOptions, ControlBiasOptions):
    """Options of :func:`run_fastslam`.

    particles : int
        Number of path particles ``N`` (``--particles``).
    variant : {"1.0", "2.0"}
    resampling : {"multinomial", "systematic", "stratified", "residual"}
        The resampling scheme (:func:`~slamkit.filtering.resampling.resample`).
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
        a factor common to all particles. ``range_scale`` None (default): the Log's
        :attr:`~slamkit.types.Log.range_scale`.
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
    range_scale: float | None = None
    range_bias_mean: float = 0.0
    association: FastSLAMAssociation = "known"

    def __post_init__(self) -> None:
        check_bounds(
            self,
            {
                **FILTER_ASSOCIATION_BOUNDS,
                **BEACON_INIT_BOUNDS,
                **CONTROL_BIAS_BOUNDS,
                **NOISE_OVERRIDE_BOUNDS,
                "particles": "count",
                "resample_threshold": "fraction",
            },
        )
        validate_association_options(self, FASTSLAM_ASSOCIATIONS, "nn/jcbb are the EKF's")
        if self.motion_noise not in ("control", "pose"):
            raise EstimatorError(
                f"FastSLAMConfig: motion_noise must be 'control' or 'pose', "
                f"got {self.motion_noise!r}"
            )
        check_control_bias(self.control_bias_sigmas, "FastSLAMConfig", self.control_bias_tau)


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


@dataclass
class FastSLAM(ParticleFilter[ParticleSet, FastSLAMConfig]):
    """Online FastSLAM: :meth:`step` per control with the measurements at the new pose (the
    bookkeeping is :class:`~slamkit.filtering.particle_filter.ParticleFilter`'s)."""

    NAME: ClassVar[str] = "FastSLAM"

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
        L = capacity if unknown else max(len(ids), 1)
        one = replace(
            ParticleSet.initial(x0, 1, L),
            **option_fields(config, 1, L, motion.control_dim, unknown, "FastSLAM"),
        )
        starts = len(ids) * config.beacon_particles if isinstance(sensor, RangeSensor) else 0
        what = f"FastSLAM with {n} particles × {L} landmark slots"
        check_particle_memory(one, n, what, shared=BEACON_START_BYTES * starts)
        extra = option_fields(config, n, L, motion.control_dim, unknown, "FastSLAM")
        ps = replace(ParticleSet.initial(x0, n, L), **extra)
        index = {} if unknown else {lid: i for i, lid in enumerate(ids)}
        return cls(motion, sensor, config, rng, ps, index)

    def _draw_step(self, u: ArrayLike, dt: float) -> tuple[StepDraws, ArrayLike]:
        """The step's random numbers and the controls it uses: ``u``, or with a control offset
        ``u + b`` per particle after the offset's step (:func:`walk_bias`)."""
        draws = StepDraws.draw(
            self.rng,
            len(self.particles.poses),
            self.motion.control_dim,
            bias=self.config.walks_bias,
        )
        return draws, self.walk(u, dt, draws.bias)

    def advance(self, s: StepInput, cols: np.ndarray) -> bool:
        draws, u = self._draw_step(s.u, s.dt)
        z, R = s.z, s.R
        if isinstance(self.sensor, RangeSensor):
            keep = self._range_only_init(cols, z, R, u, s.dt)
            cols, z, R = cols[keep], z[keep], R[keep]
        cfg = self.config
        self.particles = fastslam_step(
            self.particles,
            self.motion,
            self.sensor,
            u,
            s.Q,
            s.dt,
            cols,
            z,
            R,
            cfg.variant,
            draws,
            cfg.motion_noise,
        )
        return True

    def advance_unknown(self, s: StepInput) -> tuple[np.ndarray, bool]:
        draws, u = self._draw_step(s.u, s.dt)
        assert isinstance(self.sensor, BearingRangeSensor)  # refused by _step_unknown otherwise
        cfg = self.config
        res = fastslam_step_ml(
            self.particles,
            self.motion,
            self.sensor,
            u,
            s.Q,
            s.dt,
            s.z,
            s.R,
            cfg.variant,
            draws,
            next_id=self.next_id,
            options=self.ml_options,
            motion_noise=cfg.motion_noise,
            descriptors=s.descriptors,
        )
        self.particles, self.next_id = res.particles, res.next_id
        return res.rows, True

    def observe_first(self, ids: np.ndarray, z: FloatArray, R: FloatArray) -> None:
        cols = np.array([self.slot(int(i)) for i in ids], dtype=np.int64)
        if isinstance(self.sensor, RangeSensor):  # into the beacons' start-up filters (no motion)
            self._range_only_init(cols, z, R, np.zeros(self.motion.control_dim), 0.0)
        else:
            self.particles = fastslam_observe(self.particles, cols, z, R, self.sensor, True)

    def observe_first_unknown(
        self, z: FloatArray, R: FloatArray, descriptors: FloatArray | None
    ) -> np.ndarray:
        """The ML step with zero control over zero time (no motion)."""
        c, n = self.motion.control_dim, len(self.particles.poses)
        draws = StepDraws(np.zeros((n, c)), np.zeros((n, 3)))
        assert isinstance(self.sensor, BearingRangeSensor)  # refused by the run otherwise
        res = fastslam_step_ml(
            self.particles,
            self.motion,
            self.sensor,
            np.zeros(c),
            np.zeros((c, c)),
            0.0,
            z,
            R,
            "1.0",
            draws,
            next_id=self.next_id,
            options=self.ml_options,
            descriptors=descriptors,
        )
        self.particles, self.next_id = res.particles, res.next_id
        return res.rows

    def readout(self, st: ParticleSet) -> tuple[FloatArray, FloatArray]:
        return weighted_pose_mean_cov(st.poses, st.log_w)

    def record(self, st: ParticleSet) -> tuple[FloatArray, FloatArray]:
        """The poses and normalised log-weights (read out for the whole run in one call,
        :func:`_pose_mean_cov_batch`)."""
        return st.poses, st.log_w

    def pose_estimates(self, records: list[Any]) -> tuple[FloatArray, FloatArray]:
        return _pose_mean_cov_batch(
            np.array([p for p, _ in records]), np.array([w for _, w in records])
        )

    def run_params(self) -> dict[str, Any]:
        if self.unknown:
            return {}
        return {
            "beacons_not_converged": sorted(
                lid for lid, c in self.index.items() if c in self.beacons
            )
        }

    def _range_only_init(
        self, cols: np.ndarray, z: FloatArray, R: FloatArray, u: ArrayLike, dt: float
    ) -> np.ndarray:
        """The seam of the range-only beacon start-up (module docstring): a step's rows (slots
        ``cols``, ranges ``z``, ``R``) go to :meth:`start_beacons` from the particles' poses
        predicted with the step's controls ``u`` over ``dt``; returns which rows the landmark
        EKFs process."""
        return self.start_beacons(cols, z, R, self.motion.predict(self.particles.poses, u, dt))


def _geometric_ranges(
    config: FastSLAMConfig, z: FloatArray, R: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Measurements ``z (M, m)`` (range first) and ``R (M, m, m)`` with the known range model
    undone: ``r' = (r − b) / a``, ``R' = T R T``, ``T = diag(1/a, 1, …)``."""
    a, b = known_scale(config.range_scale), config.range_bias_mean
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
    """Run FastSLAM 1.0 or 2.0 over a whole log, with known ids or (``association="ml"``)
    per-particle ML association (:func:`~slamkit.filtering.particle_filter.run_particle_filter`)."""
    config = with_log_range_scale(config or FastSLAMConfig(), log)
    if config.particles < 1:
        raise EstimatorError(f"FastSLAM needs at least one particle, got {config.particles}")
    unknown = config.association == "ml"
    if not unknown and (log.measurements.landmark_id < 0).any():
        raise EstimatorError(
            f"FastSLAM on '{log.name}' with association='known' needs known data association; "
            "the log has landmark id -1 rows (use association='ml')"
        )
    Q, R = filter_noise(
        log,
        config.control_sigmas,
        config.range_sigma,
        config.bearing_sigma,
        config.control_noise_unit,
        config.control_floor_sigmas,
    )
    sensor, zall, Rall = measurement_rows(log, R, "FastSLAM")
    zall, Rall = _geometric_ranges(config, zall, Rall)
    f = FastSLAM.create(
        motion_model(log.motion),
        sensor,
        log.initial_pose,
        config,
        rng,
        log.measurements.landmark_ids,
        unknown=unknown,
    )
    return run_particle_filter(
        log, f, zall, Rall, Q, f"fastslam{config.variant[0]}", dict(config.__dict__)
    )

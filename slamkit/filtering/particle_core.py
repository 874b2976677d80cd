"""The particle-filter core of the FastSLAM family: what FastSLAM 1.0/2.0, UFastSLAM, IUFastSLAM
and Hf SLAM share, so that each method adds only how it draws a particle's pose (its proposal)
and how it updates a particle's landmarks.

A Rao-Blackwellised particle filter for SLAM (Montemerlo et al. 2002) carries per particle a pose
hypothesis, one small Gaussian filter per landmark, and a weight. Here:

- **State** (:class:`LandmarkParticles`): arrays with a leading particle axis ``N``; landmark
  means ``mu (N, L, 2)`` and covariances ``Sigma (N, L, 2, 2)`` in ``L`` slots with a ``seen``
  mask, log-weights, and optional arrays for the options that need them (pruning counters and
  landmark ids for unknown association, a control offset, descriptor sums). A method's particle
  class subclasses it and adds its pose fields (FastSLAM a sampled pose, UFastSLAM a pose mean
  and covariance). :meth:`~slamkit.filtering.common.ParticleArrays.take` resamples every array
  at once and :meth:`~slamkit.filtering.common.ParticleArrays.add_slots` grows the landmark axis.
- **Finishing** (:func:`maybe_resample`): normalise the weights, read the estimate off them,
  resample with the configured scheme when ``N_eff < resample_threshold · N``.
- **Unknown association** (:func:`ml_update`, Montemerlo et al. 2003 §4.3): per particle, the
  most likely landmark for every row inside the acceptance gate (exclusive within the scan); the
  paired landmarks gathered into one slot per row so that the method's update runs on them as
  with known ids; Montemerlo's ``p₀`` for a new landmark, its placement in a free slot (the
  capacity doubles when short), the counters that prune spurious landmarks, and the landmark id
  of every row in every particle, for tracing the chosen particle's association back through its
  resampling ancestry (:func:`~slamkit.association.trace_associations`).
- **The filter over a run** (:class:`ParticleFilter`, :func:`run_particle_filter`): slots for
  known landmark ids, the bookkeeping of resampling and of the control offset, the recursion in
  time with the step times, and the :class:`~slamkit.types.Estimate` (the landmark mixture over
  the particles with known ids, the most likely particle's map with unknown ones).

A method subclasses :class:`ParticleFilter` and implements its hooks: :meth:`~ParticleFilter
.advance` (a step with known ids), :meth:`~ParticleFilter.advance_unknown` (with ML association,
through :func:`ml_update`), :meth:`~ParticleFilter.observe_first` /
:meth:`~ParticleFilter.observe_first_unknown` (the rows at the first pose, mapped without motion)
and :meth:`~ParticleFilter.readout` (the pose estimate of weighted particles).

References: Montemerlo et al. 2002 (FastSLAM), 2003 (FastSLAM 2.0, §4.3 unknown association),
in full in :mod:`slamkit.filtering.fastslam`; Liu & Chen 1998 (``N_eff``), in
:mod:`slamkit.filtering.resampling`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Generic, Protocol, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from slamkit import association as da
from slamkit.errors import EstimatorError
from slamkit.filtering.common import (
    LANDMARK_SLOT_FILL,
    ParticleArrays,
    initial_control_bias,
    symmetrize,
    walk_control_bias,
)
from slamkit.filtering.resampling import (
    ResamplingScheme,
    effective_sample_size,
    normalize_log_weights,
    resample,
)
from slamkit.geometry import FloatArray
from slamkit.models import BearingRangeSensor, MotionModel, RangeSensor
from slamkit.models.sensors import SensorModel
from slamkit.progress import steps
from slamkit.types import Estimate, Log

__all__ = [
    "LandmarkParticles",
    "MLOptions",
    "MLStepResult",
    "ParticleFilter",
    "ParticleFilterOptions",
    "landmark_fields",
    "landmark_mixture",
    "maybe_resample",
    "measurement_rows",
    "ml_gate",
    "ml_update",
    "run_particle_filter",
    "walk_bias",
]


# ----------------------------------------------------------------------------- state


@dataclass(frozen=True, kw_only=True)
class LandmarkParticles(ParticleArrays):
    """What every particle of the family carries besides its pose (keyword fields, so that a
    subclass's pose fields come first in its constructor).

    ``counts``/``ids`` (unknown association: pruning counters and landmark ids unique over the
    run), ``bias`` (``control_bias_sigmas``: each particle's control offset ``(N, c)``) and
    ``desc_sum``/``desc_n`` (``assoc_descriptor_sigma``: per slot, the sum and the number of the
    descriptors paired with it) are None when their option is off."""

    SLOT_FILL: ClassVar[dict[str, Any]] = LANDMARK_SLOT_FILL

    mu: FloatArray  # (N, L, 2)
    Sigma: FloatArray  # (N, L, 2, 2)
    seen: np.ndarray  # (N, L) bool
    log_w: FloatArray  # (N,)
    counts: np.ndarray | None = None  # (N, L)
    ids: np.ndarray | None = None  # (N, L)
    bias: FloatArray | None = None  # (N, c)
    desc_sum: FloatArray | None = None  # (N, L)
    desc_n: np.ndarray | None = None  # (N, L)


S = TypeVar("S", bound=LandmarkParticles)


class ParticleFilterOptions(Protocol):
    """The options every filter of the family has (FastSLAMConfig, UFastSLAMConfig, ...)."""

    @property
    def particles(self) -> int: ...
    @property
    def resampling(self) -> ResamplingScheme: ...
    @property
    def resample_threshold(self) -> float: ...
    @property
    def association(self) -> str: ...
    @property
    def walks_bias(self) -> bool: ...
    @property
    def control_bias_sigmas(self) -> tuple[float, ...] | None: ...
    @property
    def control_bias_tau(self) -> float | None: ...
    @property
    def assoc_accept_prob(self) -> float: ...
    @property
    def assoc_new_prob(self) -> float: ...
    @property
    def assoc_accept_scale(self) -> float: ...
    @property
    def assoc_max_range(self) -> float | None: ...
    @property
    def assoc_fov(self) -> float: ...
    @property
    def assoc_prune(self) -> bool: ...
    @property
    def assoc_descriptor_sigma(self) -> float | None: ...
    @property
    def assoc_descriptor_new(self) -> bool: ...


C = TypeVar("C", bound=ParticleFilterOptions)


def landmark_fields(
    n: int, n_landmarks: int, config: ParticleFilterOptions | None = None, control_dim: int = 0,
    unknown: bool = False, who: str = "particle filter",
) -> dict[str, Any]:  # fmt: skip
    """The :class:`LandmarkParticles` fields of ``n`` particles with ``n_landmarks`` empty slots
    and equal weights; with ``config``, the arrays its options need (a zero control offset with
    ``control_bias_sigmas``; counters, ids and, with ``assoc_descriptor_sigma``, descriptor sums
    when ``unknown``)."""
    out: dict[str, Any] = {
        "mu": np.zeros((n, n_landmarks, 2)),
        "Sigma": np.tile(np.eye(2), (n, n_landmarks, 1, 1)),
        "seen": np.zeros((n, n_landmarks), dtype=bool),
        "log_w": np.full(n, -np.log(n)),
    }
    if config is None:
        return out
    if config.walks_bias:
        out["bias"] = initial_control_bias(config.control_bias_sigmas, n, control_dim, who)
    if unknown:
        out["counts"] = np.zeros((n, n_landmarks), np.int64)
        out["ids"] = np.full((n, n_landmarks), -1, np.int64)
        if config.assoc_descriptor_sigma is not None:
            out["desc_sum"] = np.zeros((n, n_landmarks))
            out["desc_n"] = np.zeros((n, n_landmarks), np.int64)
    return out


def walk_bias(
    st: S, u: ArrayLike, dt: float, sigmas: ArrayLike, normal: FloatArray,
    tau: float | None = None,
) -> tuple[S, FloatArray]:  # fmt: skip
    """One step of the particles' control offsets (:func:`~slamkit.filtering.common
    .walk_control_bias`: a random walk, or Gauss-Markov with correlation time ``tau``), and the
    controls ``u + b (N, c)`` the step then uses in every motion draw, proposal and
    association."""
    assert st.bias is not None
    b, u = walk_control_bias(st.bias, u, dt, sigmas, normal, tau)
    return replace(st, bias=b), u


# ----------------------------------------------------------------------------- finishing


def maybe_resample(
    st: S, scheme: ResamplingScheme, threshold: float, rng: np.random.Generator
) -> tuple[S, np.ndarray | None]:
    """Resample particles with normalised weights when ``N_eff < threshold · N`` (Liu & Chen
    1998's effective sample size); returns the particles and the ancestor indices (None: kept)."""
    if effective_sample_size(st.log_w) < threshold * len(st.log_w):
        idx = resample(scheme, np.exp(st.log_w), rng)
        return st.take(idx), idx
    return st, None


def landmark_mixture(st: LandmarkParticles) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Weighted mean of the landmark means ``(L, 2)``, the mixture's covariance
    ``Σ w_i (Σ_i + (μ_i − μ̄)(μ_i − μ̄)ᵀ)`` ``(L, 2, 2)`` and which slots any particle has seen
    ``(L,)``."""
    w = np.exp(normalize_log_weights(st.log_w))
    mean = np.einsum("n,nlk->lk", w, st.mu)
    d = st.mu - mean[None]
    cov = np.einsum("n,nlij->lij", w, st.Sigma) + np.einsum("n,nli,nlj->lij", w, d, d)
    return mean, symmetrize(cov), np.asarray(st.seen.any(0))


def measurement_rows(
    log: Log, R: FloatArray, who: str
) -> tuple[SensorModel, FloatArray, FloatArray]:
    """The sensor model of a log's measurements and their rows: range and bearing ``(M, 2)``
    with ``R (M, 2, 2)``, or for range-only data the ranges ``(M, 1)`` with ``R[:, :1, :1]``
    (a log that mixes the two is refused)."""
    meas = log.measurements
    ro = meas.range_only
    if len(meas) and ro.any() and not ro.all():
        raise EstimatorError(
            f"{who} on '{log.name}': mixed range-only and bearing-range measurements are not "
            "supported"
        )
    if len(meas) and ro.all():
        return RangeSensor(log.sensor_offset), meas.range[:, None], R[:, :1, :1]
    return BearingRangeSensor(log.sensor_offset), np.column_stack([meas.range, meas.bearing]), R


# ----------------------------------------------------------------------------- unknown association


@dataclass(frozen=True)
class MLOptions:
    """The settings of per-particle ML association (a config's ``assoc_*`` options, with the
    sensor range the run uses): gate probabilities, the acceptance test's σ multiplier of R, the
    range beyond which rows are rejected and landmarks not expected to be seen, the field of
    view's half-angle, counter pruning, and the descriptor cue
    (:class:`~slamkit.filtering.common.FilterAssociationOptions`)."""

    accept_prob: float = 0.999
    new_prob: float = 0.99999
    accept_scale: float = 1.0
    max_range: float | None = None
    fov: float = float(np.pi)
    prune: bool = True
    descriptor_sigma: float | None = None
    descriptor_new: bool = True

    @classmethod
    def of(cls, config: ParticleFilterOptions, max_range: float | None) -> MLOptions:
        return cls(config.assoc_accept_prob, config.assoc_new_prob, config.assoc_accept_scale,
                   max_range, config.assoc_fov, config.assoc_prune,
                   config.assoc_descriptor_sigma, config.assoc_descriptor_new)  # fmt: skip


@dataclass(frozen=True)
class MLStepResult(Generic[S]):
    """Result of one step with per-particle ML association: the particles (not resampled), the
    landmark id every row went to in every particle ``(N, M)`` (−2 rejected), the association
    among the slots before the step ``(N, M)`` (slot, NEW or REJECT), and the next free landmark
    id."""

    particles: S
    rows: np.ndarray
    assoc: np.ndarray
    next_id: int

    def widen(self, use: np.ndarray) -> MLStepResult[S]:
        """This result of the rows ``use`` (M,) bool of a step, with the others rejected."""
        n, m = self.rows.shape[0], len(use)
        rows = np.full((n, m), da.REJECT, np.int64)
        assoc = np.full((n, m), da.REJECT, np.int64)
        rows[:, use], assoc[:, use] = self.rows, self.assoc
        return MLStepResult(self.particles, rows, assoc, self.next_id)


#: A method's update of the gathered particles ``(g, rows, z, R) -> g``: slot ``j`` of particle
#: ``n`` holds the landmark its association paired with row ``j`` (``seen[n, j]`` False where
#: unpaired); the proposal, weight and landmark update run on them as with known ids.
Correct = Callable[[S, np.ndarray, FloatArray, FloatArray], S]
#: Where a method starts the new landmarks ``(out, g, n_i, m_i) -> (μ (K, 2), Σ (K, 2, 2))``:
#: row ``m_i[k]`` in particle ``n_i[k]``, from the step's particles ``out`` (poses drawn) or the
#: gathered ones ``g`` after the update.
NewLandmarks = Callable[[S, S, np.ndarray, np.ndarray], tuple[FloatArray, FloatArray]]


def ml_gate(
    st: LandmarkParticles, z: FloatArray, R: FloatArray, sensor: BearingRangeSensor,
    pose: FloatArray, pose_cov: FloatArray | None, accept_scale: float = 1.0,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray | None]:  # fmt: skip
    """Individual compatibility of rows ``z (M, 2)`` with every particle's landmarks, seen from
    ``pose (N, 3)`` with uncertainty ``pose_cov (N, 3, 3)`` (None: the pose is exact).

    The gate is linearised: ``S = H_x P H_xᵀ + H_m Σ H_mᵀ + R`` at the means
    (:func:`~slamkit.association.predict`); empty slots are parked far away (their values are
    never used, only kept finite). Returns ``ẑ (N, L, 2)``, ``D² (N, M, L)``,
    ``log det 2πS (N, M, L)`` and, when ``accept_scale ≠ 1``, the acceptance test's D² with
    ``accept_scale² R`` (else None)."""
    lm = np.where(st.seen[..., None], st.mu, pose[:, None, :2] + np.array([1e6, 0.0]))
    z_hat, _, _, C = da.predict(sensor, pose, lm, pose_cov, st.Sigma)  # (N, L, 2), (N, L, 2, 2)
    D2, logdet = da.mahalanobis2(z, z_hat, C[:, None] + R[None, :, None])
    D2a = None if accept_scale == 1.0 else (
        da.mahalanobis2(z, z_hat, C[:, None] + accept_scale**2 * R[None, :, None])[0])  # fmt: skip
    return z_hat, D2, logdet, D2a


def ml_update(
    st: S,
    z: FloatArray,
    R: FloatArray,
    sensor: BearingRangeSensor,
    pose: FloatArray,
    pose_cov: FloatArray | None,
    correct: Correct[S],
    new_landmarks: NewLandmarks[S],
    *,
    next_id: int,
    options: MLOptions,
    descriptors: FloatArray | None = None,
    who: str = "ml_update",
) -> MLStepResult[S]:
    """The update half of a step with per-particle maximum-likelihood association (Montemerlo
    et al. 2003 §4.3), vectorised over particles: ``st`` carries ``counts`` and ``ids``, rows
    ``z (M, 2)``, ``R (M, 2, 2)`` with ``M ≥ 1``.

    Per particle, each row goes to ``argmax_l log N(z; ẑ_l, S_l)`` inside the acceptance gate
    (:func:`ml_gate` at ``pose``, ``pose_cov``; exclusive within the scan,
    :func:`~slamkit.association.ml_scan`); a row beyond ``options.max_range`` is rejected after
    the scan. The paired landmarks are gathered per particle into ``M`` slots
    (``take_along_axis``; unpaired rows get finite stand-ins and are "not mapped") and
    ``correct`` runs on them exactly as with known ids. Then a NEW row weighs the particle by
    Montemerlo's ``p₀``, the density at the new-landmark gate, ``log p₀ = −½ (χ²_new + log det
    2πR)``, and its landmark (``new_landmarks``) goes into a free slot (the capacity doubles
    when short); a rejected (ambiguous) row weighs it by its best candidate's likelihood; the
    updated landmarks are scattered back; counters (+1 paired, −1 predicted visible and not
    paired, removed below 0; Montemerlo et al. 2003 §4.3.4) when ``options.prune`` and
    ``options.max_range`` are set.

    With ``options.descriptor_sigma`` (``st`` then carries ``desc_sum``/``desc_n``) the rows'
    ``descriptors (M,)`` are a third measured component, independent of range and bearing, of
    variance ``σ_d²`` about the landmark's value: each pair's ``D²`` gains
    :func:`~slamkit.association.descriptor_d2` against the particle's mean of that landmark, its
    gates a degree of freedom, its likelihood the descriptor's density; a new landmark's ``p₀``
    is taken at the 3-dof gate with ``σ_d²`` in the volume (:func:`~slamkit.association
    .ml_with_descriptor`). ``descriptor_new=False`` keeps the new-landmark test on range and
    bearing.
    """
    if st.counts is None or st.ids is None:
        raise EstimatorError(f"{who}: the particle set has no counters/ids")
    L = st.seen.shape[1]
    N, M = len(st.log_w), len(z)
    o = options
    valid = st.seen
    z_hat, D2, logdet, D2a = ml_gate(st, z, R, sensor, pose, pose_cov, o.accept_scale)
    scan = da.ml_scan(D2, logdet, D2a, R, valid, o.accept_prob, o.new_prob,
                      descriptors=descriptors, desc_sum=st.desc_sum, desc_n=st.desc_n,
                      descriptor_sigma=o.descriptor_sigma, descriptor_new=o.descriptor_new,
                      who=who)  # fmt: skip
    assoc, D2, logdet, log_p0, cue = scan.assoc, scan.D2, scan.logdet, scan.log_p0, scan.cue
    far = np.zeros(M, bool) if o.max_range is None else z[:, 0] > o.max_range
    assoc[:, far] = da.REJECT
    ll = np.where(valid[:, None, :], -0.5 * (D2 + logdet), -np.inf)
    # the paired rows, gathered per particle: row j of particle n is landmark assoc[n, j]
    mapped = assoc >= 0
    cols = np.maximum(assoc, 0)
    mu_g = np.take_along_axis(st.mu, cols[..., None], 1)  # (N, M, 2)
    Sig_g = np.take_along_axis(st.Sigma, cols[..., None, None], 1)
    filler = sensor.inverse(pose[:, None, :], z[None])  # finite stand-ins for unpaired rows
    mu_g = np.where(mapped[..., None], mu_g, filler)
    Sig_g = np.where(mapped[..., None, None], Sig_g, np.eye(2))
    g = replace(st, mu=mu_g, Sigma=Sig_g, seen=mapped, counts=None, ids=None, bias=None,
                desc_sum=None, desc_n=None)  # fmt: skip
    g = correct(g, np.arange(M), z, R)
    # rows not paired: p₀ for a new landmark, the best candidate's likelihood for a rejected one
    best = ll.max(-1) if L else np.full((N, M), -np.inf)
    rej = (assoc == da.REJECT) & ~far[None]
    extra = np.where(assoc == da.NEW, log_p0[None], np.where(rej, best, 0.0))
    if cue is not None:  # a paired row's weight: its descriptor's likelihood too
        extra = extra + cue.paired(assoc)
    log_w = g.log_w + extra.sum(1)
    # scatter the updated landmark filters back, counters (Montemerlo et al. 2003 §4.3.4)
    pl = da.scatter_paired(st.mu, st.Sigma, st.seen, st.counts, st.ids, assoc, g.mu, g.Sigma,
                           prune=o.prune, z_hat=z_hat, valid=valid, max_range=o.max_range,
                           fov=o.fov)  # fmt: skip
    rows = pl.rows
    desc_sum, desc_n = st.desc_sum, st.desc_n
    if cue is not None:
        assert desc_sum is not None and desc_n is not None and descriptors is not None
        desc_sum, desc_n = da.descriptors_after_step(desc_sum, desc_n, assoc, descriptors)
    out = replace(g, mu=pl.mu, Sigma=pl.Sigma, seen=pl.seen, log_w=log_w, counts=pl.counts,
                  ids=pl.ids, bias=st.bias, desc_sum=desc_sum, desc_n=desc_n)  # fmt: skip
    # new landmarks into free slots (growing the capacity when a particle has too few)
    is_new = assoc == da.NEW
    short = int((is_new.sum(1) - (~pl.seen).sum(1)).max())
    if short > 0:
        out = out.add_slots(max(L, short))
    assert out.counts is not None and out.ids is not None
    n_i, m_i, slot, next_id = da.place_new_landmarks(out.seen, out.counts, out.ids, rows, is_new,
                                                     next_id)  # fmt: skip
    if len(n_i):
        out.mu[n_i, slot], out.Sigma[n_i, slot] = new_landmarks(out, g, n_i, m_i)
        if out.desc_sum is not None and out.desc_n is not None and descriptors is not None:
            da.place_new_descriptors(out.desc_sum, out.desc_n, n_i, slot, descriptors[m_i])
    return MLStepResult(out, rows, assoc, next_id)


# ----------------------------------------------------------------------------- the filter


@dataclass
class ParticleFilter(Generic[S, C]):
    """A particle filter of the family over a run: the particles and the bookkeeping every
    method shares; a method implements the hooks (module docstring).

    ``Q`` in the steps is the control noise in the form the method takes it (FastSLAM the
    covariance, the unscented filters a square root of it)."""

    motion: MotionModel
    sensor: SensorModel
    config: C
    rng: np.random.Generator
    particles: S
    #: known ids: landmark id → slot
    index: dict[int, int] = field(default_factory=dict)
    resample_count: int = 0
    #: steps taken (for error messages)
    k: int = 0
    #: unknown association: next landmark id, sensor range (gating and pruning)
    next_id: int = 0
    max_range: float | None = None
    #: resampling indices of the last :meth:`finish` (None: not resampled) and the normalised
    #: log-weights it resampled from
    last_resample: np.ndarray | None = None
    last_log_w: FloatArray | None = None
    #: with a control offset: its weighted mean over the particles at every :meth:`finish`
    bias_means: list[FloatArray] = field(default_factory=list)

    #: the method's name in messages
    NAME: ClassVar[str] = "particle filter"
    #: whether :meth:`finish` may resample after the rows of the first pose
    RESAMPLE_FIRST: ClassVar[bool] = True

    @property
    def unknown(self) -> bool:
        """Whether the particles associate the rows themselves (``association="ml"``)."""
        return self.config.association == "ml"

    @property
    def ml_options(self) -> MLOptions:
        return MLOptions.of(self.config, self.max_range)

    def slot(self, lid: int) -> int:
        """The landmark slot of a known id, allocating one (the capacity doubles when full)."""
        if lid < 0:
            raise EstimatorError(
                f"{self.NAME} with association='known' needs known data association; got "
                f"landmark id -1 at step {self.k} (set association='ml')"
            )
        if lid not in self.index:
            L = self.particles.mu.shape[1]
            if len(self.index) >= L:  # grow the landmark axis (doubling)
                self.particles = self.particles.add_slots(L)
            self.index[lid] = len(self.index)
        return self.index[lid]

    def walk(self, u: ArrayLike, dt: float, normal: FloatArray | None) -> ArrayLike:
        """The controls of this step: ``u``, or with a control offset ``u + b`` per particle
        after the offset's step with the standard normals ``normal (N, c)``."""
        if normal is None:
            return u
        cfg = self.config
        self.particles, u = walk_bias(self.particles, u, dt, cfg.control_bias_sigmas or (),
                                      normal, cfg.control_bias_tau)  # fmt: skip
        return u

    def finish(self, resample_now: bool = True) -> S:
        """Normalise the weights and, with ``resample_now``, resample if ``N_eff`` is low;
        returns the weighted particles before resampling (the estimate is read off them)."""
        st = replace(self.particles, log_w=normalize_log_weights(self.particles.log_w))
        self.last_log_w = st.log_w
        self.last_resample = None
        if st.bias is not None:
            self.bias_means.append(np.exp(st.log_w) @ st.bias)
        out = st
        if resample_now:
            out, self.last_resample = maybe_resample(st, self.config.resampling,
                                                     self.config.resample_threshold, self.rng)  # fmt: skip
            self.resample_count += self.last_resample is not None
        self.particles = out
        return st

    def step(
        self, u: ArrayLike, Q: FloatArray, dt: float, ids: ArrayLike, z: FloatArray, R: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Predict, update with the measurements ``z (J, m)`` of landmarks ``ids`` and resample
        if needed; returns the pose estimate (weighted mean, covariance) before resampling."""
        return self.readout(self.finish(self._step(u, Q, dt, ids, z, R)))

    def step_unknown(
        self, u: ArrayLike, Q: FloatArray, dt: float, z: FloatArray, R: FloatArray,
        descriptors: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:  # fmt: skip
        """:meth:`step` with per-particle ML association; returns the pose estimate and the
        landmark id of every row in every particle ``(N, M)`` (before resampling;
        :attr:`last_resample` maps the new particles to these rows). ``descriptors (M,)``: the
        rows' descriptors, with ``assoc_descriptor_sigma``."""
        rows, resample_now = self._step_unknown(u, Q, dt, z, R, descriptors)
        return (*self.readout(self.finish(resample_now)), rows)

    def _step(
        self, u: ArrayLike, Q: FloatArray, dt: float, ids: ArrayLike, z: FloatArray, R: FloatArray
    ) -> bool:
        self.k += 1
        ids = np.asarray(ids, dtype=np.int64)
        m = self.sensor.dim
        z = np.asarray(z, dtype=float).reshape(len(ids), m)
        R = np.asarray(R, dtype=float).reshape(len(ids), m, m)
        cols = np.array([self.slot(int(i)) for i in ids], dtype=np.int64)
        return self.advance(u, Q, dt, cols, z, R)

    def _step_unknown(
        self, u: ArrayLike, Q: FloatArray, dt: float, z: FloatArray, R: FloatArray,
        descriptors: FloatArray | None,
    ) -> tuple[np.ndarray, bool]:  # fmt: skip
        if not isinstance(self.sensor, BearingRangeSensor):
            raise EstimatorError(f"{self.NAME} association='ml' needs bearing-range measurements")
        self.k += 1
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        R = np.asarray(R, dtype=float).reshape(len(z), 2, 2)
        return self.advance_unknown(u, Q, dt, z, R, descriptors)

    # --- the method's hooks

    def advance(
        self, u: ArrayLike, Q: FloatArray, dt: float, cols: np.ndarray, z: FloatArray,
        R: FloatArray,
    ) -> bool:  # fmt: skip
        """One step without resampling on the rows of landmark slots ``cols``; returns whether
        :meth:`finish` may resample after it."""
        raise NotImplementedError

    def advance_unknown(
        self, u: ArrayLike, Q: FloatArray, dt: float, z: FloatArray, R: FloatArray,
        descriptors: FloatArray | None,
    ) -> tuple[np.ndarray, bool]:  # fmt: skip
        """:meth:`advance` with ML association (:func:`ml_update`); returns the rows' landmark
        ids ``(N, M)`` and whether :meth:`finish` may resample."""
        raise NotImplementedError

    def observe_first(self, ids: np.ndarray, z: FloatArray, R: FloatArray) -> None:
        """Map the rows of landmarks ``ids`` at the first pose (before any control) from the
        initial particles."""
        raise NotImplementedError

    def observe_first_unknown(
        self, z: FloatArray, R: FloatArray, descriptors: FloatArray | None
    ) -> np.ndarray:
        """:meth:`observe_first` with ML association; returns the rows' landmark ids."""
        raise NotImplementedError

    def readout(self, st: S) -> tuple[FloatArray, FloatArray]:
        """The pose estimate (mean, covariance) of weighted particles."""
        raise NotImplementedError

    def record(self, st: S) -> Any:
        """What a run keeps of every step's weighted particles (default: :meth:`readout`)."""
        return self.readout(st)

    def pose_estimates(self, records: list[Any]) -> tuple[FloatArray, FloatArray]:
        """The poses ``(K, 3)`` and covariances ``(K, 3, 3)`` of a run's :meth:`record` s."""
        return np.array([m for m, _ in records]), np.array([c for _, c in records])

    def run_params(self) -> dict[str, Any]:
        """What the method adds to the Estimate's ``params`` at the end of a run."""
        return {}


def run_particle_filter(
    log: Log,
    filt: ParticleFilter[Any, Any],
    zall: FloatArray,
    R: FloatArray,
    Q: FloatArray,
    method: str,
    params: dict[str, object],
) -> Estimate:
    """Run a filter over a whole log and package the :class:`~slamkit.types.Estimate`: ``zall
    (M, m)``, ``R (M, m, m)`` every measurement row, ``Q`` the control noise per step as the
    method takes it.

    Known ids: the map is the weighted mixture of the particles' landmark filters
    (:func:`landmark_mixture`). Unknown association (``filt.unknown``): the map is the most
    likely particle's (by the last step's weights, through the last resampling), with ids unique
    over the run, and ``params["association_ids"]`` that particle's association of every row,
    traced back through its resampling ancestry. Every step's time includes its share of the
    pose read-out at the end (:meth:`ParticleFilter.pose_estimates`)."""
    meas = log.measurements
    unknown = filt.unknown
    desc = None
    if unknown:
        if not isinstance(filt.sensor, BearingRangeSensor):
            raise EstimatorError(
                f"{method} on '{log.name}': association='ml' needs bearing-range measurements "
                "(range-only rows need known ids)"
            )
        cfg = filt.config
        filt.max_range = da.ml_max_range(cfg.assoc_max_range, log)
        desc = da.descriptors_for(cfg.assoc_descriptor_sigma, log, method)
    n = log.num_poses
    secs = np.empty(n - 1)
    dt = log.dt
    # per step: the rows' ids in every particle and the resampling that followed (for tracing
    # the chosen particle's association back through its ancestry)
    history: list[da.StepAssociation] = []
    sl = meas.at_pose(0)
    rows: np.ndarray | None = None
    if sl.stop > sl.start:  # the rows at pose 0: mapped from the initial particles (no motion)
        if unknown:
            rows = filt.observe_first_unknown(zall[sl], R[sl], None if desc is None else desc[sl])
        else:
            filt.observe_first(meas.landmark_id[sl], zall[sl], R[sl])
    records = [filt.record(filt.finish(resample_now=filt.RESAMPLE_FIRST))]
    if rows is not None:
        history.append((sl, rows, filt.last_resample))
    for k in steps(n - 1, method):  # recursion in time
        t0 = time.perf_counter()
        sl = meas.at_pose(k + 1)
        if unknown:
            rows, resample_now = filt._step_unknown(log.controls[k], Q[k], dt[k], zall[sl], R[sl],
                                                    None if desc is None else desc[sl])  # fmt: skip
        else:
            resample_now = filt._step(log.controls[k], Q[k], dt[k], meas.landmark_id[sl],
                                      zall[sl], R[sl])  # fmt: skip
        records.append(filt.record(filt.finish(resample_now)))
        if unknown and (sl.stop > sl.start or filt.last_resample is not None):
            assert rows is not None
            history.append((sl, rows, filt.last_resample))
        secs[k] = time.perf_counter() - t0
    t0 = time.perf_counter()
    poses, covs = filt.pose_estimates(records)
    secs += (time.perf_counter() - t0) / max(n - 1, 1)  # the read-out's share of every step
    params = dict(params)
    params["resample_count"] = filt.resample_count
    st = filt.particles
    if unknown:
        # the most likely particle: by the weights of the last step (through the last resampling)
        assert filt.last_log_w is not None and st.ids is not None
        lw = filt.last_log_w
        best = int(np.argmax(lw if filt.last_resample is None else lw[filt.last_resample]))
        assoc = da.trace_associations(history, len(meas), best)
        keep = np.nonzero(st.seen[best])[0]
        lms = {int(st.ids[best, j]): st.mu[best, j] for j in keep}
        lcovs = {int(st.ids[best, j]): st.Sigma[best, j] for j in keep}
        params.update(
            association_ids=assoc.tolist(), landmarks_created=filt.next_id,
            rows_rejected=int((assoc == da.REJECT).sum()), assoc_max_range_used=filt.max_range,
            map="most likely particle",
        )  # fmt: skip
    else:
        mean, cov, seen = landmark_mixture(st)
        lms = {lid: mean[c] for lid, c in filt.index.items() if seen[c]}
        lcovs = {lid: cov[c] for lid, c in filt.index.items() if seen[c]}
    if filt.bias_means:
        params["control_bias_mean"] = np.array(filt.bias_means).tolist()
    params.update(filt.run_params())
    return Estimate(
        times=log.times, poses=poses, method=method, pose_covariances=covs, landmarks=lms,
        landmark_covariances=lcovs, online_poses=poses, online_pose_covariances=covs,
        step_seconds=secs, params=params,
    )  # fmt: skip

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

The filter over a run (slots for known ids, resampling bookkeeping, the recursion in time, the
Estimate) is :mod:`slamkit.filtering.particle_filter`; a method of the family supplies its
particle class, its steps and read-out there.

References: Montemerlo et al. 2002 (FastSLAM), 2003 (FastSLAM 2.0, §4.3 unknown association),
in full in :mod:`slamkit.filtering.fastslam`; Liu & Chen 1998 (``N_eff``), in
:mod:`slamkit.filtering.resampling`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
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
from slamkit.models import BearingRangeSensor

__all__ = [
    "LandmarkParticles",
    "MLOptions",
    "MLStepResult",
    "ParticleFilterOptions",
    "landmark_fields",
    "landmark_mixture",
    "maybe_resample",
    "ml_gate",
    "ml_update",
    "option_fields",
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


def landmark_fields(n: int, n_landmarks: int) -> dict[str, Any]:
    """The :class:`LandmarkParticles` fields of ``n`` particles with ``n_landmarks`` empty slots
    and equal weights (a method's ``initial`` particles)."""
    return {
        "mu": np.zeros((n, n_landmarks, 2)),
        "Sigma": np.tile(np.eye(2), (n, n_landmarks, 1, 1)),
        "seen": np.zeros((n, n_landmarks), dtype=bool),
        "log_w": np.full(n, -np.log(n)),
    }


def option_fields(
    config: ParticleFilterOptions,
    n: int,
    n_landmarks: int,
    control_dim: int,
    unknown: bool,
    who: str,
) -> dict[str, Any]:
    """The arrays the options of ``config`` add to ``n`` particles with ``n_landmarks`` slots: a
    zero control offset with ``control_bias_sigmas``; counters, ids and, with
    ``assoc_descriptor_sigma``, descriptor sums when ``unknown``."""
    out: dict[str, Any] = {}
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
    st: S,
    u: ArrayLike,
    dt: float,
    sigmas: ArrayLike,
    normal: FloatArray,
    tau: float | None = None,
) -> tuple[S, FloatArray]:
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
        return cls(
            config.assoc_accept_prob,
            config.assoc_new_prob,
            config.assoc_accept_scale,
            max_range,
            config.assoc_fov,
            config.assoc_prune,
            config.assoc_descriptor_sigma,
            config.assoc_descriptor_new,
        )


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


#: the option arrays the gathered particles do without (the method's update only reads the pose,
#: the landmark filters and the weights)
_NOT_GATHERED: dict[str, Any] = dict.fromkeys(("counts", "ids", "bias", "desc_sum", "desc_n"))


def ml_gate(
    st: LandmarkParticles,
    z: FloatArray,
    R: FloatArray,
    sensor: BearingRangeSensor,
    pose: FloatArray,
    pose_cov: FloatArray | None,
    accept_scale: float = 1.0,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray | None]:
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
    D2a = (
        None
        if accept_scale == 1.0
        else (da.mahalanobis2(z, z_hat, C[:, None] + accept_scale**2 * R[None, :, None])[0])
    )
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
    is taken at the 3-dof gate with ``σ_d²`` in the volume
    (:func:`~slamkit.association.ml_with_descriptor`). ``descriptor_new=False`` keeps the
    new-landmark test on range and bearing.
    """
    if st.counts is None or st.ids is None:
        raise EstimatorError(f"{who}: the particle set has no counters/ids")
    L = st.seen.shape[1]
    N, M = len(st.log_w), len(z)
    o = options
    valid = st.seen
    z_hat, D2, logdet, D2a = ml_gate(st, z, R, sensor, pose, pose_cov, o.accept_scale)
    scan = da.ml_scan(
        D2,
        logdet,
        D2a,
        R,
        valid,
        o.accept_prob,
        o.new_prob,
        descriptors=descriptors,
        desc_sum=st.desc_sum,
        desc_n=st.desc_n,
        descriptor_sigma=o.descriptor_sigma,
        descriptor_new=o.descriptor_new,
        who=who,
    )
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
    g = replace(st, mu=mu_g, Sigma=Sig_g, seen=mapped, **_NOT_GATHERED)
    g = correct(g, np.arange(M), z, R)
    # rows not paired: p₀ for a new landmark, the best candidate's likelihood for a rejected one
    best = ll.max(-1) if L else np.full((N, M), -np.inf)
    rej = (assoc == da.REJECT) & ~far[None]
    extra = np.where(assoc == da.NEW, log_p0[None], np.where(rej, best, 0.0))
    if cue is not None:  # a paired row's weight: its descriptor's likelihood too
        extra = extra + cue.paired(assoc)
    log_w = g.log_w + extra.sum(1)
    # scatter the updated landmark filters back, counters (Montemerlo et al. 2003 §4.3.4)
    pl = da.scatter_paired(
        st.mu,
        st.Sigma,
        st.seen,
        st.counts,
        st.ids,
        assoc,
        g.mu,
        g.Sigma,
        prune=o.prune,
        z_hat=z_hat,
        valid=valid,
        max_range=o.max_range,
        fov=o.fov,
    )
    rows = pl.rows
    desc_sum, desc_n = st.desc_sum, st.desc_n
    if cue is not None:
        assert desc_sum is not None and desc_n is not None and descriptors is not None
        desc_sum, desc_n = da.descriptors_after_step(desc_sum, desc_n, assoc, descriptors)
    out = replace(
        g,
        mu=pl.mu,
        Sigma=pl.Sigma,
        seen=pl.seen,
        log_w=log_w,
        counts=pl.counts,
        ids=pl.ids,
        bias=st.bias,
        desc_sum=desc_sum,
        desc_n=desc_n,
    )
    # new landmarks into free slots (growing the capacity when a particle has too few)
    is_new = assoc == da.NEW
    short = int((is_new.sum(1) - (~pl.seen).sum(1)).max())
    if short > 0:
        out = out.add_slots(max(L, short))
    assert out.counts is not None and out.ids is not None
    n_i, m_i, slot, next_id = da.place_new_landmarks(
        out.seen, out.counts, out.ids, rows, is_new, next_id
    )
    if len(n_i):
        out.mu[n_i, slot], out.Sigma[n_i, slot] = new_landmarks(out, g, n_i, m_i)
        if out.desc_sum is not None and out.desc_n is not None and descriptors is not None:
            da.place_new_descriptors(out.desc_sum, out.desc_n, n_i, slot, descriptors[m_i])
    return MLStepResult(out, rows, assoc, next_id)

"""Pieces every filter shares: Kalman updates in Joseph form, symmetrisation, Gaussian
log-densities and weighted pose statistics, all vectorised over leading axes.

References
----------
Y. Bar-Shalom, X. R. Li, T. Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, Wiley 2001, §5.2 (Joseph form, eq. 5.2.3-18).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar, Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from slamkit.association import check_accept_scale, check_descriptor_sigma
from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, circular_mean, wrap
from slamkit.noise import per_metre_control_cov
from slamkit.types import Log
from slamkit.validation import Bound, check_memory

__all__ = [
    "CONTROL_BIAS_BOUNDS",
    "FILTER_ASSOCIATION_BOUNDS",
    "LANDMARK_SLOT_FILL",
    "NOISE_OVERRIDE_BOUNDS",
    "ControlBiasOptions",
    "ControlNoiseUnit",
    "FilterAssociationOptions",
    "KalmanUpdate",
    "ParticleArrays",
    "check_particle_memory",
    "control_noise_per_metre",
    "filter_noise",
    "gaussian_logpdf",
    "inv2",
    "joseph_update",
    "noise_overrides",
    "symmetrize",
    "unique_batches",
    "validate_association_options",
    "weighted_mean_cov",
    "weighted_pose_mean_cov",
    "with_log_range_scale",
]

LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class FilterAssociationOptions:
    """The association options the EKF, FastSLAM and UFastSLAM configs share (each filter
    documents its own ``association`` kinds and what ``assoc_descriptor_sigma`` does in it).

    assoc_accept_prob, assoc_new_prob : float
        χ² probabilities of the acceptance and new-landmark gates (2 dof).
    assoc_accept_scale : float
        σ multiplier of R in the acceptance test only; the likelihoods, the new-landmark test and
        the updates keep R (:attr:`slamkit.association.AssociationConfig.accept_scale`).
    assoc_descriptor_sigma : float or None
        σ of the Log's measured descriptor (Victoria: trunk diameter [m]) as an association cue.
        Not in the papers; None (default): unused.
    assoc_descriptor_new : bool
        Whether the descriptor enters the new-landmark test too
        (:attr:`slamkit.association.AssociationConfig.descriptor_new`).
    assoc_prune : bool
        Montemerlo's counter pruning (needs a sensor range: ``assoc_max_range`` or the Log's
        ``meta["max_range"]``; without one nothing is pruned).
    assoc_max_range : float or None
        Rows measured beyond it are rejected, and landmarks predicted beyond it are neither
        candidates nor expected to be seen (default: the Log's ``meta["max_range"]`` if any,
        else unlimited).
    assoc_fov : float
        Half-angle of the field of view for "expected to be seen" (π = all round).
    """

    association: str = "known"
    assoc_accept_prob: float = 0.999
    assoc_new_prob: float = 0.99999
    assoc_accept_scale: float = 1.0
    assoc_descriptor_sigma: float | None = None
    assoc_descriptor_new: bool = True
    assoc_prune: bool = True
    assoc_max_range: float | None = None
    assoc_fov: float = float(np.pi)


#: the bounds of :class:`FilterAssociationOptions`' numeric options (the order of the two gate
#: probabilities and the descriptor's association are checked by
#: :func:`validate_association_options`)
FILTER_ASSOCIATION_BOUNDS: dict[str, Bound] = {
    "assoc_accept_prob": "probability",
    "assoc_new_prob": "probability",
    "assoc_accept_scale": "sigma",
    "assoc_descriptor_sigma": "sigma",
    "assoc_max_range": "positive",
    "assoc_fov": "positive",
}


@dataclass(frozen=True)
class ControlBiasOptions:
    """A control offset every particle carries and samples (FastSLAM's and UFastSLAM's; in none of
    the papers they follow; :mod:`slamkit.filtering.fastslam`, "Control offset").

    control_bias_sigmas : tuple of float, optional
        Intensity per control component [unit/√s] of the offset ``b``; each step's prediction of
        a particle uses ``u + b``. None (default) or all zeros: no offset, the papers' filters and
        random numbers.
    control_bias_tau : float, optional
        The offset's correlation time [s]: None (default) a random walk, a value a first-order
        Gauss-Markov process of the same intensity (:func:`walk_control_bias`).
    """

    control_bias_sigmas: tuple[float, ...] | None = None
    control_bias_tau: float | None = None

    @property
    def walks_bias(self) -> bool:
        """Whether the particles carry a control offset (``control_bias_sigmas`` not all 0)."""
        return self.control_bias_sigmas is not None and any(self.control_bias_sigmas)


#: the bounds of :class:`ControlBiasOptions` (σ of 0: no offset in that component)
CONTROL_BIAS_BOUNDS: dict[str, Bound] = {
    "control_bias_sigmas": "sigma0",
    "control_bias_tau": "positive",
}


#: the bounds of the noise options the EKF's and FastSLAM's configs share: overrides of the
#: Log's Q and R, the per-metre model's floor, a known range scale
NOISE_OVERRIDE_BOUNDS: dict[str, Bound] = {
    "control_sigmas": "sigma",
    "control_floor_sigmas": "sigma0",
    "range_sigma": "sigma",
    "bearing_sigma": "sigma",
    "range_scale": "sigma",
}


def validate_association_options(
    config: FilterAssociationOptions, allowed: tuple[str, ...], hint: str
) -> None:
    """Check a filter config's ``association`` (one of ``allowed``; ``hint`` says where the other
    kinds live), its gate probabilities ``0 < assoc_accept_prob ≤ assoc_new_prob < 1``, and its
    ``assoc_descriptor_sigma`` (None, or a σ with NN or ML association)."""
    name = type(config).__name__
    if config.association not in allowed:
        raise EstimatorError(
            f"{name}: association must be one of {allowed}, got {config.association!r} ({hint})"
        )
    if not 0 < config.assoc_accept_prob <= config.assoc_new_prob < 1:
        raise EstimatorError(
            f"{name}: need 0 < assoc_accept_prob ≤ assoc_new_prob < 1, got "
            f"{config.assoc_accept_prob}, {config.assoc_new_prob}"
        )
    check_accept_scale(config.assoc_accept_scale, f"{name}.assoc_accept_scale")
    check_descriptor_sigma(
        config.assoc_descriptor_sigma,
        config.association,
        f"{name}.assoc_descriptor_sigma",
        ("nn", "ml"),
    )


def inv2(S: FloatArray) -> FloatArray:
    """Inverses of 2×2 matrices ``(..., 2, 2)`` by the explicit formula."""
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    det = a * d - b * c
    out = np.empty_like(S)
    out[..., 0, 0] = d / det
    out[..., 0, 1] = -b / det
    out[..., 1, 0] = -c / det
    out[..., 1, 1] = a / det
    return out


def unique_batches(cols: np.ndarray) -> list[np.ndarray]:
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


def symmetrize(P: ArrayLike) -> FloatArray:
    """``(P + Pᵀ) / 2`` over the last two axes."""
    P = np.asarray(P, dtype=float)
    return 0.5 * (P + np.swapaxes(P, -1, -2))


_PA = TypeVar("_PA", bound="ParticleArrays")

#: what a new landmark slot of the FastSLAM family holds: no mean, unit covariance, unseen,
#: pruning counter 0, no id (-1), no descriptor
LANDMARK_SLOT_FILL: dict[str, Any] = {
    "mu": 0.0,
    "Sigma": np.eye(2),
    "seen": False,
    "counts": 0,
    "ids": -1,
    "desc_sum": 0.0,
    "desc_n": 0,
}


class ParticleArrays:
    """Resampling and map growth for a frozen dataclass of particle arrays: every field has a
    leading particle axis ``N`` (or is ``None``, its option off), one is ``log_w``, and those
    named in ``SLOT_FILL`` have a landmark-slot axis second, ``(N, L, ...)``."""

    #: field → the contents of a new slot (broadcast over ``(N, extra, ...)``)
    SLOT_FILL: ClassVar[dict[str, Any]] = {}

    def take(self: _PA, idx: np.ndarray) -> _PA:
        """The particles ``idx`` (resampling), with equal weights."""
        n = len(idx)
        state: Any = self  # a mixin: the subclass is the dataclass
        rows = {f.name: v[idx] for f in fields(state) if (v := getattr(state, f.name)) is not None}
        rows["log_w"] = np.full(n, -np.log(n))
        return replace(state, **rows)

    @property
    def nbytes(self) -> int:
        """The bytes the particles' arrays hold."""
        state: Any = self
        arrays = [getattr(state, f.name) for f in fields(state)]
        return sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))

    def add_slots(self: _PA, extra: int) -> _PA:
        """The same particles with ``extra`` more landmark slots, filled per ``SLOT_FILL``
        (refused with one line when the grown arrays would not fit in the available memory)."""
        if extra <= 0:
            return self
        slots = [a for name in self.SLOT_FILL if (a := getattr(self, name)) is not None]
        if slots:
            n, L = slots[0].shape[:2]
            per_slot = sum(a.nbytes for a in slots) / max(L, 1)
            check_memory(
                2.0 * (self.nbytes + per_slot * extra),
                f"a particle filter with {n} particles × {L + extra} landmark slots",
                "fewer particles, or stricter association gates",
            )
        grown = {}
        for name, fill in self.SLOT_FILL.items():
            a = getattr(self, name)
            if a is not None:
                new = np.broadcast_to(np.asarray(fill, a.dtype), (a.shape[0], extra, *a.shape[2:]))
                grown[name] = np.concatenate([a, new], axis=1)
        state: Any = self
        return replace(state, **grown)


def check_particle_memory(
    one: ParticleArrays, n: int, what: str, per_particle: int = 0, shared: int = 0
) -> None:
    """Refuse ``n`` particles shaped like ``one`` (the arrays of a single particle, plus
    ``per_particle`` bytes of a step's work, e.g. sigma points, and ``shared`` bytes besides)
    when they would not fit in the available memory, before they are allocated
    (:func:`~slamkit.validation.check_memory`, naming ``what``). The estimate counts the
    particles twice: resampling holds the old set and the new one."""
    check_memory(2 * n * (one.nbytes + per_particle) + shared, what, "fewer particles")


@dataclass(frozen=True)
class KalmanUpdate:
    """Result of :func:`joseph_update`: new mean, covariance, innovation and its covariance."""

    x: FloatArray
    P: FloatArray
    nu: FloatArray
    S: FloatArray
    K: FloatArray


def joseph_update(
    x: ArrayLike, P: ArrayLike, H: ArrayLike, R: ArrayLike, nu: ArrayLike
) -> KalmanUpdate:
    """Kalman measurement update with the covariance in Joseph form, vectorised.

    ``S = H P Hᵀ + R``, ``K = P Hᵀ S⁻¹``, ``x⁺ = x + K ν``,
    ``P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ`` (Bar-Shalom et al. eq. 5.2.3-18; Herranz et al. 2016,
    Alg. 1 lines 15-19 with line 17 replaced by the Joseph form, which keeps P symmetric positive
    semi-definite under rounding), then symmetrised.

    Shapes: ``x (..., n)``, ``P (..., n, n)``, ``H (..., m, n)``, ``R (..., m, m)``,
    ``nu (..., m)`` (the innovation ``z − h(x)``, angles already wrapped).
    """
    x = np.asarray(x, dtype=float)
    P = np.asarray(P, dtype=float)
    H = np.asarray(H, dtype=float)
    R = np.asarray(R, dtype=float)
    nu = np.asarray(nu, dtype=float)
    PHt = P @ np.swapaxes(H, -1, -2)
    S = symmetrize(H @ PHt + R)
    try:
        K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)
    except np.linalg.LinAlgError:
        raise EstimatorError("Kalman update: innovation covariance S is singular") from None
    n = P.shape[-1]
    IKH = np.eye(n) - K @ H
    P_new = IKH @ P @ np.swapaxes(IKH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
    x_new = x + (K @ nu[..., None])[..., 0]
    return KalmanUpdate(x_new, symmetrize(P_new), nu, S, K)


def gaussian_logpdf(nu: ArrayLike, S: ArrayLike) -> FloatArray:
    """``log N(ν; 0, S)`` over leading axes; ``ν (..., m)``, ``S (..., m, m)``."""
    nu = np.asarray(nu, dtype=float)
    S = np.asarray(S, dtype=float)
    m = nu.shape[-1]
    if m == 1:
        s = S[..., 0, 0]
        return -0.5 * (nu[..., 0] ** 2 / s + np.log(s) + LOG_2PI)
    if m == 2:
        a, b, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
        det = a * d - b * b
        q = (d * nu[..., 0] ** 2 - 2 * b * nu[..., 0] * nu[..., 1] + a * nu[..., 1] ** 2) / det
        return -0.5 * (q + np.log(det) + 2 * LOG_2PI)
    L = np.linalg.cholesky(S)
    y = np.linalg.solve(L, nu[..., None])[..., 0]
    logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)
    return -0.5 * ((y**2).sum(-1) + logdet + m * LOG_2PI)


def weighted_mean_cov(
    points: ArrayLike, log_w: ArrayLike, axis: int = 0
) -> tuple[FloatArray, FloatArray]:
    """Weighted mean ``(..., d)`` and covariance ``(..., d, d)`` of ``points`` along ``axis``.

    ``log_w`` are (possibly unnormalised) log-weights with the shape of ``points`` minus its last
    axis. The covariance is the weighted second central moment ``Σ w_i (p_i − p̄)(p_i − p̄)ᵀ``.
    """
    p = np.asarray(points, dtype=float)
    ax = axis % p.ndim  # the particle axis, counted from the front in both arrays
    p = np.moveaxis(p, ax, -2)
    lw = np.moveaxis(np.asarray(log_w, dtype=float), ax, -1)
    w = np.exp(lw - lw.max(-1, keepdims=True))
    w /= w.sum(-1, keepdims=True)
    mean = (w[..., None] * p).sum(-2)
    d = p - mean[..., None, :]
    cov = np.einsum("...i,...ij,...ik->...jk", w, d, d)
    return mean, symmetrize(cov)


def weighted_pose_mean_cov(poses: ArrayLike, log_w: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Weighted mean pose (heading on the circle) and covariance of particles ``(N, 3)``.

    The heading mean is the circular mean; residuals are ``(Δx, Δy, wrap Δθ)`` about the mean.
    """
    poses = np.asarray(poses, dtype=float)
    lw = np.asarray(log_w, dtype=float)
    w = np.exp(lw - lw.max())
    w /= w.sum()
    mean = np.empty(3)
    mean[:2] = w @ poses[:, :2]
    mean[2] = circular_mean(poses[:, 2], w)
    d = poses - mean
    d[:, 2] = wrap(d[:, 2])
    cov = (w[:, None] * d).T @ d
    return mean, symmetrize(cov)


def noise_overrides(
    log: Log,
    control_sigmas: tuple[float, ...] | None,
    range_sigma: float | None,
    bearing_sigma: float | None,
) -> tuple[FloatArray, FloatArray]:
    """Q ``(K, c, c)`` and R ``(M, 2, 2)`` of a log with optional σ overrides applied.

    ``control_sigmas`` replaces Q by ``diag(σ²)`` (one σ per control component);
    ``range_sigma``/``bearing_sigma`` replace the diagonal entries of R.
    """
    K = log.num_steps
    c = log.motion.control_dim
    if control_sigmas is not None:
        if len(control_sigmas) != c:
            raise EstimatorError(
                f"control_sigmas has {len(control_sigmas)} values but the {log.motion.kind} "
                f"model of '{log.name}' has {c} control components"
            )
        Q = np.broadcast_to(np.diag(np.square(control_sigmas)), (K, c, c)).copy()
    else:
        Q = np.broadcast_to(log.control_cov, (K, c, c)).copy()
    M = len(log.measurements)
    R = np.broadcast_to(log.meas_cov, (M, 2, 2)).copy()
    if range_sigma is not None:
        R[:, 0, 0] = range_sigma**2
        R[:, 0, 1] = R[:, 1, 0] = 0.0
    if bearing_sigma is not None:
        R[:, 1, 1] = bearing_sigma**2
        R[:, 0, 1] = R[:, 1, 0] = 0.0
    return Q, R


_C = TypeVar("_C")


def with_log_range_scale(config: _C, log: Log) -> _C:
    """``config`` with its ``range_scale`` option, where unset (None), taken from the Log's
    calibrated range model (:attr:`slamkit.types.Log.range_scale`): the one place a filter's
    range model reads the dataset's scale."""
    if getattr(config, "range_scale", 1.0) is not None:
        return config
    out: _C = replace(config, range_scale=log.range_scale)  # type: ignore[type-var]
    return out


ControlNoiseUnit = Literal["step", "metre"]


def control_noise_per_metre(
    log: Log,
    control_sigmas: tuple[float, ...] | None,
    floor_sigmas: tuple[float, ...] | None = None,
) -> FloatArray:
    """Q ``(K, c, c)`` with σ per metre travelled in each step plus a floor in quadrature:
    ``Q_k = diag((σ d_k)² + σ_floor²)`` with ``d_k`` the step's length (``‖(Δx, Δy)‖`` for the
    odometry model, ``|v| dt`` for velocity models). A robot standing still then does not
    diffuse (the same rule as the smoothers' ``control_noise_unit='metre'``)."""
    if control_sigmas is None:
        raise EstimatorError(f"{log.name}: control noise per metre needs control_sigmas")
    c = log.motion.control_dim
    if len(control_sigmas) != c:
        raise EstimatorError(
            f"control_sigmas has {len(control_sigmas)} values but the {log.motion.kind} "
            f"model of '{log.name}' has {c} control components"
        )
    return per_metre_control_cov(
        log.controls, log.motion.kind, log.dt, control_sigmas, floor_sigmas
    )


def filter_noise(
    log: Log,
    control_sigmas: tuple[float, ...] | None,
    range_sigma: float | None,
    bearing_sigma: float | None,
    unit: ControlNoiseUnit = "step",
    floor_sigmas: tuple[float, ...] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """:func:`noise_overrides`, with Q per metre travelled when ``unit == "metre"``."""
    Q, R = noise_overrides(log, control_sigmas, range_sigma, bearing_sigma)
    if unit == "metre":
        Q = control_noise_per_metre(log, control_sigmas, floor_sigmas)
    return Q, R


def check_control_bias(
    sigmas: tuple[float, ...] | None, who: str, tau: float | None = None
) -> bool:
    """Validate a filter's ``control_bias_sigmas`` (finite, ≥ 0) and ``control_bias_tau``
    (None or > 0); whether the particles carry a control offset at all (not None, not all
    zero)."""
    if tau is not None and not tau > 0:
        raise EstimatorError(f"{who}: control_bias_tau must be > 0 [s], got {tau}")
    if sigmas is None:
        return False
    b = np.asarray(sigmas, dtype=float)
    if not (np.isfinite(b).all() and (b >= 0).all()):
        raise EstimatorError(f"{who}: control_bias_sigmas must be finite and >= 0, got {sigmas}")
    return bool(b.any())


def initial_control_bias(sigmas: tuple[float, ...] | None, n: int, c: int, who: str) -> FloatArray:
    """The particles' control offsets at the start, zero ``(n, c)``; ``sigmas`` must have one
    intensity per control."""
    if sigmas is None or len(sigmas) != c:
        raise EstimatorError(
            f"{who}: control_bias_sigmas has {len(sigmas or ())} values for {c} controls"
        )
    return np.zeros((n, c))


def walk_control_bias(
    bias: FloatArray,
    u: ArrayLike,
    dt: float,
    sigmas: ArrayLike,
    normal: FloatArray,
    tau: float | None = None,
) -> tuple[FloatArray, FloatArray]:
    """One step of the particles' control offsets (``normal`` the step's ``(N, c)`` standard
    normals), and the controls ``u + b (N, c)`` the step then uses (a control offset per
    particle: FastSLAM's and UFastSLAM's ``control_bias_sigmas``). With ``tau`` None a random
    walk, ``b ← b + σ √Δt ε``; with a finite correlation time a first-order Gauss-Markov process
    of the same intensity, ``b ← a b + σ √((1 − a²) τ / 2) ε``, ``a = e^{−Δt/τ}``, whose
    stationary SD is ``σ √(τ / 2)`` (and which is the walk for ``Δt ≪ τ``)."""
    sig = np.asarray(sigmas, dtype=float)
    if tau is None:
        b = bias + np.sqrt(dt) * sig * normal
    else:
        a = np.exp(-dt / tau)
        b = a * bias + sig * np.sqrt(-np.expm1(-2 * dt / tau) * tau / 2) * normal
    return b, np.asarray(u, dtype=float) + b

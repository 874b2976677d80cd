"""Factor-graph building from a :class:`~slamkit.types.Log` (seed 003 §4.3, Alg. 3 lines 1-16).

The graph of seed 003 eq. 16: a prior ``φ₀(x₀)`` on the first pose, between factors ``ψ(k−1, k)``
from the odometry, and one factor ``ψ(k_n, b_n)`` per measurement. Its negative log is the
least-squares problem of eq. 19.

- **Prior**: ``log.initial_pose`` with ``log.initial_cov``.
- **Odometry**: :func:`slamkit.smoothing.odometry.odometry_factors` — increments through the motion
  model, covariance ``G Q Gᵀ`` propagated through the composition when steps are merged.
- **Ranges** are taken from ``pose ⊕ log.sensor_offset``: GTSAM's ``RangeFactor2D`` when the
  offset is zero, ``RangeFactorWithTransform2D`` otherwise; with a range-bias variable,
  ``RangeFactorWithTransformBias2D`` (error ``‖m − s‖ + b − z``). The CMU loader attaches each
  range to the nearest pose in time (its own timestamp is kept in ``Measurements.time``); that
  approximation is accepted here (≤ half a step, ≤ 0.15 s on Plaza). Measured: the σ of the
  range residual against the truth is 0.5436 m at the attached pose and 0.5407 m at the range's
  own time on Plaza1 (0.5659 / 0.5611 m on Plaza2), so an interpolated-pose factor would gain
  < 0.01 m of σ (``benchmarks/bench_smoothing.py``).
- **Bearing-range**: ``BearingRangeFactor2D`` with zero offset, a ``CustomFactor`` on
  :class:`~slamkit.models.BearingRangeSensor` (analytic Jacobians) otherwise.
- **Robust kernels** (Huber, Cauchy, Tukey) wrap the measurement factors, never the odometry.
- **Range bias**: one scalar offset per beacon or for the whole sensor, prior ``N(μ_b, σ_b²)``,
  or one relative scale error ``ε`` (``z = (1 + ε) d``, :func:`range_scale_factor`). The CMU
  ranges read ~2.8 m long on average, but as a 7 % scale, not an offset; a known scale
  (``range_scale``, calibrated by :func:`slamkit.calibration.fit_range_model` on another run)
  divides it out with GTSAM's own range factors.
- **Heading drift**: ``heading_rate_bias`` [rad/s] is taken out of the controls (SAM can choose
  it by profile likelihood, ``SamConfig.heading_bias_grid``).
- **Decimation**: keep every pose (``none``), the poses where a measurement arrives plus every
  ``decimate_every``-th (``measurements``), or every ``decimate_every``-th pose (``every``; each
  measurement then moves to the nearest kept pose). With ``measurements`` a grid pose closer in
  time to a measurement pose than half the median step is left out: a laser scan stamped a few
  ms after a control step (Victoria Park has 72 pairs under 5 ms apart on the 40-pose grid)
  would otherwise tie two variables by a tiny odometry factor; at poses 47400-47401, 1 ms apart,
  GTSAM's Cholesky elimination reported an indeterminate system (the simulated Victoria, which
  replays those times, and the real run with Q × 2).

Before solving, :func:`check_observability` reports, by variable name, every variable not connected
to the prior, every range-only beacon observed from fewer than three non-collinear positions (four
with a bias per beacon) and every bearing-range landmark seen once — instead of GTSAM's
``IndeterminateSystem`` in the middle of an optimisation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import gtsam
import networkx as nx
import numpy as np
from gtsam.symbol_shorthand import B, L, P, X

from slamkit.association import check_accept_scale, check_descriptor_sigma, pass_index
from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, compose, rotation
from slamkit.models import BearingRangeSensor, motion_model
from slamkit.smoothing.init import RangeInit, init_range_landmark
from slamkit.smoothing.odometry import OdometryFactors, odometry_factors
from slamkit.types import Estimate, IntArray, Log
from slamkit.validation import check_bounds

__all__ = [
    "SENSOR_BIAS_KEY",
    "SENSOR_SCALE_KEY",
    "Decimation",
    "GraphOptions",
    "GraphProblem",
    "ObservabilityReport",
    "RangeBias",
    "Robust",
    "build_graph",
    "build_problem",
    "check_observability",
    "entry_position",
    "key_name",
    "start_values",
]

Robust = Literal["none", "huber", "cauchy", "tukey"]
#: Data association of a smoother: the Log's ids, or the online front end of
#: :mod:`slamkit.smoothing.frontend` (nearest neighbour or JCBB on iSAM2's marginals). ``ml`` is
#: accepted by the type (one ``--association`` for every method) and rejected with a message: it is
#: per-particle association, for the FastSLAM family.
SmootherAssociation = Literal["known", "nn", "jcbb", "ml"]
RangeBias = Literal["none", "beacon", "sensor", "scale"]
Decimation = Literal["none", "measurements", "every"]
Unobservable = Literal["drop", "raise"]

#: Key of the one range-bias variable shared by every beacon (``range_bias="sensor"``).
SENSOR_BIAS_KEY = gtsam.symbol("c", 0)
#: Key of the one range-scale variable ``ε`` (``range_bias="scale"``: ``z = (1 + ε) d``).
SENSOR_SCALE_KEY = gtsam.symbol("s", 0)

_X_TAG = np.uint64(ord("x") << 56)  # gtsam.symbol("x", k) == (ord("x") << 56) | k

#: Default tuning constants: 95 % efficiency under Gaussian noise.
ROBUST_DEFAULT_K = {"huber": 1.345, "cauchy": 2.3849, "tukey": 4.6851}


@dataclass(frozen=True)
class GraphOptions:
    """How a Log becomes a factor graph (options shared by ``sam`` and ``isam2``).

    decimation, decimate_every
        Which poses are variables (see the module docstring).
    landmark_init, init_window
        Range-only beacon initialisation (:mod:`slamkit.smoothing.init`) over the first
        ``init_window`` observations (0: all).
    robust, robust_k
        M-estimator on the measurement factors; ``robust_k = 0`` takes the kernel's default.
    range_bias, bias_prior_mean, bias_prior_sigma
        Range-bias variables and their prior ``N(mean, σ²)`` [m] (mean 0: nothing assumed):
        ``beacon`` (one offset per beacon), ``sensor`` (one offset), or ``scale``: one relative
        scale error ``ε`` of the ranger, ``z = (1 + ε)·d`` (:func:`range_scale_factor`; prior
        ``N(mean, σ²)`` on ``ε``, dimensionless), which is what the CMU ranges carry. With a
        calibrated ``range_scale`` the variable is the scale error left after it.
    range_sigma
        σ of a range [m]; ``None`` reads the Log's R.
    meas_scale
        Multiplies every measurement σ of the Log's R (after ``range_sigma``; 1: as recorded). A
        truth-free value comes from :func:`slamkit.smoothing.noise_fit.fit_noise_scales`.
    range_scale
        Known multiplicative calibration of the ranger: a range reads ``z = s·d + n`` with ``d``
        the true distance, so each range factor uses ``z / s`` with σ ``σ_z / s`` (and landmark
        initialisation the same corrected ranges). 1: ranges as recorded. On CMU Plaza the ranges
        read ``1.070 d`` (a time-of-flight scale, not an offset: a fit ``z = a d + c`` on either
        run gives ``c`` < 0.04 m); the value is calibrated on the *other* run by
        :func:`slamkit.calibration.fit_range_model`. A bias variable then absorbs what an offset
        remains, in corrected metres.
    control_scale, control_sigmas
        Multiplies the control noise σ of the Log (1: as recorded); ``control_sigmas`` replaces
        it by a diagonal Q with these σ per step (one per control component; on the command
        line ``"0.01,0.01,0.001"``).
    control_noise_unit, control_floor_sigmas
        ``step``: ``control_sigmas`` are per step. ``metre``: per metre travelled in the step,
        ``σ_k = control_sigmas · d_k`` with ``d_k`` the step's distance (odometry ``‖(dx, dy)‖``,
        velocity models ``|v| dt``), plus ``control_floor_sigmas`` in quadrature, so a robot
        standing still does not diffuse (needs ``control_sigmas``).
    odometry_floor_sigma
        Added to every odometry factor's σ (variance floor, see :mod:`.odometry`).
    heading_rate_bias
        A gyro-like heading drift [rad/s] taken out of the controls before anything else:
        odometry ``Δθ_k − b·dt_k``, velocity ``ω_k − b`` (0: controls as recorded). SAM can pick it
        by profile likelihood (``SamConfig.heading_bias_grid``).
    unobservable
        ``drop`` leaves weakly observed landmarks out (and lists them); ``raise`` stops.
    association
        ``known``: the Log's landmark ids. ``nn`` / ``jcbb``: ids unknown, found online by
        :mod:`slamkit.smoothing.frontend` (iSAM2 marginals; SAM solves in batch with the ids the
        iSAM2 front end found). ``ml`` raises (per-particle, FastSLAM only).
    assoc_accept_prob, assoc_new_prob, assoc_prune
        The front end's χ² gates and Montemerlo counter pruning
        (:class:`~slamkit.association.AssociationConfig`).
    assoc_meas_scale
        σ multiplier of the Log's R in the front end's gates only (``None``: the factors' R, i.e.
        ``meas_scale``). Gating with the stated R while the factors use a fitted, smaller one
        keeps the associations from selecting the residuals the fit is made on (see
        :mod:`.noise_fit`).
    assoc_accept_scale
        σ multiplier of the gates' R in the acceptance test only; the new-landmark test keeps
        the gates' R (:attr:`slamkit.association.AssociationConfig.accept_scale`). With a noise
        fit's ``meas_scale`` here and the factors at the stated R, a measurement pairs only
        within the fitted gate, and one between the two gates is rejected rather than starting
        a landmark. Measured: it cures the simulated Victoria (Gaussian or heavy-tailed errors)
        and breaks the real run (docs/design.md, "An acceptance gate at the fitted R"), so the
        default is 1.
    assoc_descriptor_sigma
        σ of the Log's measured descriptor (``Measurements.descriptor``; Victoria: trunk
        diameter [m]); set, the NN front end tests each pair's descriptor against the landmark's
        mean as well (:attr:`slamkit.association.AssociationConfig.descriptor_sigma`). ``None``
        (default): descriptors unused.
    assoc_descriptor_new
        Whether the descriptor enters the new-landmark test too
        (:attr:`slamkit.association.AssociationConfig.descriptor_new`).
    assoc_max_range
        Bearing-range rows farther than this [m] are not used when associating (``None``: all);
        also the range inside which a landmark is predicted visible for the pruning counter
        (``None``: the largest range in the Log).
    marginal_every, gate_margin
        Landmark marginals are recomputed when older than ``marginal_every`` updates (the pose
        marginal every ``marginal_every`` updates, propagated through the odometry in between);
        only landmarks within ``max range + gate_margin`` [m] of the sensor are candidates.
    assoc_marginals
        ``joint``: one joint marginal of the last updated pose and the candidates
        (``ISAM2.jointMarginalCovariance``), so the prediction has its pose-landmark cross terms;
        ``independent``: separate marginals (cheaper, but without the cross terms the gate is
        wrong for landmarks correlated with the pose: 98.8 % on sim-large against 99+ % joint).
    collinearity_tol
        RMS distance [m] of the observation positions from their best line below which a
        range-only beacon counts as observed from collinear positions.
    pass_offset_sigma, pass_gap
        Landmarks seen with a per-pass offset (0: off). A landmark's rows split into *passes*
        where consecutive ones are more than ``pass_gap`` [s] apart
        (:func:`slamkit.association.pass_index`); the rows of pass ``p`` observe their own
        variable ``o_p`` (key ``p<n>``), tied to the landmark ``l`` by ``o_p − l ~ N(0, σ² I)``
        with ``σ = pass_offset_sigma`` [m]. So an error that persists through a pass (a trunk's
        detected centre, seen from one side) counts once per pass, not once per row, and a
        re-observation on a later pass is expected to be off by ``σ`` more. The landmark's
        position is ``l``, the mean over its passes. Bearing-range rows only. A truth-free σ:
        :func:`slamkit.smoothing.noise_fit.fit_noise_scales` (its third group). ``0`` is the
        plain graph, factor for factor. Measured on Victoria: docs/design.md, "Per-pass landmark
        offsets" (the fit finds σ_p 0.45 m; no better trajectory than the loader's R).
    """

    decimation: Decimation = "none"
    decimate_every: int = 10
    landmark_init: RangeInit = "grid"
    init_window: int = 0
    robust: Robust = "none"
    robust_k: float = 0.0
    range_bias: RangeBias = "none"
    bias_prior_sigma: float = 10.0
    bias_prior_mean: float = 0.0
    range_sigma: float | None = None
    meas_scale: float = 1.0
    range_scale: float = 1.0
    control_scale: float = 1.0
    control_sigmas: tuple[float, ...] | None = None
    control_noise_unit: Literal["step", "metre"] = "step"
    control_floor_sigmas: tuple[float, ...] | None = None
    odometry_floor_sigma: float = 1e-4
    heading_rate_bias: float = 0.0
    unobservable: Unobservable = "drop"
    collinearity_tol: float = 0.1
    association: SmootherAssociation = "known"
    assoc_accept_prob: float = 0.999
    assoc_new_prob: float = 0.99999
    assoc_prune: bool = True
    assoc_max_range: float | None = None
    assoc_meas_scale: float | None = None
    assoc_accept_scale: float = 1.0
    assoc_descriptor_sigma: float | None = None
    assoc_descriptor_new: bool = True
    marginal_every: int = 1
    gate_margin: float = 5.0
    assoc_marginals: Literal["joint", "independent"] = "joint"
    pass_offset_sigma: float = 0.0
    pass_gap: float = 30.0

    def __post_init__(self) -> None:
        if self.association == "ml":
            raise EstimatorError(
                "association='ml' is per-particle maximum likelihood (FastSLAM family); a "
                "smoother keeps one map: use 'known', 'nn' or 'jcbb'"
            )
        if self.association not in ("known", "nn", "jcbb"):
            raise EstimatorError(
                f"association must be 'known', 'nn' or 'jcbb' for a smoother, got "
                f"{self.association!r}"
            )
        if not 0 < self.assoc_accept_prob <= self.assoc_new_prob < 1:
            raise EstimatorError(
                "need 0 < assoc_accept_prob ≤ assoc_new_prob < 1, got "
                f"{self.assoc_accept_prob}, {self.assoc_new_prob}"
            )
        check_accept_scale(self.assoc_accept_scale, "assoc_accept_scale")
        check_descriptor_sigma(self.assoc_descriptor_sigma, self.association,
                               "assoc_descriptor_sigma")  # fmt: skip
        if not (math.isfinite(self.pass_offset_sigma) and self.pass_offset_sigma >= 0):
            raise EstimatorError(
                f"pass_offset_sigma must be ≥ 0 [m] (0: off), got {self.pass_offset_sigma}"
            )
        sig = self.control_sigmas
        if isinstance(sig, str):  # from the command line: "0.01,0.01,0.001"
            try:
                sig = tuple(float(v) for v in sig.split(",") if v.strip())
            except ValueError:
                raise EstimatorError(f"control_sigmas: cannot read {sig!r} as numbers") from None
        if sig is not None:
            sig = tuple(float(v) for v in sig)
            if any(v <= 0 for v in sig):
                raise EstimatorError(f"control_sigmas must be positive, got {sig}")
        object.__setattr__(self, "control_sigmas", sig)
        floor = self.control_floor_sigmas
        if isinstance(floor, str):
            floor = tuple(float(v) for v in floor.split(",") if v.strip())
        if floor is not None:
            floor = tuple(float(v) for v in floor)
        object.__setattr__(self, "control_floor_sigmas", floor)
        check_bounds(self, {
            "decimate_every": "count", "init_window": "count0", "robust_k": "nonnegative",
            "bias_prior_sigma": "positive", "range_sigma": "positive",
            "odometry_floor_sigma": "nonnegative", "collinearity_tol": "nonnegative",
            "assoc_max_range": "positive", "gate_margin": "nonnegative", "meas_scale": "positive",
            "assoc_meas_scale": "positive", "pass_gap": "positive", "control_scale": "positive",
            "range_scale": "positive", "marginal_every": "count",
        })  # fmt: skip


def key_name(key: int) -> str:
    """``x12``, ``l5``, ``b5``, ``c0``: the readable name of a GTSAM key."""
    return str(gtsam.Symbol(key).string())


@dataclass
class ObservabilityReport:
    """What :func:`check_observability` found: variable name → reason."""

    weak: dict[str, str] = field(default_factory=dict)
    disconnected: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.weak and not self.disconnected

    def as_params(self) -> dict[str, Any]:
        return {"weak": dict(self.weak), "disconnected": list(self.disconnected)}


@dataclass
class GraphProblem:
    """A Log turned into factor-graph pieces, before GTSAM objects are built.

    ``dead_reckoning`` is the initial estimate of every pose (Alg. 3 lines 9-12),
    ``rows`` the measurement rows used (after dropping weak landmarks), ``row_pose`` the kept pose
    each row attaches to.
    """

    log: Log
    options: GraphOptions
    kept: IntArray
    odometry: OdometryFactors
    dead_reckoning: FloatArray
    rows: IntArray
    row_pose: IntArray
    range_only: NDArrayBool
    landmark_init: dict[int, FloatArray]
    report: ObservabilityReport
    R: FloatArray  # (M, 2, 2) measurement covariance per used row (range, bearing)
    #: with ``pass_offset_sigma > 0``: the pass of each used row and the landmark of each pass
    #: (:func:`pass_index` order); ``None`` otherwise
    row_pass: IntArray | None = None
    pass_owner: IntArray | None = None
    #: wall time of the pieces of :func:`build_problem` (``dead_reckoning``, ``landmark_init``,
    #: ``problem``: the rest)
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def landmark_ids(self) -> list[int]:
        return sorted(self.landmark_init)

    @property
    def pass_owners(self) -> list[int]:
        """The landmark of each per-pass variable, in pass order (empty without a pass model)."""
        return [] if self.pass_owner is None else self.pass_owner.tolist()

    def bias_key(self, landmark: int) -> int | None:
        if self.options.range_bias == "beacon":
            return int(B(landmark))
        if self.options.range_bias == "sensor":
            return int(SENSOR_BIAS_KEY)
        if self.options.range_bias == "scale":
            return int(SENSOR_SCALE_KEY)
        return None

    @property
    def bias_keys(self) -> list[int]:
        if self.options.range_bias == "none":
            return []
        ro = {int(self.log.measurements.landmark_id[r]) for r in self.rows[self.range_only]}
        keys = {self.bias_key(i) for i in ro}
        return sorted(k for k in keys if k is not None)


NDArrayBool = np.ndarray


# ------------------------------------------------------------------------------------------------
# decimation, scaling, observability


def kept_poses(log: Log, options: GraphOptions) -> IntArray:
    """Pose indices that become variables (always 0 and K)."""
    K = log.num_steps
    every = max(int(options.decimate_every), 1)
    if options.decimation == "none":
        return np.arange(K + 1)
    base = np.arange(0, K + 1, every)
    if options.decimation != "measurements":
        return np.unique(np.r_[base, 0, K]).astype(np.int64)
    at = log.times[np.unique(log.measurements.pose_index)]
    if len(at) and K > 0:  # no grid pose a fraction of a step from a measurement pose
        tb = log.times[base]
        i = np.searchsorted(at, tb)
        lo, hi = at[np.clip(i - 1, 0, len(at) - 1)], at[np.clip(i, 0, len(at) - 1)]
        near = np.minimum(np.abs(tb - lo), np.abs(tb - hi))
        base = base[near >= 0.5 * float(np.median(log.dt))]  # a measurement pose comes back below
    return np.unique(np.r_[base, 0, K, log.measurements.pose_index]).astype(np.int64)


def _debiased(log: Log, options: GraphOptions) -> Log:
    b = float(options.heading_rate_bias)
    if b == 0.0:
        return log
    if log.motion.kind not in ("odometry", "velocity"):
        raise EstimatorError(
            f"{log.name}: heading_rate_bias needs odometry or velocity controls, not "
            f"{log.motion.kind}"
        )
    u = np.array(log.controls, dtype=float)
    u[:, -1] -= b * log.dt if log.motion.kind == "odometry" else b
    return log.replace(controls=u)


def _scaled_log(log: Log, options: GraphOptions) -> Log:
    Q = log.control_cov
    if options.control_sigmas is not None:
        if len(options.control_sigmas) != log.motion.control_dim:
            raise EstimatorError(
                f"{log.name}: control_sigmas has {len(options.control_sigmas)} values, the "
                f"{log.motion.kind} model reads {log.motion.control_dim} controls"
            )
        Q = np.diag(np.square(options.control_sigmas))
        if options.control_noise_unit == "metre":
            u = log.controls
            dist = (
                np.hypot(u[:, 0], u[:, 1])
                if log.motion.kind == "odometry"
                else np.abs(u[:, 0]) * log.dt
            )
            floor = np.zeros(len(options.control_sigmas))
            if options.control_floor_sigmas is not None:
                floor = np.asarray(options.control_floor_sigmas, dtype=float)
            var = (np.asarray(options.control_sigmas) * dist[:, None]) ** 2 + floor**2
            Q = var[:, :, None] * np.eye(len(floor))[None]
    elif options.control_noise_unit == "metre":
        raise EstimatorError(f"{log.name}: control_noise_unit='metre' needs control_sigmas")
    if options.control_scale == 1.0 and Q is log.control_cov:
        return log
    return log.replace(control_cov=Q * options.control_scale**2)


def _row_covariances(log: Log, options: GraphOptions) -> FloatArray:
    M = len(log.measurements)
    R = np.array(np.broadcast_to(log.meas_cov, (M, 2, 2)), dtype=float)
    if options.range_sigma is not None:
        R[:, 0, :] = 0.0
        R[:, :, 0] = 0.0
        R[:, 0, 0] = options.range_sigma**2
    if options.meas_scale != 1.0:
        R *= options.meas_scale**2
    return R


def _spread(points: FloatArray) -> float:
    """RMS distance of ``points`` from their least-squares line."""
    if len(points) < 3:
        return 0.0
    c = points - points.mean(0)
    sv = np.linalg.svd(c, compute_uv=False)
    return float(sv[-1] / np.sqrt(len(points)))


def weak_landmarks(
    landmark_ids: IntArray,
    range_only: NDArrayBool,
    sensor_xy: FloatArray,
    options: GraphOptions,
) -> dict[int, str]:
    """Landmarks whose observations cannot fix them: id → reason.

    A range-only beacon needs at least three distinct, non-collinear observation positions
    (four with its own bias variable); a bearing-range landmark needs two observations to be more
    than its one measurement.
    """
    need = 4 if options.range_bias == "beacon" else 3
    out: dict[int, str] = {}
    for lid in np.unique(landmark_ids):
        sel = landmark_ids == lid
        if range_only[sel].all():
            pts = np.unique(np.round(sensor_xy[sel], 6), axis=0)
            if len(pts) < need:
                out[int(lid)] = (
                    f"range-only beacon observed from {len(pts)} distinct position(s), needs {need}"
                )
            elif _spread(pts) < options.collinearity_tol:
                out[int(lid)] = (
                    f"range-only beacon observed from collinear positions (spread "
                    f"{_spread(pts):.3g} m < {options.collinearity_tol} m)"
                )
        elif sel.sum() < 2:
            out[int(lid)] = "bearing-range landmark seen once"
    return out


def entry_position(
    problem: GraphProblem, lid: int, js: IntArray, poses: FloatArray
) -> FloatArray | None:
    """Where landmark ``lid`` enters a growing graph, or ``None`` while it is still weak.

    ``js`` are its used rows so far (indices into ``problem.rows``), ``poses`` the current estimate
    of every pose. The rule of iSAM2 and of SAM's incremental start: the landmark must pass
    :func:`weak_landmarks` on the observation positions of ``poses``; a range-only beacon is then
    initialised by ``options.landmark_init`` over the first ``init_window`` observations, a
    bearing-range landmark by the inverse sensor model from its first bearing-range sighting.
    """
    log, options = problem.log, problem.options
    meas = log.measurements
    js = np.asarray(js, dtype=np.int64)
    ro = problem.range_only[js]
    sensor = compose(poses[problem.row_pose[js]], log.sensor_offset)
    if weak_landmarks(np.full(len(js), lid), ro, sensor[:, :2], options):
        return None
    if ro.all():
        window = options.init_window if options.init_window > 0 else None
        use = slice(0, window)
        return init_range_landmark(
            options.landmark_init,
            sensor[use, :2],
            meas.range[problem.rows[js[use]]] / options.range_scale,
            float(sensor[0, 2]),
        )
    first = js[~ro][0]
    row = problem.rows[first]
    z = np.array([meas.range[row], meas.bearing[row]])
    return BearingRangeSensor(log.sensor_offset).inverse(poses[problem.row_pose[first]], z)


def check_observability(problem: GraphProblem) -> ObservabilityReport:
    """Connectivity to the prior (networkx) on the variables the problem's factors create.

    Every factor is a clique over its variables; a node ``prior`` stands for the prior factors.
    Landmark-level weaknesses found while building (:func:`weak_landmarks`) are already in
    ``problem.report``; this adds the variables not connected to the prior.

    The pose chain is one node ``poses``: the prior holds the first pose and an odometry factor
    joins every pair of consecutive kept poses, so the chain is one connected block by
    construction, and a landmark is connected through any of its rows. The graph is then one
    edge per (landmark, bias) pair instead of one per row (the same components).
    """
    g = nx.Graph()
    g.add_node("prior")
    g.add_edge("prior", "poses")  # prior on x0, odometry x_{k-1} -> x_k for every kept pose
    lids = problem.log.measurements.landmark_id[problem.rows]
    for lid in np.unique(lids):
        g.add_edge("poses", f"l{lid}")
    for lid in np.unique(lids[problem.range_only]):
        bk = problem.bias_key(int(lid))
        if bk is not None:
            bname = key_name(bk)
            g.add_edge(f"l{lid}", bname)
            g.add_edge("prior", bname)
    for lid in problem.landmark_ids:
        g.add_node(f"l{lid}")
    reach = nx.node_connected_component(g, "prior")
    problem.report.disconnected = sorted(str(n) for n in g.nodes if n not in reach)
    return problem.report


def require_ids(log: Log, method: str) -> None:
    """``association="known"`` leaves rows without a landmark id out (a front end's rejections);
    a Log none of whose measurements has an id would silently give dead reckoning: refuse it."""
    m = log.measurements
    if len(m) and not (m.landmark_id >= 0).any():
        raise EstimatorError(
            f"{method} on '{log.name}' with association='known': none of its {len(m)} "
            "measurements has a landmark id, so the graph would be the odometry alone; use "
            "association='nn' or 'jcbb'"
        )


def build_problem(log: Log, options: GraphOptions | None = None) -> GraphProblem:
    """Decimate, propagate the odometry, check the landmarks and initialise them (no truth used).

    Raises
    ------
    EstimatorError
        With ``unobservable="raise"`` when a landmark is weakly observed, and always when a
        variable is not connected to the prior; the message names the variables.
    """
    options = options or GraphOptions()
    t_start = time.perf_counter()
    log = _debiased(log, options)
    slog = _scaled_log(log, options)
    kept = kept_poses(log, options)
    odo = odometry_factors(slog, kept, options.odometry_floor_sigma)
    model = motion_model(log.motion)
    t0 = time.perf_counter()
    dr = model.integrate_cumulative(log.initial_pose, log.controls, log.dt)  # = integrate
    t_dr = time.perf_counter() - t0

    meas = log.measurements
    rows = np.arange(len(meas))
    row_pose = meas.pose_index.copy()
    if options.decimation == "every":  # move each measurement to the nearest kept pose
        j = np.clip(np.searchsorted(kept, row_pose), 1, len(kept) - 1)
        before = (row_pose - kept[j - 1]) <= (kept[j] - row_pose)
        row_pose = np.where(before, kept[j - 1], kept[j])
    known = meas.landmark_id >= 0
    rows, row_pose = rows[known], row_pose[known]
    range_only = np.isnan(meas.bearing[rows])
    sensor = compose(dr[row_pose], log.sensor_offset)
    lids = meas.landmark_id[rows]
    weak = weak_landmarks(lids, range_only, sensor[:, :2], options)
    report = ObservabilityReport(weak={f"l{k}": v for k, v in weak.items()})
    if weak and options.unobservable == "raise":
        raise EstimatorError(
            f"{log.name}: weakly observed landmark(s) — "
            + "; ".join(f"{k}: {v}" for k, v in report.weak.items())
            + " (set unobservable=drop to leave them out)"
        )
    keep = ~np.isin(lids, list(weak))
    rows, row_pose, range_only, sensor = rows[keep], row_pose[keep], range_only[keep], sensor[keep]
    lids = lids[keep]
    R = _row_covariances(log, options)[rows]

    t0 = time.perf_counter()
    init: dict[int, FloatArray] = {}
    window = options.init_window if options.init_window > 0 else None
    sensor_model = BearingRangeSensor(log.sensor_offset)
    for lid in np.unique(lids):
        sel = np.flatnonzero(lids == lid)
        if range_only[sel].all():
            use = sel[:window]
            init[int(lid)] = init_range_landmark(
                options.landmark_init,
                sensor[use, :2],
                meas.range[rows[use]] / options.range_scale,
                float(sensor[use[0], 2]),
            )
        else:
            first = sel[~range_only[sel]][0]
            z = np.array([meas.range[rows[first]], meas.bearing[rows[first]]])
            init[int(lid)] = sensor_model.inverse(dr[row_pose[first]], z)

    t_init = time.perf_counter() - t0
    problem = GraphProblem(
        slog, options, kept, odo, dr, rows, row_pose, range_only, init, report, R
    )
    if options.pass_offset_sigma > 0:
        if range_only.any():
            raise EstimatorError(
                f"{log.name}: pass_offset_sigma needs bearing-range rows; "
                f"{int(range_only.sum())} are range-only"
            )
        problem.row_pass, n_pass = pass_index(lids, meas.time[rows], options.pass_gap)
        problem.pass_owner = np.empty(n_pass, np.int64)
        problem.pass_owner[problem.row_pass] = lids
    check_observability(problem)
    problem.seconds = {
        "dead_reckoning": t_dr,
        "landmark_init": t_init,
        "problem": time.perf_counter() - t_start - t_dr - t_init,
    }
    if problem.report.disconnected:
        raise EstimatorError(
            f"{log.name}: variable(s) not connected to the prior: "
            + ", ".join(problem.report.disconnected)
        )
    return problem


# ------------------------------------------------------------------------------------------------
# GTSAM factors


def _robust(options: GraphOptions, base: gtsam.noiseModel.Base) -> gtsam.noiseModel.Base:
    if options.robust == "none":
        return base
    k = options.robust_k or ROBUST_DEFAULT_K[options.robust]
    kernels: dict[str, Any] = {
        "huber": gtsam.noiseModel.mEstimator.Huber,
        "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
        "tukey": gtsam.noiseModel.mEstimator.Tukey,
    }
    est = kernels[options.robust].Create(k)
    return gtsam.noiseModel.Robust.Create(est, base)


def _body_jacobian(H_world: FloatArray, theta: float) -> FloatArray:
    """∂h/∂δ for GTSAM's right perturbation ``x ⊕ δ`` from the world-frame ``∂h/∂(x, y, θ)``."""
    J = np.eye(3)
    J[:2, :2] = rotation(theta)
    return H_world @ J


def bearing_range_offset_factor(
    pose_key: int, point_key: int, z: FloatArray, R: FloatArray, offset: FloatArray,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:  # fmt: skip
    """Bearing-range factor measured from ``pose ⊕ offset`` (error ``z_hat − z``, range first)."""
    sensor = BearingRangeSensor(offset)
    z = np.asarray(z, dtype=float)

    def error(
        this: gtsam.CustomFactor, values: gtsam.Values, H: list[FloatArray] | None
    ) -> FloatArray:
        pose = values.atPose2(this.keys()[0])
        m = values.atPoint2(this.keys()[1])
        x = np.array([pose.x(), pose.y(), pose.theta()])
        zh = sensor.h(x, m)
        e = zh - z
        e[1] = (e[1] + np.pi) % (2 * np.pi) - np.pi
        if H is not None:
            Hx, Hm = sensor.jacobians(x, m)
            H[0] = _body_jacobian(Hx, x[2])
            H[1] = Hm
        return e

    del R
    return gtsam.CustomFactor(noise, [pose_key, point_key], error)


def range_scale_factor(
    pose_key: int, point_key: int, scale_key: int, z: float, offset: FloatArray,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:  # fmt: skip
    """Range with a scale-error variable: error ``(1 + ε)·‖m − s(x)‖ − z``, ``s = x ⊕ offset``.

    Analytic Jacobians for GTSAM's body-frame pose perturbation: with ``u = (m − s)/‖m − s‖``,
    ``∂e/∂δ_xy = −(1 + ε) uᵀ R(θ)``, ``∂e/∂δ_θ = −(1 + ε) uᵀ R(θ) J o`` (``J`` the 90° turn,
    ``o`` the offset's translation), ``∂e/∂m = (1 + ε) uᵀ``, ``∂e/∂ε = ‖m − s‖``.
    """
    o = np.asarray(offset, dtype=float)[:2]
    Jo = np.array([-o[1], o[0]])

    def error(
        this: gtsam.CustomFactor, values: gtsam.Values, H: list[FloatArray] | None
    ) -> FloatArray:
        keys = this.keys()
        pose = values.atPose2(keys[0])
        m = np.asarray(values.atPoint2(keys[1]), dtype=float)
        k = 1.0 + values.atDouble(keys[2])
        Rt = rotation(pose.theta())
        sensor = np.array([pose.x(), pose.y()]) + Rt @ o
        diff = m - sensor
        d = float(np.hypot(diff[0], diff[1]))
        if H is not None:
            u = diff / max(d, 1e-12)
            uR = u @ Rt
            H[0] = -k * np.array([[uR[0], uR[1], uR @ Jo]])
            H[1] = k * u[None, :]
            H[2] = np.array([[d]])
        return np.array([k * d - z])

    return gtsam.CustomFactor(noise, [pose_key, point_key, scale_key], error)


class FactorFactory:
    """Builds the GTSAM factors of a :class:`GraphProblem`, one piece at a time (for iSAM2) or
    all at once (:func:`build_graph`)."""

    def __init__(self, problem: GraphProblem) -> None:
        self.p = problem
        off = problem.log.sensor_offset
        self.offset = gtsam.Pose2(float(off[0]), float(off[1]), float(off[2]))
        self.zero_offset = not np.any(off)
        # one noise model per distinct covariance (per-step odometry noise repeats while the
        # robot stands still; range σ is usually one value): built once, shared by the factors
        self._noise: dict[tuple[str, bytes], gtsam.noiseModel.Base] = {}
        self._odo_keys: list[int] | None = None
        self._odo_delta: list[list[float]] = []
        sigma = problem.options.pass_offset_sigma
        self._pass_noise = gtsam.noiseModel.Isotropic.Sigma(2, sigma) if sigma > 0 else None
        self._entered: set[int] = set()  # passes already in a growing graph (entering_pass)

    def _gaussian(self, cov: FloatArray, robust: bool) -> gtsam.noiseModel.Base:
        cov = np.ascontiguousarray(cov, dtype=float)
        key = ("r" if robust else "g", cov.tobytes())
        noise = self._noise.get(key)
        if noise is None:
            noise = gtsam.noiseModel.Gaussian.Covariance(cov)
            if robust:
                noise = _robust(self.p.options, noise)
            self._noise[key] = noise
        return noise

    def _range_noise(self, sigma: float) -> gtsam.noiseModel.Base:
        key = ("s", np.float64(sigma).tobytes())
        noise = self._noise.get(key)
        if noise is None:
            noise = _robust(self.p.options, gtsam.noiseModel.Isotropic.Sigma(1, sigma))
            self._noise[key] = noise
        return noise

    def prior(self) -> list[gtsam.NonlinearFactor]:
        log = self.p.log
        x0 = log.initial_pose
        out: list[gtsam.NonlinearFactor] = [
            gtsam.PriorFactorPose2(
                X(0),
                gtsam.Pose2(*map(float, x0)),
                # the prior's covariance is in the world frame; GTSAM's tangent is the body frame
                gtsam.noiseModel.Gaussian.Covariance(_world_to_body(log.initial_cov, x0[2])),
            )
        ]
        sigma = self.p.options.bias_prior_sigma
        mean = float(self.p.options.bias_prior_mean)
        for key in self.p.bias_keys:
            noise = gtsam.noiseModel.Isotropic.Sigma(1, sigma)
            out.append(gtsam.PriorFactorDouble(key, mean, noise))
        return out

    def odometry(self, i: int) -> gtsam.BetweenFactorPose2:
        # every step's covariance differs (rotated by its own Δθ): no noise model to share
        o = self.p.odometry
        if self._odo_keys is None:  # Python ints and floats once, not per factor
            self._odo_keys = (_X_TAG | o.kept.astype(np.uint64)).tolist()
            self._odo_delta = o.delta.tolist()
        keys = self._odo_keys
        return gtsam.BetweenFactorPose2(
            keys[i],
            keys[i + 1],
            gtsam.Pose2(*self._odo_delta[i]),
            gtsam.noiseModel.Gaussian.Covariance(o.cov[i]),
        )

    def measurement(self, j: int) -> gtsam.NonlinearFactor:
        """Factor of used row ``j`` (an index into ``problem.rows``); on its pass's variable
        when the problem has passes."""
        p = self.p
        row = int(p.rows[j])
        lid = int(p.log.measurements.landmark_id[row])
        pass_ = None if p.row_pass is None else int(p.row_pass[j])
        return self.factor(row, lid, int(p.row_pose[j]), p.R[j], bool(p.range_only[j]), pass_)

    def entering_pass(self, j: int) -> int | None:
        """The pass of used row ``j`` if the row is its pass's first to enter a growing graph
        (the caller then adds :meth:`pass_link` and a start for ``P(pass)``), else ``None``."""
        if self.p.row_pass is None:
            return None
        pass_ = int(self.p.row_pass[j])
        if pass_ in self._entered:
            return None
        self._entered.add(pass_)
        return pass_

    def pass_link(self, pass_: int, lid: int) -> gtsam.NonlinearFactor:
        """``o_p − l ~ N(0, σ² I)``: pass ``pass_``'s variable tied to its landmark ``lid``
        (:attr:`GraphOptions.pass_offset_sigma`)."""
        if self._pass_noise is None:
            raise EstimatorError("pass_link: the problem has no passes (pass_offset_sigma = 0)")
        return gtsam.BetweenFactorPoint2(
            L(int(lid)), P(int(pass_)), gtsam.Point2(0.0, 0.0), self._pass_noise
        )

    def factor(
        self,
        row: int,
        lid: int,
        pose: int,
        R: FloatArray,
        range_only: bool,
        pass_: int | None = None,
    ) -> gtsam.NonlinearFactor:
        """Factor of measurement ``row`` of the Log on pose ``pose`` and landmark ``lid`` (the id
        given here, e.g. by a data-association front end, not read from the Log), or on pass
        ``pass_``'s variable of that landmark."""
        p = self.p
        meas = p.log.measurements
        xk = X(int(pose))
        lk = L(int(lid)) if pass_ is None else P(int(pass_))
        z = float(meas.range[row])
        if range_only:
            # a calibrated scale s: z / s = d + n / s (see GraphOptions.range_scale)
            s = float(p.options.range_scale)
            z /= s
            sigma = float(np.sqrt(R[0, 0])) / s
            noise = self._range_noise(sigma)
            bk = p.bias_key(lid)
            if bk is not None and p.options.range_bias == "scale":
                return range_scale_factor(xk, lk, bk, z, p.log.sensor_offset, noise)
            if bk is not None:
                return gtsam.RangeFactorWithTransformBias2D(xk, lk, bk, z, noise, self.offset)
            if self.zero_offset:
                return gtsam.RangeFactor2D(xk, lk, z, noise)
            return gtsam.RangeFactorWithTransform2D(xk, lk, z, noise, self.offset)
        b = float(meas.bearing[row])
        if self.zero_offset:
            Rbr = R[::-1, ::-1]  # GTSAM orders (bearing, range)
            noise = self._gaussian(Rbr, robust=True)
            return gtsam.BearingRangeFactor2D(xk, lk, gtsam.Rot2(b), z, noise)
        noise = self._gaussian(R, robust=True)
        return bearing_range_offset_factor(xk, lk, np.array([z, b]), R, p.log.sensor_offset, noise)


def _world_to_body(P: FloatArray, theta: float) -> FloatArray:
    J = np.eye(3)
    J[:2, :2] = rotation(theta).T
    S = J @ P @ J.T
    return 0.5 * (S + S.T)


def body_to_world(P: FloatArray, theta: FloatArray) -> FloatArray:
    """Pose covariances from GTSAM's body-frame tangent to world ``(Δx, Δy, Δθ)`` (for NEES)."""
    J = np.zeros((*np.shape(theta), 3, 3))
    J[..., :2, :2] = rotation(theta)
    J[..., 2, 2] = 1.0
    S = J @ P @ np.swapaxes(J, -1, -2)
    return 0.5 * (S + np.swapaxes(S, -1, -2))


def insert_pose(values: gtsam.Values, k: int, pose: FloatArray) -> None:
    """Insert pose ``x_k``. By keyword: ``Values.insert`` has ~50 overloads and a positional Pose2
    is tried against four numpy-array overloads first (4-6x slower after a large iSAM2 update)."""
    values.insert(X(int(k)), pose2=gtsam.Pose2(float(pose[0]), float(pose[1]), float(pose[2])))


def build_graph(
    problem: GraphProblem,
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The whole graph and its initial values (dead reckoning, initialised landmarks, zero bias)."""
    f = FactorFactory(problem)
    graph = gtsam.NonlinearFactorGraph()
    for fac in f.prior():
        graph.add(fac)
    for i in range(len(problem.odometry)):
        graph.add(f.odometry(i))
    for j in range(len(problem.rows)):
        graph.add(f.measurement(j))
    for p, lid in enumerate(problem.pass_owners):  # after the rows (noise_fit.group_rows' order)
        graph.add(f.pass_link(p, lid))
    values = gtsam.Values()
    kept = problem.kept
    for key, pose in zip(
        (_X_TAG | kept.astype(np.uint64)).tolist(),
        problem.dead_reckoning[kept].tolist(),
        strict=True,
    ):
        values.insert(key, pose2=gtsam.Pose2(*pose))  # by keyword: see insert_pose
    for lid, m in problem.landmark_init.items():
        values.insert(L(lid), gtsam.Point2(float(m[0]), float(m[1])))
    for p, lid in enumerate(problem.pass_owners):
        m = problem.landmark_init[lid]
        values.insert(P(p), gtsam.Point2(float(m[0]), float(m[1])))
    for key in problem.bias_keys:
        values.insert(key, float(problem.options.bias_prior_mean))
    return graph, values


def read_poses(values: gtsam.Values, kept: IntArray) -> FloatArray:
    """Poses ``(n, 3)`` of the kept pose keys.

    When ``values`` holds exactly these poses (every Pose2 in our graphs is an ``x`` key, kept is
    increasing and Values are ordered by key), GTSAM's ``extractPose2`` reads them in one call;
    otherwise pose by pose.
    """
    kept = np.asarray(kept, dtype=np.uint64)
    keys = np.asarray(values.keys(), dtype=np.uint64)
    pose_keys = keys[(keys >> np.uint64(56)) == np.uint64(ord("x"))]
    if np.array_equal(pose_keys, _X_TAG | kept):
        allp = gtsam.utilities.extractPose2(values)
        if len(allp) == len(kept):
            return np.array(allp, dtype=float).reshape(len(kept), 3)
    out = np.empty((len(kept), 3))
    for i, k in enumerate(kept):
        p = values.atPose2(X(int(k)))
        out[i] = (p.x(), p.y(), p.theta())
    return out


def read_landmarks(values: gtsam.Values, ids: list[int]) -> dict[int, FloatArray]:
    return {
        lid: np.asarray(values.atPoint2(L(lid)), dtype=float)
        for lid in ids
        if values.exists(L(lid))
    }


def read_biases(values: gtsam.Values, keys: list[int]) -> dict[str, float]:
    return {key_name(k): float(values.atDouble(k)) for k in keys if values.exists(k)}


def fill_skipped(problem: GraphProblem, kept_poses_est: FloatArray) -> FloatArray:
    """All K+1 poses: kept ones as estimated, skipped ones composed from the nearest kept pose with
    the odometry in between (forwards from the previous one or backwards from the next)."""
    from slamkit.smoothing.odometry import compose_from_anchor

    K1 = problem.log.num_poses
    kept = problem.kept
    if len(kept) == K1:
        return kept_poses_est
    idx = np.arange(K1)
    j = np.clip(np.searchsorted(kept, idx), 1, len(kept) - 1)
    prev, nxt = kept[j - 1], kept[j]
    use_next = (nxt - idx) < (idx - prev)
    anchor_pos = np.where(use_next, j, j - 1)
    anchor_pos = np.where(np.isin(idx, kept), np.searchsorted(kept, idx), anchor_pos)
    anchor = kept[anchor_pos]
    return compose_from_anchor(kept_poses_est[anchor_pos], anchor, problem.dead_reckoning)


ErrorFunction = Callable[[gtsam.CustomFactor, gtsam.Values, Any], FloatArray]


def start_values(initial: gtsam.Values, problem: GraphProblem, start: Estimate) -> gtsam.Values:
    """``initial`` with every variable that ``start`` estimates set to its value: the kept poses,
    the landmarks by id and each landmark pass at its landmark (a solve started from another
    estimator's answer, e.g. SAM from its iSAM2 front end's or a noise fit from a front end's)."""
    values = gtsam.Values(initial)
    for k in problem.kept:
        p = start.poses[int(k)]
        values.update(X(int(k)), gtsam.Pose2(float(p[0]), float(p[1]), float(p[2])))
    for lid in problem.landmark_ids:
        m = start.landmarks.get(lid)
        if m is not None:
            values.update(L(lid), gtsam.Point2(float(m[0]), float(m[1])))
    for p, lid in enumerate(problem.pass_owners):  # a pass starts at its landmark
        m = start.landmarks.get(lid)
        if m is not None:
            values.update(P(p), gtsam.Point2(float(m[0]), float(m[1])))
    return values

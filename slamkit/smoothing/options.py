"""How a Log becomes a factor graph: :class:`GraphOptions`, the options shared by ``sam`` and
``isam2`` (decimation, landmark initialisation, robust kernels, range bias and scale, noise
scales, the association front end's gates, per-pass landmark variables), and their choices."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from slamkit.association import check_accept_scale, check_descriptor_sigma
from slamkit.errors import EstimatorError
from slamkit.smoothing.init import RangeInit
from slamkit.validation import Bound, check_bounds

__all__ = [
    "GRAPH_BOUNDS",
    "Decimation",
    "GraphOptions",
    "RangeBias",
    "Robust",
    "SmootherAssociation",
    "Unobservable",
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
        scale error ``ε`` of the ranger, ``z = (1 + ε)·d``
        (:func:`~slamkit.smoothing.factors.range_scale_factor`; prior ``N(mean, σ²)`` on ``ε``,
        dimensionless), which is what the CMU ranges carry. With a calibrated ``range_scale`` the
        variable is the scale error left after it.
    range_sigma
        σ of a range [m]; ``None`` reads the Log's R.
    meas_scale
        Multiplies every measurement σ of the Log's R (after ``range_sigma``; 1: as recorded). A
        truth-free value comes from :func:`slamkit.smoothing.noise_fit.fit_noise_scales`.
    range_scale
        Known multiplicative calibration of the ranger: a range reads ``z = s·d + n`` with ``d``
        the true distance, so each range factor uses ``z / s`` with σ ``σ_z / s`` (and landmark
        initialisation the same corrected ranges). 1: ranges as recorded; None (default): the
        Log's :attr:`~slamkit.types.Log.range_scale`. On CMU Plaza the ranges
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
        and breaks the real run (docs/findings.md, "An acceptance gate at the fitted R"), so the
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
        plain graph, factor for factor. Measured on Victoria: docs/methods/smoothers.md, "Per-pass
        landmark offsets" (the fit finds σ_p 0.45 m; no better trajectory than the loader's R).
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
    range_scale: float | None = None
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
        for name in ("control_sigmas", "control_floor_sigmas"):
            object.__setattr__(self, name, _floats(name, getattr(self, name)))
        check_bounds(self, GRAPH_BOUNDS)
        if not self.assoc_accept_prob <= self.assoc_new_prob:
            raise EstimatorError(
                "need 0 < assoc_accept_prob ≤ assoc_new_prob < 1, got "
                f"{self.assoc_accept_prob}, {self.assoc_new_prob}"
            )
        check_accept_scale(self.assoc_accept_scale, "assoc_accept_scale")
        check_descriptor_sigma(
            self.assoc_descriptor_sigma, self.association, "assoc_descriptor_sigma"
        )


#: the bounds of :class:`GraphOptions` (:func:`~slamkit.validation.check_bounds`); the order of
#: the two gate probabilities and the descriptor's association are checked apart
GRAPH_BOUNDS: dict[str, Bound] = {
    "decimate_every": "count",
    "init_window": "count0",
    "robust_k": "nonnegative",
    "bias_prior_sigma": "sigma",
    "range_sigma": "sigma",
    "meas_scale": "sigma",
    "range_scale": "sigma",
    "control_scale": "sigma",
    "control_sigmas": "sigma",
    "control_floor_sigmas": "sigma0",
    "odometry_floor_sigma": "sigma0",
    "collinearity_tol": "nonnegative",
    "assoc_accept_prob": "probability",
    "assoc_new_prob": "probability",
    "assoc_max_range": "positive",
    "assoc_meas_scale": "sigma",
    "assoc_accept_scale": "sigma",
    "assoc_descriptor_sigma": "sigma",
    "marginal_every": "count",
    "gate_margin": "nonnegative",
    "pass_offset_sigma": "sigma0",
    "pass_gap": "positive",
}


def _floats(name: str, value: Any) -> tuple[float, ...] | None:
    """A tuple option as floats: from a sequence, or ``"0.01,0.01,0.001"`` (a string, as the
    command line gives it)."""
    if value is None:
        return None
    try:
        if isinstance(value, str):
            return tuple(float(v) for v in value.split(",") if v.strip())
        return tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise EstimatorError(f"{name}: cannot read {value!r} as numbers") from None

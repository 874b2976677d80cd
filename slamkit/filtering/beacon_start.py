"""The range-only beacon start-up that every filter starting beacons from ranges uses
(:func:`beacon_start_step`, one range at a time, with :class:`~slamkit.filtering.beacon_pf.BeaconInitOptions`;
:func:`shared_beacon_start` for the particle filters with landmark EKFs), on the particle-filter
primitives of :mod:`slamkit.filtering.beacon_pf`:

1. the first range rings a new filter round the sensor (Alg. 1 line 7);
2. the filter treats the sensor positions as known, so the range variance it uses also carries the
   position uncertainty accrued since it started (the drift: the largest eigenvalue of
   ``P_pp(now) − P_pp(start)``, a bound of ``uᵀ ΔP u``); the uncertainty the robot had already is
   common to all its ranges and moves the whole cloud with the robot, which the anchored entry
   (below) accounts for;
3. from ``beacon_min_updates`` ranges on, each range first tests convergence of the cloud so far
   (line 9); after ``beacon_confirm`` consecutive passes the beacon is **entered**, with
   ``beacon_refine`` only once the Gauss-Newton fit of the filter's ranges (:func:`refine_beacon`)
   beats the fit from the mirror image by ``beacon_mirror_gap`` — otherwise the entry is
   **rejected** and the count restarts; a beacon that is not entered takes the range (line 12);
4. the entered mean and covariance are the fit's (or the cloud's moments), relative to the robot:
   the filter enters it anchored to its current position (the EKF ``m = p + d``, ``Cov d = Σ``;
   FastSLAM ``μ^i = x̂^i + (m̂ − x̄)`` in every particle, :func:`shared_beacon_start`); the range
   of the entering step goes to the map's filter, none of the earlier ones does.

Herranz et al. 2016 as written are two settings of these options: Alg. 1's entry at the first
passed test, from the cloud's moments (:data:`FIRST_CONVERGENCE`), and Alg. 2's per-particle
rings on first sight (``ROFastSLAMConfig.beacon_init="ring"``, which starts no shared filter).

References
----------
F. Herranz, A. Llamazares, E. Molinos, M. Ocaña, M. A. Sotelo, "WiFi SLAM algorithms: an
experimental comparison", Robotica 34(4), 2016.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering.beacon_pf import (
    BeaconFit,
    BeaconInitOptions,
    beacon_converged,
    refine_beacon,
    resample_regularized,
    ring_init,
    update_ranges,
)
from slamkit.filtering.common import symmetrize, weighted_mean_cov, weighted_pose_mean_cov
from slamkit.filtering.resampling import normalize_log_weights
from slamkit.geometry import FloatArray
from slamkit.models import RangeSensor

__all__ = [
    "BeaconStart",
    "BeaconStep",
    "Decision",
    "SharedStart",
    "beacon_start_step",
    "shared_beacon_start",
]


#: what one range did to a beacon's start-up (:func:`beacon_start_step`): ``"starting"`` the
#: filter took it; ``"entered"`` the beacon is ready to enter the map (mean and covariance given;
#: the range is the map's to apply); ``"rejected"`` the cloud passed its convergence tests but
#: the Gauss-Newton fit did not exclude the mirror image (or the ranges did not constrain it), so
#: the entry was refused, the filter took the range and its count of passes restarts
Decision = Literal["starting", "entered", "rejected"]


@dataclass(frozen=True)
class BeaconStart:
    """The start-up filter of one beacon: its cloud ``points (B, 2)`` with ``log_w (B,)``, the
    sensor positions ``(n, 2)`` and geometric distances ``(r − b) / a`` ``(n,)`` of the ``n``
    ranges it used (for the Gauss-Newton fit), the sensor's position covariance when it started
    ``(2, 2)`` and its consecutive passed convergence tests."""

    points: FloatArray
    log_w: FloatArray
    sensors: FloatArray
    ranges: FloatArray
    P_start: FloatArray
    passes: int = 0

    @property
    def updates(self) -> int:
        """The ranges the filter has used, the first one (its ring) included."""
        return len(self.ranges)


@dataclass(frozen=True)
class BeaconStep:
    """The result of :func:`beacon_start_step`: the filter after the range (the one given when
    ``decision`` is ``"entered"``), the decision and, when entered, the beacon's mean and
    covariance relative to the robot — ``(x, y)``, or ``(x, y, b)`` with the beacon's own
    additive range bias ``b`` in range units when its bias was estimated."""

    state: BeaconStart
    decision: Decision
    mean: FloatArray | None = None
    cov: FloatArray | None = None


def beacon_start_step(
    state: BeaconStart | None,
    sensor_xy: ArrayLike,
    r: float,
    var: float,
    options: BeaconInitOptions,
    rng: np.random.Generator,
    *,
    P_pos: ArrayLike | None = None,
    bias: float = 0.0,
    bias_var: float = 0.0,
    bias_sigma: float | None = None,
    scale: float = 1.0,
) -> BeaconStep:
    """One range ``r`` (variance ``var``) to a beacon not yet in the map, from the sensor
    position ``sensor_xy (2,)``; the start-up rule of the module docstring.

    Parameters
    ----------
    state : BeaconStart or None
        The beacon's start-up filter; ``None`` for its first range (a new ring).
    options : BeaconInitOptions
        The start-up's options (any config that is one, e.g. ``EKFConfig``).
    P_pos : (2, 2), optional
        The sensor position's covariance now (the EKF's ``P_pp``, a particle cloud's spread);
        its growth since the filter started is added to the range variance (the drift).
        ``None``: the positions are exact.
    bias, bias_var : float
        The range model's additive bias ``b`` and the variance of its estimate, shared with the
        other beacons (a filter's global bias, or the spread of the particles' biases), taken as
        extra range noise.
    bias_sigma : float, optional
        The beacon's own additive bias is unknown, with prior ``N(bias, bias_sigma²)``: extra
        range noise for the cloud, estimated by the Gauss-Newton fit (with ``beacon_refine``;
        else the entry carries the prior) and entered as a third component.
    scale : float
        The range model's known scale ``a``.

    Notes
    -----
    Cost: ``O(B)`` per range for the cloud, plus ``O(n)`` for the fit when it is tried.
    """
    s = np.asarray(sensor_xy, dtype=float)
    P_now = np.zeros((2, 2)) if P_pos is None else np.array(P_pos, dtype=float)
    P_start = P_now if state is None else state.P_start
    drift = max(float(np.linalg.eigvalsh(P_now - P_start)[-1]), 0.0)
    a = scale
    own = 0.0 if bias_sigma is None else bias_sigma**2
    var_pf = var + bias_var + own + a * a * drift  # a position variance is a² of range variance
    r_geo = (r - bias) / a  # the geometric distance the range implies
    if state is None:  # Herranz et al. 2016 Alg. 1 line 7
        pts, lw = ring_init(
            s, r, np.sqrt(var_pf), options.beacon_particles, rng, bias=bias, scale=a
        )
        return BeaconStep(BeaconStart(pts, lw, s[None, :2], np.array([r_geo]), P_now), "starting")
    ok = state.updates >= options.beacon_min_updates and beacon_converged(
        state.points, state.log_w, options.beacon_alpha, options.beacon_separation
    )
    passes = state.passes + 1 if ok else 0
    decision: Decision = "starting"
    if passes >= options.beacon_confirm:  # line 9
        mean, cov = weighted_mean_cov(state.points, state.log_w, axis=0)
        if options.beacon_refine:
            # the ranges' own noise, plus the drift, in the units of the stored distances
            try:
                fit: BeaconFit | None = refine_beacon(
                    state.sensors,
                    state.ranges,
                    var / (a * a) + drift,
                    mean,
                    None if bias_sigma is None else bias_sigma / a,
                )
            except EstimatorError:  # singular normal equations: the ranges do not fix it yet
                fit = None
            if fit is not None and fit.gap >= options.beacon_mirror_gap:
                return BeaconStep(
                    state, "entered", *_entry(fit.state, fit.cov, bias, bias_sigma, a)
                )
            passes, decision = 0, "rejected"  # the mirror image is not excluded yet
        else:
            return BeaconStep(state, "entered", *_entry(mean, cov, bias, bias_sigma, a, True))
    lw, _ = update_ranges(state.points, state.log_w, s, r, var_pf, bias, scale=a)  # line 12
    pts, lw = resample_regularized(
        state.points,
        lw,
        options.beacon_resample_threshold,
        options.beacon_jitter,
        rng,
        options.beacon_min_jitter,
    )
    new = BeaconStart(
        pts,
        lw,
        np.vstack([state.sensors, s[None, :2]]),
        np.append(state.ranges, r_geo),
        state.P_start,
        passes,
    )
    return BeaconStep(new, decision)


def _entry(
    mean: FloatArray,
    cov: FloatArray,
    bias: float,
    bias_sigma: float | None,
    a: float,
    prior: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """The entered beacon: with its own bias, a fit's ``(x, y, b')`` (``b'`` geometric, about
    ``bias``; ``prior``: the cloud's ``(x, y)`` and the bias prior) in range units, ``b = bias +
    a b'``."""
    if bias_sigma is None:
        return mean, cov
    if prior:  # no bias estimate from a cloud: the prior
        mean = np.append(mean, 0.0)
        cov = np.pad(cov, (0, 1))
        cov[2, 2] = (bias_sigma / a) ** 2
    T = np.diag([1.0, 1.0, a])
    mean = T @ mean
    mean[2] += bias
    out: FloatArray = T @ cov @ T
    return mean, out


@dataclass(frozen=True)
class SharedStart:
    """The result of :func:`shared_beacon_start`: which rows the particles' landmark filters
    process ``keep (J,)``, their landmark arrays with the beacons entered at this step
    installed (the arrays given when none entered), the start-up filters still running, by
    landmark slot, and the slots entered."""

    keep: np.ndarray
    mu: FloatArray
    Sigma: FloatArray
    seen: np.ndarray
    starts: dict[int, BeaconStart]
    entered: tuple[int, ...]


def shared_beacon_start(
    starts: Mapping[int, BeaconStart],
    cols: ArrayLike,
    ranges: ArrayLike,
    var: ArrayLike,
    poses: ArrayLike,
    log_w: ArrayLike,
    mu: FloatArray,
    Sigma: FloatArray,
    seen: np.ndarray,
    sensor: RangeSensor,
    options: BeaconInitOptions,
    rng: np.random.Generator,
    *,
    pose_covs: ArrayLike | None = None,
) -> SharedStart:
    """The start-up of range-only beacons for a particle filter with landmark EKFs (FastSLAM,
    UFastSLAM): one filter per new beacon, shared by all particles, on their weighted-mean pose
    (Blanco et al.'s suggestion, followed by Herranz et al. 2016 §4.2).

    ``cols (J,)`` are the landmark slots of the step's rows, ``ranges (J,)`` and ``var (J,)``
    their ranges (the known range model undone: geometric distances) and variances; ``poses
    (N, 3)`` the particles' poses the ranges were taken from (predicted to this step),
    ``log_w (N,)`` their weights, ``mu (N, L, 2)``, ``Sigma (N, L, 2, 2)``, ``seen (N, L)``
    their landmark filters. The spread of the poses is the position uncertainty of
    :func:`beacon_start_step`, plus ``Σ w_i P_i`` when the particles carry pose covariances
    ``pose_covs (N, 3, 3)`` (UFastSLAM). A row of a beacon every particle has keeps going to the
    landmark filters; a row of a new beacon goes to its start-up filter, and once that enters,
    every particle starts its EKF at its own position plus the estimate's offset from the mean
    position, ``μ^i = x̂^i + (m̂ − x̄)``, ``Σ^i = Σ_fit`` (the beacon relative to the robot), and
    the row goes to the landmark filters. Rows are taken in order (a few per step)."""
    x = np.asarray(poses, dtype=float)
    mean_pose, cov = weighted_pose_mean_cov(x, log_w)
    if pose_covs is not None:
        w = np.exp(normalize_log_weights(log_w))
        cov = symmetrize(cov + np.einsum("n,nij->ij", w, np.asarray(pose_covs, dtype=float)))
    s = sensor.sensor_pose(mean_pose)[:2]
    cols = np.asarray(cols, dtype=np.int64)
    r = np.asarray(ranges, dtype=float).reshape(len(cols))
    v = np.asarray(var, dtype=float).reshape(len(cols))
    keep = np.ones(len(cols), dtype=bool)
    out = dict(starts)
    entered: list[int] = []
    for j, c in enumerate(cols.tolist()):  # a few rows per step, in order
        if seen[:, c].all():
            continue
        keep[j] = False
        step = beacon_start_step(
            out.get(c), s, float(r[j]), float(v[j]), options, rng, P_pos=cov[:2, :2]
        )
        if step.decision != "entered":
            out[c] = step.state
            continue
        assert step.mean is not None and step.cov is not None
        if not entered:  # the caller's arrays stay as they were
            mu, Sigma, seen = mu.copy(), Sigma.copy(), seen.copy()
        mu[:, c] = x[:, :2] + (step.mean[:2] - mean_pose[:2])
        Sigma[:, c] = symmetrize(step.cov[:2, :2])
        seen[:, c] = True
        del out[c]
        entered.append(c)
        keep[j] = True
    return SharedStart(keep, mu, Sigma, seen, out, tuple(entered))

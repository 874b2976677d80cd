"""A Log turned into the pieces of a factor graph before GTSAM objects are built
(:class:`GraphProblem`, :func:`build_problem`; Herranz et al. 2016, Alg. 3 lines 1-16): the kept
poses (decimation), the odometry between them, the noise as the options scale it, the rows used
and the landmarks' initial positions, and the variables' keys.

**Decimation**: keep every pose (``none``), the poses where a measurement arrives plus every
``decimate_every``-th (``measurements``), or every ``decimate_every``-th pose (``every``; each
measurement then moves to the nearest kept pose). With ``measurements`` a grid pose closer in
time to a measurement pose than half the median step is left out: a laser scan stamped a few ms
after a control step (Victoria Park has 72 pairs under 5 ms apart on the 40-pose grid) would
otherwise tie two variables by a tiny odometry factor; at poses 47400-47401, 1 ms apart, GTSAM's
Cholesky elimination reported an indeterminate system (the simulated Victoria, which replays
those times, and the real run with Q × 2).

**Heading drift**: ``heading_rate_bias`` [rad/s] is taken out of the controls (SAM can choose it
by profile likelihood, ``SamConfig.heading_bias_grid``).

Before solving, :func:`check_observability` reports, by variable name, every variable not
connected to the prior, every range-only beacon observed from fewer than three non-collinear
positions (four with a bias per beacon) and every bearing-range landmark seen once — instead of
GTSAM's ``IndeterminateSystem`` in the middle of an optimisation.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import gtsam
import networkx as nx
import numpy as np
from gtsam.symbol_shorthand import B

from slamkit.association import pass_index
from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, compose
from slamkit.models import BearingRangeSensor, motion_model
from slamkit.noise import known_scale
from slamkit.smoothing.init import init_range_landmark
from slamkit.smoothing.odometry import OdometryFactors, odometry_factors
from slamkit.smoothing.options import GraphOptions
from slamkit.types import IntArray, Log

__all__ = [
    "SENSOR_BIAS_KEY",
    "SENSOR_SCALE_KEY",
    "X_TAG",
    "GraphProblem",
    "ObservabilityReport",
    "build_problem",
    "check_observability",
    "entry_position",
    "kept_poses",
    "key_name",
    "require_ids",
    "row_covariances",
    "weak_landmarks",
]

NDArrayBool = np.ndarray


#: Key of the one range-bias variable shared by every beacon (``range_bias="sensor"``).
SENSOR_BIAS_KEY = gtsam.symbol("c", 0)
#: Key of the one range-scale variable ``ε`` (``range_bias="scale"``: ``z = (1 + ε) d``).
SENSOR_SCALE_KEY = gtsam.symbol("s", 0)

#: The tag of the pose keys: ``gtsam.symbol("x", k) == X_TAG | k``.
X_TAG = np.uint64(ord("x") << 56)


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


def row_covariances(log: Log, options: GraphOptions) -> FloatArray:
    """``(M, 2, 2)``: each row's R as the factors use it (``range_sigma``, ``meas_scale``)."""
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
            meas.range[problem.rows[js[use]]] / known_scale(options.range_scale),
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
    if options.range_scale is None:  # the Log's calibrated range model
        options = dataclasses.replace(options, range_scale=log.range_scale)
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
    R = row_covariances(log, options)[rows]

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
                meas.range[rows[use]] / known_scale(options.range_scale),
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

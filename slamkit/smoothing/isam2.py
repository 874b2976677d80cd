"""iSAM2: the graph of :mod:`slamkit.smoothing.graph`, updated incrementally as the run unfolds.

At kept pose ``k`` the odometry factor into ``x_k`` and the measurements taken at ``k`` are added;
``x_k`` starts at the current estimate of the previous pose composed with the odometry. A landmark
enters only once it is constrained (the rule of :func:`~slamkit.smoothing.problem.weak_landmarks`,
evaluated on the online pose estimates): until then its measurements wait, and when it enters it
is initialised (``landmark_init``, on the online estimates of the observation poses) and every
waiting factor is added with it. GTSAM's ISAM2 (Bayes tree, fluid relinearisation) does the rest.

``online_poses[k]`` is what is known at time ``k``: the estimate of the newest pose right after the
last update at or before ``k``, composed with the odometry up to ``k`` (the same as the estimate
right after the update at ``k`` when updating every pose). ``poses`` is the final smoothed
estimate, after ``final_iterations`` extra relinearisation rounds.

A numerical failure inside GTSAM is caught: the estimate so far (online poses, then dead reckoning
onwards) is returned with ``params['failure']`` naming the variable, or, with
``on_failure="raise"``, an :class:`~slamkit.errors.EstimatorError` carrying it as ``.partial``.

References
----------
M. Kaess, H. Johannsson, R. Roberts, V. Ila, J. Leonard, F. Dellaert, "iSAM2: Incremental
smoothing and mapping using the Bayes tree", IJRR 31(2), 2012.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, P, X

from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, between, compose, rotation
from slamkit.progress import steps
from slamkit.smoothing.factors import FactorFactory
from slamkit.smoothing.graph import insert_pose
from slamkit.smoothing.options import GraphOptions
from slamkit.smoothing.problem import GraphProblem, build_problem, entry_position, require_ids
from slamkit.smoothing.solution import (
    Covariances,
    body_to_world,
    estimate_params,
    gtsam_failure,
    read_solution,
    total_error,
)
from slamkit.types import Estimate, Log
from slamkit.validation import check_bounds

__all__ = [
    "Isam2Config",
    "OnlinePoses",
    "Update",
    "cholesky_then_qr",
    "compose_jacobian",
    "conclude",
    "finish",
    "isam2_known",
    "isam2_params",
    "newest_pose",
    "propagate_pose_covariance",
    "replay_bare",
]


@dataclass(frozen=True)
class Isam2Config(GraphOptions):
    """Options of :func:`slamkit.smoothing.isam2` (graph options:
    :class:`~slamkit.smoothing.options.GraphOptions`).

    update_every
        Update after every this many kept poses (1: per pose); the last pose always updates.
    update_on_measurement
        Also update at every pose where a measurement factor was added.
    relinearize_threshold, relinearize_skip
        ISAM2Params: relinearise a variable whose delta exceeds the threshold, check every
        ``relinearize_skip`` updates. GTSAM's own defaults, 0.1 and 10, chosen on a grid
        (threshold 0.1 / 0.05 / 0.01 × skip 10 / 1, ``benchmarks/bench_isam2_gtsam.py``): the
        final rounds bring every setting to the batch minimum (Plaza1 and Plaza2 within
        0.3 mm), the online estimate is as good (online ATE Plaza1 1.333 m against 1.332 m at
        (0.01, 1), Plaza2 1.747 m against 1.754 m), and the run takes about the bare GTSAM
        loop's time instead of 6.4x it (Plaza1).
    final_iterations, final_force_relinearize, final_tolerance
        Extra ``update()`` rounds after the last pose. Fluid relinearisation never relinearises a
        variable whose delta stays under ``relinearize_threshold``, so the threshold alone can
        stop short of the batch minimum (Victoria Park: total error 2386 against SAM's 2334);
        with ``final_force_relinearize`` each round relinearises every variable (one Gauss-Newton
        step on the whole Bayes tree: ``ISAM2UpdateParams.force_relinearize`` with
        ``forceFullSolve``; ``force_relinearize`` alone only forces the threshold check, and
        relinearises nothing whose delta is under the threshold), and the rounds stop once the
        total error changes by less than ``final_tolerance`` (relative). The final
        estimate is ``calculateBestEstimate`` (full back-substitution; ``calculateEstimate`` stops
        propagating deltas under the wildfire threshold).
    factorization
        ISAM2Params' elimination: ``cholesky`` (GTSAM's default, fastest), ``qr``, which
        factors the Jacobian instead of forming the information matrix and so survives worse
        conditioning (Cholesky squares the condition number), or ``auto``: Cholesky, and if
        GTSAM fails numerically the whole run again with QR (``params['factorization_used']``
        says which gave the estimate, ``params['cholesky_failure']`` why Cholesky was left).
        Where Cholesky runs through, ``auto`` is Cholesky exactly. Victoria Park undecimated
        (every control step a pose, some steps 1-2 ms long) with pruning fails under Cholesky
        at pose 2470 of 68 889; QR runs through.
    covariances, covariance_stride
        Marginals of the final estimate, as in :class:`~slamkit.smoothing.sam.SamConfig`.
    online_covariances
        Also compute each update's pose marginal (``ISAM2.marginalCovariance`` of the newest pose,
        propagated through the odometry between updates) into
        ``Estimate.online_pose_covariances``, the covariance of ``online_poses`` (what the online
        estimate claims, for its NEES). Costs one marginal per update; the association front end
        computes it anyway and always records it.
    on_failure
        ``return`` the estimate so far with ``params['failure']``, or ``raise``.
    """

    update_every: int = 1
    update_on_measurement: bool = False
    relinearize_threshold: float = 0.1
    relinearize_skip: int = 10
    final_iterations: int = 10
    final_force_relinearize: bool = True
    final_tolerance: float = 1e-7
    factorization: Literal["auto", "cholesky", "qr"] = "auto"
    covariances: Covariances = "all"
    covariance_stride: int = 1
    online_covariances: bool = False
    on_failure: Literal["return", "raise"] = "return"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_bounds(
            self,
            {
                "update_every": "count",
                "relinearize_threshold": "nonnegative",
                "relinearize_skip": "count",
                "final_iterations": "count0",
                "final_tolerance": "nonnegative",
                "covariance_stride": "count",
            },
        )


def isam2_params(config: Isam2Config) -> gtsam.ISAM2Params:
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(config.relinearize_threshold)
    params.relinearizeSkip = int(config.relinearize_skip)
    if config.factorization not in ("cholesky", "qr"):
        raise EstimatorError(  # "auto" is resolved by isam2() before a run starts
            f"isam2: factorization must be 'auto', 'cholesky' or 'qr', got {config.factorization!r}"
        )
    params.setFactorization(config.factorization.upper())
    return params


#: One ``ISAM2.update``: the new factors, the new values and the kept pose it was made at.
Update = tuple[gtsam.NonlinearFactorGraph, gtsam.Values, int]
#: One iSAM2 run with its factorization decided: ``(log, config, record) -> Estimate``.
Run = Callable[[Log, Isam2Config, list[Update] | None], Estimate]


def replay_bare(updates: Sequence[Update]) -> gtsam.Values:
    """GTSAM alone on a run's recorded updates (``isam2(..., record=updates)``): one
    ``ISAM2.update`` per batch on an ISAM2 with GTSAM's default parameters, then
    ``calculateEstimate``; no online pose read, no final rounds. The reference loop that
    slamkit's iSAM2 is timed against (``benchmarks/speed_ratios.py``)."""
    isam = gtsam.ISAM2(gtsam.ISAM2Params())
    for factors, values, _ in updates:
        isam.update(factors, values)
    return isam.calculateEstimate()


def cholesky_then_qr(
    run: Run, log: Log, config: Isam2Config, record: list[Update] | None
) -> Estimate:
    """``factorization="auto"`` (:class:`Isam2Config`) of ``run`` (known ids or the association
    front end): a Cholesky run, and on a numerical failure in GTSAM a QR run from the start
    (iSAM2's state after a failed update is not usable). An error that is not numerical (an
    unobservable variable, bad options) is raised as is."""
    asked = {"factorization": config.factorization, "on_failure": config.on_failure}
    t0 = time.perf_counter()
    try:
        est = run(log, replace(config, factorization="cholesky", on_failure="raise"), record)
        return replace(est, params={**est.params, **asked, "factorization_used": "cholesky"})
    except EstimatorError as exc:
        if not hasattr(exc, "partial"):
            raise
        failed = {"cholesky_failure": str(exc), "cholesky_seconds": time.perf_counter() - t0}
    if record is not None:
        record.clear()  # the replayable updates are the QR run's
    est = run(log, replace(config, factorization="qr"), record)
    return replace(est, params={**est.params, **asked, "factorization_used": "qr", **failed})


def compose_jacobian(pose: FloatArray, delta: FloatArray) -> FloatArray:
    """``∂(pose ⊕ delta)/∂pose`` in world coordinates."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    F = np.eye(3)
    F[0, 2] = -s * delta[0] - c * delta[1]
    F[1, 2] = c * delta[0] - s * delta[1]
    return F


def propagate_pose_covariance(
    P: FloatArray, pose: FloatArray, delta: FloatArray, cov: FloatArray
) -> FloatArray:
    """World-frame covariance of ``pose ⊕ delta`` with ``delta`` noisy on the right.

    ``P`` (3, 3) world-frame ``(Δx, Δy, Δθ)`` of ``pose``; ``cov`` the between factor's covariance
    (noise in the frame at the end of the increment, :mod:`slamkit.smoothing.odometry`).
    """
    F = compose_jacobian(pose, delta)
    W = np.eye(3)
    W[:2, :2] = rotation(pose[2] + delta[2])
    out = F @ P @ F.T + W @ cov @ W.T
    return 0.5 * (out + out.T)


class OnlinePoses:
    """Bookkeeping of what is known when: the updates' newest-pose estimates and, when the loop
    records them (:meth:`record_covariance`, once per kept pose), their covariances."""

    def __init__(self, problem: GraphProblem) -> None:
        self.dr = problem.dead_reckoning
        self.kept = problem.kept
        self.update_pose: list[int] = [0]
        self.update_est: list[FloatArray] = [np.asarray(problem.log.initial_pose, float)]
        self.pred: list[FloatArray] = []  # per kept pose: before its update (odometry only)
        self.post: list[FloatArray] = []  # and after it (the pose marginal), or the same

    def record(self, k: int, est: FloatArray) -> None:
        self.update_pose.append(int(k))
        self.update_est.append(est)

    def record_covariance(self, pred: FloatArray, post: FloatArray) -> None:
        self.pred.append(np.array(pred, dtype=float))
        self.post.append(np.array(post, dtype=float))

    def poses(self, n: int) -> FloatArray:
        up = np.asarray(self.update_pose)
        est = np.asarray(self.update_est)
        idx = np.arange(n)
        u = np.searchsorted(up, idx, side="right") - 1
        return compose(est[u], between(self.dr[up[u]], self.dr[idx]))

    def covariances(self, n: int) -> FloatArray | None:
        """World-frame covariance of :meth:`poses` (``None`` if none was recorded).

        A kept pose gets its covariance after its update; a pose between two kept ones the
        element-wise interpolation, by index, from the first's after-update covariance to the
        second's before-update one (the odometry's growth in between, a convex combination, so
        PSD). Kept poses after a failure, and poses after the last kept one, are NaN.
        """
        if not self.post:
            return None
        m = len(self.post)
        kept = self.kept[:m]
        pred, post = np.stack(self.pred), np.stack(self.post)
        out = np.full((n, 3, 3), np.nan)
        out[kept] = post
        idx = np.arange(n)
        nxt = np.searchsorted(kept, idx, side="left")  # first kept pose at or after idx
        between_ = (nxt > 0) & (nxt < m)
        between_ &= kept[np.minimum(nxt, m - 1)] != idx
        i1 = nxt[between_]
        k0, k1 = kept[i1 - 1], kept[i1]
        w = ((idx[between_] - k0) / (k1 - k0))[:, None, None]
        out[between_] = (1.0 - w) * post[i1 - 1] + w * pred[i1]
        return out


def _compose1(a: FloatArray, b: FloatArray) -> tuple[float, float, float]:
    """:func:`slamkit.geometry.compose` of one pose pair in scalar ``math`` (the same formula and
    wrap; ~30x less overhead than numpy on 3-vectors, called once per pose)."""
    x, y, t = float(a[0]), float(a[1]), float(a[2])
    c, s = math.cos(t), math.sin(t)
    bx, by = float(b[0]), float(b[1])
    th = (t + float(b[2]) + math.pi) % (2.0 * math.pi) - math.pi
    return x + c * bx - s * by, y + s * bx + c * by, th


def newest_pose(isam: gtsam.ISAM2, key: int, theta: gtsam.Pose2) -> tuple[float, float, float]:
    """The estimate of pose ``key`` right after the update that added it, ``theta`` the value it
    was inserted with.

    A variable enters with a zero delta, so no relinearisation moves its linearisation point in
    the update that adds it: the estimate is ``theta`` retracted by the mean of the variable's
    marginal on the Bayes tree (``ISAM2.marginalFactor``: one small conditional for the newest
    variables; ~50 µs). That is the full back-substitution's value (to 1e-10 on Plaza1).
    ``calculateEstimatePose2(key)`` reads the same variable from ``ISAM2::updateDelta``, which
    first back-substitutes every clique the update replaced (and stops where a change is under
    the wildfire threshold: up to 2 mm off on Plaza1). GTSAM runs that only every
    ``relinearizeSkip`` updates; read after every update, it was half of a Plaza1 run's time
    at ``relinearize_skip=10`` (15 of 31 CPU s).
    """
    d = isam.marginalFactor(key).solve(gtsam.VectorValues()).at(key)
    p = theta.retract(d)
    return p.x(), p.y(), p.theta()


def finish(
    isam: gtsam.ISAM2, graph: gtsam.NonlinearFactorGraph, config: Isam2Config
) -> tuple[gtsam.Values, int]:
    """The final relinearisation rounds of :class:`Isam2Config` (``final_iterations``,
    ``final_force_relinearize``, ``final_tolerance``); returns the best estimate and the number of
    rounds. ``graph`` holds every factor in ``isam`` (for the total error)."""
    result = isam.calculateBestEstimate()
    err = total_error(graph, result)
    rounds = 0
    for _ in range(config.final_iterations):
        rounds += 1
        if config.final_force_relinearize:
            # force_relinearize alone only forces the threshold check; forceFullSolve makes
            # the threshold 0 and back-substitutes the whole tree (GTSAM's ISAM2 UpdateImpl)
            up = gtsam.ISAM2UpdateParams()
            up.force_relinearize = True
            up.forceFullSolve = True
            isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), up)
        else:
            isam.update()
        result = isam.calculateBestEstimate()
        err, prev = total_error(graph, result), err
        if abs(prev - err) <= config.final_tolerance * max(prev, 1e-300):
            break
    return result, rounds


def isam2_known(log: Log, config: Isam2Config, record: list[Update] | None = None) -> Estimate:
    """Incremental smoothing (iSAM2) over ``log`` on its landmark ids; see the module docstring.
    ``config.factorization`` is ``cholesky`` or ``qr`` (``auto`` is decided by
    :func:`slamkit.smoothing.isam2`, which calls this with known ids).

    ``record``, when given, receives every ``(new_factors, new_values, pose)`` handed to
    ``ISAM2.update`` in order, so the same updates can be replayed on a bare GTSAM loop
    (``benchmarks/bench_smoothing.py`` times that).

    Raises
    ------
    EstimatorError
        When the graph cannot be built (unobservable variable, named), or with
        ``on_failure="raise"`` on a numerical failure (``.partial`` holds the estimate so far).
    """
    if config.association != "known":
        raise EstimatorError(
            f"isam2_known: association={config.association!r}; unknown ids go through "
            "slamkit.smoothing.isam2, which runs the association front end"
        )
    require_ids(log, "iSAM2")
    t_start = time.perf_counter()
    problem = build_problem(log, config)
    fac = FactorFactory(problem)
    meas = problem.log.measurements
    kept = problem.kept
    odo = problem.odometry
    K1 = log.num_poses

    isam = gtsam.ISAM2(isam2_params(config))
    all_factors = gtsam.NonlinearFactorGraph()
    online = OnlinePoses(problem)
    guess = np.array(problem.dead_reckoning, copy=True)  # latest known estimate of every pose
    rows_at: dict[int, list[int]] = {int(k): [] for k in kept}
    for j, k in enumerate(problem.row_pose):
        rows_at[int(k)].append(j)
    active: set[int] = set()
    pending: dict[int, list[int]] = {}
    bias_in: set[int] = set()
    step_seconds = np.zeros(max(K1 - 1, 0))
    new_f = gtsam.NonlinearFactorGraph()
    new_v = gtsam.Values()
    for f0 in fac.prior()[:1]:
        new_f.add(f0)
    insert_pose(new_v, 0, log.initial_pose)
    guess[0] = log.initial_pose
    failure: EstimatorError | None = None
    since_update = 0
    bias_prior = {key: f for key, f in zip(problem.bias_keys, fac.prior()[1:], strict=True)}

    def add_measurement(j: int) -> None:
        lid = int(meas.landmark_id[problem.rows[j]])
        pk = fac.entering_pass(j)
        if pk is not None:  # a pass's first row: its variable starts at the landmark's estimate
            lk = L(lid)
            at = new_v.atPoint2(lk) if new_v.exists(lk) else isam.calculateEstimatePoint2(lk)
            new_v.insert(P(pk), gtsam.Point2(float(at[0]), float(at[1])))
            new_f.add(fac.pass_link(pk, lid))
        new_f.add(fac.measurement(j))
        bk = problem.bias_key(lid) if problem.range_only[j] else None
        if bk is not None and bk not in bias_in:
            bias_in.add(bk)
            new_f.add(bias_prior[bk])
            new_v.insert(bk, float(config.bias_prior_mean))

    def try_enter(lid: int) -> bool:
        js = np.asarray(pending[lid])
        m = entry_position(problem, lid, js, guess)
        if m is None:
            return False
        new_v.insert(L(lid), gtsam.Point2(float(m[0]), float(m[1])))
        for j in js:
            add_measurement(int(j))
        active.add(lid)
        del pending[lid]
        return True

    t_setup = time.perf_counter() - t_start
    n_updates = 0
    P_pose = np.asarray(log.initial_cov, dtype=float)  # only with config.online_covariances
    for i in steps(len(kept), f"isam2 ({config.factorization})"):
        t0 = time.perf_counter()
        k = int(kept[i])
        if i > 0:
            prev = int(kept[i - 1])
            new_f.add(fac.odometry(i - 1))
            if config.online_covariances:
                P_pose = propagate_pose_covariance(
                    P_pose, guess[prev], odo.delta[i - 1], odo.cov[i - 1]
                )
            guess[k] = _compose1(guess[prev], odo.delta[i - 1])
            insert_pose(new_v, k, guess[k])
        P_pred = P_pose
        added_meas = False
        for j in rows_at[k]:
            lid = int(meas.landmark_id[problem.rows[j]])
            if lid in active:
                add_measurement(j)
                added_meas = True
            else:
                pending.setdefault(lid, []).append(j)
                added_meas |= try_enter(lid)
        since_update += 1
        due = (
            since_update >= config.update_every
            or i == len(kept) - 1
            or (config.update_on_measurement and added_meas)
        )
        if due:
            if record is not None:
                record.append((new_f, new_v, k))
            try:
                isam.update(new_f, new_v)
            except RuntimeError as exc:
                failure = gtsam_failure(exc, f"{log.name}: isam2 update at pose {k}")
                break
            all_factors.push_back(new_f)
            guess[k] = newest_pose(isam, X(k), new_v.atPose2(X(k)))
            new_f = gtsam.NonlinearFactorGraph()
            new_v = gtsam.Values()
            online.record(k, guess[k].copy())
            if config.online_covariances:
                P_pose = body_to_world(np.asarray(isam.marginalCovariance(X(k))), guess[k][2])
            since_update = 0
            n_updates += 1
        if config.online_covariances:
            online.record_covariance(P_pred, P_pose)
        if k > 0:
            step_seconds[k - 1] += time.perf_counter() - t0

    extra: dict[str, Any] = {"updates": n_updates, "pending_landmarks": sorted(pending)}
    seconds = {"setup": t_setup}
    return conclude(
        log,
        config,
        problem,
        isam,
        all_factors,
        online,
        step_seconds,
        failure,
        extra,
        seconds,
        t_start,
    )


def conclude(
    log: Log,
    config: Isam2Config,
    problem: GraphProblem,
    isam: gtsam.ISAM2,
    graph: gtsam.NonlinearFactorGraph,
    online: OnlinePoses,
    step_seconds: FloatArray,
    failure: EstimatorError | None,
    extra: dict[str, Any],
    seconds: dict[str, float],
    t_start: float,
) -> Estimate:
    """The end of an iSAM2 run, shared by :func:`isam2_known` and the association front end: the final
    relinearisation rounds (:func:`finish`; their time goes to the last step), then either the
    estimate up to a failure (online poses, dead reckoning after; ``on_failure``) or the smoothed
    one with its marginals. ``graph`` holds every factor in ``isam``; ``extra`` the run's own
    params; ``seconds`` its timings so far (``setup``, the loop's parts), completed here with
    ``updates``, ``final_marginals`` and ``total`` (from ``t_start``)."""
    K1 = log.num_poses
    online_poses, online_covs = online.poses(K1), online.covariances(K1)
    final_rounds = 0
    if failure is None:
        t0 = time.perf_counter()
        try:
            result, final_rounds = finish(isam, graph, config)
        except RuntimeError as exc:
            failure = gtsam_failure(exc, f"{log.name}: isam2 final relinearisation")
        if step_seconds.size:
            step_seconds[-1] += time.perf_counter() - t0
    if failure is not None:
        est = Estimate(
            times=log.times,
            poses=online_poses,
            method="isam2",
            online_poses=online_poses,
            online_pose_covariances=online_covs,
            step_seconds=step_seconds,
            params=estimate_params(config, problem, {**extra, "failure": str(failure)}),
        )
        if config.on_failure == "raise":
            failure.partial = est  # type: ignore[attr-defined]
            raise failure
        return est
    sol = read_solution(
        graph,
        result,
        problem,
        config.covariances,
        config.covariance_stride,
        "qr" if config.factorization == "qr" else "auto",
    )
    extra = {
        **extra,
        "final_error": total_error(graph, result),
        "final_rounds": final_rounds,
        "range_bias_estimate": sol.biases,
        "marginals_factorization": sol.marginals_factorization,
        "seconds": {
            **seconds,
            "updates": float(step_seconds.sum()),
            "final_marginals": sol.marginals_seconds,
            "total": time.perf_counter() - t_start,
        },
    }
    params = estimate_params(config, problem, extra)
    return sol.estimate(log.times, "isam2", step_seconds, params, online_poses, online_covs)

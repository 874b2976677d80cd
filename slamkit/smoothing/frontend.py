"""Unknown data association for the smoothers: an online front end inside the iSAM2 loop.

The ids of the Log are not read. At every kept pose with measurements:

1. The pose is predicted by the odometry from the last iSAM2 estimate, its world-frame covariance
   propagated from iSAM2's marginal of the last updated pose (``P ← F P Fᵀ + W Σ Wᵀ`` with ``F``
   the Jacobian of ``x ⊕ Δ`` by ``x`` and ``Σ`` the odometry factor's covariance, rotated to the
   world by ``W``); the pose marginal is refreshed every ``marginal_every`` updates. Both are
   kept, per pose, as ``Estimate.online_pose_covariances`` (the covariance the gates believed,
   for the online estimate's NEES).
2. **Candidates** are the landmarks whose last known position lies within ``max range +
   gate_margin`` of the sensor (computing marginals of every landmark every step would be too
   slow); their current positions are read from iSAM2 and their marginals
   (``ISAM2.marginalCovariance``) recomputed when older than ``marginal_every`` updates.
3. :class:`~slamkit.association.OnlineAssociator` pairs the measurements by nearest neighbour or
   JCBB on ``S = Hx Pxx Hxᵀ + Hm Pll Hmᵀ + R`` (marginals: no pose-landmark cross term, so the gate
   is conservative for a landmark correlated with the pose), allocates a new landmark for every
   measurement beyond the new-landmark gate of all candidates (initialised by the inverse sensor
   model from the predicted pose), and updates Montemerlo's counters (Montemerlo 2003 §4.3.4): a
   landmark predicted visible (inside the max range and the sensor's field of view) but not seen
   loses one, seen gains one; below zero its factors are removed from iSAM2
   (``removeFactorIndices``; GTSAM then drops the variable) and its rows count as rejected.
4. The bearing-range factors are added and iSAM2 updated (every pose with measurements updates,
   so the next association sees them).

With per-pass landmark variables (``pass_offset_sigma > 0``, :class:`GraphOptions`), a candidate
last seen within ``pass_gap`` is predicted from its current pass's variable; otherwise a new pass
begins, predicted from the landmark with the offset's ``σ² I`` added to its marginal (the new
pass's offset is independent of everything so far). A row paired after a gap opens the pass
variable (at the landmark's estimate) and its link to the landmark: ``pass_index``'s rule, so batch
SAM on the ids found has the same passes.

A bearing-range landmark seen once is determined by its one factor (two equations, two unknowns),
so a new landmark enters the graph at once, unlike a range-only beacon (range-only rows are
refused: nearest neighbour on a scalar range cannot tell beacons apart).

Batch SAM with unknown association (:func:`sam_unknown`) runs this front end (iSAM2 in the loop)
for the associations, then solves the whole graph with those ids in batch.

References
----------
M. Montemerlo, "FastSLAM: a factored solution to the SLAM problem with unknown data association",
PhD thesis, CMU, 2003 (§4.3). J. Neira, J. D. Tardós, "Data association in stochastic mapping
using the joint compatibility test", IEEE T-RA 17(6), 2001. M. Kaess et al., "iSAM2", IJRR 31(2),
2012 (marginal covariances from the Bayes tree).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, P, X

from slamkit.association import REJECT, AssociationConfig, OnlineAssociator, descriptors_for
from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, compose, rotation
from slamkit.models import BearingRangeSensor
from slamkit.progress import steps
from slamkit.smoothing.graph import (
    FactorFactory,
    GraphOptions,
    _row_covariances,
    body_to_world,
    build_problem,
    insert_pose,
)
from slamkit.smoothing.isam2 import (
    Isam2Config,
    _compose_jacobian,
    _conclude,
    _Online,
    isam2,
    isam2_params,
    propagate_pose_covariance,
)
from slamkit.smoothing.sam import SamConfig, gtsam_failure
from slamkit.types import IntArray, Log

__all__ = [
    "associations",
    "isam2_unknown",
    "propagate_pose_covariance",
    "sam_unknown",
    "with_associations",
]


def _hidden(log: Log) -> Log:
    meas = log.measurements
    unknown = dataclasses.replace(meas, landmark_id=np.full(len(meas), -1, np.int64))
    return log.replace(measurements=unknown)


def _row_pose(kept: IntArray, pose_index: IntArray, options: GraphOptions) -> IntArray:
    """The kept pose each row attaches to (its own, or the nearest with ``decimation='every'``)."""
    if options.decimation != "every":
        return pose_index.copy()
    j = np.clip(np.searchsorted(kept, pose_index), 1, len(kept) - 1)
    before = (pose_index - kept[j - 1]) <= (kept[j] - pose_index)
    return np.where(before, kept[j - 1], kept[j])


def isam2_unknown(log: Log, config: Isam2Config) -> Any:
    """iSAM2 with the online association front end (module docstring); ids in the Log unused.

    The estimate's ``params['association_ids']`` holds, per measurement row, the landmark id it was
    given (ids in order of creation) or ``-2`` (rejected, beyond ``assoc_max_range``, or on a
    pruned landmark); read it with :func:`associations`.

    Raises
    ------
    EstimatorError
        For range-only rows, or with ``on_failure="raise"`` on a numerical failure in GTSAM.
    """
    if config.factorization == "auto":  # Cholesky, then QR on a failure (isam2 decides)
        return isam2(log, config)
    t_start = time.perf_counter()
    meas = log.measurements
    if meas.range_only.any():
        raise EstimatorError(
            f"{log.name}: association={config.association!r} needs bearing-range measurements; "
            f"{int(meas.range_only.sum())} rows are range-only (use association='known')"
        )
    ulog = _hidden(log)
    problem = build_problem(ulog, config)
    fac = FactorFactory(problem)
    kept, odo = problem.kept, problem.odometry
    K1 = log.num_poses
    sensor = BearingRangeSensor(log.sensor_offset)
    R_rows = _row_covariances(log, config)
    R_gate = R_rows  # the gates' R: the factors' unless assoc_meas_scale says otherwise
    if config.assoc_meas_scale is not None:
        R_gate = _row_covariances(
            log, dataclasses.replace(config, meas_scale=config.assoc_meas_scale)
        )
    desc = descriptors_for(config.assoc_descriptor_sigma, log, "iSAM2")
    use = np.ones(len(meas), bool)
    if config.assoc_max_range is not None:
        use &= meas.range <= config.assoc_max_range
    max_range = (
        float(config.assoc_max_range)
        if config.assoc_max_range is not None
        else float(meas.range.max(initial=0.0))
    )
    fov = float(np.abs(meas.bearing[use]).max(initial=np.pi))
    assoc = OnlineAssociator(
        sensor,
        R_gate[0] if len(R_gate) else np.eye(2),
        AssociationConfig(
            config.association,
            config.assoc_accept_prob,
            config.assoc_new_prob,
            exclusive=True,
            prune=config.assoc_prune,
            accept_scale=config.assoc_accept_scale,
            descriptor_sigma=config.assoc_descriptor_sigma,
            descriptor_new=config.assoc_descriptor_new,
        ),
        max_range=max_range,
        fov=fov,
    )
    row_pose = _row_pose(kept, meas.pose_index, config)
    rows = np.flatnonzero(use)
    pos_in_kept = np.searchsorted(kept, row_pose[rows])
    starts = np.searchsorted(pos_in_kept, np.arange(len(kept)), side="left")
    stops = np.searchsorted(pos_in_kept, np.arange(len(kept)), side="right")

    isam = gtsam.ISAM2(isam2_params(config))
    online = _Online(problem)
    guess = np.array(problem.dead_reckoning, copy=True)
    guess[0] = log.initial_pose
    P_pose = np.asarray(log.initial_cov, dtype=float)
    last_pose, F_acc, N_acc = 0, np.eye(3), np.zeros((3, 3))  # odometry since the last update
    new_f = gtsam.NonlinearFactorGraph()
    new_v = gtsam.Values()
    tags: list[int] = []  # landmark id of each factor in new_f (−1: prior/odometry)
    factors: dict[int, gtsam.NonlinearFactor] = {}  # iSAM2 factor index → factor
    pending: list[gtsam.NonlinearFactor] = []
    factor_index: dict[int, list[int]] = {}
    lm_pos: dict[int, FloatArray] = {}
    lm_cov: dict[int, tuple[FloatArray, int, int]] = {}  # covariance, update, variable
    assigned = np.full(len(meas), REJECT, np.int64)
    pruned: set[int] = set()
    remove: list[int] = []
    failure: EstimatorError | None = None
    step_seconds = np.zeros(max(K1 - 1, 0))
    n_updates = since_update = 0
    seconds = {"association": 0.0, "marginals": 0.0, "update": 0.0}
    # per-pass landmark variables (GraphOptions.pass_offset_sigma): a landmark seen within
    # pass_gap of its last row is predicted from its current pass's variable, otherwise from the
    # landmark with the new pass's offset covariance σ² I added
    passes = config.pass_offset_sigma > 0
    var_p = float(config.pass_offset_sigma) ** 2
    last_seen: dict[int, float] = {}
    cur_pass: dict[int, int] = {}
    n_pass = 0

    def key_of(j: int, t: float) -> int:
        """The variable landmark ``j`` is predicted from at time ``t``."""
        if passes and t - last_seen[j] <= config.pass_gap:
            return int(P(cur_pass[j]))
        return int(L(j))

    def add(f: gtsam.NonlinearFactor, tag: int) -> None:
        new_f.add(f)
        pending.append(f)
        tags.append(tag)

    add(fac.prior()[0], -1)
    insert_pose(new_v, 0, guess[0])
    t_setup = time.perf_counter() - t_start
    for i in steps(len(kept), f"isam2 association ({config.factorization})"):
        t0 = time.perf_counter()
        k = int(kept[i])
        if i > 0:
            prev = int(kept[i - 1])
            add(fac.odometry(i - 1), -1)
            guess[k] = compose(guess[prev], odo.delta[i - 1])
            P_pose = propagate_pose_covariance(
                P_pose, guess[prev], odo.delta[i - 1], odo.cov[i - 1]
            )
            F_acc = _compose_jacobian(guess[prev], odo.delta[i - 1]) @ F_acc
            N_acc = propagate_pose_covariance(N_acc, guess[prev], odo.delta[i - 1], odo.cov[i - 1])
            insert_pose(new_v, k, guess[k])
        P_pred = P_pose
        sl = rows[starts[i] : stops[i]]
        observed: list[int] = []
        if len(sl):
            ta = time.perf_counter()
            z = np.column_stack([meas.range[sl], meas.bearing[sl]])
            s_xy = sensor.sensor_pose(guess[k])[:2]
            ids = np.fromiter(lm_pos, np.int64, len(lm_pos))
            cand: list[int] = []
            if len(ids):
                pos = np.stack([lm_pos[int(j)] for j in ids])
                near = np.hypot(*(pos - s_xy).T) <= max_range + config.gate_margin
                cand = [int(j) for j in ids[near]]
            tm = time.perf_counter()
            t_scan = float(meas.time[sl[0]])
            ckeys = [key_of(j, t_scan) for j in cand]
            new_pass = (
                [ck == int(L(j)) for j, ck in zip(cand, ckeys, strict=True)] if passes else []
            )
            for j, ck in zip(cand, ckeys, strict=True):
                lm_pos[j] = np.asarray(isam.calculateEstimatePoint2(ck), dtype=float)
            P_x, P_cross, P_ll = P_pose, None, None
            if config.assoc_marginals == "joint" and cand:
                # joint marginal of the last updated pose and the candidates, carried to pose k
                # through the odometry since: Pxx' = F Pxx Fᵀ + N, Pxl' = F Pxl
                keys = gtsam.KeyVector([X(last_pose), *ckeys])
                full = np.asarray(isam.jointMarginalCovariance(keys).fullMatrix())
                J = np.eye(3)
                J[:2, :2] = rotation(guess[last_pose][2])
                TJ = F_acc @ J
                P_x = TJ @ full[:3, :3] @ TJ.T + N_acc
                P_cross = (TJ @ full[:3, 3:]).reshape(3, len(cand), 2).transpose(1, 0, 2)
                nc = len(cand)
                P_ll = full[3:, 3:].reshape(nc, 2, nc, 2).transpose(0, 2, 1, 3).copy()
                for n, j in enumerate(cand):
                    if passes and new_pass[n]:  # a new pass: its own offset, independent
                        P_ll[n, n] += var_p * np.eye(2)
                    lm_cov[j] = (P_ll[n, n], n_updates, ckeys[n])
            else:
                for n, (j, ck) in enumerate(zip(cand, ckeys, strict=True)):
                    cov = lm_cov.get(j)
                    if cov is None or n_updates - cov[1] >= config.marginal_every or cov[2] != ck:
                        c = np.asarray(isam.marginalCovariance(ck))
                        if passes and new_pass[n]:
                            c = c + var_p * np.eye(2)
                        lm_cov[j] = (c, n_updates, ck)
            seconds["marginals"] += time.perf_counter() - tm
            assoc.R = R_gate[sl[0]]
            out, removed = assoc.associate(
                z,
                guess[k],
                P_x,
                cand,
                np.array([lm_pos[j] for j in cand]).reshape(-1, 2),
                np.array([lm_cov[j][0] for j in cand]).reshape(-1, 2, 2),
                P_cross,
                P_ll,
                None if desc is None else desc[sl],
            )
            for row, gid, zr in zip(sl, out, z, strict=True):
                gid = int(gid)
                if gid == REJECT:
                    continue
                pass_ = None
                t_row = float(meas.time[row])
                if gid not in lm_pos:  # a new landmark, from the inverse sensor model
                    m = sensor.inverse(guess[k], zr)
                    new_v.insert(L(gid), gtsam.Point2(float(m[0]), float(m[1])))
                    lm_pos[gid] = m
                    last_seen[gid] = -np.inf
                if passes:  # the rule of pass_index: a new pass after a gap > pass_gap
                    if t_row - last_seen[gid] > config.pass_gap:
                        cur_pass[gid], n_pass = n_pass, n_pass + 1
                        m = lm_pos[gid]  # the landmark as predicted (or just created)
                        new_v.insert(P(cur_pass[gid]), gtsam.Point2(float(m[0]), float(m[1])))
                        add(fac.pass_link(cur_pass[gid], gid), gid)
                    pass_ = cur_pass[gid]
                last_seen[gid] = t_row
                add(fac.factor(int(row), gid, k, R_rows[row], False, pass_), gid)
                assigned[row] = gid
                observed.append(gid)
            for gid in removed:
                remove.extend(factor_index.pop(gid, []))
                lm_pos.pop(gid, None)
                lm_cov.pop(gid, None)
                pruned.add(gid)
            seconds["association"] += time.perf_counter() - ta
        since_update += 1
        due = bool(len(sl)) or since_update >= max(config.update_every, 1) or i == len(kept) - 1
        if due:
            tu = time.perf_counter()
            try:
                res = isam.update(new_f, new_v, remove)
            except RuntimeError as exc:
                failure = gtsam_failure(exc, f"{log.name}: isam2 update at pose {k}")
                break
            for fi in remove:
                factors.pop(fi, None)
            for tag, fi, f in zip(tags, res.getNewFactorsIndices(), pending, strict=True):
                factors[int(fi)] = f
                if tag >= 0:
                    factor_index.setdefault(tag, []).append(int(fi))
            new_f, new_v = gtsam.NonlinearFactorGraph(), gtsam.Values()
            tags, pending, remove = [], [], []
            p = isam.calculateEstimatePose2(X(k))
            guess[k] = (p.x(), p.y(), p.theta())
            online.record(k, guess[k].copy())
            last_pose, F_acc, N_acc = k, np.eye(3), np.zeros((3, 3))
            for gid in set(observed):
                ck = int(P(cur_pass[gid])) if passes else int(L(gid))
                lm_pos[gid] = np.asarray(isam.calculateEstimatePoint2(ck), dtype=float)
            n_updates += 1
            since_update = 0
            if n_updates % config.marginal_every == 0:
                tm = time.perf_counter()
                P_pose = body_to_world(np.asarray(isam.marginalCovariance(X(k))), guess[k][2])
                seconds["marginals"] += time.perf_counter() - tm
            seconds["update"] += time.perf_counter() - tu
        online.record_covariance(P_pred, P_pose)
        if k > 0:
            step_seconds[k - 1] += time.perf_counter() - t0

    assigned[np.isin(assigned, list(pruned))] = REJECT
    extra: dict[str, Any] = {
        "updates": n_updates,
        "association_ids": assigned.tolist(),
        "landmarks_created": int(assoc.next_id),
        "landmarks_pruned": len(pruned),
        "rows_rejected": int((assigned == REJECT).sum()),
        "num_measurement_factors": int((assigned >= 0).sum()),
        "association_max_range": max_range,
        "association_fov": fov,
    }
    graph = gtsam.NonlinearFactorGraph()
    for fi in sorted(factors):
        graph.add(factors[fi])
    problem.landmark_init = dict(lm_pos)
    return _conclude(log, config, problem, isam, graph, online, step_seconds, failure, extra,
                    {"setup": t_setup, **seconds}, t_start)  # fmt: skip


def associations(estimate: Any) -> IntArray:
    """Per-row landmark ids a smoother's front end chose (``-2`` rejected)."""
    a = estimate.params.get("association_ids")
    if not isinstance(a, list):
        raise EstimatorError(
            f"estimate of {estimate.method}: no per-row association in its params (ids known?)"
        )
    return np.asarray(a, dtype=np.int64)


def with_associations(log: Log, ids: IntArray) -> Log:
    """The Log with a front end's per-row ids (:func:`associations`) as its landmark ids; rejected
    rows (``< 0``) become unassociated, so a known-association estimator leaves them out."""
    ids = np.asarray(ids, dtype=np.int64)
    meas = dataclasses.replace(log.measurements, landmark_id=np.where(ids >= 0, ids, -1))
    return log.replace(measurements=meas)


#: SAM's batch solve counts as stuck when its total error exceeds its front end's on the same
#: ids by this factor (the two solve the same graph: within 1e-6 of each other when both
#: converge, tested; 4e-8 on Victoria).
WORSE_THAN_FRONT_END = 1.05


def worse_than_front_end(sam_error: float, front_error: float) -> str | None:
    """A warning when SAM's batch solve ended at a total error above ``WORSE_THAN_FRONT_END`` ×
    its iSAM2 front end's on the same ids: a worse local minimum than one SAM had at hand (on
    Victoria from dead reckoning: 1.64e6 against 4510, 73 m against 2.17 m of ATE)."""
    if not sam_error > WORSE_THAN_FRONT_END * front_error:
        return None
    return (f"SAM's batch solve ended at total error {sam_error:.6g}, above its iSAM2 front "
            f"end's {front_error:.6g} on the same ids: a worse local minimum (start it from "
            f"the front end's estimate, --set initial=front_end, or from growing prefixes, "
            f"--set initial=incremental)")  # fmt: skip


def sam_unknown(log: Log, config: SamConfig) -> Any:
    """Batch SAM with unknown association: the iSAM2 front end (:func:`isam2_unknown`, same graph
    and association options) finds the ids, then the whole graph with those ids is solved in
    batch by :func:`~slamkit.smoothing.sam.sam` (rejected rows left out).

    Raises
    ------
    EstimatorError
        When the front end fails (a numerical failure in its iSAM2): its ids stop there, and a
        batch solve on them would score a run that was mostly not associated.
    """
    from slamkit.smoothing.sam import sam

    t0 = time.perf_counter()
    fields = {f.name for f in dataclasses.fields(GraphOptions)}
    graph_opts = {n: getattr(config, n) for n in fields}
    front = isam2(log, Isam2Config(**graph_opts, covariances="none"))
    if front.params.get("failure"):  # ids up to the failure only: never solve on them
        raise EstimatorError(
            f"sam: the iSAM2 association front end failed, so there are no ids for the whole "
            f"run: {front.params['failure']}"
        )
    ids = associations(front)
    t_front = time.perf_counter() - t0
    est = sam(with_associations(log, ids), dataclasses.replace(config, association="known"),
              start=front if config.initial == "front_end" else None)  # fmt: skip
    params = {
        **est.params,
        "association_ids": ids.tolist(),
        "association_source": "iSAM2 online front end (slamkit.smoothing.frontend)",
        "front_end_seconds": t_front,
        "front_end_factorization": front.params["factorization_used"],
        "front_end_final_error": front.params["final_error"],
        "landmarks_pruned": front.params["landmarks_pruned"],
    }
    note = worse_than_front_end(est.params["final_error"], front.params["final_error"])
    if note:
        params["start_warning"] = note
    if "cholesky_failure" in front.params:
        params["front_end_cholesky_failure"] = front.params["cholesky_failure"]
    return dataclasses.replace(est, params=params)

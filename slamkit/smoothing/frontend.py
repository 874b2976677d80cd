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
   slow); their current positions are read from iSAM2. With ``assoc_marginals="joint"`` (the
   default) one joint marginal of the last updated pose and the candidates
   (``ISAM2.jointMarginalCovariance``), carried to the current pose through the odometry since,
   gives the prediction its pose-landmark cross terms; with ``"independent"`` each candidate's own
   marginal (``ISAM2.marginalCovariance``, recomputed when older than ``marginal_every`` updates)
   and no cross term, so the gate is too wide for a landmark correlated with the pose (one
   mapped from it).
3. :class:`~slamkit.association.OnlineAssociator` pairs the measurements by nearest neighbour or
   JCBB on ``S = H P Hᵀ + R`` (``H = [Hx Hm]`` over the pose and the landmark), allocates a new
   landmark for every measurement beyond the new-landmark gate of all candidates (initialised by
   the inverse sensor model from the predicted pose), and updates Montemerlo's counters
   (Montemerlo 2003 §4.3.4): a landmark predicted visible (inside the max range and the sensor's
   field of view) but not seen loses one, seen gains one; below zero its factors are removed from
   iSAM2 (``removeFactorIndices``; GTSAM then drops the variable) and its rows count as rejected.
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

:func:`slamkit.smoothing.isam2` with unknown association returns this front end's estimate;
:func:`slamkit.smoothing.sam` runs it for the ids (:func:`associations`), then solves the whole
graph on them in batch (:func:`with_associations`, :mod:`slamkit.smoothing.smoothers`).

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
from slamkit.smoothing.factors import FactorFactory
from slamkit.smoothing.graph import insert_pose
from slamkit.smoothing.isam2 import (
    Isam2Config,
    OnlinePoses,
    compose_jacobian,
    conclude,
    isam2_params,
    propagate_pose_covariance,
)
from slamkit.smoothing.options import GraphOptions
from slamkit.smoothing.problem import build_problem, row_covariances
from slamkit.smoothing.solution import body_to_world, gtsam_failure
from slamkit.types import Estimate, IntArray, Log

__all__ = ["associations", "isam2_front_end", "with_associations"]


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


def isam2_front_end(log: Log, config: Isam2Config) -> Estimate:
    """iSAM2 with the online association front end (module docstring); ids in the Log unused.
    ``config.factorization`` is ``cholesky`` or ``qr`` (``auto`` is decided by
    :func:`slamkit.smoothing.isam2`, which calls this with unknown association).

    The estimate's ``params['association_ids']`` holds, per measurement row, the landmark id it was
    given (ids in order of creation) or ``-2`` (rejected, beyond ``assoc_max_range``, or on a
    pruned landmark); read it with :func:`associations`.

    Raises
    ------
    EstimatorError
        For range-only rows, or with ``on_failure="raise"`` on a numerical failure in GTSAM.
    """
    meas = log.measurements
    if meas.range_only.any():
        raise EstimatorError(
            f"{log.name}: association={config.association!r} needs bearing-range measurements; "
            f"{int(meas.range_only.sum())} rows are range-only (use association='known')"
        )
    return _FrontEnd(log, config).run()


class _Batch:
    """What waits for the next ``ISAM2.update``: new factors (each tagged with its landmark's id,
    ``-1`` for the prior and the odometry), new values, and factor indices to remove."""

    def __init__(self) -> None:
        self.factors = gtsam.NonlinearFactorGraph()
        self.values = gtsam.Values()
        self.tags: list[int] = []
        self.pending: list[gtsam.NonlinearFactor] = []
        self.remove: list[int] = []

    def add(self, factor: gtsam.NonlinearFactor, tag: int) -> None:
        self.factors.add(factor)
        self.pending.append(factor)
        self.tags.append(tag)


class _Passes:
    """Per-pass landmark variables (``GraphOptions.pass_offset_sigma``): a landmark seen within
    ``gap`` of its last row is predicted from its current pass's variable, otherwise from the
    landmark itself (a new pass, whose offset covariance ``var · I`` the gate adds)."""

    def __init__(self, sigma: float, gap: float) -> None:
        self.on = sigma > 0
        self.var = float(sigma) ** 2
        self.gap = gap
        self.last_seen: dict[int, float] = {}  # landmark → time of its last paired row
        self.current: dict[int, int] = {}  # landmark → its current pass
        self.count = 0

    def key(self, j: int, t: float) -> int:
        """The variable landmark ``j`` is predicted from at time ``t``."""
        if self.on and t - self.last_seen[j] <= self.gap:
            return int(P(self.current[j]))
        return int(L(j))

    def current_key(self, j: int) -> int:
        """The variable landmark ``j``'s latest row is on."""
        return int(P(self.current[j])) if self.on else int(L(j))


class _FrontEnd:
    """One run of iSAM2 with online association (module docstring): the loop over the kept
    poses and its state. Steps per kept pose: :meth:`_predict` by the odometry, :meth:`_scan`
    (candidates, their marginals, the association, the new factors) where rows attach, and
    :meth:`_update` of iSAM2 when one is due."""

    def __init__(self, log: Log, config: Isam2Config) -> None:
        self.t_start = time.perf_counter()
        self.log, self.config = log, config
        meas = log.measurements
        self.problem = build_problem(_hidden(log), config)
        self.fac = FactorFactory(self.problem)
        self.sensor = BearingRangeSensor(log.sensor_offset)
        self.R_rows = row_covariances(log, config)
        self.R_gate = self.R_rows  # the gates' R: the factors' unless assoc_meas_scale says
        if config.assoc_meas_scale is not None:
            self.R_gate = row_covariances(
                log, dataclasses.replace(config, meas_scale=config.assoc_meas_scale)
            )
        self.desc = descriptors_for(config.assoc_descriptor_sigma, log, "iSAM2")
        use = np.ones(len(meas), bool)
        if config.assoc_max_range is not None:
            use &= meas.range <= config.assoc_max_range
        self.max_range = (
            float(config.assoc_max_range)
            if config.assoc_max_range is not None
            else float(meas.range.max(initial=0.0))
        )
        self.fov = float(np.abs(meas.bearing[use]).max(initial=np.pi))
        self.assoc = OnlineAssociator(
            self.sensor,
            self.R_gate[0] if len(self.R_gate) else np.eye(2),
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
            max_range=self.max_range,
            fov=self.fov,
        )
        # the rows of each kept pose: rows[starts[i]:stops[i]]
        kept = self.problem.kept
        self.rows = np.flatnonzero(use)
        pos_in_kept = np.searchsorted(kept, _row_pose(kept, meas.pose_index, config)[self.rows])
        self.starts = np.searchsorted(pos_in_kept, np.arange(len(kept)), side="left")
        self.stops = np.searchsorted(pos_in_kept, np.arange(len(kept)), side="right")

        self.isam = gtsam.ISAM2(isam2_params(config))
        self.online = OnlinePoses(self.problem)
        self.guess = np.array(self.problem.dead_reckoning, copy=True)
        self.guess[0] = log.initial_pose
        self.P_pose = np.asarray(log.initial_cov, dtype=float)  # world frame, the newest pose
        # the odometry since the last update: pose k = F_acc · (last updated pose) + noise N_acc
        self.last_pose, self.F_acc, self.N_acc = 0, np.eye(3), np.zeros((3, 3))
        self.batch = _Batch()
        self.factors: dict[int, gtsam.NonlinearFactor] = {}  # iSAM2 factor index → factor
        self.factor_index: dict[int, list[int]] = {}  # landmark → its factors' indices
        self.lm_pos: dict[int, FloatArray] = {}  # last known position
        self.lm_cov: dict[int, tuple[FloatArray, int, int]] = {}  # covariance, update, variable
        self.assigned = np.full(len(meas), REJECT, np.int64)
        self.pruned: set[int] = set()
        self.passes = _Passes(config.pass_offset_sigma, config.pass_gap)
        self.n_updates = self.since_update = 0
        self.seconds = {"association": 0.0, "marginals": 0.0, "update": 0.0}

    def run(self) -> Estimate:
        config, kept = self.config, self.problem.kept
        self.batch.add(self.fac.prior()[0], -1)
        insert_pose(self.batch.values, 0, self.guess[0])
        t_setup = time.perf_counter() - self.t_start
        step_seconds = np.zeros(max(self.log.num_poses - 1, 0))
        failure: EstimatorError | None = None
        for i in steps(len(kept), f"isam2 association ({config.factorization})"):
            t0 = time.perf_counter()
            k = int(kept[i])
            if i > 0:
                self._predict(i, k)
            P_pred = self.P_pose
            sl = self.rows[self.starts[i] : self.stops[i]]
            observed = self._scan(k, sl) if len(sl) else []
            self.since_update += 1
            due = bool(len(sl)) or self.since_update >= config.update_every or i == len(kept) - 1
            if due:
                failure = self._update(k, observed)
                if failure is not None:
                    break
            self.online.record_covariance(P_pred, self.P_pose)
            if k > 0:
                step_seconds[k - 1] += time.perf_counter() - t0
        return self._conclude(step_seconds, failure, t_setup)

    def _predict(self, i: int, k: int) -> None:
        """Pose ``k`` (kept index ``i``) by the odometry from the previous kept pose: its guess,
        world-frame covariance, and the accumulated Jacobian and noise since the last update."""
        odo, guess = self.problem.odometry, self.guess
        prev = int(self.problem.kept[i - 1])
        self.batch.add(self.fac.odometry(i - 1), -1)
        guess[k] = compose(guess[prev], odo.delta[i - 1])
        self.P_pose = propagate_pose_covariance(
            self.P_pose, guess[prev], odo.delta[i - 1], odo.cov[i - 1]
        )
        self.F_acc = compose_jacobian(guess[prev], odo.delta[i - 1]) @ self.F_acc
        self.N_acc = propagate_pose_covariance(
            self.N_acc, guess[prev], odo.delta[i - 1], odo.cov[i - 1]
        )
        insert_pose(self.batch.values, k, guess[k])

    def _scan(self, k: int, sl: IntArray) -> list[int]:
        """Associate the rows ``sl`` at pose ``k`` and add their factors (and new landmarks and
        passes) to the batch; returns the landmarks paired."""
        ta = time.perf_counter()
        meas, lm_pos = self.log.measurements, self.lm_pos
        z = np.column_stack([meas.range[sl], meas.bearing[sl]])
        cand, ckeys, new_pass = self._candidates(k, float(meas.time[sl[0]]))
        P_x, P_cross, P_ll = self._marginals(cand, ckeys, new_pass)
        self.assoc.R = self.R_gate[sl[0]]
        out, removed = self.assoc.associate(
            z,
            self.guess[k],
            P_x,
            cand,
            np.array([lm_pos[j] for j in cand]).reshape(-1, 2),
            np.array([self.lm_cov[j][0] for j in cand]).reshape(-1, 2, 2),
            P_cross,
            P_ll,
            None if self.desc is None else self.desc[sl],
        )
        observed = []
        for row, gid, zr in zip(sl, out, z, strict=True):
            gid = int(gid)
            if gid != REJECT:
                self._add_row(int(row), gid, k, zr)
                observed.append(gid)
        for gid in removed:
            self.batch.remove.extend(self.factor_index.pop(gid, []))
            lm_pos.pop(gid, None)
            self.lm_cov.pop(gid, None)
            self.pruned.add(gid)
        self.seconds["association"] += time.perf_counter() - ta
        return observed

    def _candidates(self, k: int, t_scan: float) -> tuple[list[int], list[int], list[bool]]:
        """The landmarks last known within ``max range + gate_margin`` of the sensor at pose
        ``k``, the variables they are predicted from (their pass's or their own), whether that
        starts a new pass; their positions refreshed from iSAM2."""
        lm_pos = self.lm_pos
        s_xy = self.sensor.sensor_pose(self.guess[k])[:2]
        ids = np.fromiter(lm_pos, np.int64, len(lm_pos))
        cand: list[int] = []
        if len(ids):
            pos = np.stack([lm_pos[int(j)] for j in ids])
            near = np.hypot(*(pos - s_xy).T) <= self.max_range + self.config.gate_margin
            cand = [int(j) for j in ids[near]]
        ckeys = [self.passes.key(j, t_scan) for j in cand]
        new_pass = (
            [ck == int(L(j)) for j, ck in zip(cand, ckeys, strict=True)] if self.passes.on else []
        )
        for j, ck in zip(cand, ckeys, strict=True):
            lm_pos[j] = np.asarray(self.isam.calculateEstimatePoint2(ck), dtype=float)
        return cand, ckeys, new_pass

    def _marginals(
        self, cand: list[int], ckeys: list[int], new_pass: list[bool]
    ) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
        """The predicted pose's covariance and, with ``assoc_marginals="joint"``, the pose-landmark
        cross covariances and the candidates' joint covariance; each candidate's own marginal
        goes to ``lm_cov`` (a new pass's with its offset's ``σ² I`` added)."""
        tm = time.perf_counter()
        config, passes = self.config, self.passes
        P_x, P_cross, P_ll = self.P_pose, None, None
        if config.assoc_marginals == "joint" and cand:
            # joint marginal of the last updated pose and the candidates, carried to pose k
            # through the odometry since: Pxx' = F Pxx Fᵀ + N, Pxl' = F Pxl
            keys = gtsam.KeyVector([X(self.last_pose), *ckeys])
            full = np.asarray(self.isam.jointMarginalCovariance(keys).fullMatrix())
            J = np.eye(3)
            J[:2, :2] = rotation(self.guess[self.last_pose][2])
            TJ = self.F_acc @ J
            P_x = TJ @ full[:3, :3] @ TJ.T + self.N_acc
            P_cross = (TJ @ full[:3, 3:]).reshape(3, len(cand), 2).transpose(1, 0, 2)
            nc = len(cand)
            P_ll = full[3:, 3:].reshape(nc, 2, nc, 2).transpose(0, 2, 1, 3).copy()
            for n, j in enumerate(cand):
                if passes.on and new_pass[n]:  # a new pass: its own offset, independent
                    P_ll[n, n] += passes.var * np.eye(2)
                self.lm_cov[j] = (P_ll[n, n], self.n_updates, ckeys[n])
        else:
            for n, (j, ck) in enumerate(zip(cand, ckeys, strict=True)):
                cov = self.lm_cov.get(j)
                if cov is None or self.n_updates - cov[1] >= config.marginal_every or cov[2] != ck:
                    c = np.asarray(self.isam.marginalCovariance(ck))
                    if passes.on and new_pass[n]:
                        c = c + passes.var * np.eye(2)
                    self.lm_cov[j] = (c, self.n_updates, ck)
        self.seconds["marginals"] += time.perf_counter() - tm
        return P_x, P_cross, P_ll

    def _add_row(self, row: int, gid: int, k: int, zr: FloatArray) -> None:
        """The factor of ``row`` on landmark ``gid`` at pose ``k``; a new landmark is placed by the
        inverse sensor model, and a row after a gap > ``pass_gap`` opens a new pass (the rule of
        ``pass_index``) at the landmark as predicted."""
        passes, values = self.passes, self.batch.values
        t_row = float(self.log.measurements.time[row])
        if gid not in self.lm_pos:
            m = self.sensor.inverse(self.guess[k], zr)
            values.insert(L(gid), gtsam.Point2(float(m[0]), float(m[1])))
            self.lm_pos[gid] = m
            passes.last_seen[gid] = -np.inf
        pass_ = None
        if passes.on:
            if t_row - passes.last_seen[gid] > passes.gap:
                passes.current[gid], passes.count = passes.count, passes.count + 1
                m = self.lm_pos[gid]
                values.insert(P(passes.current[gid]), gtsam.Point2(float(m[0]), float(m[1])))
                self.batch.add(self.fac.pass_link(passes.current[gid], gid), gid)
            pass_ = passes.current[gid]
        passes.last_seen[gid] = t_row
        self.batch.add(self.fac.factor(row, gid, k, self.R_rows[row], False, pass_), gid)
        self.assigned[row] = gid

    def _update(self, k: int, observed: list[int]) -> EstimatorError | None:
        """``ISAM2.update`` with the batch; then pose ``k``'s and the paired landmarks' estimates,
        and every ``marginal_every`` updates the pose marginal. Returns GTSAM's failure, if any."""
        tu = time.perf_counter()
        isam, batch = self.isam, self.batch
        try:
            res = isam.update(batch.factors, batch.values, batch.remove)
        except RuntimeError as exc:
            return gtsam_failure(exc, f"{self.log.name}: isam2 update at pose {k}")
        for fi in batch.remove:
            self.factors.pop(fi, None)
        for tag, fi, f in zip(batch.tags, res.getNewFactorsIndices(), batch.pending, strict=True):
            self.factors[int(fi)] = f
            if tag >= 0:
                self.factor_index.setdefault(tag, []).append(int(fi))
        self.batch = _Batch()
        p = isam.calculateEstimatePose2(X(k))
        self.guess[k] = (p.x(), p.y(), p.theta())
        self.online.record(k, self.guess[k].copy())
        self.last_pose, self.F_acc, self.N_acc = k, np.eye(3), np.zeros((3, 3))
        for gid in set(observed):
            ck = self.passes.current_key(gid)
            self.lm_pos[gid] = np.asarray(isam.calculateEstimatePoint2(ck), dtype=float)
        self.n_updates += 1
        self.since_update = 0
        if self.n_updates % self.config.marginal_every == 0:
            tm = time.perf_counter()
            marginal = np.asarray(isam.marginalCovariance(X(k)))
            self.P_pose = body_to_world(marginal, self.guess[k][2])
            self.seconds["marginals"] += time.perf_counter() - tm
        self.seconds["update"] += time.perf_counter() - tu
        return None

    def _conclude(
        self, step_seconds: FloatArray, failure: EstimatorError | None, t_setup: float
    ) -> Estimate:
        assigned = self.assigned
        assigned[np.isin(assigned, list(self.pruned))] = REJECT
        extra: dict[str, Any] = {
            "updates": self.n_updates,
            "association_ids": assigned.tolist(),
            "landmarks_created": int(self.assoc.next_id),
            "landmarks_pruned": len(self.pruned),
            "rows_rejected": int((assigned == REJECT).sum()),
            "num_measurement_factors": int((assigned >= 0).sum()),
            "association_max_range": self.max_range,
            "association_fov": self.fov,
        }
        graph = gtsam.NonlinearFactorGraph()
        for fi in sorted(self.factors):
            graph.add(self.factors[fi])
        self.problem.landmark_init = dict(self.lm_pos)
        seconds = {"setup": t_setup, **self.seconds}
        return conclude(
            self.log,
            self.config,
            self.problem,
            self.isam,
            graph,
            self.online,
            step_seconds,
            failure,
            extra,
            seconds,
            self.t_start,
        )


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

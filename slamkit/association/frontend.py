"""Association with one global landmark list: the online front end of an estimator that keeps
one map (:class:`OnlineAssociator`), the same association along given poses
(:func:`associate_known_poses`, which isolates the association from the estimator), and the
passes of a landmark's rows (:func:`pass_index`).

:class:`OnlineAssociator` takes marginal covariances in and gives global landmark ids out: new
ids allocated, tentative landmarks pruned by Montemerlo's counters
(:func:`~slamkit.association.update_counters`).

References
----------
J. Neira, J. D. Tardós, "Data association in stochastic mapping using the joint compatibility
test", IEEE T-RA 17(6), 2001. M. Montemerlo, "FastSLAM: a factored solution to the simultaneous
localization and mapping problem with unknown data association", PhD thesis, CMU, 2003 (§4.3).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from slamkit.association.config import NEW, REJECT, AssociationConfig
from slamkit.association.descriptors import DescriptorMeans, with_descriptor
from slamkit.association.gating import gates, mahalanobis2, predict
from slamkit.association.ml import ml_per_particle
from slamkit.association.nearest import jcbb, nearest_neighbour
from slamkit.association.pruning import predicted_visible, update_counters
from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray
from slamkit.models.sensors import BearingRangeSensor
from slamkit.types import IntArray, Log

__all__ = ["OnlineAssociator", "associate_known_poses", "pass_index"]


@dataclass
class OnlineAssociator:
    """Association front end for an estimator that keeps one global landmark list (iSAM2 from its
    marginals, or an EKF): give it the current estimate, get global landmark ids back.

    Each call :meth:`associate` predicts every landmark with :func:`predict` (pose and landmark
    marginals, cross terms if the estimator has them), pairs by NN or JCBB (the joint
    covariance built from the shared pose marginal: ``C_jk = Hx_j Pxx Hx_kᵀ`` off the diagonal),
    allocates a new id for each :data:`NEW` measurement (``next_id`` onwards), and with
    ``config.prune`` updates the counters of the landmarks created from then on; :meth:`associate`
    returns the ids to remove as well. Ids are never reused.

    Parameters
    ----------
    sensor : BearingRangeSensor
    R : (2, 2)
        Measurement noise covariance.
    config : AssociationConfig
    max_range, fov : float
        For predicting which landmarks should have been seen (pruning).
    """

    sensor: BearingRangeSensor
    R: FloatArray
    config: AssociationConfig = field(default_factory=AssociationConfig)
    max_range: float = np.inf
    fov: float = np.pi
    next_id: int = 0
    counters: dict[int, int] = field(default_factory=dict)
    descriptor_means: DescriptorMeans | None = None

    def __post_init__(self) -> None:
        if self.config.descriptor_sigma is not None and self.descriptor_means is None:
            self.descriptor_means = DescriptorMeans(self.config.descriptor_sigma)

    def associate(
        self,
        z: ArrayLike,
        pose: ArrayLike,
        P_pose: ArrayLike,
        ids: Sequence[int],
        landmarks: ArrayLike,
        P_landmarks: ArrayLike,
        P_cross: ArrayLike | None = None,
        P_landmark_joint: ArrayLike | None = None,
        descriptors: ArrayLike | None = None,
    ) -> tuple[IntArray, list[int]]:
        """Global landmark id per measurement (a fresh id for a new landmark, −2 for rejected)
        and the ids whose counter fell below zero (to be removed by the caller).

        ``P_cross`` (L, 3, 2) pose-landmark and ``P_landmark_joint`` (L, L, 2, 2) landmark-landmark
        covariances, when the estimator has them (a joint marginal), make JCBB's joint
        prediction covariance exact: ``C_jk = Hx_j Pxx Hx_kᵀ + Hx_j Pxl_k Hm_kᵀ +
        Hm_j Plx_j Hx_kᵀ + Hm_j Pl_jl_k Hm_kᵀ`` (Neira & Tardós 2001 eq. 9); without them only the
        shared pose term is off the diagonal.

        ``descriptors`` (M,), the rows' measured descriptors, are needed when
        ``config.descriptor_sigma`` is set: each pair's test then includes :func:`descriptor_d2`
        against the landmark's mean so far (:attr:`descriptor_means`), which the paired and new
        rows update."""
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
        ids = [int(i) for i in ids]
        if self.config.method not in ("nn", "jcbb"):
            raise EstimatorError(
                f"OnlineAssociator: method must be 'nn' or 'jcbb', got {self.config.method!r}"
            )
        dm = self.descriptor_means
        desc = np.full(len(z), np.nan)
        if dm is not None:
            if descriptors is None:
                raise EstimatorError(
                    "OnlineAssociator: descriptor_sigma is set but no descriptors were passed"
                )
            desc = np.asarray(descriptors, dtype=float).reshape(len(z))
        acc, new = gates(2, self.config.accept_prob, self.config.new_prob)
        local: IntArray
        z_hat = np.zeros((0, 2))
        if len(lm) == 0:
            local = np.full(len(z), NEW, np.int64)
        else:
            Pl = np.asarray(P_landmarks, dtype=float).reshape(-1, 2, 2)
            z_hat, Hx, _, Cd = predict(self.sensor, pose, lm, P_pose, Pl, P_cross)
            R_acc = self.config.accept_scale**2 * self.R
            if self.config.method == "nn":
                D2, _ = mahalanobis2(z, z_hat, Cd + R_acc)
                D2n = (
                    None
                    if self.config.accept_scale == 1.0
                    else (mahalanobis2(z, z_hat, Cd + self.R)[0])
                )
                acc_g: float | FloatArray = acc
                new_g: float | FloatArray = new
                rank: FloatArray | None = None
                if dm is not None:
                    t = with_descriptor(
                        D2,
                        D2n,
                        desc,
                        dm,
                        ids,
                        self.config.accept_prob,
                        self.config.new_prob,
                        self.config.descriptor_new,
                    )
                    D2, D2n, acc_g, new_g, rank = t.D2, t.D2_new, t.accept, t.new, t.score
                local = nearest_neighbour(D2, acc_g, new_g, self.config.exclusive, D2n, rank)
            else:
                Pxx = np.asarray(P_pose, dtype=float)
                n2 = 2 * len(lm)
                Cj = np.einsum("jab,bc,kdc->jakd", Hx, Pxx, Hx)
                if P_cross is not None and P_landmark_joint is not None:
                    Pxl = np.asarray(P_cross, dtype=float)
                    Pll = np.asarray(P_landmark_joint, dtype=float)
                    _, _, Hm, _ = predict(self.sensor, pose, lm)
                    X = np.einsum("jab,kbc,kdc->jakd", Hx, Pxl, Hm)
                    Cj = Cj + X + np.einsum("jakd->kdja", X)
                    Cj = (Cj + np.einsum("jab,jkbc,kdc->jakd", Hm, Pll, Hm)).reshape(n2, n2)
                    Cj = 0.5 * (Cj + Cj.T)
                else:
                    Cj = Cj.reshape(n2, n2)
                    for j in range(len(lm)):  # diagonal blocks: the full marginal prediction
                        Cj[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = Cd[j]
                local = jcbb(
                    z,
                    z_hat,
                    Cj,
                    R_acc,
                    self.config.accept_prob,
                    self.config.new_prob,
                    R_new=None if self.config.accept_scale == 1.0 else self.R,
                )
        out = np.full(len(z), REJECT, np.int64)
        for i, a in enumerate(local):  # per measurement of one scan
            if a >= 0:
                out[i] = ids[a]
            elif a == NEW:
                out[i] = self.next_id
                self.counters[self.next_id] = 0  # raised to 1 below: seen once
                self.next_id += 1
        if dm is not None:
            dm.add(out, desc)
        removed: list[int] = []
        if self.config.prune and self.counters and len(lm):
            tracked = [k for k, i in enumerate(ids) if i in self.counters]
            if tracked:
                seen = np.isin(np.asarray(ids)[tracked], out)
                vis = predicted_visible(z_hat[tracked], self.max_range, self.fov)
                c0 = np.array([self.counters[ids[k]] for k in tracked])
                c1, rm = update_counters(c0, seen, vis)
                for k, c, r in zip(tracked, c1, rm, strict=True):
                    self.counters[ids[k]] = int(c)
                    if r:
                        removed.append(ids[k])
                        del self.counters[ids[k]]
                        if dm is not None:
                            dm.remove(ids[k])
        for i in out[out >= 0]:  # the new ones are seen once
            if int(i) in self.counters and int(i) not in ids:
                self.counters[int(i)] += 1
        return out, removed


def associate_known_poses(
    log: Log,
    poses: ArrayLike,
    config: AssociationConfig,
    *,
    pose_cov: ArrayLike | None = None,
    n_particles: int = 1,
    rng: np.random.Generator | None = None,
    max_landmarks: int | None = None,
) -> IntArray:
    """Associate a Log's measurements while mapping from given poses (e.g. the true ones).

    Landmarks are 2-D EKFs initialised by the inverse sensor model and updated with each paired
    measurement (R = ``log.R``). ``nn``/``jcbb`` keep one map; ``pose_cov`` (3, 3), if given, is
    the pose uncertainty entered into the prediction (the shared term JCBB exploits). ``ml``
    keeps ``n_particles`` maps, each particle at ``poses[k]`` plus its own draw from
    ``N(0, pose_cov)`` (``rng`` required then), vectorised over particles; the first particle's
    association is returned. Measurement ids of the Log are not read.

    Returns
    -------
    (M,) int
        Per measurement row, the id of the landmark it was assigned to (ids in order of creation)
        or :data:`REJECT`.
    """
    poses = np.asarray(poses, dtype=float)
    meas = log.measurements
    if len(poses) != log.num_poses:
        raise EstimatorError(f"associate_known_poses: {len(poses)} poses for {log.num_poses}")
    if config.method == "known":
        return meas.landmark_id.copy()
    sensor = BearingRangeSensor(log.sensor_offset)
    R = np.asarray(log.R(), dtype=float).reshape(-1, 2, 2)
    acc, new = gates(2, config.accept_prob, config.new_prob)
    N = n_particles if config.method == "ml" else 1
    Pp = None if pose_cov is None else np.asarray(pose_cov, dtype=float)
    if config.method == "ml" and N > 1 and Pp is not None and rng is None:
        raise EstimatorError("associate_known_poses: ml with pose_cov needs rng")
    cap = max_landmarks or max(16, len(meas))
    mu = np.zeros((N, 16, 2))
    P = np.tile(np.eye(2), (N, 16, 1, 1))
    n_lm = np.zeros(N, np.int64)
    out = np.full(len(meas), REJECT, np.int64)
    ks = np.unique(meas.pose_index)
    for k in ks:  # a recursion in time
        sl = meas.at_pose(int(k))
        z = np.column_stack([meas.range[sl], meas.bearing[sl]])
        Rk = R[0] if len(R) == 1 else R[sl][0]
        pose = np.broadcast_to(poses[k], (N, 3)).copy()
        if config.method == "ml" and Pp is not None and N > 1:
            pose += rng.multivariate_normal(np.zeros(3), Pp, size=N)  # type: ignore[union-attr]
        L = int(n_lm.max())
        if L:
            z_hat, _, _, C = predict(sensor, pose, mu[:, :L], Pp, P[:, :L])
            valid = np.arange(L)[None, :] < n_lm[:, None]
            s2 = config.accept_scale**2
            D2, logdet = mahalanobis2(z, z_hat, C + Rk)  # the new test and likelihoods: R
            D2 = np.where(valid[:, None, :], D2, np.inf)
            D2a = (
                None
                if s2 == 1.0
                else np.where(valid[:, None, :], mahalanobis2(z, z_hat, C + s2 * Rk)[0], np.inf)
            )
            if config.method == "nn":
                a = nearest_neighbour(D2 if D2a is None else D2a, acc, new, config.exclusive, D2)
            elif config.method == "ml":
                a, _ = ml_per_particle(D2, logdet, acc, new, config.exclusive, valid, D2a)
            else:
                _, Hx, _, _ = predict(sensor, pose[0], mu[0, :L])
                Cj = np.zeros((2 * L, 2 * L))
                if Pp is not None:
                    Cj = np.einsum("jab,bc,kdc->jakd", Hx, Pp, Hx).reshape(2 * L, 2 * L)
                for j in range(L):
                    Cj[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = C[0, j]
                a = jcbb(
                    z,
                    z_hat[0],
                    Cj,
                    s2 * Rk,
                    config.accept_prob,
                    config.new_prob,
                    R_new=None if s2 == 1.0 else Rk,
                )[None, :]
        else:
            a = np.full((N, len(z)), NEW, np.int64)
        # EKF update of the paired landmarks, vectorised over (particle, measurement)
        n_i, m_i = np.nonzero(a >= 0)
        if len(n_i):
            lj = a[n_i, m_i]
            zh = sensor.h(pose[n_i], mu[n_i, lj])
            _, Hm_ = sensor.jacobians(pose[n_i], mu[n_i, lj])
            Pj = P[n_i, lj]
            S = Hm_ @ Pj @ np.swapaxes(Hm_, -1, -2) + Rk
            K = Pj @ np.swapaxes(Hm_, -1, -2) @ np.linalg.inv(S)
            nu = sensor.residual(z[m_i], zh)
            mu[n_i, lj] = mu[n_i, lj] + (K @ nu[..., None])[..., 0]
            IKH = np.eye(2) - K @ Hm_
            Pn = IKH @ Pj @ np.swapaxes(IKH, -1, -2) + K @ Rk @ np.swapaxes(K, -1, -2)  # Joseph
            P[n_i, lj] = 0.5 * (Pn + np.swapaxes(Pn, -1, -2))
        # new landmarks, in measurement order per particle
        is_new = a == NEW
        count = is_new.sum(1)
        need = int((n_lm + count).max())
        if need > mu.shape[1]:
            grow = max(need, 2 * mu.shape[1])
            if grow > cap:
                raise EstimatorError(
                    f"associate_known_poses: more than {cap} landmarks at pose {k}"
                )
            mu = np.concatenate([mu, np.zeros((N, grow - mu.shape[1], 2))], 1)
            P = np.concatenate([P, np.tile(np.eye(2), (N, grow - P.shape[1], 1, 1))], 1)
        n_i, m_i = np.nonzero(is_new)
        if len(n_i):
            slot = n_lm[n_i] + (np.cumsum(is_new, 1) - 1)[n_i, m_i]
            mu[n_i, slot] = sensor.inverse(pose[n_i], z[m_i])
            _, Jz = sensor.inverse_jacobians(pose[n_i], z[m_i])
            P[n_i, slot] = Jz @ Rk @ np.swapaxes(Jz, -1, -2)
            a = a.copy()
            a[n_i, m_i] = slot
        n_lm = n_lm + count
        first = a[0]
        out[sl] = np.where(first >= 0, first, REJECT)
    return out


def pass_index(landmark_id: ArrayLike, times: ArrayLike, gap: float) -> tuple[IntArray, int]:
    """The *pass* of each row and the number of passes: a landmark's rows, in time order, split
    where consecutive ones are more than ``gap`` [s] apart. Passes are numbered in landmark,
    then time order (ties keep the rows' order)."""
    lid = np.asarray(landmark_id)
    t = np.asarray(times, dtype=float)
    order = np.lexsort((t, lid))  # by landmark, then in time (stable)
    t_o, l_o = t[order], lid[order]
    new = (
        np.r_[True, (l_o[1:] != l_o[:-1]) | (np.diff(t_o) > gap)] if len(lid) else np.zeros(0, bool)
    )
    out = np.empty(len(lid), np.int64)
    out[order] = np.cumsum(new) - 1
    return out, int(new.sum())

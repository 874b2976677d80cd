"""Range-only FastSLAM with one particle filter per beacon per path particle (seed 003 Alg. 2).

State, all with a leading path-particle axis ``N``: poses ``(N, 3)``, log-weights ``(N,)``, and
for each of ``L`` beacons a 2D particle filter of ``B`` points ``(N, L, B, 2)`` with log-weights
``(N, L, B)`` and a seen mask ``(N, L)`` ("NB + 1" filters, seed 003 §4.2).

One step (seed 003 Alg. 2):

- lines 5-8: sample every path particle from the motion model, ``x^j = f(x^j, u + ε^j)``;
- lines 12-13: a beacon seen for the first time gets, in every path particle, a ring-initialised
  filter round that particle's sensor position (:func:`~slamkit.filtering.beacon_pf.ring_init`);
  the path weight does not change (the first range says nothing about the path);
- lines 15, 17: a beacon seen before is updated in every path particle with the range from that
  particle's pose, and the path weight is multiplied by the beacon filter's predictive
  likelihood ``p(r | x^j, m^j) = Σ_b w_b N(r; ‖m_b − s^j‖ + β, σ²)``;
- line 23: path particles are resampled when ``N_eff < resample_threshold · N``; beacon filters
  are resampled (systematic, regularised) when their own ``N_eff`` drops.

Optional range bias ``β`` (``range_bias``): ``"none"`` (β = 0) or ``"particle"``: each path
particle carries its own constant bias drawn from ``N(0, range_bias_sigma²)`` at the start,
jittered by ``range_bias_walk`` per update (a static parameter in a particle filter needs a little
artificial dynamics to avoid degeneracy). The estimated bias is the weighted mean over particles.

Estimate read-out: pose = weighted mean (circular heading) and weighted covariance of the path
particles before resampling; beacon = the weighted mean over path particles of each beacon
filter's mean, covariance = the mixture covariance of all ``N × B`` points with weights
``w_j w_{j,b}``.

References
----------
seed 003, Alg. 2 and §4.2. J.-L. Blanco, J.-A. Fernández-Madrigal, J. González, "Efficient
probabilistic range-only SLAM", IROS 2008 (ref. [11] of seed 003).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import logsumexp

from slamkit.errors import EstimatorError
from slamkit.filtering.beacon_pf import resample_regularized, ring_init, update_ranges
from slamkit.filtering.common import noise_overrides, symmetrize, weighted_pose_mean_cov
from slamkit.filtering.fastslam import fastslam_predict
from slamkit.filtering.resampling import (
    ResamplingScheme,
    effective_sample_size,
    normalize_log_weights,
    resample,
)
from slamkit.geometry import FloatArray
from slamkit.models import MotionModel, RangeSensor, motion_model
from slamkit.types import Estimate, Log

__all__ = [
    "BeaconParticles",
    "ROFastSLAMConfig",
    "ro_fastslam_observe",
    "run_ro_fastslam",
]


@dataclass(frozen=True)
class ROFastSLAMConfig:
    """Options of :func:`run_ro_fastslam`.

    particles : int
        Path particles ``N`` (``--particles``).
    beacon_particles : int
        Points per beacon filter ``B``.
    resampling, resample_threshold : path-particle resampling (see FastSLAM).
    beacon_resample_threshold, beacon_jitter : beacon-filter resampling and regularisation.
    control_sigmas, range_sigma : optional overrides of Q and R.
    range_bias : {"none", "particle"}; range_bias_sigma, range_bias_walk : its prior and jitter.
    """

    particles: int = 100
    beacon_particles: int = 200
    resampling: ResamplingScheme = "systematic"
    resample_threshold: float = 0.5
    beacon_resample_threshold: float = 0.5
    beacon_jitter: float = 1.0
    control_sigmas: tuple[float, ...] | None = None
    range_sigma: float | None = None
    range_bias: Literal["none", "particle"] = "none"
    range_bias_sigma: float = 3.0
    range_bias_walk: float = 0.01


@dataclass(frozen=True)
class BeaconParticles:
    """The particle state of range-only FastSLAM."""

    poses: FloatArray  # (N, 3)
    log_w: FloatArray  # (N,)
    points: FloatArray  # (N, L, B, 2)
    point_log_w: FloatArray  # (N, L, B)
    seen: np.ndarray  # (N, L)
    bias: FloatArray  # (N,)

    @classmethod
    def initial(cls, pose: ArrayLike, n: int, n_beacons: int, n_points: int) -> BeaconParticles:
        return cls(
            np.tile(np.asarray(pose, dtype=float), (n, 1)),
            np.full(n, -np.log(n)),
            np.zeros((n, n_beacons, n_points, 2)),
            np.full((n, n_beacons, n_points), -np.log(n_points)),
            np.zeros((n, n_beacons), dtype=bool),
            np.zeros(n),
        )

    def take(self, idx: np.ndarray) -> BeaconParticles:
        n = len(idx)
        return BeaconParticles(self.poses[idx], np.full(n, -np.log(n)), self.points[idx],
                               self.point_log_w[idx], self.seen[idx], self.bias[idx])  # fmt: skip


def ro_fastslam_observe(
    bp: BeaconParticles,
    col: int,
    r: float,
    var: float,
    sensor: RangeSensor,
    config: ROFastSLAMConfig,
    rng: np.random.Generator,
) -> BeaconParticles:
    """One range ``r`` to beacon slot ``col`` (seed 003 Alg. 2 lines 11-19), all particles at once."""
    s = sensor.sensor_pose(bp.poses)[:, :2]  # (N, 2)
    seen = bp.seen[:, col]  # (N,)
    points, plw = bp.points.copy(), bp.point_log_w.copy()
    log_w = bp.log_w
    if (~seen).any():  # line 13: new beacon in these particles
        new_pts, new_lw = ring_init(s[~seen], r, np.sqrt(var), plw.shape[-1], rng,
                                    bias=bp.bias[~seen])  # fmt: skip
        points[~seen, col] = new_pts
        plw[~seen, col] = new_lw
    if seen.any():  # lines 15, 17: update the beacon filters and weight the path particles
        lw_new, pred_ll = update_ranges(bp.points[seen, col], bp.point_log_w[seen, col], s[seen],
                                        r, np.full(int(seen.sum()), var), bp.bias[seen])  # fmt: skip
        pts_new, lw_new = resample_regularized(
            bp.points[seen, col], lw_new, config.beacon_resample_threshold, config.beacon_jitter,
            rng,
        )  # fmt: skip
        points[seen, col] = pts_new
        plw[seen, col] = lw_new
        log_w = log_w.copy()
        log_w[seen] += pred_ll
    new_seen = bp.seen.copy()
    new_seen[:, col] = True
    bias = bp.bias
    if config.range_bias == "particle" and seen.any():
        bias = bias + config.range_bias_walk * rng.standard_normal(len(bias))
    return BeaconParticles(bp.poses, log_w, points, plw, new_seen, bias)


def beacon_estimates(bp: BeaconParticles) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Mean ``(L, 2)`` and covariance ``(L, 2, 2)`` of each beacon over all ``N × B`` points
    (weights ``w_j w_{j,b}``), and which beacons have been seen ``(L,)``."""
    lw = normalize_log_weights(bp.log_w)[:, None, None] + normalize_log_weights(bp.point_log_w)
    N, L, B, _ = bp.points.shape
    flat_lw = np.moveaxis(lw, 1, 0).reshape(L, N * B)
    flat_pts = np.moveaxis(bp.points, 1, 0).reshape(L, N * B, 2)
    w = np.exp(flat_lw - logsumexp(flat_lw, axis=-1, keepdims=True))
    mean = np.einsum("lk,lkd->ld", w, flat_pts)
    d = flat_pts - mean[:, None]
    cov = np.einsum("lk,lki,lkj->lij", w, d, d)
    return mean, symmetrize(cov), np.asarray(bp.seen.any(0))


def run_ro_fastslam(
    log: Log, rng: np.random.Generator, config: ROFastSLAMConfig | None = None
) -> Estimate:
    """Run range-only FastSLAM (seed 003 Alg. 2) over a whole log of range measurements."""
    config = config or ROFastSLAMConfig()
    meas = log.measurements
    if len(meas) and not meas.range_only.all():
        raise EstimatorError(
            f"ro-fastslam on '{log.name}': the log has bearing measurements; it uses ranges only "
            "(use fastslam1/fastslam2 for bearing-range data)"
        )
    if (meas.landmark_id < 0).any():
        raise EstimatorError("ro-fastslam needs known beacon ids (landmark id -1 found)")
    if config.particles < 1 or config.beacon_particles < 2:
        raise EstimatorError("ro-fastslam needs particles ≥ 1 and beacon_particles ≥ 2")
    Q, R = noise_overrides(log, config.control_sigmas, config.range_sigma, None)
    model: MotionModel = motion_model(log.motion)
    sensor = RangeSensor(log.sensor_offset)
    ids = meas.landmark_ids
    index = {lid: i for i, lid in enumerate(ids)}
    bp = BeaconParticles.initial(log.initial_pose, config.particles, max(len(ids), 1),
                                 config.beacon_particles)  # fmt: skip
    if config.range_bias == "particle":
        bp = replace(bp, bias=config.range_bias_sigma * rng.standard_normal(config.particles))
    n = log.num_poses
    poses = np.empty((n, 3))
    covs = np.empty((n, 3, 3))
    secs = np.empty(n - 1)
    dt = log.dt
    resamples = 0
    c = model.control_dim

    def observe(bp: BeaconParticles, k: int) -> BeaconParticles:
        sl = meas.at_pose(k)
        for j in range(sl.start, sl.stop):  # a few ranges per step, in order
            bp = ro_fastslam_observe(bp, index[int(meas.landmark_id[j])], float(meas.range[j]),
                                     float(R[j, 0, 0]), sensor, config, rng)  # fmt: skip
        return bp

    def finish(bp: BeaconParticles) -> tuple[BeaconParticles, FloatArray, FloatArray, bool]:
        bp = replace(bp, log_w=normalize_log_weights(bp.log_w))
        mean, cov = weighted_pose_mean_cov(bp.poses, bp.log_w)
        if effective_sample_size(bp.log_w) < config.resample_threshold * len(bp.poses):
            return bp.take(resample(config.resampling, np.exp(bp.log_w), rng)), mean, cov, True
        return bp, mean, cov, False

    bp = observe(bp, 0)
    bp, poses[0], covs[0], _ = finish(bp)
    for k in range(n - 1):  # recursion in time
        t0 = time.perf_counter()
        eps = rng.standard_normal((config.particles, c))
        bp = replace(bp, poses=fastslam_predict(bp.poses, model, log.controls[k], Q[k], dt[k], eps))
        bp = observe(bp, k + 1)
        bp, poses[k + 1], covs[k + 1], did = finish(bp)
        resamples += did
        secs[k] = time.perf_counter() - t0
    mean, cov, seen = beacon_estimates(bp)
    lms = {lid: mean[i] for lid, i in index.items() if seen[i]}
    lcovs = {lid: cov[i] for lid, i in index.items() if seen[i]}
    params = dict(config.__dict__)
    params["resample_count"] = int(resamples)
    w = np.exp(normalize_log_weights(bp.log_w))
    params["range_bias_estimate"] = float(w @ bp.bias)
    return Estimate(
        times=log.times, poses=poses, method="ro-fastslam", pose_covariances=covs,
        landmarks=lms, landmark_covariances=lcovs, online_poses=poses, step_seconds=secs,
        params=params,
    )  # fmt: skip

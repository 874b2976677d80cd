"""Range-only FastSLAM with one particle filter per beacon per path particle (Herranz et al.
2016, Alg. 2).

State, all with a leading path-particle axis ``N``: poses ``(N, 3)``, log-weights ``(N,)``, and
for each of ``L`` beacons a 2D particle filter of ``B`` points ``(N, L, B, 2)`` with log-weights
``(N, L, B)`` and a seen mask ``(N, L)`` ("NB + 1" filters, Herranz et al. 2016 §4.2).

One step (Alg. 2):

- lines 5-8: sample every path particle from the motion model, ``x^j = f(x^j, u + ε^j)``;
- lines 12-13: a beacon seen for the first time gets, in every path particle, a ring-initialised
  filter round that particle's sensor position (:func:`~slamkit.filtering.beacon_pf.ring_init`;
  ``beacon_init="ring"``, Alg. 2 as written), or (``"shared"``, the default) its ranges go to the
  start-up every filter shares (:func:`~slamkit.filtering.beacon_start.beacon_start_step`) until it
  enters the beacon, and every particle's filter then starts from the entered estimate
  (:class:`ROFastSLAMConfig`); the path weight does not change (a range to a beacon not in the
  map says nothing about the path);
- lines 15, 17: a beacon seen before is updated in every path particle with the range from that
  particle's pose, and the path weight is multiplied by the beacon filter's predictive
  likelihood ``p(r | x^j, m^j) = Σ_b w_b N(r; ‖m_b − s^j‖ + β, σ²)``;
- line 23: path particles are resampled when ``N_eff < resample_threshold · N``; beacon filters
  are resampled (systematic, regularised) when their own ``N_eff`` drops.

Optional range bias ``β`` (``range_bias``): ``"none"`` (β = 0) or ``"particle"``: each path
particle carries its own constant bias drawn from ``N(0, range_bias_sigma²)`` at the start,
jittered by ``range_bias_walk`` per update (a static parameter in a particle filter needs a little
artificial dynamics to avoid degeneracy). The estimated bias is the weighted mean over particles.

Optional heading-rate bias ``γ`` of the odometry (``heading_bias_sigma > 0``), a gyro-like drift:
each path particle carries its own ``γ ~ N(0, heading_bias_sigma²)`` [rad/s], the heading
increment it applies is ``Δθ + γ dt`` (odometry; ``ω + γ`` for the velocity model), and ``γ``
takes a random walk of ``heading_bias_walk`` per step. The particles' weights select the drift
the ranges support, as they do the range bias. (Plaza2's true heading rate exceeds its
odometry's by 0.0054 rad/s, 2.2 rad over the run, while the per-step heading noise about that
drift is ~3e-4 rad; Plaza1's truth heading is its odometry heading; measured in
``benchmarks/bench_filters.py``.) Off by default, and not safe yet: with a 0.01 rad/s prior it
failed on Plaza1 (ate 17 m; in 9 of 20 seeds no beacon entered), because the particles' heading
spread grows before any beacon is mapped and the shared start-up filter, which runs on the mean
pose, stalls or misplaces the beacons (``benchmarks/results/filters-2026-12-13-range-scale.md``).

Estimate read-out: pose = weighted mean (circular heading) and weighted covariance of the path
particles before resampling; beacon = the weighted mean over path particles of each beacon
filter's mean, covariance = the mixture covariance of all ``N × B`` points with weights
``w_j w_{j,b}``.

References
----------
F. Herranz, A. Llamazares, E. Molinos, M. Ocaña, M. A. Sotelo, "WiFi SLAM algorithms: an
experimental comparison", Robotica 34(4), 2016, Alg. 2 and §4.2.
J.-L. Blanco, J.-A. Fernández-Madrigal, J. González, "Efficient probabilistic range-only SLAM",
IROS 2008 (ref. [11] of Herranz et al.).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering.beacon_pf import (
    BEACON_INIT_BOUNDS,
    BEACON_START_BYTES,
    BeaconInitOptions,
    resample_regularized,
    ring_init,
    update_ranges,
)
from slamkit.filtering.beacon_start import BeaconStart, beacon_start_step
from slamkit.filtering.common import (
    ControlNoiseUnit,
    ParticleArrays,
    check_particle_memory,
    filter_noise,
    symmetrize,
    weighted_pose_mean_cov,
    with_log_range_scale,
)
from slamkit.filtering.fastslam import fastslam_predict
from slamkit.filtering.resampling import (
    ResamplingScheme,
    effective_sample_size,
    normalize_log_weights,
    resample,
)
from slamkit.geometry import FloatArray
from slamkit.models import MotionModel, RangeSensor, motion_model
from slamkit.noise import known_scale
from slamkit.numerics import logsumexp
from slamkit.progress import steps
from slamkit.types import Estimate, Log
from slamkit.validation import Bound, check_bounds

__all__ = [
    "BeaconParticles",
    "ROFastSLAMConfig",
    "ro_fastslam_observe",
    "run_ro_fastslam",
    "shared_beacon_observe",
]


BeaconInit = Literal["shared", "ring"]


@dataclass(frozen=True)
class ROFastSLAMConfig(BeaconInitOptions):
    """Options of :func:`run_ro_fastslam`.

    particles : int
        Path particles ``N`` (``--particles``).
    beacon_points : int
        Points ``B`` of each beacon's filter in each path particle.
    resampling, resample_threshold : path-particle resampling (see FastSLAM).
    control_sigmas, range_sigma : optional overrides of Q and R.
    control_noise_unit, control_floor_sigmas : ``"metre"``: ``control_sigmas`` are per metre
        travelled, plus the floor in quadrature (:func:`~slamkit.filtering.common.filter_noise`).
    range_bias : {"none", "particle", "beacon"}
        ``"particle"``: one bias per path particle (prior ``N(0, range_bias_sigma²)``, jittered
        by ``range_bias_walk`` per update); ``"beacon"``: every beacon point carries its own
        bias, ``(x, y, b)`` (points ``(N, L, B, 3)``), with the same prior.
    range_bias_sigma : float
        Prior σ of the range bias [m] (``range_bias`` other than ``"none"``).
    range_bias_mean : float
        Prior mean of the range bias [m].
    range_bias_walk : float
        σ of the bias's jitter per update [m] (a static parameter in a particle filter needs a
        little diffusion to be estimated).
    heading_bias_sigma, heading_bias_walk : float
        Prior σ [rad/s] of the per-particle heading-rate bias (0 = none) and its random walk
        [rad/s per step] (see the module docstring).
    range_scale : float or None
        Known scale ``a`` of the range model ``r = a ‖m − s‖ + β + ε`` (None, the default: the
        Log's :attr:`~slamkit.types.Log.range_scale`; 1 = ideal; the CMU
        Plaza ranges read ~7 % long, see :class:`~slamkit.filtering.ekf.EKFConfig`).
    beacon_init : {"shared", "ring"}
        ``"ring"``: Herranz et al. 2016 Alg. 2 line 13 as written, a ring per beacon per path
        particle from the first range. ``"shared"`` (default): the start-up every filter uses
        (:func:`~slamkit.filtering.beacon_start.beacon_start_step`), one filter per beacon on the
        weighted-mean pose with the particles' position spread for the drift; once it enters,
        every path particle's filter starts as ``B`` draws from ``N(m̂ + (p^j − p̄), Σ̂)``
        (anchored to that particle's position). The ranges before entry do not weight the path
        particles. Independent per-particle rings lock onto the wrong mirror arc in many
        particles at once (measured: 0.97 m mean pose error on the range-only test circle,
        beacons 4-11 m off).
    beacon_* : the shared start-up's options
        (:class:`~slamkit.filtering.beacon_pf.BeaconInitOptions`; ``beacon_particles`` are its
        filter's); ``beacon_resample_threshold`` and ``beacon_jitter`` also resample and
        regularise the per-particle beacon filters.
    """

    particles: int = 100
    beacon_points: int = 200
    resampling: ResamplingScheme = "systematic"
    resample_threshold: float = 0.5
    control_sigmas: tuple[float, ...] | None = None
    range_sigma: float | None = None
    control_noise_unit: ControlNoiseUnit = "step"
    control_floor_sigmas: tuple[float, ...] | None = None
    range_bias: Literal["none", "particle", "beacon"] = "none"
    range_bias_sigma: float = 3.0
    range_bias_mean: float = 0.0
    range_bias_walk: float = 0.01
    range_scale: float | None = None
    heading_bias_sigma: float = 0.0
    heading_bias_walk: float = 1e-5
    beacon_init: BeaconInit = "shared"

    def __post_init__(self) -> None:
        bounds: dict[str, Bound] = {
            "particles": "count",
            "beacon_points": "count",
            "resample_threshold": "fraction",
            "control_sigmas": "sigma",
            "control_floor_sigmas": "sigma0",
            "range_sigma": "sigma",
            "range_bias_sigma": "sigma0",
            "range_bias_walk": "sigma0",
            "range_scale": "sigma",
            "heading_bias_sigma": "sigma0",
            "heading_bias_walk": "sigma0",
        }
        check_bounds(self, {**BEACON_INIT_BOUNDS, **bounds})


@dataclass(frozen=True)
class BeaconParticles(ParticleArrays):
    """The particle state of range-only FastSLAM."""

    poses: FloatArray  # (N, 3)
    log_w: FloatArray  # (N,)
    points: FloatArray  # (N, L, B, 2)
    point_log_w: FloatArray  # (N, L, B)
    seen: np.ndarray  # (N, L)
    bias: FloatArray  # (N,)
    heading_bias: FloatArray | None = None  # (N,) rad/s, or None without heading_bias_sigma

    @classmethod
    def initial(
        cls, pose: ArrayLike, n: int, n_beacons: int, n_points: int, dim: int = 2
    ) -> BeaconParticles:
        return cls(
            np.tile(np.asarray(pose, dtype=float), (n, 1)),
            np.full(n, -np.log(n)),
            np.zeros((n, n_beacons, n_points, dim)),
            np.full((n, n_beacons, n_points), -np.log(n_points)),
            np.zeros((n, n_beacons), dtype=bool),
            np.zeros(n),
        )


def ro_fastslam_observe(
    bp: BeaconParticles,
    col: int,
    r: float,
    var: float,
    sensor: RangeSensor,
    config: ROFastSLAMConfig,
    rng: np.random.Generator,
) -> BeaconParticles:
    """One range ``r`` to beacon slot ``col`` (Herranz et al. 2016 Alg. 2 lines 11-19), all
    particles at once."""
    s = sensor.sensor_pose(bp.poses)[:, :2]  # (N, 2)
    seen = bp.seen[:, col]  # (N,)
    points, plw = bp.points.copy(), bp.point_log_w.copy()
    log_w = bp.log_w
    if (~seen).any():  # line 13: new beacon in these particles
        per_beacon = config.range_bias == "beacon"
        bias_sigma = config.range_bias_sigma if per_beacon else None
        b0 = config.range_bias_mean if per_beacon else bp.bias[~seen]
        scale = known_scale(config.range_scale)
        new_pts, new_lw = ring_init(
            s[~seen],
            r,
            np.sqrt(var),
            plw.shape[-1],
            rng,
            bias=b0,
            bias_sigma=bias_sigma,
            scale=scale,
        )
        points[~seen, col] = new_pts
        plw[~seen, col] = new_lw
    if seen.any():  # lines 15, 17: update the beacon filters and weight the path particles
        lw_new, pred_ll = update_ranges(
            bp.points[seen, col],
            bp.point_log_w[seen, col],
            s[seen],
            r,
            np.full(int(seen.sum()), var),
            bp.bias[seen],
            scale=known_scale(config.range_scale),
        )
        pts_new, lw_new = resample_regularized(
            bp.points[seen, col],
            lw_new,
            config.beacon_resample_threshold,
            config.beacon_jitter,
            rng,
        )
        points[seen, col] = pts_new
        plw[seen, col] = lw_new
        log_w = log_w.copy()
        log_w[seen] += pred_ll
    new_seen = bp.seen.copy()
    new_seen[:, col] = True
    bias = bp.bias
    if config.range_bias == "particle" and seen.any():
        bias = bias + config.range_bias_walk * rng.standard_normal(len(bias))
    return replace(bp, log_w=log_w, points=points, point_log_w=plw, seen=new_seen, bias=bias)


def shared_beacon_observe(
    bp: BeaconParticles,
    col: int,
    r: float,
    var: float,
    sensor: RangeSensor,
    config: ROFastSLAMConfig,
    rng: np.random.Generator,
    state: BeaconStart | None,
) -> tuple[BeaconParticles, BeaconStart | None]:
    """One range to a beacon not yet in the path particles (``beacon_init="shared"``).

    Takes the range into the beacon's start-up filter on the weighted-mean pose
    (:func:`~slamkit.filtering.beacon_start.beacon_start_step`, with the particles' position spread
    for the drift and the spread of their range biases as extra noise), or, once that enters,
    starts every path particle's filter from the entered estimate anchored to that particle's
    position (see :class:`ROFastSLAMConfig`). Returns the particles and the start-up filter
    (``None`` once the beacon has entered; the caller then applies ``r`` with
    :func:`ro_fastslam_observe`). The path weights are not changed here."""
    cfg = config
    mean, cov = weighted_pose_mean_cov(bp.poses, bp.log_w)
    own = cfg.range_bias == "beacon"
    w = np.exp(normalize_log_weights(bp.log_w))
    b = cfg.range_bias_mean if own else float(w @ bp.bias)
    var_b = 0.0 if own else float(w @ (bp.bias - b) ** 2)
    step = beacon_start_step(
        state,
        sensor.sensor_pose(mean)[:2],
        r,
        var,
        cfg,
        rng,
        P_pos=cov[:2, :2],
        bias=b,
        bias_var=var_b,
        bias_sigma=cfg.range_bias_sigma if own else None,
        scale=known_scale(cfg.range_scale),
    )
    if step.decision != "entered":
        return bp, step.state
    assert step.mean is not None and step.cov is not None
    N, _, B, D = bp.points.shape
    L = np.linalg.cholesky(symmetrize(step.cov) + 1e-12 * np.eye(D))
    pts = step.mean + rng.standard_normal((N, B, D)) @ L.T
    pts[..., :2] += (bp.poses[:, :2] - mean[:2])[:, None]
    points, plw, seen = bp.points.copy(), bp.point_log_w.copy(), bp.seen.copy()
    points[:, col] = pts
    plw[:, col] = -np.log(B)
    seen[:, col] = True
    return replace(bp, points=points, point_log_w=plw, seen=seen), None


def beacon_estimates(bp: BeaconParticles) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Mean ``(L, 2)`` and covariance ``(L, 2, 2)`` of each beacon over all ``N × B`` points
    (weights ``w_j w_{j,b}``), and which beacons have been seen ``(L,)``."""
    lw = normalize_log_weights(bp.log_w)[:, None, None] + normalize_log_weights(bp.point_log_w)
    N, L, B = bp.point_log_w.shape
    flat_lw = np.moveaxis(lw, 1, 0).reshape(L, N * B)
    flat_pts = np.moveaxis(bp.points[..., :2], 1, 0).reshape(L, N * B, 2)
    w = np.exp(flat_lw - logsumexp(flat_lw, axis=-1)[:, None])
    mean = np.einsum("lk,lkd->ld", w, flat_pts)
    d = flat_pts - mean[:, None]
    cov = np.einsum("lk,lki,lkj->lij", w, d, d)
    return mean, symmetrize(cov), np.asarray(bp.seen.any(0))


def run_ro_fastslam(
    log: Log, rng: np.random.Generator, config: ROFastSLAMConfig | None = None
) -> Estimate:
    """Run range-only FastSLAM (Herranz et al. 2016 Alg. 2) over a whole log of ranges."""
    config = with_log_range_scale(config or ROFastSLAMConfig(), log)
    meas = log.measurements
    if len(meas) and not meas.range_only.all():
        raise EstimatorError(
            f"ro-fastslam on '{log.name}': the log has bearing measurements; it uses ranges only "
            "(use fastslam1/fastslam2 for bearing-range data)"
        )
    if (meas.landmark_id < 0).any():
        raise EstimatorError("ro-fastslam needs known beacon ids (landmark id -1 found)")
    if config.particles < 1 or config.beacon_points < 2:
        raise EstimatorError("ro-fastslam needs particles ≥ 1 and beacon_points ≥ 2")
    if config.heading_bias_sigma > 0 and log.motion.kind not in ("odometry", "velocity"):
        raise EstimatorError(
            f"ro-fastslam on '{log.name}': heading_bias_sigma needs the odometry or velocity "
            f"model (the log's is {log.motion.kind!r})"
        )
    Q, R = filter_noise(
        log,
        config.control_sigmas,
        config.range_sigma,
        None,
        config.control_noise_unit,
        config.control_floor_sigmas,
    )
    model: MotionModel = motion_model(log.motion)
    sensor = RangeSensor(log.sensor_offset)
    ids = meas.landmark_ids
    index = {lid: i for i, lid in enumerate(ids)}
    dim = 3 if config.range_bias == "beacon" else 2
    L, B = max(len(ids), 1), config.beacon_points
    one = BeaconParticles.initial(log.initial_pose, 1, L, B, dim)
    check_particle_memory(
        one,
        config.particles,
        f"range-only FastSLAM with {config.particles} particles × {L} beacons × {B} beacon_points",
        shared=BEACON_START_BYTES * L * config.beacon_particles,
    )
    bp = BeaconParticles.initial(log.initial_pose, config.particles, L, B, dim)
    shared: dict[int, BeaconStart | None] = {}
    if config.range_bias == "particle":
        bias = config.range_bias_mean + config.range_bias_sigma * rng.standard_normal(
            config.particles
        )
        bp = replace(bp, bias=bias)
    heading_col = 2 if log.motion.kind == "odometry" else 1  # Δθ, or ω
    if config.heading_bias_sigma > 0:
        bp = replace(
            bp, heading_bias=config.heading_bias_sigma * rng.standard_normal(config.particles)
        )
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
            col, r, var = index[int(meas.landmark_id[j])], float(meas.range[j]), float(R[j, 0, 0])
            if config.beacon_init == "shared" and not bp.seen[:, col].all():
                bp, shared[col] = shared_beacon_observe(
                    bp, col, r, var, sensor, config, rng, shared.get(col)
                )
                if shared[col] is not None:
                    continue
            bp = ro_fastslam_observe(bp, col, r, var, sensor, config, rng)
        return bp

    def finish(bp: BeaconParticles) -> tuple[BeaconParticles, FloatArray, FloatArray, bool]:
        bp = replace(bp, log_w=normalize_log_weights(bp.log_w))
        mean, cov = weighted_pose_mean_cov(bp.poses, bp.log_w)
        if effective_sample_size(bp.log_w) < config.resample_threshold * len(bp.poses):
            return bp.take(resample(config.resampling, np.exp(bp.log_w), rng)), mean, cov, True
        return bp, mean, cov, False

    bp = observe(bp, 0)
    bp, poses[0], covs[0], _ = finish(bp)
    for k in steps(n - 1, "ro-fastslam"):  # recursion in time
        t0 = time.perf_counter()
        eps = rng.standard_normal((config.particles, c))
        u: FloatArray = log.controls[k]
        if bp.heading_bias is not None:  # per-particle drift: Δθ + γ dt (or ω + γ)
            u = np.tile(u, (config.particles, 1))
            u[:, heading_col] += bp.heading_bias * (dt[k] if heading_col == 2 else 1.0)
            walk = config.heading_bias_walk * rng.standard_normal(config.particles)
            bp = replace(bp, heading_bias=bp.heading_bias + walk)
        bp = replace(bp, poses=fastslam_predict(bp.poses, model, u, Q[k], dt[k], eps))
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
    if bp.heading_bias is not None:
        params["heading_bias_estimate"] = float(w @ bp.heading_bias)
    if dim == 3:
        pw = np.exp(normalize_log_weights(bp.log_w)[:, None, None] + bp.point_log_w)
        bias_l = np.einsum("nlb,nlb->l", pw, bp.points[..., 2])
        params["beacon_bias_estimates"] = {
            str(lid): float(bias_l[i]) for lid, i in index.items() if seen[i]
        }
    params["beacons_not_converged"] = sorted(lid for lid, i in index.items() if not seen[i])
    return Estimate(
        times=log.times,
        poses=poses,
        method="ro-fastslam",
        pose_covariances=covs,
        landmarks=lms,
        landmark_covariances=lcovs,
        online_poses=poses,
        online_pose_covariances=covs,
        step_seconds=secs,
        params=params,
    )

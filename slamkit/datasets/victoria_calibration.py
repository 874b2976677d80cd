"""Steering-encoder offset of an ACFR car, calibrated from its own laser (no GPS).

A constant offset δ of the steering reading turns the dead-reckoned heading by ``v tan(α + δ)/L``
instead of ``v tan(α)/L`` per second (the Hf SLAM paper, eq. 60, the heading row), so the same trunk
seen in two scans ``dt`` seconds apart is placed at two different world points when the laser
detections are put into the world through dead reckoning. The calibration chooses the δ that
makes those two placements agree best:

1. dead-reckon the run with the raw steering; pair the detections of the same trunk in scans
   ``dt`` apart (mutual nearest neighbours in the world within ``gate`` metres,
   :func:`scan_pairs`);
2. for each δ of a coarse grid, dead-reckon again with the steering shifted by δ and take the
   median distance between the two placements of every pair (:func:`placement_spread`);
3. re-pair at the best coarse δ and refine on a fine grid around it; δ̂ is the fine value with
   the smallest median.

Only the speed/steering readings and the laser detections enter; the GPS is never read. The
*idea* (that the steering reading of Victoria Park is biased) came from looking at iSAM2's error
against the GPS (``benchmarks/bench_victoria_errors.py``, docs/findings.md); the *value* does not
use the GPS. A laser yaw offset ε (every bearing + ε) moves the placements in a similar way: on
Victoria Park the median over a (δ, ε) grid has a long shallow valley (best +4 mrad / −20 mrad,
``benchmarks/results/victoria-steering-calibration.md``), so the two are only weakly
separable from this criterion. :func:`calibrate_steering` estimates δ alone with the laser's
mounting taken as given; :func:`calibrate_steering_and_yaw` estimates both on a (δ, ε) grid, with
the bearings rotated by ε before the placements. Measured on Victoria (docs/findings.md,
``benchmarks/results/victoria-calibration-likelihood.md``): δ alone improves dead reckoning
and iSAM2 but makes every filter worse (EKF 2.50 → 5.92 m, monotone in δ); the joint optimum
(δ, ε) = (+4, −20) mrad brings the EKF to 2.01 m, and it is also where the EKF's own likelihood of
the detections (same pairing, no GPS) is highest on the grid tried — two GPS-free criteria agree.

References
----------
J. Guivant, E. Nebot, "Optimization of the simultaneous localization and map-building algorithm
for real-time implementation", IEEE T-RA 17(3), 2001 (the Hf SLAM paper; the vehicle model,
eqs. 60-61).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray
from slamkit.types import Log

__all__ = [
    "COARSE_GRID",
    "JointCalibration",
    "SteeringCalibration",
    "calibrate_steering",
    "calibrate_steering_and_yaw",
    "dead_reckon_offsets",
    "placement_spread",
    "scan_pairs",
    "with_steering_offset",
    "world_points",
]

#: The coarse grid of steering offsets [rad]: −10 .. +15 mrad in 2.5 mrad steps.
COARSE_GRID = np.round(np.arange(-0.01, 0.01501, 0.0025), 5)


def with_steering_offset(log: Log, offset: float) -> Log:
    """A copy of an Ackermann ``log`` with every steering reading shifted by ``offset`` [rad]."""
    if log.motion.kind != "ackermann":
        raise DatasetError(
            f"{log.name}: a steering offset needs Ackermann controls, not {log.motion.kind!r}"
        )
    c = np.array(log.controls, dtype=float)
    c[:, 1] += offset
    return log.replace(controls=c)


def dead_reckon_offsets(log: Log, offsets: ArrayLike) -> FloatArray:
    """Dead-reckoned poses of an Ackermann ``log`` for each steering offset, all at once.

    The Euler recursion of the Hf SLAM paper, eq. 60 (as
    :class:`~slamkit.models.motion.AckermannModel` and
    :func:`~slamkit.filtering.dead_reckoning.dead_reckoning` apply it) has an explicit solution:
    ``θ_k = θ_0 + Σ_{j<k} dt_j ω_j`` and the positions are cumulative sums of terms in ``cos θ_k,
    sin θ_k``. So the G offsets and the K steps are one vectorised expression.

    Parameters
    ----------
    log : Log
        An Ackermann log (``controls = (v_e, α)``).
    offsets : (G,) array
        Steering offsets δ [rad] added to every α.

    Returns
    -------
    (G, K+1, 3) array
        Poses (heading not wrapped).
    """
    p = log.motion.params
    L, H, a, b = p["wheelbase"], p.get("H", 0.0), p.get("a", 0.0), p.get("b", 0.0)
    d = np.atleast_1d(np.asarray(offsets, dtype=float))[:, None]
    dt = log.dt[None, :]
    ta = np.tan(log.controls[None, :, 1] + d)
    v = log.controls[None, :, 0] / (1.0 - H / L * ta)  # eq. 61
    w = v * ta / L
    x0 = log.initial_pose
    th = x0[2] + np.concatenate([np.zeros((len(d), 1)), np.cumsum(dt * w, axis=1)], axis=1)
    c, s = np.cos(th[:, :-1]), np.sin(th[:, :-1])
    dx = dt * (v * c - w * (a * s + b * c))
    dy = dt * (v * s + w * (a * c - b * s))
    out = np.empty((len(d), log.num_poses, 3))
    out[:, 0, :2] = x0[:2]
    out[:, 1:, 0] = x0[0] + np.cumsum(dx, axis=1)
    out[:, 1:, 1] = x0[1] + np.cumsum(dy, axis=1)
    out[..., 2] = th
    return out


def world_points(
    log: Log, poses: FloatArray, rows: ArrayLike | None = None, yaw: float = 0.0
) -> FloatArray:
    """World positions of measurement ``rows`` (all by default) seen from ``poses``.

    ``poses`` is ``(K+1, 3)`` or ``(G, K+1, 3)``; the pose is the sensor's position (the ACFR
    loaders' convention, zero sensor offset); ``yaw`` [rad] is added to every bearing (a rotated
    laser). Returns ``(..., len(rows), 2)``.
    """
    m = log.measurements
    idx = np.arange(len(m)) if rows is None else np.asarray(rows, dtype=np.int64)
    p = poses[..., m.pose_index[idx], :]
    ang = p[..., 2] + m.bearing[idx] + yaw
    r = m.range[idx]
    return p[..., :2] + np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1)


def scan_pairs(
    log: Log, poses: FloatArray, dt: float = 2.0, gate: float = 1.5, slack: float = 0.15
) -> tuple[np.ndarray, np.ndarray]:
    """Detections of the same trunk in two scans ``dt`` seconds apart.

    For every scan s, the scan at ``t_s + dt`` (skipped unless within ``slack`` s of it): the
    detections of both placed in the world through ``poses``, paired when each is the other's
    nearest neighbour and closer than ``gate`` metres. A loop over scans (a few thousand small
    distance matrices), not over particles.

    Returns
    -------
    a, b : int arrays
        Row indices into ``log.measurements`` (row ``a[i]`` and row ``b[i]`` are one trunk).
    """
    m = log.measurements
    if len(m) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    scans = np.unique(m.pose_index)
    ts = log.times[scans]
    starts = np.searchsorted(m.pose_index, scans)
    ends = np.searchsorted(m.pose_index, scans, side="right")
    w = world_points(log, poses)
    jj = np.searchsorted(ts, ts + dt)
    a_out, b_out = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for s in np.flatnonzero(jj < len(scans)):
        j = jj[s]
        if abs(ts[j] - ts[s] - dt) > slack:
            continue
        ia, ib = np.arange(starts[s], ends[s]), np.arange(starts[j], ends[j])
        dist = np.linalg.norm(w[ia, None] - w[None, ib], axis=-1)
        nn = dist.argmin(1)
        ok = (dist.argmin(0)[nn] == np.arange(len(ia))) & (dist[np.arange(len(ia)), nn] < gate)
        a_out.append(ia[ok])
        b_out.append(ib[nn[ok]])
    return np.concatenate(a_out), np.concatenate(b_out)


def placement_spread(
    log: Log, a: np.ndarray, b: np.ndarray, offsets: ArrayLike, yaw: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Median and RMS distance between the two placements of each pair, per steering offset
    (every bearing + ``yaw``).

    Returns two ``(G,)`` arrays (median [m], RMS [m]) for the G ``offsets``.
    """
    P = dead_reckon_offsets(log, offsets)
    e = np.linalg.norm(world_points(log, P, a, yaw) - world_points(log, P, b, yaw), axis=-1)
    return np.median(e, axis=1), np.sqrt(np.mean(e**2, axis=1))


def _rule(dt: float, gate: float, over: str) -> str:
    return (
        "laser only, no GPS: median distance between the dead-reckoned world placements of "
        f"the same trunk seen {dt:g} s apart (mutual nearest neighbours within {gate:g} m), "
        f"minimised over {over}"
    )


def _start(
    log: Log, grids: list[ArrayLike], dt: float, gate: float
) -> tuple[list[FloatArray], tuple[np.ndarray, np.ndarray]]:
    """Checks shared by the calibrations, the grids as arrays, and the trunk pairs formed through
    the raw dead reckoning."""
    if log.motion.kind != "ackermann":
        raise DatasetError(
            f"{log.name}: steering calibration needs Ackermann controls, not {log.motion.kind!r}"
        )
    out = [np.asarray(g, dtype=float) for g in grids]
    for g in out:
        if g.ndim != 1 or len(g) < 3 or (np.diff(g) <= 0).any():
            raise DatasetError(
                f"{log.name}: steering calibration grid must be ≥ 3 increasing values"
            )
    a, b = scan_pairs(log, dead_reckon_offsets(log, [0.0])[0], dt, gate)
    if len(a) == 0:
        raise DatasetError(
            f"{log.name}: steering calibration found no trunk seen twice "
            f"{dt:g} s apart within {gate:g} m"
        )
    return out, (a, b)


@dataclass(frozen=True)
class SteeringCalibration:
    """The result of :func:`calibrate_steering`.

    ``offset`` is δ̂ [rad]; ``offsets``/``median``/``rms`` the fine grid and its scores [m];
    ``coarse_offsets``/``coarse_median`` the first pass; ``pairs`` the trunk pairs of the fine
    pass; ``dt`` [s] and ``gate`` [m] the pairing settings.
    """

    offset: float
    offsets: FloatArray
    median: FloatArray
    rms: FloatArray
    coarse_offsets: FloatArray
    coarse_median: FloatArray
    pairs: int
    dt: float
    gate: float

    def to_meta(self) -> dict[str, Any]:
        """JSON-ready summary for a Log's meta."""
        return {
            "rule": _rule(self.dt, self.gate, "the steering offset"),
            "pairs": self.pairs,
            "offsets_rad": [float(x) for x in self.offsets],
            "median_m": [round(float(x), 6) for x in self.median],
            "rms_m": [round(float(x), 6) for x in self.rms],
            "coarse_offsets_rad": [float(x) for x in self.coarse_offsets],
            "coarse_median_m": [round(float(x), 6) for x in self.coarse_median],
        }


def calibrate_steering(
    log: Log,
    coarse: ArrayLike = COARSE_GRID,
    fine_step: float = 0.0005,
    fine_half_width: float = 0.002,
    dt: float = 2.0,
    gate: float = 1.5,
) -> SteeringCalibration:
    """Steering-encoder offset δ̂ from the laser and the odometry alone (module docstring).

    Parameters
    ----------
    log : Log
        An Ackermann log with range-bearing detections, pose = sensor position (the ACFR
        loaders' Logs). Its truth is not read.
    coarse : (G,) array
        First-pass offsets [rad], increasing.
    fine_step, fine_half_width : float
        The refinement grid ``δ_coarse ± fine_half_width`` in steps of ``fine_step`` [rad].
    dt, gate : float
        Scan separation [s] and pairing gate [m] (:func:`scan_pairs`).

    Raises
    ------
    DatasetError
        When no trunk is seen twice ``dt`` apart, or the coarse minimum is at an end of
        ``coarse`` (the minimum may lie outside it: widen the grid).
    """
    (coarse,), (a, b) = _start(log, [coarse], dt, gate)
    cmed, _ = placement_spread(log, a, b, coarse)
    i = int(np.argmin(cmed))
    if i in (0, len(coarse) - 1):
        raise DatasetError(
            f"{log.name}: steering calibration minimum at the grid end {coarse[i]:+.4f} rad "
            f"(grid {coarse[0]:+.4f}..{coarse[-1]:+.4f}); widen the grid"
        )
    d0 = float(coarse[i])
    a, b = scan_pairs(log, dead_reckon_offsets(log, [d0])[0], dt, gate)
    n = round(fine_half_width / fine_step)
    fine = np.asarray(np.round(d0 + fine_step * np.arange(-n, n + 1), 7), dtype=np.float64)
    med, rms = placement_spread(log, a, b, fine)
    return SteeringCalibration(
        offset=float(fine[int(np.argmin(med))]),
        offsets=fine,
        median=med,
        rms=rms,
        coarse_offsets=coarse,
        coarse_median=cmed,
        pairs=len(a),
        dt=dt,
        gate=gate,
    )


#: The coarse grid of laser yaw offsets [rad] for :func:`calibrate_steering_and_yaw`:
#: −60 .. +40 mrad in 10 mrad steps.
COARSE_YAW_GRID = np.round(np.arange(-0.06, 0.04001, 0.01), 4)


@dataclass(frozen=True)
class JointCalibration:
    """The result of :func:`calibrate_steering_and_yaw`: ``offset`` δ̂ and ``yaw`` ε̂ [rad];
    ``median`` the fine grid's scores [m] (rows ``offsets``, columns ``yaws``); ``pairs``, ``dt``
    and ``gate`` as in :class:`SteeringCalibration`."""

    offset: float
    yaw: float
    offsets: FloatArray
    yaws: FloatArray
    median: FloatArray
    pairs: int
    dt: float
    gate: float

    def to_meta(self) -> dict[str, Any]:
        """JSON-ready summary for a Log's meta."""
        return {
            "rule": _rule(self.dt, self.gate, "the steering offset and the laser yaw"),
            "pairs": self.pairs,
            "offsets_rad": [float(x) for x in self.offsets],
            "yaws_rad": [float(x) for x in self.yaws],
            "median_m": [[round(float(x), 6) for x in r] for r in self.median],
        }


def _grid_median(
    log: Log, a: np.ndarray, b: np.ndarray, offsets: FloatArray, yaws: FloatArray
) -> FloatArray:
    """Median placement distance on the grid, ``(len(offsets), len(yaws))``."""
    return np.array([placement_spread(log, a, b, offsets, float(e))[0] for e in yaws]).T


def calibrate_steering_and_yaw(
    log: Log,
    coarse: ArrayLike = COARSE_GRID,
    coarse_yaw: ArrayLike = COARSE_YAW_GRID,
    fine_step: float = 0.0005,
    fine_yaw_step: float = 0.0025,
    dt: float = 2.0,
    gate: float = 1.5,
) -> JointCalibration:
    """Steering offset δ̂ and laser yaw ε̂ from the laser and the odometry alone.

    As :func:`calibrate_steering` on a (δ, ε) grid: pairs formed through the raw dead reckoning,
    the coarse grid scored, pairs formed again at the coarse optimum (bearings rotated by its ε),
    and a fine grid of ± two coarse steps around it (steps ``fine_step``, ``fine_yaw_step``)
    decides. Its truth is not read.

    Raises
    ------
    DatasetError
        As :func:`calibrate_steering`; also when the coarse minimum is on an edge of either grid.
    """
    (d_grid, e_grid), (a, b) = _start(log, [coarse, coarse_yaw], dt, gate)
    cmed = _grid_median(log, a, b, d_grid, e_grid)
    i, j = np.unravel_index(int(np.argmin(cmed)), cmed.shape)
    if i in (0, len(d_grid) - 1) or j in (0, len(e_grid) - 1):
        raise DatasetError(
            f"{log.name}: steering/yaw calibration minimum on the grid edge (δ {d_grid[i]:+.4f}, "
            f"ε {e_grid[j]:+.4f} rad); widen the grids"
        )
    d0, e0 = float(d_grid[i]), float(e_grid[j])
    m = log.measurements
    rotated = log.replace(measurements=dataclasses.replace(m, bearing=m.bearing + e0))
    a, b = scan_pairs(rotated, dead_reckon_offsets(log, [d0])[0], dt, gate)
    hd = np.diff(d_grid).max()
    he = np.diff(e_grid).max()
    fine_d = np.round(
        d0 + fine_step * np.arange(-round(2 * hd / fine_step), round(2 * hd / fine_step) + 1), 7
    )
    fine_e = np.round(
        e0
        + fine_yaw_step
        * np.arange(-round(2 * he / fine_yaw_step), round(2 * he / fine_yaw_step) + 1),
        7,
    )
    med = _grid_median(log, a, b, fine_d, fine_e)
    i, j = np.unravel_index(int(np.argmin(med)), med.shape)
    return JointCalibration(
        offset=float(fine_d[i]),
        yaw=float(fine_e[j]),
        offsets=fine_d,
        yaws=fine_e,
        median=med,
        pairs=len(a),
        dt=dt,
        gate=gate,
    )

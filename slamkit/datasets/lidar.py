"""A simulated 2D lidar: ray casting against wall segments, vectorised over poses and beams.

A beam leaves the sensor at ``pose ⊕ offset`` in direction ``θ_sensor + beam_angle`` and returns
the distance to the nearest wall segment it crosses. Beam ``p + t d`` meets segment
``a + u (b − a)`` where (2D cross product ``×``)

    t = ((a − p) × (b − a)) / (d × (b − a)),   u = ((a − p) × d) / (d × (b − a)),

with ``t > 0`` and ``0 ≤ u ≤ 1``; the range is the smallest such ``t``. A beam that meets nothing
within ``max_range`` is a *no return* and reads ``max_range`` (as a Hokuyo reports its limit).
Range noise ``N(0, σ²)`` is added to the returns only, then clipped to ``[0, max_range]``.

The scanner is a :class:`~slamkit.scanlog.LidarSpec`. Also here: :func:`segment_blocked`, the
occlusion test used to hide landmarks behind walls.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray, compose
from slamkit.scanlog import LidarSpec

__all__ = ["cast_rays", "scan", "segment_blocked"]

_EPS = 1e-12


def _segments(walls: ArrayLike) -> FloatArray:
    seg = np.asarray(walls, dtype=float)
    if seg.ndim != 2 or seg.shape[1] != 4 or not np.isfinite(seg).all():
        raise DatasetError(
            f"lidar: walls must be a finite (S, 4) array of segments (x0, y0, x1, y1), got "
            f"shape {seg.shape}"
        )
    return seg


def cast_rays(
    origins: ArrayLike,
    directions: ArrayLike,
    walls: ArrayLike,
    max_range: float,
    *,
    chunk: int = 2_000_000,
) -> tuple[FloatArray, np.ndarray]:
    """Noise-free ranges of rays against wall segments.

    Parameters
    ----------
    origins : (P, 2) array
        Ray origins (sensor positions).
    directions : (P, B) array
        Absolute ray directions [rad], one row of B beams per origin.
    walls : (S, 4) array
        Segments ``(x0, y0, x1, y1)``.
    max_range : float
    chunk : int
        Bound on ``P_chunk · B · S`` held in memory at once.

    Returns
    -------
    ranges : (P, B) array
        Distance to the nearest crossing, ``max_range`` where there is none within it.
    hit : (P, B) bool array
        Whether the beam returned.
    """
    p = np.asarray(origins, dtype=float).reshape(-1, 2)
    ang = np.asarray(directions, dtype=float)
    if ang.ndim != 2 or ang.shape[0] != len(p):
        raise DatasetError(
            f"lidar: directions must be (P, B) with P = {len(p)} origins, got {ang.shape}"
        )
    seg = _segments(walls)
    P, B = ang.shape
    out = np.full((P, B), float(max_range))
    if len(seg) == 0 or P == 0:
        return out, np.zeros((P, B), dtype=bool)
    a = seg[:, :2]  # (S, 2)
    e = seg[:, 2:] - a  # (S, 2)
    step = max(1, chunk // max(1, B * len(seg)))
    for lo in range(0, P, step):  # bounded memory; each chunk is one (p, B, S) expression
        pc = p[lo : lo + step]
        dx, dy = np.cos(ang[lo : lo + step]), np.sin(ang[lo : lo + step])  # (p, B)
        w = a[None, :, :] - pc[:, None, :]  # (p, S, 2)
        denom = dx[:, :, None] * e[None, None, :, 1] - dy[:, :, None] * e[None, None, :, 0]
        cross_we = w[:, None, :, 0] * e[None, None, :, 1] - w[:, None, :, 1] * e[None, None, :, 0]
        cross_wd = w[:, None, :, 0] * dy[:, :, None] - w[:, None, :, 1] * dx[:, :, None]
        ok = np.abs(denom) > _EPS
        safe = np.where(ok, denom, 1.0)
        t = cross_we / safe
        u = cross_wd / safe
        valid = ok & (t > _EPS) & (u >= 0.0) & (u <= 1.0)
        t = np.where(valid, t, np.inf).min(axis=-1)  # (p, B)
        out[lo : lo + step] = np.minimum(t, max_range)
    hit = out < max_range
    return out, hit


def scan(
    poses: ArrayLike,
    walls: ArrayLike,
    spec: LidarSpec,
    rng: np.random.Generator | None = None,
) -> tuple[FloatArray, np.ndarray]:
    """Lidar scans taken at ``poses`` (P, 3): ranges (P, B) and the return mask (P, B).

    Noise ``N(0, spec.sigma²)`` from ``rng`` is added to the returns (``rng=None``: noise-free),
    drawn as one ``(P, B)`` standard-normal array so a seed gives identical scans.
    """
    x = np.asarray(poses, dtype=float).reshape(-1, 3)
    sensor = compose(x, np.asarray(spec.offset))  # (P, 3)
    directions = sensor[:, 2:3] + spec.beam_angles[None, :]
    ranges, hit = cast_rays(sensor[:, :2], directions, walls, spec.max_range)
    if rng is not None and spec.sigma > 0:
        noise = spec.sigma * rng.standard_normal(ranges.shape)
        ranges = np.where(hit, np.clip(ranges + noise, 0.0, spec.max_range), ranges)
    return ranges, hit


def segment_blocked(start: ArrayLike, end: ArrayLike, walls: ArrayLike) -> np.ndarray:
    """Whether the straight line ``start → end`` (each (M, 2)) crosses a wall strictly inside.

    An end point lying on a wall (a door jamb seen as a landmark) does not count as blocked: the
    crossing parameter must be in ``(ε, 1 − ε)`` along the line.
    """
    s = np.asarray(start, dtype=float).reshape(-1, 2)
    f = np.asarray(end, dtype=float).reshape(-1, 2)
    seg = _segments(walls)
    if len(seg) == 0:
        return np.zeros(len(s), dtype=bool)
    d = f - s  # (M, 2)
    a, e = seg[:, :2], seg[:, 2:] - seg[:, :2]
    w = a[None] - s[:, None]  # (M, S, 2)
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    ok = np.abs(denom) > _EPS
    safe = np.where(ok, denom, 1.0)
    t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / safe
    u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / safe
    tol = 1e-6
    crosses = ok & (t > tol) & (t < 1 - tol) & (u >= -tol) & (u <= 1 + tol)
    return np.asarray(crosses.any(axis=1))

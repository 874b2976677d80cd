"""Feature extraction from 2-D laser scans of the ACFR vehicles: tree trunks (Victoria Park) and
reflective beacons (Sydney Car Park), vectorised over scans, plus a no-truth check of where the
laser sits on the vehicle.

A scan is ``B`` ranges at angles ``φ_j = φ_0 + j δ`` in the laser frame (SICK LMS: 361 beams,
``δ = 0.5°``, ``φ ∈ [0, π]``, ``φ = π/2`` straight ahead); a range at or beyond ``max_range`` is
"no return" (Victoria Park: > 80 m, 8000 cm in the file; Car Park: 81.91 m).

Tree trunks (:func:`detect_trees`). A trunk is a run of consecutive returns with no range jump
larger than ``jump`` between neighbours, standing in front of what is on either side (the beams
beside it return nothing or return farther away), not touching the edge of the scan. For a
circle of radius ρ whose centre is at distance D, the rays that hit it span the angle
2β with ``sin β = ρ / D``; the nearest surface point is at ``D − ρ``. With ``n`` beams on the
trunk, 2β ≈ n δ (the run covers ``(n − 1) δ`` between its end beams plus half a beam each side),
the nearest return ``r_min ≈ D − ρ``, hence ``ρ = r_min sin β / (1 − sin β)``, the diameter 2ρ,
the range to the centre ``D = r_min + ρ``, and the bearing the mid-angle of the run. This is the
geometry of Nebot's ``DetecTrees.m`` (the ACFR utility that produced the preprocessed
``measurements.dat``), not a copy of its code, which is not available here.

Beacons (:func:`detect_beacons`): runs of consecutive beams with non-zero intensity (the
reflective tape of the Car Park's poles); range = the run's mean range plus the beacon radius,
bearing = its mid-angle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray
from slamkit.types import IntArray

__all__ = [
    "LASER_DELTA",
    "ScanFeatures",
    "beam_angles",
    "detect_beacons",
    "detect_trees",
    "detection_spread",
    "runs",
]

#: Angular step of the ACFR SICK scans [rad] (0.5°).
LASER_DELTA = np.deg2rad(0.5)


def beam_angles(n_beams: int = 361, delta: float = LASER_DELTA, first: float = 0.0) -> FloatArray:
    """Angles of the beams in the laser frame: ``first + j δ``."""
    return np.asarray(first + delta * np.arange(n_beams), dtype=np.float64)


@dataclass(frozen=True, eq=False)
class ScanFeatures:
    """Features found in a stack of scans, one row each, sorted by scan then beam.

    ``scan`` (M,) index of the scan; ``range`` [m] to the feature's centre; ``bearing`` [rad] in
    the laser frame; ``diameter`` [m] (NaN for beacons); ``beams`` number of beams on it.
    """

    scan: IntArray
    range: FloatArray
    bearing: FloatArray
    diameter: FloatArray
    beams: IntArray

    def __len__(self) -> int:
        return len(self.scan)


def runs(
    mask: ArrayLike, values: ArrayLike | None = None, jump: float = np.inf
) -> tuple[IntArray, IntArray]:
    """Maximal runs of consecutive true beams in each row of ``mask`` (N, B).

    A run also breaks where ``|values[j] − values[j−1]| > jump``. Returns flat (row-major) indices
    of the first and last beam of every run, sorted; runs never cross rows.
    """
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        raise DatasetError(f"scans: a stack of scans must be 2-D (N, B), got shape {m.shape}")
    B = m.shape[1]
    flat = np.flatnonzero(m.ravel())
    if len(flat) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    new = np.ones(len(flat), dtype=bool)
    new[1:] = (np.diff(flat) != 1) | (flat[1:] % B == 0)
    if values is not None and np.isfinite(jump):
        v = np.asarray(values, dtype=float).ravel()[flat]
        new[1:] |= np.abs(np.diff(v)) > jump
    starts = flat[new]
    ends = np.append(flat[np.flatnonzero(new)[1:] - 1], flat[-1])
    return starts.astype(np.int64), ends.astype(np.int64)


def _check_scans(ranges: ArrayLike, name: str) -> FloatArray:
    r = np.asarray(ranges, dtype=float)
    if r.ndim == 1:
        r = r[None, :]
    if r.ndim != 2 or r.shape[1] < 3:
        raise DatasetError(f"{name}: scans must be (N, B) with B ≥ 3 beams, got shape {r.shape}")
    if np.isnan(r).any():
        row = int(np.argwhere(np.isnan(r))[0][0])
        raise DatasetError(f"{name}: scan {row} has a NaN range")
    return r


def detect_trees(
    ranges: ArrayLike,
    *,
    delta: float = LASER_DELTA,
    first_angle: float = 0.0,
    max_range: float = 80.0,
    jump: float = 1.5,
    min_diameter: float = 0.05,
    max_diameter: float = 2.0,
) -> ScanFeatures:
    """Tree trunks in a stack of scans (see the module docstring for the geometry).

    Parameters
    ----------
    ranges : (N, B) array
        Ranges [m]; a value ``≥ max_range`` means no return.
    delta, first_angle : float
        Beam spacing and the angle of beam 0 [rad].
    jump : float
        A range step [m] between neighbouring beams larger than this separates two objects.
    min_diameter, max_diameter : float
        Trunks outside this diameter range [m] are dropped (walls, bushes, noise).
    """
    r = _check_scans(ranges, "detect_trees")
    N, B = r.shape
    valid = r < max_range
    s, e = runs(valid, r, jump)
    flat = r.ravel()
    scan = s // B
    n = e - s + 1
    # occlusion: the beam before and after must return nothing or be farther away
    left_ok = (s % B != 0) & ((~valid.ravel()[s - 1]) | (flat[s - 1] > flat[s]))
    e1 = np.minimum(e + 1, N * B - 1)
    right_ok = ((e + 1) % B != 0) & ((~valid.ravel()[e1]) | (flat[e1] > flat[e]))
    # reduceat over [s_i, s_{i+1}) includes the gap beams up to the next run: mask them out
    masked = np.where(valid.ravel(), flat, np.inf)
    r_min = np.minimum.reduceat(masked, s) if len(s) else np.zeros(0)
    r_min = np.minimum(r_min, np.maximum(flat[s], flat[e]))  # never beyond the run's own beams
    sin_b = np.sin(np.minimum(0.5 * n * delta, 0.5 * np.pi - 1e-6))
    rho = r_min * sin_b / (1.0 - sin_b)
    diameter = 2.0 * rho
    keep = left_ok & right_ok & (diameter >= min_diameter) & (diameter <= max_diameter)
    bearing = first_angle + delta * 0.5 * ((s % B) + (e % B))
    return ScanFeatures(
        scan=scan[keep].astype(np.int64),
        range=(r_min + rho)[keep],
        bearing=bearing[keep],
        diameter=diameter[keep],
        beams=n[keep].astype(np.int64),
    )


def detect_beacons(
    ranges: ArrayLike,
    intensity: ArrayLike,
    *,
    delta: float = LASER_DELTA,
    first_angle: float = 0.0,
    max_range: float = 81.0,
    jump: float = 0.5,
    radius: float = 0.0,
) -> ScanFeatures:
    """Reflective beacons: runs of beams with non-zero ``intensity`` and a return.

    Parameters
    ----------
    ranges, intensity : (N, B) arrays
    jump : float
        Two reflective runs closer than this in range on neighbouring beams are one beacon.
    radius : float
        Beacon radius added to the mean range of the run [m] (the Car Park's poles are thin; 0).
    """
    r = _check_scans(ranges, "detect_beacons")
    inten = np.asarray(intensity)
    if inten.shape != r.shape:
        raise DatasetError(
            f"detect_beacons: intensity has shape {inten.shape} but the ranges have {r.shape}"
        )
    B = r.shape[1]
    mask = (inten > 0) & (r < max_range)
    s, e = runs(mask, r, jump)
    if len(s) == 0:
        z = np.zeros(0)
        return ScanFeatures(np.zeros(0, np.int64), z, z, z, np.zeros(0, np.int64))
    flat = np.where(mask.ravel(), r.ravel(), 0.0)
    n = e - s + 1
    total = np.add.reduceat(flat, s)
    # reduceat sums [s_i, s_{i+1}); the beams between runs are zero in `flat`
    mean_r = total / n
    bearing = first_angle + delta * 0.5 * ((s % B) + (e % B))
    return ScanFeatures(
        scan=(s // B).astype(np.int64),
        range=mean_r + radius,
        bearing=bearing,
        diameter=np.full(len(s), np.nan),
        beams=n.astype(np.int64),
    )


def detection_spread(
    times: ArrayLike,
    poses: ArrayLike,
    det_time: ArrayLike,
    det_range: ArrayLike,
    det_bearing: ArrayLike,
    offset: tuple[float, float, float],
    lags: tuple[float, ...] = (1.0, 2.0, 3.0),
    tolerance: float = 0.3,
    cap: float = 2.0,
) -> FloatArray:
    """How well detections taken ``lag`` seconds apart agree when placed in the world through the
    vehicle poses and a candidate sensor ``offset`` (x forward, y left, heading) in the body frame.

    Each detection is placed at ``pose(t) ⊕ offset`` + range·(cos, sin)(heading + bearing), the
    pose taken at the nearest of ``times``; for each lag, the median over detections of the
    distance to the nearest detection from a scan ``lag ± tolerance`` seconds later (capped at
    ``cap``). Over a few seconds dead reckoning is accurate, so the offset that best explains the
    data gives the smallest spread: a check of the mounting that needs no ground truth.

    Returns
    -------
    (len(lags),) array
        The median spread per lag [m].
    """
    from scipy.spatial import cKDTree

    times = np.asarray(times, dtype=float)
    poses = np.asarray(poses, dtype=float)
    t = np.asarray(det_time, dtype=float)
    k = np.clip(np.searchsorted(times, t), 0, len(times) - 1)
    p = poses[k]
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    lx = p[:, 0] + offset[0] * c - offset[1] * s
    ly = p[:, 1] + offset[0] * s + offset[1] * c
    ang = p[:, 2] + offset[2] + np.asarray(det_bearing, dtype=float)
    rr = np.asarray(det_range, dtype=float)
    X = np.column_stack([lx + rr * np.cos(ang), ly + rr * np.sin(ang)])
    # search in (x, y, time·scale): with a large time scale the nearest point is the nearest
    # detection of the scan closest in time to t + lag
    scale = 1000.0
    tree = cKDTree(np.column_stack([X, t * scale]))
    out = []
    for lag in lags:
        _, j = tree.query(np.column_stack([X, (t + lag) * scale]))
        ok = np.abs(t[j] - t - lag) < tolerance
        d = np.hypot(*(X[j] - X).T)
        out.append(float(np.median(np.minimum(d[ok], cap))) if ok.any() else np.nan)
    return np.asarray(out)

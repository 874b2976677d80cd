"""Range-only datasets in the Djugash ``.mat`` layout: CMU Plaza1/2 (in the gtsam wheel), CMU
Gesling1-3 and the UAH WiFi logs (same layout, ``DR_PROC`` for the processed dead reckoning).

Layout (Djugash et al.; docs/datasets.md):

- ``GT``  [t, x, y, θ]  ground-truth pose per step (GPS/total station)
- ``DR``  [t, Δd, Δθ]  odometry: distance travelled and heading change since the previous pose
- ``DRp`` or ``DR_PROC`` [t, x, y, θ]  the recorders' own dead reckoning
- ``TD``  [t, sender id, receiver id, range]  range measurements (robot ↔ beacon)
- ``TL``  [id, x, y]  surveyed beacon positions

What the loader does with it, and why:

- Pose ``k`` is at ``times[k]``: the first dead-reckoning (or truth) time, then the ``DR`` times
  (``DR[k]`` moves pose ``k`` to pose ``k+1``). The odometry becomes body-frame increments
  ``(Δd, 0, Δθ)`` (the first-order step that reproduces the files' own dead reckoning).
- ``TD`` rows are sorted by time (Plaza1's come in blocks out of order;
  ``meta['range_time_backward_jumps']`` counts the backward jumps found).
- Ranges are taken between pose times. Each is attached to the *nearest* pose and keeps its own
  timestamp (``Measurements.time``); ``meta['range_pose_dt_max']`` records the largest gap.
- Heading convention of the truth. The data themselves decide: over the steps where the true
  position moves, the circular mean of (true heading − direction of travel), with the direction of
  travel reversed where the odometry says the robot backed up, is ~0 when the headings follow the
  robot's x axis. In Plaza2 it is ~π (the GT heading points backwards), so every true heading is
  turned by π; ``meta['truth_heading_offset']`` records the measured offset and
  ``meta['truth_heading_correction']`` the correction applied (0 or π). Nothing here looks at
  the file name.
- When the truth has one row per pose and its times differ from the pose times by less than half
  the shortest step (Plaza's first GT row is 0.02 s early), truth is put on the pose times.
- Which end of ``TD`` is the beacon: the column whose ids are all in ``TL``.

Noise: the files carry none. The Log's noise model is a :class:`~slamkit.noise.DatasetNoise`
given to :func:`load_cmu_arrays` (``noise``): for Plaza1 and Plaza2 the calibration measured on the
other run (:mod:`slamkit.datasets.plaza_calibration`: the ranges read ~7 % long, ``r ≈ 1.07 d``
with σ ≈ 0.55 m about that, and the odometry's noise grows with the distance travelled); for any
other file of this layout hand-chosen defaults (``DEFAULT_NOISE``: per-step σ, an ideal range
scale), which ``--calibrate-on`` replaces by a fit on a run of the user's own. The Log records
the model and its provenance in ``meta["noise_model"]``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from slamkit.datasets.matfile import check_time, load_mat
from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray, circular_mean, wrap
from slamkit.noise import DatasetNoise
from slamkit.types import Log, Measurements, MotionSpec, Truth

__all__ = [
    "DEFAULT_CONTROL_SIGMAS",
    "DEFAULT_NOISE",
    "DEFAULT_RANGE_SIGMA",
    "load_cmu",
    "load_cmu_arrays",
]

DEFAULT_CONTROL_SIGMAS = (0.05, 0.01, 0.02)
DEFAULT_RANGE_SIGMA = 1.5
#: the noise model of a Djugash-layout file with no calibration of its own
DEFAULT_NOISE = DatasetNoise(
    range_scale=1.0,
    range_sigma=DEFAULT_RANGE_SIGMA,
    control_sigmas=DEFAULT_CONTROL_SIGMAS,
    provenance={
        "all": "hand-chosen defaults of the Djugash layout, not fitted (per-step σ of Δd, "
        "lateral slip, Δθ; an ideal range scale): calibrate on a run with truth "
        "(--calibrate-on)"
    },
)
#: Prior on the first pose (σ of x, y [m], θ [rad]): the estimators' frame is anchored there.
INITIAL_SIGMAS = (0.01, 0.01, 0.01)


def _field(
    mat: dict[str, Any], source: str, names: tuple[str, ...], cols: int, required: bool = True
) -> FloatArray | None:
    """The first key of ``names`` present (exact, then case-insensitive), as an (N, cols) array."""
    keys = [k for k in mat if not k.startswith("__")]
    found = next((k for n in names for k in keys if k == n), None)
    if found is None:
        found = next((k for n in names for k in keys if k.lower() == n.lower()), None)
    if found is None:
        if not required:
            return None
        raise DatasetError(
            f"{source}: missing field '{names[0]}' (file has: {', '.join(keys) or 'no fields'})"
        )
    try:
        arr = np.asarray(mat[found], dtype=float)
    except (TypeError, ValueError):
        raise DatasetError(f"{source}: field '{found}' is not numeric") from None
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise DatasetError(f"{source}: field '{found}' has shape {arr.shape}, expected (N, {cols})")
    if arr.shape[0] == 0:
        raise DatasetError(f"{source}: field '{found}' is empty")
    bad = ~np.isfinite(arr)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise DatasetError(
            f"{source}: field '{found}' has a non-finite value in row {row}: {arr[row]}"
        )
    return arr


def heading_offset(
    poses: FloatArray, forward: FloatArray | None = None, min_step: float = 0.05
) -> tuple[float, float]:
    """Circular mean and resultant length of (heading − direction of travel) over moving steps.

    ``forward`` (K,) marks steps driven forwards (+1) or backwards (−1); default all forwards.
    Returns ``(nan, 0)`` when the poses never move ``min_step``.
    """
    step = np.diff(poses[:, :2], axis=0)
    dist = np.hypot(step[:, 0], step[:, 1])
    moving = dist > min_step
    if forward is not None:
        moving &= forward != 0
    if not moving.any():
        return float("nan"), 0.0
    travel = np.arctan2(step[moving, 1], step[moving, 0])
    if forward is not None:
        travel = travel + np.where(forward[moving] < 0, np.pi, 0.0)
    diff = wrap(poses[:-1][moving, 2] - travel)
    mean = float(circular_mean(diff))
    resultant = float(np.hypot(np.cos(diff).mean(), np.sin(diff).mean()))
    return mean, resultant


def load_cmu_arrays(
    mat: dict[str, Any],
    source: str,
    name: str | None = None,
    *,
    noise: DatasetNoise = DEFAULT_NOISE,
) -> Log:
    """Build a :class:`Log` from the arrays of a Djugash-layout file (see the module docstring)
    with the noise model ``noise``.

    Raises
    ------
    DatasetError
        Also for a noise option that is not positive and finite (naming it).
    """
    noise.check(f"{source}: noise model")
    dr = _field(mat, source, ("DR",), 3)
    gt = _field(mat, source, ("GT",), 4, required=False)
    drp = _field(mat, source, ("DRp", "DR_PROC"), 4, required=False)
    td = _field(mat, source, ("TD",), 4)
    tl = _field(mat, source, ("TL",), 3)
    assert dr is not None and td is not None and tl is not None
    check_time(source, "DR", dr[:, 0])
    first = drp if drp is not None else gt
    if first is None:
        raise DatasetError(f"{source}: needs 'DRp' (or 'DR_PROC') or 'GT' to place the first pose")
    if first[0, 0] >= dr[0, 0]:
        raise DatasetError(
            f"{source}: the first pose time {first[0, 0]!r} is not before the time of 'DR' row 0 "
            f"({dr[0, 0]!r})"
        )
    times = np.concatenate([[first[0, 0]], dr[:, 0]])
    controls = np.column_stack([dr[:, 1], np.zeros(len(dr)), dr[:, 2]])
    meta: dict[str, Any] = {"source": source, "layout": "djugash-mat", "units": "m, rad, s"}

    # beacons
    ids = tl[:, 0]
    if (ids != np.round(ids)).any() or len(np.unique(ids)) != len(ids):
        raise DatasetError(f"{source}: field 'TL' column 0 must hold distinct integer beacon ids")
    beacons = {int(i): tl[j, 1:3] for j, i in enumerate(ids)}
    known = set(beacons)

    # ranges: which column is the beacon, nearest pose, checks
    # Plaza1's TD holds blocks out of time order (2 backward jumps): sort, and say so in meta.
    meta["range_time_backward_jumps"] = int((np.diff(td[:, 0]) < 0).sum())
    td = td[np.argsort(td[:, 0], kind="stable")]
    cols = [c for c in (2, 1) if set(np.unique(td[:, c]).astype(int)) <= known]
    if not cols:
        bad_col = td[:, 2].astype(int)
        row = int(np.argmax([b not in known for b in bad_col]))
        raise DatasetError(
            f"{source}: field 'TD' row {row} names beacon {bad_col[row]}, which is not in 'TL' "
            f"(known beacons: {sorted(known)})"
        )
    bcol = cols[0]
    if (td[:, 3] < 0).any():
        row = int(np.argmax(td[:, 3] < 0))
        raise DatasetError(f"{source}: field 'TD' row {row} has a negative range {td[row, 3]!r}")
    outside = (td[:, 0] < times[0]) | (td[:, 0] > times[-1])
    keep = ~outside
    meta["ranges_outside_run"] = int(outside.sum())
    t_meas = td[keep, 0]
    after = np.clip(np.searchsorted(times, t_meas), 1, len(times) - 1)
    nearer_before = (t_meas - times[after - 1]) <= (times[after] - t_meas)
    pose_index = np.where(nearer_before, after - 1, after)
    meta["range_pose_dt_max"] = (
        float(np.abs(t_meas - times[pose_index]).max()) if len(t_meas) else 0.0
    )
    order = np.argsort(pose_index, kind="stable")
    meas = Measurements(
        pose_index[order],
        td[keep, bcol][order].astype(np.int64),
        td[keep, 3][order],
        np.full(int(keep.sum()), np.nan),
        t_meas[order],
        source=source,
    )

    # truth
    truth = None
    x0 = drp[0, 1:4].copy() if drp is not None else None
    if gt is not None:
        check_time(source, "GT", gt[:, 0])
        gt_t, gt_p = gt[:, 0], gt[:, 1:4].copy()
        if len(gt) == len(times):
            mismatch = float(np.abs(gt_t - times).max())
            if mismatch < 0.5 * float(np.diff(times).min()):
                gt_t = times
                meta["truth_time_mismatch_max"] = mismatch
        forward = np.sign(dr[:, 1]) if len(gt) == len(times) else None
        offset, resultant = heading_offset(gt_p, forward)
        meta["truth_heading_offset"] = offset
        meta["truth_heading_offset_resultant"] = resultant
        correction = 0.0
        if resultant > 0.5 and abs(wrap(offset - np.pi)) < np.pi / 4:
            correction = float(np.pi)
        gt_p[:, 2] = wrap(gt_p[:, 2] + correction)
        meta["truth_heading_correction"] = correction
        truth = Truth(gt_t, gt_p, beacons, source=source)
        # the prior sits at the true first pose (interpolated if truth starts elsewhere)
        x0 = np.array(
            [
                np.interp(times[0], gt_t, gt_p[:, 0]),
                np.interp(times[0], gt_t, gt_p[:, 1]),
                gt_p[0, 2],
            ]
        )
    assert x0 is not None
    if drp is not None:
        meta["dead_reckoning_field"] = "DRp" if "DRp" in mat else "DR_PROC"

    return Log(
        name=name or Path(source).stem,
        times=times,
        controls=controls,
        motion=MotionSpec("odometry"),
        control_cov=noise.control_cov(controls, "odometry", np.diff(times)),
        measurements=meas,
        meas_cov=np.diag([noise.range_sigma**2, 1.0]),
        initial_pose=x0,
        initial_cov=np.diag(np.square(INITIAL_SIGMAS)),
        truth=truth,
        meta={**meta, "noise_model": noise.meta()},
        range_scale=noise.range_scale,
    )


def load_cmu(path: str | Path, name: str | None = None, **kwargs: Any) -> Log:
    """Load a Djugash-layout ``.mat`` file (Plaza, Gesling, UAH) as a range-only :class:`Log`.

    Keyword arguments are passed to :func:`load_cmu_arrays` (``noise``).

    Raises
    ------
    DatasetError
        For an unreadable file, a missing or malformed field, time going backwards, a negative range
        or a range to a beacon that ``TL`` does not list; the message names file, field and row.
    """
    path = Path(path)
    return load_cmu_arrays(load_mat(path), str(path), name, **kwargs)

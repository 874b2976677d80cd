"""GTSAM's ``victoria_park.txt`` (shipped in the gtsam wheel) as a :class:`~slamkit.types.Log`.

The file has two kinds of lines (checked against the file and GTSAM's own reader,
``gtsam/slam/dataset.cpp``):

- ``ODOMETRY i j dx dy dθ c0 c1 c2 c3 c4 c5`` — the increment from pose ``i`` to pose ``j`` in
  ``i``'s frame (poses and landmarks share one id space, so ``j`` skips the ids new landmarks
  take; the loader renumbers the poses ``0..K`` in chain order) and its covariance, upper triangle in row order
  ``[[c0 c1 c2], [c1 c3 c4], [c2 c4 c5]]`` (GTSAM's ``NoiseFormatCOV``, the layout its reader
  detects for this file).
- ``LANDMARK i l x y v1 v2 v3`` — landmark ``l`` seen from pose ``i`` at ``(x, y)`` in the body
  frame, with an x-y covariance ``[[v1 v2], [v2 v3]]``. Converted to range and bearing.

Noise of the landmark sightings (``bearing_range_cov``):

- ``"gtsam"`` (default) follows GTSAM's reader: for an isotropic ``v1 = v3`` it takes the
  covariance as describing a 10 m range, ``σ_r = √v1``, ``σ_b = √(v1/10)``.
- ``"propagated"`` maps the x-y covariance through the polar Jacobian at each sighting.

There are no timestamps: pose ``k`` is at ``times[k] = k`` seconds (``meta['time_unit']``), no truth,
the sensor offset is zero (the file's sightings are already in the vehicle frame) and the first
pose is the origin. The motion model is ``odometry`` with a per-step ``control_cov``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from slamkit.errors import DatasetError
from slamkit.types import Log, Measurements, MotionSpec

__all__ = ["load_victoria_gtsam"]

#: Prior on the first pose (σ x, y [m], θ [rad]): the origin, as in GTSAM's examples.
INITIAL_SIGMAS = (0.01, 0.01, 0.01)


def _parse(path: Path) -> tuple[list[list[float]], list[list[float]]]:
    odo: list[list[float]] = []
    lms: list[list[float]] = []
    try:
        text = path.read_text()
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({exc})") from None
    for lineno, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        tag, rest = parts[0], parts[1:]
        want = {"ODOMETRY": 11, "LANDMARK": 7}.get(tag)
        if want is None:
            raise DatasetError(f"{path}: line {lineno}: unknown tag {tag!r}")
        if len(rest) != want:
            raise DatasetError(
                f"{path}: line {lineno}: {tag} needs {want} numbers, found {len(rest)}"
            )
        try:
            vals = [float(v) for v in rest]
        except ValueError:
            raise DatasetError(f"{path}: line {lineno}: {tag} has a non-numeric field") from None
        (odo if tag == "ODOMETRY" else lms).append(vals)
    return odo, lms


def load_victoria_gtsam(
    path: str | Path | None = None,
    bearing_range_cov: Literal["gtsam", "propagated"] = "gtsam",
) -> Log:
    """Read ``victoria_park.txt`` (default: the copy in the gtsam wheel) as a bearing-range Log.

    Raises
    ------
    DatasetError
        For a malformed line (file and line number named), odometry that does not chain
        ``i → i+1`` from pose 0, or a sighting from a pose the odometry does not reach.
    """
    if path is None:
        from slamkit.datasets.registry import gtsam_data_file

        path = gtsam_data_file("victoria_park.txt")
    path = Path(path)
    odo_l, lm_l = _parse(path)
    if not odo_l:
        raise DatasetError(f"{path}: no ODOMETRY lines")
    odo = np.asarray(odo_l)
    i, j = odo[:, 0].astype(np.int64), odo[:, 1].astype(np.int64)
    K = len(odo)
    # Pose and landmark ids share one numbering: a pose id is skipped where a new landmark takes it
    # (ODOMETRY 4 6 after LANDMARK 4 5). The odometry must chain; poses are renumbered 0..K.
    broken = np.flatnonzero(i[1:] != j[:-1])
    if i[0] != 0 or len(broken) or (j <= i).any():
        bad = int(broken[0]) + 1 if len(broken) else int(np.argmax(j <= i)) if i[0] == 0 else 0
        raise DatasetError(
            f"{path}: ODOMETRY row {bad} links poses {i[bad]} → {j[bad]}; the odometry must chain "
            "from pose 0 (each row starting where the previous one ended)"
        )
    pose_ids = np.concatenate([[0], j])
    c = odo[:, 5:11]
    Q = np.empty((K, 3, 3))
    Q[:, 0] = c[:, [0, 1, 2]]
    Q[:, 1] = c[:, [1, 3, 4]]
    Q[:, 2] = c[:, [2, 4, 5]]

    lm = np.asarray(lm_l).reshape(-1, 7)
    seen_from = lm[:, 0].astype(np.int64)
    pose = np.searchsorted(pose_ids, seen_from)
    unknown = (pose >= len(pose_ids)) | (pose_ids[np.minimum(pose, K)] != seen_from)
    if unknown.any():
        row = int(np.argmax(unknown))
        raise DatasetError(
            f"{path}: LANDMARK row {row} is seen from pose id {seen_from[row]}, which no ODOMETRY "
            "line reaches"
        )
    order = np.argsort(pose, kind="stable")
    lm, pose = lm[order], pose[order]
    x, y = lm[:, 2], lm[:, 3]
    rng = np.hypot(x, y)
    brg = np.arctan2(y, x)
    v1, v2, v3 = lm[:, 4], lm[:, 5], lm[:, 6]
    R = np.zeros((len(lm), 2, 2))
    if bearing_range_cov == "gtsam":
        iso = np.abs(v1 - v3) < 1e-4
        R[:, 0, 0] = np.where(iso, v1, 1.0)
        R[:, 1, 1] = np.where(iso, v1 / 10.0, 1.0)
    else:  # J Σ_xy Jᵀ, J = ∂(r, b)/∂(x, y)
        J = np.stack([np.stack([x / rng, y / rng], -1), np.stack([-y / rng**2, x / rng**2], -1)], 1)
        S = np.stack([np.stack([v1, v2], -1), np.stack([v2, v3], -1)], 1)
        R = J @ S @ np.swapaxes(J, 1, 2)
        R = 0.5 * (R + np.swapaxes(R, 1, 2))
    times = np.arange(K + 1, dtype=float)
    meas = Measurements(pose, lm[:, 1].astype(np.int64), rng, brg, times[pose], source=str(path))
    return Log(
        name="victoria-park-gtsam",
        times=times,
        controls=odo[:, 2:5],
        motion=MotionSpec("odometry"),
        control_cov=Q,
        measurements=meas,
        meas_cov=R,
        initial_pose=np.zeros(3),
        initial_cov=np.diag(np.square(INITIAL_SIGMAS)),
        meta={
            "source": str(path),
            "layout": "gtsam-text (ODOMETRY, LANDMARK)",
            "time_unit": "pose index (no timestamps in the file; 1 s steps)",
            "bearing_range_cov": bearing_range_cov,
            "truth": "none",
            "pose_ids": "file ids renumbered 0..K in odometry order (landmark ids kept)",
            "last_pose_id": int(pose_ids[-1]),
        },
    )

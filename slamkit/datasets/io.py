"""File I/O: a :class:`Log` or an :class:`Estimate` in one ``.npz`` (no pickles), trajectories in
TUM format.

The ``.npz`` holds plain numeric arrays and one JSON string per mapping (``meta``, ``motion``,
``params``), and a ``format`` tag; it is read with ``allow_pickle=False``. A missing key or a field
of the wrong shape raises :class:`~slamkit.DatasetError` naming the file and the field.

TUM format (one pose per line, ``timestamp tx ty tz qx qy qz qw``) is what evo and most trajectory
tools read; planar poses get ``z = 0`` and a yaw-only quaternion.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import DatasetError
from slamkit.types import (
    ESTIMATE_FORMAT,
    LOG_FORMAT,
    Estimate,
    Log,
    Measurements,
    MotionSpec,
    Truth,
)

__all__ = [
    "load_estimate",
    "load_log",
    "read_tum",
    "save_estimate",
    "save_log",
    "write_tum",
]


def _landmarks_to_arrays(landmarks: Mapping[int, Any], shape: tuple[int, ...]) -> tuple[Any, Any]:
    ids = np.array(sorted(landmarks), dtype=np.int64)
    values = np.array([landmarks[i] for i in ids], dtype=float).reshape((len(ids), *shape))
    return ids, values


def _write_npz(path: str | Path, arrays: dict[str, Any]) -> Path:
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    return path


class _NpzReader:
    """Reads fields from an ``.npz``, turning absent keys into DatasetError naming file and key."""

    def __init__(self, path: str | Path, fmt: str) -> None:
        self.path = Path(path)
        try:
            self._data = np.load(self.path, allow_pickle=False)
        except FileNotFoundError:
            raise DatasetError(f"{self.path}: no such file") from None
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise DatasetError(f"{self.path}: not a readable .npz file ({exc})") from None
        found = self.text("format")
        if found != fmt:
            raise DatasetError(f"{self.path}: field 'format' is {found!r}, expected {fmt!r}")

    def __contains__(self, key: str) -> bool:
        return key in self._data.files

    def array(self, key: str) -> Any:
        if key not in self._data.files:
            raise DatasetError(f"{self.path}: missing field '{key}'")
        try:
            return self._data[key]
        except ValueError as exc:  # e.g. an object array, refused without pickles
            raise DatasetError(f"{self.path}: field '{key}' cannot be read ({exc})") from None

    def text(self, key: str) -> str:
        arr = self.array(key)
        if arr.dtype.kind != "U" or arr.ndim != 0:
            raise DatasetError(f"{self.path}: field '{key}' must be a string")
        return str(arr)

    def json(self, key: str) -> Any:
        try:
            return json.loads(self.text(key))
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{self.path}: field '{key}' is not valid JSON ({exc})") from None

    def optional(self, key: str) -> Any:
        return self.array(key) if key in self else None


def save_log(log: Log, path: str | Path) -> Path:
    """Write ``log`` to one ``.npz`` (the suffix is added if missing); returns the path written."""
    m = log.measurements
    arrays: dict[str, Any] = {
        "format": np.array(LOG_FORMAT),
        "name": np.array(log.name),
        "times": log.times,
        "controls": log.controls,
        "motion": np.array(
            json.dumps({"kind": log.motion.kind, "params": dict(log.motion.params)})
        ),
        "control_cov": log.control_cov,
        "meas_pose_index": m.pose_index,
        "meas_landmark_id": m.landmark_id,
        "meas_range": m.range,
        "meas_bearing": m.bearing,
        "meas_time": m.time,
        "meas_cov": log.meas_cov,
        "initial_pose": log.initial_pose,
        "initial_cov": log.initial_cov,
        "sensor_offset": log.sensor_offset,
        "meta": np.array(json.dumps(dict(log.meta))),
    }
    if m.descriptor is not None:
        arrays["meas_descriptor"] = m.descriptor
    if log.truth is not None:
        ids, xy = _landmarks_to_arrays(log.truth.landmarks, (2,))
        arrays.update(
            truth_times=log.truth.times,
            truth_poses=log.truth.poses,
            truth_landmark_ids=ids,
            truth_landmarks=xy,
        )
        if log.truth.association is not None:
            arrays["truth_association"] = log.truth.association
    return _write_npz(path, arrays)


def load_log(path: str | Path) -> Log:
    """Read a ``.npz`` written by :func:`save_log`; every field is validated again."""
    f = _NpzReader(path, LOG_FORMAT)
    src = str(f.path)
    motion = f.json("motion")
    if not isinstance(motion, dict) or "kind" not in motion:
        raise DatasetError(f"{src}: field 'motion' must be a JSON object with a 'kind'")
    truth = None
    if "truth_times" in f:
        ids = f.array("truth_landmark_ids")
        xy = f.array("truth_landmarks")
        if len(ids) != len(xy):
            raise DatasetError(
                f"{src}: fields 'truth_landmark_ids' and 'truth_landmarks' differ in length"
            )
        truth = Truth(
            f.array("truth_times"),
            f.array("truth_poses"),
            dict(zip(ids.tolist(), xy, strict=True)),
            source=src,
            association=f.optional("truth_association"),
        )
    meta = f.json("meta")
    if not isinstance(meta, dict):
        raise DatasetError(f"{src}: field 'meta' must be a JSON object")
    meas = Measurements(
        f.array("meas_pose_index"), f.array("meas_landmark_id"), f.array("meas_range"),
        f.array("meas_bearing"), f.array("meas_time"), source=src,
        descriptor=f.optional("meas_descriptor"),
    )  # fmt: skip
    return Log(
        name=f.text("name"),
        times=f.array("times"),
        controls=f.array("controls"),
        motion=MotionSpec(motion["kind"], motion.get("params", {})),
        control_cov=f.array("control_cov"),
        measurements=meas,
        meas_cov=f.array("meas_cov"),
        initial_pose=f.array("initial_pose"),
        initial_cov=f.array("initial_cov"),
        sensor_offset=f.array("sensor_offset"),
        truth=truth,
        meta={**meta, "source": meta.get("source", src)},
    )


def save_estimate(est: Estimate, path: str | Path) -> Path:
    """Write ``est`` to one ``.npz``; returns the path written."""
    ids, xy = _landmarks_to_arrays(est.landmarks, (2,))
    cov_ids, covs = _landmarks_to_arrays(est.landmark_covariances, (2, 2))
    arrays: dict[str, Any] = {
        "format": np.array(ESTIMATE_FORMAT),
        "method": np.array(est.method),
        "times": est.times,
        "poses": est.poses,
        "landmark_ids": ids,
        "landmarks": xy,
        "landmark_cov_ids": cov_ids,
        "landmark_covariances": covs,
        "params": np.array(json.dumps(dict(est.params))),
        "seed": np.array(-1 if est.seed is None else est.seed, dtype=np.int64),
    }
    for key in ("pose_covariances", "online_poses", "online_pose_covariances", "step_seconds"):
        value = getattr(est, key)
        if value is not None:
            arrays[key] = value
    return _write_npz(path, arrays)


def load_estimate(path: str | Path) -> Estimate:
    """Read a ``.npz`` written by :func:`save_estimate`."""
    f = _NpzReader(path, ESTIMATE_FORMAT)
    seed = int(f.array("seed"))
    ids, xy = f.array("landmark_ids"), f.array("landmarks")
    cov_ids, covs = f.array("landmark_cov_ids"), f.array("landmark_covariances")
    if len(ids) != len(xy) or len(cov_ids) != len(covs):
        raise DatasetError(f"{f.path}: landmark ids and values differ in length")
    return Estimate(
        times=f.array("times"),
        poses=f.array("poses"),
        method=f.text("method"),
        pose_covariances=f.optional("pose_covariances"),
        landmarks=dict(zip(ids.tolist(), xy, strict=True)),
        landmark_covariances=dict(zip(cov_ids.tolist(), covs, strict=True)),
        online_poses=f.optional("online_poses"),
        online_pose_covariances=f.optional("online_pose_covariances"),
        step_seconds=f.optional("step_seconds"),
        params=f.json("params"),
        seed=None if seed < 0 else seed,
    )


def write_tum(path: str | Path, times: ArrayLike, poses: ArrayLike) -> Path:
    """Write planar poses ``(N, 3)`` at ``times`` as a TUM trajectory (z = 0, yaw quaternion)."""
    t = np.asarray(times, dtype=float)
    p = np.asarray(poses, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(t) != len(p):
        raise DatasetError(f"write_tum: need times (N,) and poses (N, 3), got {t.shape}, {p.shape}")
    half = 0.5 * p[:, 2]
    zeros = np.zeros(len(p))
    rows = np.column_stack([t, p[:, 0], p[:, 1], zeros, zeros, zeros, np.sin(half), np.cos(half)])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, rows, fmt="%.9f", header="timestamp tx ty tz qx qy qz qw", comments="# ")
    return path


def read_tum(path: str | Path) -> tuple[Any, Any]:
    """Read a TUM trajectory as ``(times (N,), planar poses (N, 3))`` (yaw from the quaternion)."""
    try:
        rows = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a readable TUM trajectory ({exc})") from None
    if rows.shape[1] != 8:
        raise DatasetError(f"{path}: TUM rows need 8 columns, found {rows.shape[1]}")
    qx, qy, qz, qw = rows[:, 4:8].T
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2))
    return rows[:, 0], np.column_stack([rows[:, 1], rows[:, 2], yaw])

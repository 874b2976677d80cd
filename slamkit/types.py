"""The data flowing between every part of slamkit: :class:`Log`, :class:`Truth`, :class:`Estimate`.

Conventions (one for the whole project):

- A pose is ``(x, y, theta)`` [m, m, rad]; pose ``k`` is the robot at ``times[k]``.
- ``controls[k]`` is applied over ``[times[k], times[k+1]]`` and read by the motion model named in
  :class:`MotionSpec`.
- **Q is the control (process) noise covariance, R the measurement noise covariance**, as in
  Kim et al. 2008 (UFastSLAM), the Hf SLAM paper and Bailey's simulator. (Thrun's
  *Probabilistic Robotics*, PythonRobotics and filterpy swap the letters; slamkit does not.)
- A measurement is one row: pose index, landmark id (``-1`` when association is unknown), range,
  bearing (NaN for a range-only measurement), and the time it was taken; optionally a
  *descriptor*, one scalar the sensor measures of the landmark itself (Victoria Park: the trunk's
  diameter [m]), NaN where a row has none, which association can use as a cue.

Every container validates itself on construction and raises :class:`~slamkit.DatasetError` naming
the source, the field and the first offending row. Arrays are copied and made read-only.

A Log or an Estimate is one ``.npz`` (:func:`save_log`, :func:`load_log`, :func:`save_estimate`,
:func:`load_estimate`): plain numeric arrays, one JSON string per mapping (``meta``, ``motion``,
``params``) and a ``format`` tag, read with ``allow_pickle=False`` (:mod:`slamkit.npz`); a
missing key or a field of the wrong shape raises a DatasetError naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import DatasetError
from slamkit.fields import (
    check_array,
    check_covariance,
    check_increasing,
    field_error,
    json_safe,
    landmark_map,
)
from slamkit.npz import NpzReader, landmarks_to_arrays, write_npz

T = TypeVar("T")

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

MotionKind = Literal["odometry", "velocity", "ackermann"]
MOTION_KINDS: tuple[str, ...] = get_args(MotionKind)
#: Number of control components each motion model reads.
CONTROL_DIM: dict[str, int] = {"odometry": 3, "velocity": 2, "ackermann": 2}

LOG_FORMAT = "slamkit-log-1"
ESTIMATE_FORMAT = "slamkit-estimate-1"

__all__ = [
    "CONTROL_DIM",
    "MOTION_KINDS",
    "Estimate",
    "Log",
    "Measurements",
    "MotionKind",
    "MotionSpec",
    "Truth",
    "hide_associations",
    "load_estimate",
    "load_log",
    "save_estimate",
    "save_log",
]


# --------------------------------------------------------------------------------------------
# the containers


@dataclass(frozen=True)
class MotionSpec:
    """Which motion model reads the controls, and its fixed parameters.

    ``odometry``: body-frame increments ``(dx, dy, dθ)`` per step.
    ``velocity``: unicycle ``(v, ω)`` held over the step.
    ``ackermann``: car ``(v, α)`` (speed, steering angle) with ``wheelbase`` L and, for the
    encoder and sensor geometry of the Hf SLAM paper, eqs. 60-61, ``H`` (encoder offset from the
    centre line; ``0`` means the speed is already the rear-axle centre's).
    """

    kind: MotionKind
    params: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in MOTION_KINDS:
            raise DatasetError(f"motion: unknown motion model {self.kind!r}; known: {MOTION_KINDS}")
        params = {str(k): float(v) for k, v in dict(self.params).items()}
        if self.kind == "ackermann" and params.get("wheelbase", 0.0) <= 0:
            raise DatasetError("motion: the ackermann model needs a positive 'wheelbase' parameter")
        object.__setattr__(self, "params", params)

    @property
    def control_dim(self) -> int:
        return CONTROL_DIM[self.kind]


@dataclass(frozen=True, eq=False)
class Measurements:
    """Landmark measurements, one row each (see the module docstring)."""

    pose_index: IntArray
    landmark_id: IntArray
    range: FloatArray
    bearing: FloatArray
    time: FloatArray
    source: str = "measurements"
    descriptor: FloatArray | None = None

    def __post_init__(self) -> None:
        s = self.source
        pi = check_array(s, "pose_index", self.pose_index, (None,), np.int64)
        m = len(pi)
        lid = check_array(s, "landmark_id", self.landmark_id, (m,), np.int64)
        rng = check_array(s, "range", self.range, (m,))
        brg = check_array(s, "bearing", self.bearing, (m,), allow_nan=True)
        t = check_array(s, "time", self.time, (m,))
        if (rng < 0).any():
            row = int(np.argmax(rng < 0))
            raise field_error(s, f"field 'range' is negative in row {row}: {rng[row]}")
        if (lid < -1).any():
            row = int(np.argmax(lid < -1))
            raise field_error(
                s, f"field 'landmark_id' must be ≥ -1 (−1 = unknown); row {row}: {lid[row]}"
            )
        if (pi < 0).any():
            row = int(np.argmax(pi < 0))
            raise field_error(s, f"field 'pose_index' is negative in row {row}: {pi[row]}")
        if m > 1 and (np.diff(pi) < 0).any():
            row = int(np.argmax(np.diff(pi) < 0)) + 1
            raise field_error(s, f"measurements must be sorted by pose index; row {row} goes back")
        for name, arr in [
            ("pose_index", pi),
            ("landmark_id", lid),
            ("range", rng),
            ("bearing", brg),
            ("time", t),
        ]:
            object.__setattr__(self, name, arr)
        if self.descriptor is not None:
            d = check_array(s, "descriptor", self.descriptor, (m,), allow_nan=True)
            object.__setattr__(self, "descriptor", d)

    def __len__(self) -> int:
        return len(self.pose_index)

    @classmethod
    def empty(cls) -> Measurements:
        z = np.zeros(0)
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), z, z, z)

    @property
    def range_only(self) -> FloatArray:
        """Boolean mask of the range-only rows (bearing NaN)."""
        return np.isnan(self.bearing)

    @property
    def landmark_ids(self) -> list[int]:
        """Sorted distinct known landmark ids."""
        return sorted(int(i) for i in np.unique(self.landmark_id) if i >= 0)

    def at_pose(self, k: int) -> slice:
        """Slice of the rows taken at pose ``k`` (rows are sorted by pose index)."""
        lo = int(np.searchsorted(self.pose_index, k, side="left"))
        hi = int(np.searchsorted(self.pose_index, k, side="right"))
        return slice(lo, hi)

    def select(self, mask: ArrayLike) -> Measurements:
        """The rows where ``mask`` is true (or the rows indexed by ``mask``)."""
        idx = np.asarray(mask)
        return Measurements(
            self.pose_index[idx],
            self.landmark_id[idx],
            self.range[idx],
            self.bearing[idx],
            self.time[idx],
            self.source,
            None if self.descriptor is None else self.descriptor[idx],
        )


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground truth: poses at ``times`` (heading NaN where only positions are known, e.g. GPS;
    a whole row NaN where nothing is known), landmark positions by id, and optionally the true
    landmark id of every measurement row (``association``, aligned with ``Log.measurements``), for
    scoring data association when the measurements' own ids are hidden (−1)."""

    times: FloatArray
    poses: FloatArray
    landmarks: Mapping[int, FloatArray] = field(default_factory=dict)
    source: str = "truth"
    association: IntArray | None = None

    def __post_init__(self) -> None:
        s = self.source
        t = check_array(s, "truth.times", self.times, (None,))
        p = check_array(s, "truth.poses", self.poses, (len(t), 3), allow_nan=True)
        check_increasing(s, "truth.times", t)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "poses", p)
        object.__setattr__(
            self, "landmarks", landmark_map(s, "truth.landmarks", self.landmarks, (2,))
        )
        if self.association is not None:
            assoc = check_array(s, "truth.association", self.association, (None,), np.int64)
            object.__setattr__(self, "association", assoc)

    @property
    def has_headings(self) -> bool:
        """True when at least one true heading is known."""
        return bool(np.isfinite(self.poses[:, 2]).any())

    @property
    def known(self) -> NDArray[np.bool_]:
        """Rows whose position is known."""
        return np.asarray(np.isfinite(self.poses[:, :2]).all(axis=1))


@dataclass(frozen=True, eq=False)
class Log:
    """One run, independent of where it came from.

    Parameters
    ----------
    name : str
        Short name (``"plaza1"``, ``"sim-floor"``); used in messages and file names.
    times : (K+1,) array
        Pose timestamps [s], strictly increasing.
    controls : (K, c) array
        Controls applied over ``[times[k], times[k+1]]``.
    motion : MotionSpec
        The motion model reading ``controls``.
    control_cov : (c, c) or (K, c, c) array
        Q, the covariance of the control noise (per step if 3-D).
    measurements : Measurements
    meas_cov : (2, 2) or (M, 2, 2) array
        R, the covariance of ``(range, bearing)``; range-only rows use ``R[0, 0]``.
    initial_pose : (3,) array
        The pose every estimator is anchored at (the prior's mean).
    initial_cov : (3, 3) array
        The prior's covariance.
    sensor_offset : (3,) array
        Pose of the range/bearing sensor in the body frame.
    range_scale : float
        The sensor's range model ``r = range_scale · d + n`` (1: ideal). A calibration the
        dataset states (the CMU Plaza radios read ~7 % long); every method's range model reads
        it where the method's own ``range_scale`` option is unset, and ``R[0, 0]`` is the
        variance about the scaled range.
    truth : Truth, optional
    meta : mapping
        JSON-serialisable facts a converter learned (source file, units, corrections applied).
    """

    name: str
    times: FloatArray
    controls: FloatArray
    motion: MotionSpec
    control_cov: FloatArray
    measurements: Measurements
    meas_cov: FloatArray
    initial_pose: FloatArray
    initial_cov: FloatArray
    sensor_offset: FloatArray = field(default_factory=lambda: np.zeros(3))
    truth: Truth | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)
    range_scale: float = 1.0

    def __post_init__(self) -> None:
        s = str(self.meta.get("source", self.name)) if isinstance(self.meta, Mapping) else self.name
        if not isinstance(self.motion, MotionSpec):
            raise field_error(
                s, f"field 'motion' must be a MotionSpec, got {type(self.motion).__name__}"
            )
        t = check_array(s, "times", self.times, (None,))
        if len(t) < 1:
            raise field_error(s, "field 'times' is empty: a log needs at least one pose")
        check_increasing(s, "times", t)
        k = len(t) - 1
        c = self.motion.control_dim
        controls = self.controls if np.size(self.controls) else np.zeros((0, c))
        u = check_array(s, "controls", controls, (k, c))
        Q = check_covariance(s, "control_cov", self.control_cov, c, k)
        meas = self.measurements
        if not isinstance(meas, Measurements):
            raise field_error(s, "field 'measurements' must be a Measurements")
        if len(meas) and meas.pose_index.max() > k:
            row = int(np.argmax(meas.pose_index > k))
            raise field_error(
                s,
                f"measurement row {row} refers to pose {meas.pose_index[row]} but the log has "
                f"poses 0..{k}",
            )
        R = check_covariance(s, "meas_cov", self.meas_cov, 2, len(meas))
        x0 = check_array(s, "initial_pose", self.initial_pose, (3,))
        P0 = check_covariance(s, "initial_cov", self.initial_cov, 3, None)
        off = check_array(s, "sensor_offset", self.sensor_offset, (3,))
        scale = self.range_scale
        if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
            raise field_error(s, f"field 'range_scale' must be positive and finite, got {scale!r}")
        object.__setattr__(self, "range_scale", float(scale))
        if self.truth is not None and not isinstance(self.truth, Truth):
            raise field_error(s, "field 'truth' must be a Truth or None")
        assoc = None if self.truth is None else self.truth.association
        if assoc is not None and len(assoc) != len(meas):
            raise field_error(
                s,
                f"field 'truth.association' has {len(assoc)} rows but there are {len(meas)} "
                "measurements",
            )
        checked = {
            "times": t,
            "controls": u,
            "control_cov": Q,
            "meas_cov": R,
            "initial_pose": x0,
            "initial_cov": P0,
            "sensor_offset": off,
        }
        for name, val in checked.items():
            object.__setattr__(self, name, val)
        object.__setattr__(self, "meta", json_safe(s, "meta", self.meta))

    # ------------------------------------------------------------------ conveniences

    @property
    def num_poses(self) -> int:
        return len(self.times)

    @property
    def num_steps(self) -> int:
        return len(self.times) - 1

    @property
    def dt(self) -> FloatArray:
        """Step durations ``times[k+1] - times[k]`` (K,)."""
        return np.diff(self.times)

    @property
    def range_only(self) -> bool:
        """True when every measurement is range-only."""
        return bool(len(self.measurements) == 0 or self.measurements.range_only.all())

    def Q(self, k: int) -> FloatArray:
        """Control noise covariance of step ``k``."""
        return self.control_cov if self.control_cov.ndim == 2 else self.control_cov[k]

    def R(self, row: int | slice | None = None) -> FloatArray:
        """Measurement noise covariance of a row (or rows) of :attr:`measurements`."""
        if self.meas_cov.ndim == 2:
            return self.meas_cov
        return self.meas_cov if row is None else self.meas_cov[row]

    def replace(self, **changes: Any) -> Log:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def select_measurements(self, mask: ArrayLike) -> Log:
        """The log with only the measurement rows under ``mask`` (a boolean mask or row
        indices), their per-row R and their true ids with them; poses and controls unchanged."""
        idx = np.asarray(mask)
        cov = self.meas_cov if self.meas_cov.ndim == 2 else self.meas_cov[idx]
        truth = self.truth
        if truth is not None and truth.association is not None:
            truth = dataclasses.replace(truth, association=truth.association[idx])
        return self.replace(measurements=self.measurements.select(idx), meas_cov=cov, truth=truth)

    def save(self, path: str | Path) -> Path:
        """Write to one ``.npz`` (no pickles); see :func:`save_log`."""
        return save_log(self, path)

    @staticmethod
    def load(path: str | Path) -> Log:
        """Read a ``.npz`` written by :meth:`save`."""
        return load_log(path)


def hide_associations(log: Log) -> Log:
    """The Log with every landmark id set to −1 and the true ids kept in ``truth.association``
    (a Log without truth gets one holding only them), for running and scoring an estimator with
    unknown association; ``meta['associations_hidden']`` says so."""
    meas = log.measurements
    truth = log.truth
    true_ids = meas.landmark_id.copy()
    if truth is None:
        truth = Truth(np.zeros(0), np.zeros((0, 3)), source=log.name, association=true_ids)
    elif truth.association is None:
        truth = dataclasses.replace(truth, association=true_ids)
    hidden = dataclasses.replace(meas, landmark_id=np.full(len(meas), -1, np.int64))
    meta = {**log.meta, "associations_hidden": True}
    return log.replace(measurements=hidden, truth=truth, meta=meta)


@dataclass(frozen=True, eq=False)
class Estimate:
    """What every method returns.

    ``online_poses[k]`` is the estimate of pose k available at time k from data up to k: equal to
    ``poses`` for a filter, the estimate right after the update at k for iSAM2, ``None`` for batch
    SAM. ``online_pose_covariances[k]`` is its world-frame ``(x, y, θ)`` covariance as known at
    time k (a filter's ``pose_covariances``; NaN rows where the estimator computed none).
    ``step_seconds[k]`` is the wall time spent on step k. ``provenance`` says which data the
    estimate came from (the dataset, its loader options and seed, a fingerprint of the Log's
    arrays; :mod:`slamkit.provenance`), ``None`` where unknown.
    """

    times: FloatArray
    poses: FloatArray
    method: str
    pose_covariances: FloatArray | None = None
    landmarks: Mapping[int, FloatArray] = field(default_factory=dict)
    landmark_covariances: Mapping[int, FloatArray] = field(default_factory=dict)
    online_poses: FloatArray | None = None
    step_seconds: FloatArray | None = None
    params: Mapping[str, Any] = field(default_factory=dict)
    seed: int | None = None
    online_pose_covariances: FloatArray | None = None
    provenance: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        s = f"estimate of {self.method}"
        t = check_array(s, "times", self.times, (None,))
        check_increasing(s, "times", t)
        n = len(t)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "poses", check_array(s, "poses", self.poses, (n, 3)))
        if self.pose_covariances is not None:
            cov = check_array(
                s, "pose_covariances", self.pose_covariances, (n, 3, 3), allow_nan=True
            )
            object.__setattr__(self, "pose_covariances", cov)
        if self.online_poses is not None:
            object.__setattr__(
                self, "online_poses", check_array(s, "online_poses", self.online_poses, (n, 3))
            )
        if self.online_pose_covariances is not None:
            if self.online_poses is None:
                raise DatasetError(f"{s}: online_pose_covariances given without online_poses")
            oc = check_array(
                s,
                "online_pose_covariances",
                self.online_pose_covariances,
                (n, 3, 3),
                allow_nan=True,
            )
            object.__setattr__(self, "online_pose_covariances", oc)
        if self.step_seconds is not None:
            secs = check_array(s, "step_seconds", self.step_seconds, (max(n - 1, 0),))
            object.__setattr__(self, "step_seconds", secs)
        object.__setattr__(self, "landmarks", landmark_map(s, "landmarks", self.landmarks, (2,)))
        covs = landmark_map(s, "landmark_covariances", self.landmark_covariances, (2, 2))
        object.__setattr__(self, "landmark_covariances", covs)
        object.__setattr__(self, "params", json_safe(s, "params", self.params))
        if self.seed is not None:
            object.__setattr__(self, "seed", int(self.seed))
        if self.provenance is not None:
            object.__setattr__(self, "provenance", json_safe(s, "provenance", self.provenance))

    @property
    def runtime_s(self) -> float | None:
        """Total wall time of the steps, when recorded."""
        return None if self.step_seconds is None else float(self.step_seconds.sum())

    def save(self, path: str | Path) -> Path:
        """Write to one ``.npz`` (no pickles); see :func:`save_estimate`."""
        return save_estimate(self, path)

    @staticmethod
    def load(path: str | Path) -> Estimate:
        """Read a ``.npz`` written by :meth:`save`."""
        return load_estimate(path)


# --------------------------------------------------------------------------------------------
# files: one .npz per Log or Estimate (plain arrays and JSON strings, a format tag, no pickles)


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
    if log.range_scale != 1.0:
        arrays["range_scale"] = np.array(log.range_scale)
    if m.descriptor is not None:
        arrays["meas_descriptor"] = m.descriptor
    if log.truth is not None:
        ids, xy = landmarks_to_arrays(log.truth.landmarks, (2,))
        arrays.update(
            truth_times=log.truth.times,
            truth_poses=log.truth.poses,
            truth_landmark_ids=ids,
            truth_landmarks=xy,
        )
        if log.truth.association is not None:
            arrays["truth_association"] = log.truth.association
    return write_npz(path, arrays)


def _from_file(path: str | Path, fmt: str, read: Callable[[NpzReader], T]) -> T:
    """``read`` the fields of the ``.npz`` at ``path`` (format tag ``fmt``), every failure one
    :class:`DatasetError` naming the file: a damaged container (:class:`NpzReader`), a field
    the object's own checks refuse (their message names the data the file says it holds; the
    file's path goes in front), or a field of the wrong kind for the reader itself (a 0-d
    array where ids are listed, text where a number is stored)."""
    f = NpzReader(path, fmt)
    try:
        return read(f)
    except DatasetError as exc:
        if str(f.path) in str(exc):
            raise
        raise DatasetError(f"{f.path}: {exc}") from None
    except (TypeError, ValueError, IndexError, KeyError, OverflowError, AttributeError) as exc:
        raise DatasetError(f"{f.path}: malformed field ({exc})") from None


def load_log(path: str | Path) -> Log:
    """Read a ``.npz`` written by :func:`save_log`; every field is validated again, and every
    failure is one :class:`DatasetError` naming the file."""
    return _from_file(path, LOG_FORMAT, _read_log)


def _read_log(f: NpzReader) -> Log:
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
        f.array("meas_pose_index"),
        f.array("meas_landmark_id"),
        f.array("meas_range"),
        f.array("meas_bearing"),
        f.array("meas_time"),
        source=src,
        descriptor=f.optional("meas_descriptor"),
    )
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
        range_scale=float(scale) if (scale := f.optional("range_scale")) is not None else 1.0,
    )


def save_estimate(est: Estimate, path: str | Path) -> Path:
    """Write ``est`` to one ``.npz``; returns the path written."""
    ids, xy = landmarks_to_arrays(est.landmarks, (2,))
    cov_ids, covs = landmarks_to_arrays(est.landmark_covariances, (2, 2))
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
    if est.provenance is not None:
        arrays["provenance"] = np.array(json.dumps(dict(est.provenance)))
    for key in ("pose_covariances", "online_poses", "online_pose_covariances", "step_seconds"):
        value = getattr(est, key)
        if value is not None:
            arrays[key] = value
    return write_npz(path, arrays)


def load_estimate(path: str | Path) -> Estimate:
    """Read a ``.npz`` written by :func:`save_estimate`; every failure is one
    :class:`DatasetError` naming the file."""
    return _from_file(path, ESTIMATE_FORMAT, _read_estimate)


def _read_estimate(f: NpzReader) -> Estimate:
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
        provenance=f.json("provenance") if "provenance" in f else None,
    )

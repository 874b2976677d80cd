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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import DatasetError
from slamkit.npz import NpzReader, landmarks_to_arrays, write_npz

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
# validation helpers


def _fail(source: str, what: str) -> DatasetError:
    return DatasetError(f"{source}: {what}")


def _array(
    source: str,
    name: str,
    value: ArrayLike,
    shape: tuple[int | None, ...],
    dtype: type = np.float64,
    *,
    allow_nan: bool = False,
) -> NDArray[Any]:
    """Copy ``value`` into a read-only array of ``dtype`` and check its shape and finiteness.

    ``None`` in ``shape`` matches any length.
    """
    try:
        arr: NDArray[Any] = np.array(value, dtype=dtype, copy=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise _fail(source, f"field '{name}' is not a numeric array ({exc})") from None
    mismatch = arr.ndim != len(shape) or any(
        s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)
    )
    if mismatch:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise _fail(source, f"field '{name}' has shape {arr.shape}, expected {want}")
    if arr.dtype.kind == "f":
        bad = ~np.isfinite(arr) if not allow_nan else np.isinf(arr)
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise _fail(source, f"field '{name}' has a non-finite value in row {row}: {arr[row]}")
    arr.flags.writeable = False
    return arr


def _increasing(source: str, name: str, t: FloatArray) -> None:
    d = np.diff(t)
    if (d <= 0).any():
        row = int(np.argmax(d <= 0)) + 1
        raise _fail(
            source,
            f"field '{name}' must be strictly increasing; row {row} has t={t[row]!r} "
            f"after t={t[row - 1]!r}",
        )


def _covariance(source: str, name: str, value: ArrayLike, n: int, count: int | None) -> FloatArray:
    """A covariance ``(n, n)`` or a stack ``(count, n, n)``, symmetric positive semi-definite."""
    arr = np.asarray(value, dtype=float)
    shape: tuple[int | None, ...] = (n, n) if arr.ndim == 2 else (count, n, n)
    arr = _array(source, name, arr, shape)
    stack = arr.reshape(-1, n, n)
    asym = np.abs(stack - np.swapaxes(stack, -1, -2)).max(axis=(-1, -2))
    scale = np.abs(stack).max(axis=(-1, -2)) + 1e-300
    if (asym > 1e-9 * scale).any():
        row = int(np.argmax(asym > 1e-9 * scale))
        raise _fail(source, f"field '{name}' is not symmetric (row {row})")
    eig_min = np.linalg.eigvalsh(stack).min(axis=-1)
    if (eig_min < -1e-9 * scale).any():
        row = int(np.argmax(eig_min < -1e-9 * scale))
        raise _fail(source, f"field '{name}' is not positive semi-definite (row {row})")
    return arr


def _json_safe(source: str, name: str, value: Mapping[str, Any]) -> dict[str, Any]:
    try:
        out: dict[str, Any] = json.loads(json.dumps(dict(value)))
    except (TypeError, ValueError) as exc:
        raise _fail(source, f"field '{name}' must be JSON-serialisable ({exc})") from None
    return out


def _landmark_map(
    source: str, name: str, value: Mapping[int, ArrayLike], shape: tuple[int, ...]
) -> dict[int, Any]:
    """Landmark id → read-only array of ``shape``, sorted by id."""
    out = {int(key): _array(source, f"{name}[{key}]", v, shape) for key, v in value.items()}
    return dict(sorted(out.items()))


# --------------------------------------------------------------------------------------------
# the containers


@dataclass(frozen=True)
class MotionSpec:
    """Which motion model reads the controls, and its fixed parameters.

    ``odometry``: body-frame increments ``(dx, dy, dθ)`` per step.
    ``velocity``: unicycle ``(v, ω)`` held over the step.
    ``ackermann``: car ``(v, α)`` (speed, steering angle) with ``wheelbase`` L and, for the
    encoder and sensor geometry of seed 000 eqs. 60-61, ``H`` (encoder offset from the centre
    line; ``0`` means the speed is already the rear-axle centre's).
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
        pi = _array(s, "pose_index", self.pose_index, (None,), np.int64)
        m = len(pi)
        lid = _array(s, "landmark_id", self.landmark_id, (m,), np.int64)
        rng = _array(s, "range", self.range, (m,))
        brg = _array(s, "bearing", self.bearing, (m,), allow_nan=True)
        t = _array(s, "time", self.time, (m,))
        if (rng < 0).any():
            row = int(np.argmax(rng < 0))
            raise _fail(s, f"field 'range' is negative in row {row}: {rng[row]}")
        if (lid < -1).any():
            row = int(np.argmax(lid < -1))
            raise _fail(
                s, f"field 'landmark_id' must be ≥ -1 (−1 = unknown); row {row}: {lid[row]}"
            )
        if (pi < 0).any():
            row = int(np.argmax(pi < 0))
            raise _fail(s, f"field 'pose_index' is negative in row {row}: {pi[row]}")
        if m > 1 and (np.diff(pi) < 0).any():
            row = int(np.argmax(np.diff(pi) < 0)) + 1
            raise _fail(s, f"measurements must be sorted by pose index; row {row} goes back")
        for name, arr in [("pose_index", pi), ("landmark_id", lid), ("range", rng),
                          ("bearing", brg), ("time", t)]:  # fmt: skip
            object.__setattr__(self, name, arr)
        if self.descriptor is not None:
            d = _array(s, "descriptor", self.descriptor, (m,), allow_nan=True)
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
            self.pose_index[idx], self.landmark_id[idx], self.range[idx], self.bearing[idx],
            self.time[idx], self.source,
            None if self.descriptor is None else self.descriptor[idx],
        )  # fmt: skip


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
        t = _array(s, "truth.times", self.times, (None,))
        p = _array(s, "truth.poses", self.poses, (len(t), 3), allow_nan=True)
        _increasing(s, "truth.times", t)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "poses", p)
        object.__setattr__(
            self, "landmarks", _landmark_map(s, "truth.landmarks", self.landmarks, (2,))
        )
        if self.association is not None:
            assoc = _array(s, "truth.association", self.association, (None,), np.int64)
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

    def __post_init__(self) -> None:
        s = str(self.meta.get("source", self.name)) if isinstance(self.meta, Mapping) else self.name
        if not isinstance(self.motion, MotionSpec):
            raise _fail(s, f"field 'motion' must be a MotionSpec, got {type(self.motion).__name__}")
        t = _array(s, "times", self.times, (None,))
        if len(t) < 1:
            raise _fail(s, "field 'times' is empty: a log needs at least one pose")
        _increasing(s, "times", t)
        k = len(t) - 1
        c = self.motion.control_dim
        controls = self.controls if np.size(self.controls) else np.zeros((0, c))
        u = _array(s, "controls", controls, (k, c))
        Q = _covariance(s, "control_cov", self.control_cov, c, k)
        meas = self.measurements
        if not isinstance(meas, Measurements):
            raise _fail(s, "field 'measurements' must be a Measurements")
        if len(meas) and meas.pose_index.max() > k:
            row = int(np.argmax(meas.pose_index > k))
            raise _fail(
                s, f"measurement row {row} refers to pose {meas.pose_index[row]} but the log has "
                f"poses 0..{k}",
            )  # fmt: skip
        R = _covariance(s, "meas_cov", self.meas_cov, 2, len(meas))
        x0 = _array(s, "initial_pose", self.initial_pose, (3,))
        P0 = _covariance(s, "initial_cov", self.initial_cov, 3, None)
        off = _array(s, "sensor_offset", self.sensor_offset, (3,))
        if self.truth is not None and not isinstance(self.truth, Truth):
            raise _fail(s, "field 'truth' must be a Truth or None")
        assoc = None if self.truth is None else self.truth.association
        if assoc is not None and len(assoc) != len(meas):
            raise _fail(
                s, f"field 'truth.association' has {len(assoc)} rows but there are {len(meas)} "
                "measurements",
            )  # fmt: skip
        checked = {"times": t, "controls": u, "control_cov": Q, "meas_cov": R,
                   "initial_pose": x0, "initial_cov": P0, "sensor_offset": off}  # fmt: skip
        for name, val in checked.items():
            object.__setattr__(self, name, val)
        object.__setattr__(self, "meta", _json_safe(s, "meta", self.meta))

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
        t = _array(s, "times", self.times, (None,))
        _increasing(s, "times", t)
        n = len(t)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "poses", _array(s, "poses", self.poses, (n, 3)))
        if self.pose_covariances is not None:
            cov = _array(s, "pose_covariances", self.pose_covariances, (n, 3, 3), allow_nan=True)
            object.__setattr__(self, "pose_covariances", cov)
        if self.online_poses is not None:
            object.__setattr__(
                self, "online_poses", _array(s, "online_poses", self.online_poses, (n, 3))
            )
        if self.online_pose_covariances is not None:
            if self.online_poses is None:
                raise DatasetError(f"{s}: online_pose_covariances given without online_poses")
            oc = _array(
                s,
                "online_pose_covariances",
                self.online_pose_covariances,
                (n, 3, 3),
                allow_nan=True,
            )
            object.__setattr__(self, "online_pose_covariances", oc)
        if self.step_seconds is not None:
            secs = _array(s, "step_seconds", self.step_seconds, (max(n - 1, 0),))
            object.__setattr__(self, "step_seconds", secs)
        object.__setattr__(self, "landmarks", _landmark_map(s, "landmarks", self.landmarks, (2,)))
        covs = _landmark_map(s, "landmark_covariances", self.landmark_covariances, (2, 2))
        object.__setattr__(self, "landmark_covariances", covs)
        object.__setattr__(self, "params", _json_safe(s, "params", self.params))
        if self.seed is not None:
            object.__setattr__(self, "seed", int(self.seed))
        if self.provenance is not None:
            object.__setattr__(self, "provenance", _json_safe(s, "provenance", self.provenance))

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


def load_log(path: str | Path) -> Log:
    """Read a ``.npz`` written by :func:`save_log`; every field is validated again."""
    f = NpzReader(path, LOG_FORMAT)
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
    """Read a ``.npz`` written by :func:`save_estimate`."""
    f = NpzReader(path, ESTIMATE_FORMAT)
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

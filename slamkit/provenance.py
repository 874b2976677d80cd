"""Which data an estimate came from: the dataset, its loader options and seed, and a fingerprint
of the Log's arrays.

:func:`slamkit.datasets.load` records the first three in ``log.meta["provenance"]``;
:func:`slamkit.experiments.methods.run_method`, which every registered method runs through,
copies them into ``Estimate.provenance`` with :func:`log_fingerprint` of the Log it ran on. The
fingerprint is a sha256 of the arrays a method reads and the evaluator scores against: times,
controls, their covariance, the measurements (pose index, range, bearing, time, descriptor) and
theirs, the prior, the sensor offset, and the truth (poses, times, landmarks). Landmark ids are
left out, so a run on a copy with its ids hidden (``hide_associations``) is a run on the same
data. The bytes hashed are the arrays' own (dtype and shape included), so the fingerprint is the
same after ``Log.save``/``Log.load`` and in another process.

:func:`check_estimate_matches` is what ``slamkit evaluate`` asks before scoring a saved estimate
against a dataset's truth: an estimate of other data is refused with one line naming both.
"""

from __future__ import annotations

import hashlib
import weakref
from collections.abc import Mapping
from typing import Any

import numpy as np

from slamkit.errors import EvaluationError
from slamkit.types import Estimate, Log

__all__ = [
    "FINGERPRINT_VERSION",
    "check_estimate_matches",
    "estimate_provenance",
    "loaded_as",
    "log_fingerprint",
    "log_provenance",
]

#: Changes when what the fingerprint covers changes (a stored fingerprint of another version is
#: not compared).
FINGERPRINT_VERSION = 1

_CACHE: weakref.WeakKeyDictionary[Log, str] = weakref.WeakKeyDictionary()


def _update(h: Any, name: str, value: Any) -> None:
    h.update(name.encode("utf-8") + b"\0")
    if value is None:
        h.update(b"none\0")
        return
    a = np.ascontiguousarray(value)
    h.update(f"{a.dtype.str}{a.shape}\0".encode())
    h.update(a.tobytes())


def log_fingerprint(log: Log) -> str:
    """The sha256 (hex) of ``log``'s arrays (see the module doc); cached per Log object."""
    cached = _CACHE.get(log)
    if cached is not None:
        return cached
    h = hashlib.sha256(f"slamkit-log-fingerprint-{FINGERPRINT_VERSION}\0".encode())
    m = log.measurements
    for name, value in [
        ("times", log.times),
        ("controls", log.controls),
        ("control_cov", log.control_cov),
        ("pose_index", m.pose_index),
        ("range", m.range),
        ("bearing", m.bearing),
        ("time", m.time),
        ("descriptor", m.descriptor),
        ("meas_cov", log.meas_cov),
        ("initial_pose", log.initial_pose),
        ("initial_cov", log.initial_cov),
        ("sensor_offset", log.sensor_offset),
    ]:
        _update(h, name, value)
    h.update(log.motion.kind.encode() + repr(sorted(log.motion.params.items())).encode())
    truth = log.truth
    if truth is None:
        _update(h, "truth", None)
    else:
        _update(h, "truth.times", truth.times)
        _update(h, "truth.poses", truth.poses)
        ids = np.array(sorted(truth.landmarks), dtype=np.int64)
        xy = np.array([truth.landmarks[i] for i in ids.tolist()], dtype=float).reshape(-1, 2)
        _update(h, "truth.landmark_ids", ids)
        _update(h, "truth.landmarks", xy)
    digest = h.hexdigest()
    _CACHE[log] = digest
    return digest


def loaded_as(dataset: str, options: Mapping[str, str], seed: int | None) -> dict[str, Any]:
    """What :func:`slamkit.datasets.load` records in ``log.meta["provenance"]``."""
    return {"dataset": dataset, "options": dict(sorted(options.items())), "seed": seed}


def log_provenance(log: Log) -> dict[str, Any]:
    """``log``'s provenance: the dataset it was loaded as (its name when it was not loaded
    through the registry), the loader options, the seed, the steps kept (``head``) and the
    fingerprint."""
    given = log.meta.get("provenance")
    base = dict(given) if isinstance(given, Mapping) else loaded_as(log.name, {}, None)
    return {
        **base,
        "log": log.name,
        "steps": log.meta.get("head_steps"),
        "fingerprint": log_fingerprint(log),
        "fingerprint_version": FINGERPRINT_VERSION,
    }


def estimate_provenance(est: Estimate, log: Log) -> dict[str, Any]:
    """The provenance :func:`run_method` gives an estimate of ``log`` (``est``'s own wins)."""
    return {**log_provenance(log), **dict(est.provenance or {})}


def _describe(p: Mapping[str, Any]) -> str:
    text = str(p.get("dataset") or p.get("log") or "an unnamed log")
    opts = p.get("options") or {}
    if opts:
        text += " (" + ", ".join(f"{k}={v}" for k, v in opts.items()) + ")"
    if p.get("seed") is not None:
        text += f" seed {p['seed']}"
    if p.get("steps") is not None:
        text += f", first {p['steps']} steps"
    return text


def check_estimate_matches(est: Estimate, log: Log, *, force: bool = False) -> bool:
    """Whether ``est`` was computed on ``log``'s data (by fingerprint).

    Returns True when it was, False when that cannot be told (an estimate without provenance, or
    of another fingerprint version) or ``force`` lets a mismatch through.

    Raises
    ------
    EvaluationError
        When the fingerprints differ and ``force`` is false; one line naming both datasets.
    """
    p = est.provenance or {}
    if not p.get("fingerprint") or p.get("fingerprint_version") != FINGERPRINT_VERSION:
        return False
    if p["fingerprint"] == log_fingerprint(log):
        return True
    if force:
        return False
    raise EvaluationError(
        f"the estimate of {est.method} was made on {_describe(p)}, not on "
        f"{_describe(log_provenance(log))}: their data differ (pass force=True, or --force, "
        "to score it anyway)"
    )

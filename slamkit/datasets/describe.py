"""What ``slamkit datasets NAME`` and ``slamkit show`` say about a dataset and its Log: the
registry's facts, the Log's size, and its noise model (Q and R as the Log states them, with what
its ``meta`` records of where they come from)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.datasets.registry import DatasetInfo, find_data_file, get
from slamkit.errors import DataNotFoundError
from slamkit.types import Log

__all__ = ["DatasetDescription", "describe_dataset", "noise_model", "summarise_log"]

#: the control components each motion model reads, in order
CONTROL_NAMES = {
    "odometry": ("dx [m]", "dy [m]", "dθ [rad]"),
    "velocity": ("v [m/s]", "ω [rad/s]"),
    "ackermann": ("speed [m/s]", "steering [rad]"),
}
#: ``meta`` keys that say where a Log's noise comes from (or what the truth's was)
_NOISE_WORDS = ("noise", "sigma", "cov")


def summarise_log(log: Log) -> dict[str, Any]:
    """The facts ``slamkit show`` prints about a Log: its size, its motion model, how many rows
    lack a landmark id and, with truth, the truth's extent."""
    m = log.measurements
    out: dict[str, Any] = {
        "name": log.name,
        "poses": log.num_poses,
        "duration_s": float(log.times[-1] - log.times[0]),
        "motion": log.motion.kind,
        "measurements": len(m),
        "range_only": log.range_only,
        "landmarks_observed": len(m.landmark_ids),
        "unknown_association": int((m.landmark_id < 0).sum()),
    }
    if log.truth is not None:
        known = log.truth.known
        xy = log.truth.poses[known, :2]
        out["truth_rows"] = len(log.truth.times)
        out["truth_landmarks"] = len(log.truth.landmarks)
        out["truth_path_length_m"] = (
            float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0
        )
    return out


def _sigmas(cov: np.ndarray) -> str:
    """σ per component of a covariance, or of a stack of them (median and range then)."""
    sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1)).reshape(-1, cov.shape[-1])
    if len(sd) == 1 or np.all(sd == sd[0]):
        return ", ".join(f"{v:.4g}" for v in sd[0])
    med, lo, hi = np.median(sd, axis=0), sd.min(axis=0), sd.max(axis=0)
    return ", ".join(f"{m:.4g} ({a:.3g}..{b:.3g})" for m, a, b in zip(med, lo, hi, strict=True)) + (
        f" (median (range) over {len(sd)} rows)"
    )


def noise_model(log: Log) -> list[tuple[str, str]]:
    """The Log's noise model as ``(what, value)`` pairs: the σ of Q per control component, of R
    (range, bearing) and the range scale, then where each comes from (the loader's
    ``meta["noise_model"]`` provenance, or every ``meta`` entry that speaks of noise: the
    loader's defaults, the simulation's true noise, what the filter is told), and the dataset's
    own settings for its methods (``meta["method_defaults"]``) with theirs."""
    names = CONTROL_NAMES.get(log.motion.kind)
    q_dim = log.control_cov.shape[-1]
    what = ", ".join(names) if names is not None and len(names) == q_dim else f"{q_dim} components"
    out = [
        (f"Q: σ of {what}", _sigmas(log.control_cov)),
        ("R: σ of range [m], bearing [rad]", _sigmas(log.meas_cov)),
    ]
    if log.range_only:
        out[-1] = ("R: σ of range [m] (range-only)", _sigmas(log.meas_cov).split(",")[0])
    out.append(("range scale (r = s d)", f"{log.range_scale:.6g}"))
    model = log.meta.get("noise_model")
    if isinstance(model, dict):
        for key, value in model.items():
            if key != "provenance":
                out.append((f"noise_model.{key}", str(value)))
        for key, value in dict(model.get("provenance") or {}).items():
            out.append((f"provenance of {key}", str(value)))
    for key, value in log.meta.items():
        if key != "noise_model" and any(w in key for w in _NOISE_WORDS):
            out.append((f"meta.{key}", str(value)))
    settings = log.meta.get("method_defaults")
    if settings:
        out.append(
            ("dataset's method settings", ", ".join(f"{k}={v}" for k, v in settings.items()))
        )
        for key, value in dict(log.meta.get("method_defaults_provenance") or {}).items():
            out.append((f"provenance of {key}", str(value)))
    if len(out) == 3:
        out.append(("provenance", "not recorded in the Log's meta"))
    return out


@dataclass(frozen=True, eq=False)
class DatasetDescription:
    """A dataset as ``slamkit datasets NAME`` shows it: the registry's entry, whether its data is
    here (and why not), and, when it could be loaded, its Log's summary and noise model."""

    info: DatasetInfo
    available: bool
    why_not: str = ""
    summary: dict[str, Any] = field(default_factory=dict)
    noise: list[tuple[str, str]] = field(default_factory=list)


def describe_dataset(
    name: str,
    data_dir: str | Path | None = None,
    seed: int | None = None,
    options: Mapping[str, str] | None = None,
) -> DatasetDescription:
    """Describe the dataset ``name`` (a registered name or a Log file), loading it where its
    data is here to read its size and noise model.

    Raises
    ------
    DatasetError
        For an unknown name or a path without a Log.
    """
    info = get(name)
    if not info.available(data_dir):
        why = "its files are not here"
        if info.needs:
            try:
                for rel in info.needs:
                    find_data_file(rel, data_dir, dataset=info.name, how_to_get=info.how_to_get)
            except DataNotFoundError as exc:
                why = str(exc)
        return DatasetDescription(info, False, why)
    log = info.load(data_dir, seed, options)
    return DatasetDescription(info, True, "", summarise_log(log), noise_model(log))

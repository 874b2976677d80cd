"""Noise models a dataset states for its Log: control noise that grows with the distance
travelled, and the checks of a dataset's noise options.

A wheel odometer's error grows with the distance driven, not with the number of samples: at
Plaza's 5 Hz a robot that stands still for a minute must not diffuse. The per-step covariance
is ``Q_k = diag((σ d_k)² + σ_floor²)`` with ``σ`` per metre travelled, ``d_k`` the step's length
(``‖(Δx, Δy)‖`` of an odometry increment, ``|v| Δt`` for the velocity models) and a floor in
quadrature (the same rule as the smoothers' ``control_noise_unit="metre"``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import DatasetError

__all__ = [
    "DatasetNoise",
    "check_noise_option",
    "known_scale",
    "per_metre_control_cov",
    "step_lengths",
]


def check_noise_option(value: float | Sequence[float], option: str, where: str) -> None:
    """Refuse a dataset noise option (a σ, a scale, or a tuple of them) that is not positive and
    finite, in one line naming ``option`` and ``where`` it was given (a DatasetError)."""
    values = [value] if isinstance(value, (int, float)) else list(value)
    if not values or not all(
        isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in values
    ):
        raise DatasetError(f"{where}: {option} must be positive and finite, got {value!r}")


def step_lengths(controls: ArrayLike, motion_kind: str, dt: ArrayLike) -> NDArray[np.float64]:
    """The distance travelled in each step ``(K,)``: ``‖(Δx, Δy)‖`` of an odometry increment,
    ``|v| Δt`` for the velocity and Ackermann models (speed first)."""
    u = np.asarray(controls, dtype=float)
    if motion_kind == "odometry":
        return np.asarray(np.hypot(u[:, 0], u[:, 1]), dtype=float)
    return np.asarray(np.abs(u[:, 0]) * np.asarray(dt, dtype=float), dtype=float)


def per_metre_control_cov(
    controls: ArrayLike,
    motion_kind: str,
    dt: ArrayLike,
    sigmas: Sequence[float],
    floor_sigmas: Sequence[float] | None = None,
) -> NDArray[np.float64]:
    """``Q (K, c, c)``: ``Q_k = diag((σ d_k)² + σ_floor²)`` with ``σ`` = ``sigmas`` per metre
    travelled and ``d_k`` = :func:`step_lengths` (module docstring)."""
    sig = np.asarray(sigmas, dtype=float)
    floor = np.zeros(len(sig)) if floor_sigmas is None else np.asarray(floor_sigmas, dtype=float)
    d = step_lengths(controls, motion_kind, dt)
    var = (sig[None, :] * d[:, None]) ** 2 + floor[None, :] ** 2
    out: NDArray[np.float64] = var[:, :, None] * np.eye(len(sig))[None]
    return out


@dataclass(frozen=True)
class DatasetNoise:
    """The sensor and noise model a dataset states for its Log, with where it comes from.

    range_scale : float
        ``r = range_scale · d + n`` (:attr:`slamkit.types.Log.range_scale`).
    range_sigma : float
        σ of ``n``, the ranges' scatter about the scaled range [m] (the Log's ``R[0, 0]``).
    control_sigmas : tuple of float
        σ of each control component: per metre travelled when ``control_unit`` is
        ``"metre"`` (:func:`per_metre_control_cov`), else per step.
    control_floor_sigmas : tuple of float, optional
        The per-metre model's floor (``"metre"`` only).
    control_unit : {"step", "metre"}
    provenance : mapping
        What each value is and where it comes from (which run, which fit, how many samples,
        when), as ``slamkit datasets NAME`` and ``slamkit show`` print it; the Log keeps it in
        ``meta["noise_model"]``.
    """

    range_scale: float
    range_sigma: float
    control_sigmas: tuple[float, ...]
    control_floor_sigmas: tuple[float, ...] | None = None
    control_unit: Literal["step", "metre"] = "step"
    provenance: Mapping[str, str] = field(default_factory=dict)

    def check(self, where: str) -> None:
        """Refuse any option that is not positive and finite (one line naming it)."""
        check_noise_option(self.range_scale, "range_scale", where)
        check_noise_option(self.range_sigma, "range_sigma", where)
        check_noise_option(self.control_sigmas, "control_sigmas", where)
        if self.control_floor_sigmas is not None:
            check_noise_option(self.control_floor_sigmas, "control_floor_sigmas", where)
            if len(self.control_floor_sigmas) != len(self.control_sigmas):
                raise DatasetError(
                    f"{where}: control_floor_sigmas has {len(self.control_floor_sigmas)} values, "
                    f"control_sigmas {len(self.control_sigmas)}"
                )
        if self.control_unit not in ("step", "metre"):
            raise DatasetError(
                f"{where}: control_unit must be 'step' or 'metre', got {self.control_unit!r}"
            )

    def control_cov(
        self, controls: ArrayLike, motion_kind: str, dt: ArrayLike
    ) -> NDArray[np.float64]:
        """Q as the Log holds it: ``(c, c)`` per step, or ``(K, c, c)`` per metre travelled."""
        if self.control_unit == "step":
            return np.diag(np.square(np.asarray(self.control_sigmas, dtype=float)))
        return per_metre_control_cov(
            controls, motion_kind, dt, self.control_sigmas, self.control_floor_sigmas
        )

    def meta(self) -> dict[str, object]:
        """What the Log's ``meta["noise_model"]`` records: the values and their provenance."""
        values: dict[str, object] = {
            "range_scale": self.range_scale,
            "range_sigma": self.range_sigma,
            "control_unit": self.control_unit,
            "control_sigmas": list(self.control_sigmas),
        }
        if self.control_floor_sigmas is not None:
            values["control_floor_sigmas"] = list(self.control_floor_sigmas)
        return {**values, "provenance": dict(self.provenance)}


def known_scale(scale: float | None) -> float:
    """A range model's scale as a method reads it once resolved against its Log
    (``range_scale`` options are None until then): None reads as the ideal 1."""
    return 1.0 if scale is None else float(scale)

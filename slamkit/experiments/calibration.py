"""Calibration of a sensor model on *another* run of the same sensor (``--calibrate-on``).

A method's noise options are hand-chosen defaults. What can be measured instead is the range
sensor: on a run with truth, the ranges against the true distances give its scale and spread
(:func:`slamkit.calibration.fit_range_model`; the CMU Plaza ranges read 7 % long, see
docs/datasets.md). Fitting that on the run being scored would tune on the truth it is scored
against, so the calibration run must be a different one; this module refuses the same run.

Only methods whose configuration has a ``range_scale`` option take the fit (their
``range_sigma`` then becomes the spread about the scaled range); options the user set by hand
win over it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from slamkit.calibration import fit_range_model
from slamkit.errors import SlamkitError
from slamkit.types import Log

__all__ = ["RangeCalibration", "calibrated_options", "range_calibration"]


@dataclass(frozen=True)
class RangeCalibration:
    """The range model ``r = scale · d`` fitted on run ``source``: ``sigma`` is the spread of the
    ranges about it [m], ``n`` the number of ranges fitted."""

    source: str
    scale: float
    sigma: float
    n: int

    def options(self) -> dict[str, str]:
        return {"range_scale": repr(self.scale), "range_sigma": repr(self.sigma)}

    def describe(self) -> str:
        return (
            f"range model from {self.source} ({self.n} ranges against its truth): "
            f"r = {self.scale:.4f} d, sigma {self.sigma:.3f} m"
        )


def range_calibration(calibration: Log, evaluated: Log) -> RangeCalibration:
    """Fit the range model on ``calibration`` for use on ``evaluated`` (a different run).

    Raises
    ------
    SlamkitError
        If both are the same run (same name and the same ranges), or the calibration run has no truth, no surveyed beacons or no
        range-only rows to fit.
    """
    same = calibration is evaluated or (
        calibration.name == evaluated.name
        and len(calibration.measurements) == len(evaluated.measurements)
        and np.array_equal(calibration.measurements.range, evaluated.measurements.range)
    )  # another seed of a simulated world is another run
    if same:
        raise SlamkitError(
            f"--calibrate-on {calibration.name}: that is the run being scored; calibrate on "
            "another run of the same sensor (e.g. plaza2 for plaza1)"
        )
    try:
        fit = fit_range_model(calibration)
    except SlamkitError as exc:
        raise SlamkitError(f"--calibrate-on {calibration.name}: {exc}") from None
    return RangeCalibration(calibration.name, fit.scale_only, fit.sigma_scale_only, fit.n)


def calibrated_options(
    calibration: RangeCalibration,
    methods: Sequence[str],
    given: Mapping[str, Mapping[str, str]],
) -> tuple[dict[str, dict[str, str]], list[str]]:
    """``given`` with the calibration's options added for every method that has ``range_scale``
    (a value in ``given`` is kept); also the names of the methods that took it."""
    from slamkit.experiments.methods import get_method

    out = {m: dict(v) for m, v in given.items()}
    took = []
    for m in methods:
        fields = {f.name for f in dataclasses.fields(get_method(m).config_type)}
        if "range_scale" not in fields:
            continue
        opts = out.setdefault(m, {})
        for key, value in calibration.options().items():
            if key in fields:
                opts.setdefault(key, value)
        took.append(m)
    return out, took

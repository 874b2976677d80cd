"""Calibration of a sensor model on a run with truth: the range model ``z = s·d + c + n`` of a
range sensor against the true distances (:func:`fit_range_model`).

A calibration is fitted on *another* run of the same sensor than the one it is used on (the
command line's ``--calibrate-on``, :mod:`slamkit.experiments.calibration`): fitted on the run
being scored, it would tune on the truth the run is scored against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slamkit.errors import EstimatorError
from slamkit.geometry import compose
from slamkit.types import Log

__all__ = ["RangeModelFit", "fit_range_model"]


@dataclass(frozen=True)
class RangeModelFit:
    """Least-squares range model ``z = scale · d + offset + n`` of a Log against its truth.

    ``scale_only`` is the fit through the origin (``z = s d``), ``sigma`` and ``sigma_scale_only``
    the residual standard deviations of each fit, ``n`` the number of ranges used.
    """

    scale: float
    offset: float
    sigma: float
    scale_only: float
    sigma_scale_only: float
    n: int


def fit_range_model(log: Log) -> RangeModelFit:
    """Fit the range model of a *calibration* run (never the evaluation run) against its truth.

    The true distance of each range-only row is taken from the true sensor position at the
    range's own timestamp (truth positions interpolated linearly in time, heading from the
    nearest truth pose) to the surveyed beacon. Used to calibrate the smoothers' and the filters'
    ``range_scale`` and ``range_sigma``
    (:attr:`slamkit.smoothing.options.GraphOptions.range_scale`) of one run on another run of the
    same sensor.

    Raises
    ------
    EstimatorError
        If the Log has no truth, no surveyed landmarks or no range-only row with a known id.
    """
    truth = log.truth
    meas = log.measurements
    if truth is None or not truth.landmarks:
        raise EstimatorError(f"{log.name}: fit_range_model needs truth poses and landmarks")
    known = truth.known
    tt, tp = truth.times[known], truth.poses[known]
    sel = np.flatnonzero(np.isnan(meas.bearing) & np.isin(meas.landmark_id, list(truth.landmarks)))
    if len(sel) == 0:
        raise EstimatorError(f"{log.name}: no range-only row of a surveyed landmark to fit")
    t = meas.time[sel]
    near = np.clip(np.searchsorted(tt, t), 0, len(tt) - 1)
    heading = tp[near, 2]
    heading = np.where(np.isfinite(heading), heading, 0.0)
    pose = np.column_stack([np.interp(t, tt, tp[:, 0]), np.interp(t, tt, tp[:, 1]), heading])
    sensor = compose(pose, log.sensor_offset)
    m = np.array([truth.landmarks[int(i)] for i in meas.landmark_id[sel]], dtype=float)
    d = np.hypot(m[:, 0] - sensor[:, 0], m[:, 1] - sensor[:, 1])
    z = meas.range[sel]
    A = np.column_stack([d, np.ones_like(d)])
    (a, c), *_ = np.linalg.lstsq(A, z, rcond=None)
    s0 = float(d @ z / (d @ d))
    return RangeModelFit(
        scale=float(a),
        offset=float(c),
        sigma=float(np.std(z - A @ np.array([a, c]), ddof=2)),
        scale_only=s0,
        sigma_scale_only=float(np.std(z - s0 * d, ddof=1)),
        n=len(sel),
    )

"""The CMU Plaza runs' sensor and noise model, each calibrated on the *other* run.

Like a camera's intrinsics, the radios' range model and the odometer's noise are properties of
the robot, not of one run: they are measured once, on a run with truth, and used on every other
run of the same robot. Plaza1 is scored with the calibration measured on Plaza2 and Plaza2 with
the one measured on Plaza1, so no value a method is given on a run comes from that run's truth.

- **Range model** ``r = s · d + n``: :func:`slamkit.calibration.fit_range_model` on the other
  run, the fit through the origin (``scale_only``, ``sigma_scale_only``). The ranges read about
  7 % long on both runs and every beacon (1.068-1.071), with a Gaussian scatter of ~0.55 m about
  the scaled range: a scale, not an offset. ``tests/datasets/test_plaza_calibration.py`` fits it again
  from the other run's data and checks the constants below.
- **Control noise per metre travelled** (:func:`slamkit.noise.per_metre_control_cov`): σ of the
  odometry's distance, lateral slip and heading per metre, with a floor so that a robot standing
  still does not diffuse. No closed-form fit serves here: Plaza1's odometry heading follows its
  truth exactly while Plaza2's drifts by 2.2 rad, so a fit on one run says nothing of the
  other's heading. The σ are the candidate of a small grid (``CONTROL_GRID``) with the lowest
  mean ATE + map error of the EKF and range-only FastSLAM on the other run
  (``benchmarks/bench_plaza_defaults.py`` runs the grid and prints the choice).

Online self-calibration instead (the ranges as recorded and a scale variable ``1 + ε`` in
SAM's graph, ``range_bias="scale"``) was measured against this calibration: it finds
``1 + ε`` = 1.065 / 1.067 on Plaza1 / Plaza2 but ends at 0.263 / 0.176 m ATE and 0.215 /
0.107 m map error, in 7-8× SAM's time, against 0.176 / 0.155 m and 0.056 / 0.032 m with the
other run's calibration (``benchmarks/results/plaza-smoothers.md``, ``defaults.md``); the
filters have no scale in their state. So the Plaza Logs state the other run's calibration, and
the scale variable stays an option for a sensor without a calibration run.
"""

from __future__ import annotations

from slamkit.noise import DatasetNoise
from slamkit.types import Log

__all__ = [
    "CALIBRATED_ON",
    "CONTROL_FLOOR_SIGMAS",
    "CONTROL_GRID",
    "PLAZA_METHOD_SETTINGS",
    "PLAZA_NOISE",
    "plaza_noise",
    "with_plaza_settings",
]

#: the per-metre σ (distance, lateral, heading) the control-noise choice is made among
CONTROL_GRID: tuple[tuple[float, float, float], ...] = (
    (0.05, 0.05, 0.01),
    (0.1, 0.1, 0.02),
)
#: the per-metre model's floor (σ per step of each component, added in quadrature)
CONTROL_FLOOR_SIGMAS = (0.001, 0.001, 0.0001)

_DATE = "2026-12-24"
_CHOICE = (
    "the range scale is a calibration from the other run, not a variable estimated online: "
    "SAM with a scale variable in its graph measured worse (0.263 / 0.176 m ATE on Plaza1 / "
    "Plaza2 against 0.176 / 0.155 m; slamkit.datasets.plaza_calibration)"
)
_RANGE_FIT = "slamkit.calibration.fit_range_model: least squares through the origin, r = s d"

#: what each run is given, fitted on the other run (see the module docstring)
PLAZA_NOISE: dict[str, DatasetNoise] = {
    "plaza1": DatasetNoise(
        range_scale=1.0697356968744027,
        range_sigma=0.5610827387911573,
        control_sigmas=(0.05, 0.05, 0.01),
        control_floor_sigmas=CONTROL_FLOOR_SIGMAS,
        control_unit="metre",
        provenance={
            "range_scale, range_sigma": f"fitted on plaza2 ({_RANGE_FIT}; 1816 ranges against "
            f"plaza2's truth; {_DATE})",
            "control_sigmas": "per metre travelled, chosen on plaza2 (lowest EKF and range-only "
            f"FastSLAM ATE + map error over CONTROL_GRID; {_DATE})",
            "control_floor_sigmas": "per step, in quadrature (a robot standing still does not "
            "diffuse)",
            "calibration, not self-calibration": _CHOICE,
        },
    ),
    "plaza2": DatasetNoise(
        range_scale=1.0701050237287886,
        range_sigma=0.5406577691986346,
        control_sigmas=(0.05, 0.05, 0.01),
        control_floor_sigmas=CONTROL_FLOOR_SIGMAS,
        control_unit="metre",
        provenance={
            "range_scale, range_sigma": f"fitted on plaza1 ({_RANGE_FIT}; 3529 ranges against "
            f"plaza1's truth; {_DATE})",
            "control_sigmas": "per metre travelled, chosen on plaza1 (lowest EKF and range-only "
            f"FastSLAM ATE + map error over CONTROL_GRID; {_DATE})",
            "control_floor_sigmas": "per step, in quadrature (a robot standing still does not "
            "diffuse)",
            "calibration, not self-calibration": _CHOICE,
        },
    ),
}

#: the other run each Plaza run is calibrated on
CALIBRATED_ON = {"plaza1": "plaza2", "plaza2": "plaza1"}


def plaza_noise(name: str) -> DatasetNoise:
    """The noise model of Plaza run ``name`` (``"plaza1"`` or ``"plaza2"``)."""
    return PLAZA_NOISE[name]


#: the Plaza runs' own settings for their particle filters (``meta["method_defaults"]``,
#: ``METHOD.KEY``), each chosen on the other run, with where it comes from
PLAZA_METHOD_SETTINGS: dict[str, dict[str, object]] = {
    # on plaza2 (2 seeds, ATE / map [m]): FastSLAM 1.0 100 → 300 particles 0.811 / 0.403 →
    # 0.689 / 0.196, range-only FastSLAM 0.736 / 0.410 → 0.666 / 0.244, FastSLAM 2.0
    # 0.935 / 0.458 → 1.225 / 0.703 (keeps its default 100)
    "plaza1": {"fastslam1.particles": 300, "ro-fastslam.particles": 300},
    "plaza2": {
        "fastslam1.particles": 300,
        "fastslam2.particles": 300,
        "ro-fastslam.particles": 300,
    },
}
PLAZA_METHOD_SETTINGS_PROVENANCE: dict[str, dict[str, str]] = {
    run: {
        "particles": f"chosen on {other}, per particle filter (100 against 300 path particles, "
        f"mean ATE + map error over 2 seeds at the calibrated noise model; "
        f"benchmarks/bench_plaza_defaults.py; {_DATE})"
    }
    for run, other in (("plaza1", "plaza2"), ("plaza2", "plaza1"))
}


def with_plaza_settings(log: Log) -> Log:
    """The Plaza Log with its particle filters' settings (:data:`PLAZA_METHOD_SETTINGS`) and
    their provenance in ``meta``."""
    meta = {
        **log.meta,
        "method_defaults": dict(PLAZA_METHOD_SETTINGS[log.name]),
        "method_defaults_provenance": dict(PLAZA_METHOD_SETTINGS_PROVENANCE[log.name]),
    }
    return log.replace(meta=meta)

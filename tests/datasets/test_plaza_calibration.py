"""The datasets' noise model: per-metre control noise in closed form, the Plaza calibration
re-derived from the *other* run's data, the Log's range scale read by every method where its
own option is unset, bad noise options refused when the Log is built, and the default filters
beating dead reckoning on a Plaza2 prefix."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from slamkit.calibration import fit_range_model
from slamkit.datasets import load
from slamkit.datasets.cmu import load_cmu
from slamkit.datasets.plaza_calibration import CALIBRATED_ON, CONTROL_GRID, PLAZA_NOISE
from slamkit.datasets.registry import gtsam_data_file
from slamkit.errors import DatasetError
from slamkit.experiments.methods import run_method
from slamkit.experiments.runner import head
from slamkit.filtering.common import with_log_range_scale
from slamkit.filtering.ekf import EKFConfig
from slamkit.noise import DatasetNoise, per_metre_control_cov, step_lengths
from slamkit.smoothing.options import GraphOptions
from slamkit.smoothing.problem import build_problem


def test_per_metre_control_noise_is_sigma_times_the_step_length_plus_the_floor():
    u = np.array([[3.0, 4.0, 0.1], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.2]])
    Q = per_metre_control_cov(u, "odometry", np.ones(3), (0.1, 0.2, 0.01), (0.01, 0.01, 0.001))
    assert Q.shape == (3, 3, 3)
    np.testing.assert_allclose(np.diagonal(Q[0]), [0.5**2 + 1e-4, 1.0**2 + 1e-4, 0.05**2 + 1e-6])
    np.testing.assert_allclose(np.diagonal(Q[1]), [1e-4, 1e-4, 1e-6])  # standing still: floor
    np.testing.assert_allclose(Q[2] - np.diag(np.diagonal(Q[2])), 0.0)
    v = np.array([[2.0, 0.1], [-1.0, 0.0]])
    np.testing.assert_allclose(step_lengths(v, "velocity", [0.5, 2.0]), [1.0, 2.0])


@pytest.mark.parametrize("run", ["plaza1", "plaza2"])
def test_the_plaza_range_model_is_the_fit_on_the_other_run(run):
    """The constants are what ``fit_range_model`` gives on the other run's data (not on the
    scored run's: there the fit differs in the fourth digit)."""
    other = CALIBRATED_ON[run]
    fit = fit_range_model(load(other))
    noise = PLAZA_NOISE[run]
    assert noise.range_scale == pytest.approx(fit.scale_only, rel=1e-9)
    assert noise.range_sigma == pytest.approx(fit.sigma_scale_only, rel=1e-9)
    assert f"{fit.n} ranges" in noise.provenance["range_scale, range_sigma"]
    assert f"fitted on {other}" in noise.provenance["range_scale, range_sigma"]
    own = fit_range_model(load(run))
    assert abs(own.scale_only - noise.range_scale) > 1e-5
    assert noise.control_sigmas in CONTROL_GRID


def test_the_plaza_log_carries_its_calibration(plaza1):
    noise = PLAZA_NOISE["plaza1"]
    assert plaza1.range_scale == noise.range_scale
    assert plaza1.meas_cov[0, 0] == pytest.approx(noise.range_sigma**2)
    Q = plaza1.control_cov
    assert Q.shape == (plaza1.num_steps, 3, 3)
    d = np.hypot(plaza1.controls[:, 0], plaza1.controls[:, 1])
    k = int(np.argmax(d))
    expect = (noise.control_sigmas[0] * d[k]) ** 2 + noise.control_floor_sigmas[0] ** 2
    assert Q[k, 0, 0] == pytest.approx(expect)
    assert plaza1.meta["noise_model"]["provenance"]


def test_a_method_reads_the_logs_range_scale_where_its_option_is_unset(plaza2):
    assert with_log_range_scale(EKFConfig(), plaza2).range_scale == plaza2.range_scale
    assert with_log_range_scale(EKFConfig(range_scale=1.0), plaza2).range_scale == 1.0
    short = head(plaza2, 300)
    problem = build_problem(short, GraphOptions())
    assert problem.options.range_scale == plaza2.range_scale


@pytest.mark.parametrize(
    ("change", "option"),
    [
        ({"range_scale": 0.0}, "range_scale"),
        ({"range_sigma": float("nan")}, "range_sigma"),
        ({"control_sigmas": (0.05, -0.01, 0.01)}, "control_sigmas"),
        ({"control_floor_sigmas": (0.001, float("inf"), 0.0001)}, "control_floor_sigmas"),
    ],
)
def test_a_noise_option_that_is_not_positive_and_finite_is_refused_naming_it(change, option):
    bad = dataclasses.replace(PLAZA_NOISE["plaza2"], **change)
    with pytest.raises(DatasetError, match=f"{option} must be positive and finite") as info:
        load_cmu(gtsam_data_file("Plaza2_.mat"), name="plaza2", noise=bad)
    assert "\n" not in str(info.value)


def test_the_log_refuses_a_range_scale_that_is_not_positive(plaza2):
    with pytest.raises(DatasetError, match="range_scale"):
        plaza2.replace(range_scale=-1.0)


def test_a_log_file_keeps_its_range_scale(plaza2, tmp_path):
    back = plaza2.save(tmp_path / "p2.npz")
    from slamkit.types import Log

    assert Log.load(back).range_scale == plaza2.range_scale
    assert DatasetNoise(1.0, 1.0, (1.0,)).control_cov([[1.0]], "velocity", [1.0]).shape == (1, 1)


@pytest.mark.slow
def test_the_default_filters_beat_dead_reckoning_on_a_plaza2_prefix(plaza2):
    """Seeded, 2 seeds per filter on the first 1500 steps of Plaza2 (where dead reckoning has
    drifted to ~3 m): every run of every default filter below dead reckoning. A faithful filter
    fails this by chance far less often than 1 in 100 (the runs measured sit at a third of dead
    reckoning's error or less)."""
    from slamkit.evaluation import evaluate

    short = head(plaza2, 1500)
    dr = evaluate(run_method("dead-reckoning", short), short).ate_mean
    for method in ("ekf", "ro-fastslam", "fastslam2"):
        for seed in range(2):
            ate = evaluate(run_method(method, short, seed=seed), short).ate_mean
            assert ate < dr, (method, seed, ate, dr)

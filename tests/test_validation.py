"""Option bounds (slamkit.validation): bad values are refused when a config is made."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from slamkit.cli import main
from slamkit.errors import EstimatorError
from slamkit.experiments.methods import get_method, list_methods, make_config
from slamkit.validation import check_bounds


@pytest.mark.parametrize(
    ("method", "options", "message"),
    [
        ("ekf", {"gate": -1.0}, "gate must be in (0, 1), got -1.0"),
        ("ekf", {"gate": 1.0}, "gate must be in (0, 1)"),
        ("ekf", {"beacon_particles": 0}, "beacon_particles must be an integer ≥ 1, got 0"),
        ("fastslam2", {"particles": 0}, "particles must be an integer ≥ 1, got 0"),
        ("fastslam1", {"resample_threshold": 1.5}, "resample_threshold must be in [0, 1]"),
        ("fastslam2", {"assoc_fov": float("nan")}, "assoc_fov is NaN"),
        ("fastslam2", {"beacon_alpha": 0.0}, "beacon_alpha must be in (0, 1)"),
        ("ufastslam", {"iterations": 0}, "iterations must be an integer ≥ 1"),
        ("ufastslam", {"beacon_jitter": -0.5}, "beacon_jitter must be ≥ 0"),
        ("hfslam", {"cso_pa": 2.0}, "cso_pa must be in [0, 1]"),
        ("hfslam", {"ifls_window": 0}, "ifls_window must be an integer ≥ 1"),
        ("iufastslam", {"meas_cov_scale": 0.0}, "meas_cov_scale must be > 0"),
        ("ro-fastslam", {"range_scale": -1.07}, "range_scale must be > 0"),
        ("ro-fastslam", {"beacon_points": 2.5}, "beacon_points must be an integer"),
        ("isam2", {"relinearize_skip": 0}, "relinearize_skip must be an integer ≥ 1"),
        ("isam2", {"decimate_every": -3}, "decimate_every must be an integer ≥ 1"),
        ("sam", {"max_iterations": 0}, "max_iterations must be an integer ≥ 1"),
        ("sam", {"bias_prior_sigma": 0.0}, "bias_prior_sigma must be > 0"),
        ("hmm", {"n_states": 0}, "n_states must be an integer ≥ 1"),
    ],
)
def test_an_option_outside_its_bound_is_refused(method, options, message):
    info = get_method(method)
    with pytest.raises(EstimatorError, match="must be|is NaN") as exc:
        dataclasses.replace(make_config(info, {}), **options)
    assert message in str(exc.value)


def test_every_default_config_and_numpy_integers_pass():
    for info in list_methods():
        cfg = make_config(info, {})
        if dataclasses.is_dataclass(cfg) and hasattr(cfg, "particles"):
            dataclasses.replace(cfg, particles=np.int64(7))  # a sweep's counts are numpy ints


def test_unset_options_and_booleans_are_not_counts():
    @dataclasses.dataclass
    class Opts:
        n: int | None = None
        flag: bool = True
        x: float = 1.0

    check_bounds(Opts(), {"n": "count", "x": "positive"})
    with pytest.raises(EstimatorError, match="flag must be an integer"):
        check_bounds(Opts(), {"flag": "count"})
    with pytest.raises(EstimatorError, match="x must be > 0, got -2.0"):
        check_bounds(Opts(x=-2.0), {"x": "positive"})


def test_the_command_line_says_which_option(capsys):
    assert main(["run", "ekf", "--dataset", "plaza2", "--set", "gate=-1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("slamkit: error: EKFConfig: gate must be in (0, 1), got -1.0")

"""``--calibrate-on``: the range model fitted on another run, and who takes it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from slamkit.cli import main
from slamkit.datasets import load
from slamkit.errors import SlamkitError
from slamkit.experiments.calibration import calibrated_options, range_calibration
from slamkit.types import Log


def _long_ranges(log: Log, scale: float) -> Log:
    m = log.measurements
    return log.replace(measurements=dataclasses.replace(m, range=m.range * scale))


def test_the_scale_of_a_long_ranger_is_recovered_within_its_standard_error():
    # sim-beacons ranges have sigma 0.5 m; the fit's standard error of the scale is
    # sigma / ||d|| (a 4-sigma bound fails once in ~16000 seeds if the fit is right)
    cal = _long_ranges(load("sim-beacons", seed=3), 1.07)
    fit = range_calibration(cal, load("sim-beacons", seed=4))
    d = cal.measurements.range / 1.07
    se = 0.5 * 1.07 / np.sqrt(np.sum(d**2))
    assert abs(fit.scale - 1.07) < 4 * se
    assert fit.sigma == pytest.approx(0.5 * 1.07, rel=0.1)
    assert fit.n == len(cal.measurements)


def test_the_run_being_scored_is_refused_as_its_own_calibration():
    log = load("sim-beacons", seed=3)
    with pytest.raises(SlamkitError, match="the run being scored"):
        range_calibration(log, load("sim-beacons", seed=3))


def test_only_methods_with_a_range_scale_take_it_and_hand_set_options_win():
    cal = range_calibration(load("sim-beacons", seed=3), load("sim-beacons", seed=4))
    given = {"ekf": {"range_sigma": "2.0"}}
    out, took = calibrated_options(cal, ["ekf", "sam", "dead-reckoning", "ufastslam"], given)
    assert took == ["ekf", "sam"]
    assert out["ekf"] == {"range_sigma": "2.0", "range_scale": repr(cal.scale)}
    assert out["sam"] == {"range_scale": repr(cal.scale), "range_sigma": repr(cal.sigma)}
    assert "dead-reckoning" not in out and "ufastslam" not in out
    assert given == {"ekf": {"range_sigma": "2.0"}}  # not modified in place


@pytest.mark.slow
def test_compare_on_plaza1_calibrated_on_plaza2_records_the_fit(tmp_path, capsys):
    status = main(
        [
            "compare",
            "--dataset",
            "plaza1",
            "--methods",
            "ekf",
            "--calibrate-on",
            "plaza2",
            "--steps",
            "2000",
            "--no-progress",
            "--no-figures",
            "--out",
            str(tmp_path),
        ]
    )
    assert status == 0
    assert "range model from plaza2" in capsys.readouterr().out
    import json

    manifest = json.loads((tmp_path / "sweep.json").read_text())
    scale = float(manifest["options"]["ekf"]["range_scale"])
    assert 1.05 < scale < 1.09  # docs/datasets.md: the Plaza ranges read ~7 % long
    assert manifest["configs"]["ekf"]["range_scale"] == scale


def test_run_refuses_to_calibrate_on_the_scored_run(capsys):
    assert main(["run", "ekf", "--dataset", "plaza1", "--calibrate-on", "plaza1"]) == 2
    assert "the run being scored" in capsys.readouterr().err

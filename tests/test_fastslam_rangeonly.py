"""Range-only data through FastSLAM 1.0 / 2.0 (issue 5): the shared beacon start-up (seed 003
§4.1-4.2, the EKF's rule) hands every beacon to the per-particle landmark EKFs, and the filter
then tracks the path and maps the beacons."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

import slamkit.datasets as ds
from slamkit.evaluation import evaluate
from slamkit.filtering.dead_reckoning import dead_reckoning
from slamkit.filtering.fastslam import FastSLAMConfig, Variant, run_fastslam

sys.path.insert(0, str(Path(__file__).parent))
from test_filtering_ekf import small_world


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_range_only_fastslam_maps_every_beacon_of_a_small_world(variant: Variant) -> None:
    """Range-only circle (300 steps, σ_r 0.1 m, 5 beacons seen at every step), 50 particles,
    3 seeds: every beacon enters and ends within 0.5 m of the truth, mean pose error below
    0.3 m. Measured: beacons within 0.22 m, mean pose error 0.04-0.12 m (both variants); the
    start-up before 2026-12-13 (3 ranges, no mirror test) put seed 1's beacons 3-6 m off."""
    for seed in range(3):
        log = small_world(np.random.default_rng(300 + seed), steps=300, range_only=True)
        est = run_fastslam(log, np.random.default_rng(seed),
                           FastSLAMConfig(particles=50, variant=variant))  # fmt: skip
        assert log.truth is not None
        assert sorted(est.landmarks) == sorted(log.truth.landmarks)
        assert est.params["beacons_not_converged"] == []
        for i, m in est.landmarks.items():
            assert np.linalg.norm(m - log.truth.landmarks[i]) < 0.5
        err = np.linalg.norm(est.poses[:, :2] - log.truth.poses[:, :2], axis=1)
        assert err.mean() < 0.3


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_range_only_fastslam_beats_dead_reckoning_on_sim_beacons(variant: Variant) -> None:
    """sim-beacons (16 beacons, σ_r 0.5 m, ranges every 5th step), 100 particles, seeds 0-3:
    the mean over the seeds of the aligned ``ate_mean`` is below dead reckoning's, and every run
    hands at least 5 beacons to the landmark EKFs.

    Measured on this world: dead reckoning 2.11 m; FastSLAM 1.0 ATE 0.89-1.89 (mean 1.23) m,
    8-11 beacons entered; 2.0 ATE 0.65-1.72 (1.03) m, 7-10 beacons. With a per-seed spread of
    ~0.45 m the mean of four sits ~4 standard errors below the bound: a false-alarm rate below
    ~0.1% under a normal approximation. The start-up before 2026-12-13 scored 6.1 / 5.8 m ATE
    (seed 0) and fails. (Not asserted, because it does not hold: the map. The beacons' aligned
    errors, 1.0-3.2 m mean per run, are no better than a batch fit of the same beacons to their
    ranges from the dead-reckoned path, and a beacon entered while the path had drifted by
    several metres can sit in the wrong basin, 16 m off in one run.)"""
    log = ds.load("sim-beacons", seed=0)
    dr_ate = float(evaluate(dead_reckoning(log), log).to_dict()["ate_mean"])
    ate = []
    for seed in range(4):
        est = run_fastslam(log, np.random.default_rng(seed),
                           FastSLAMConfig(particles=100, variant=variant))  # fmt: skip
        ate.append(float(evaluate(est, log).to_dict()["ate_mean"]))
        assert len(est.landmarks) >= 5
    assert np.mean(ate) < dr_ate


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_range_model_equals_geometric_ranges(variant: Variant) -> None:
    """A known range model ``r = a d + b + ε``: FastSLAM with ``range_scale=a``,
    ``range_bias_mean=b`` on the raw ranges gives the same estimate as on the log whose ranges
    are ``(r − b) / a`` with σ_r / a, on the same random numbers."""
    a, b = 1.07, 0.4
    geo = small_world(np.random.default_rng(7), steps=120, range_only=True)
    m = geo.measurements
    raw = geo.replace(
        measurements=dataclasses.replace(m, range=a * m.range + b),
        meas_cov=geo.meas_cov * np.diag([a * a, 1.0]),
    )
    cfg = FastSLAMConfig(particles=20, variant=variant, beacon_particles=200)
    ref = run_fastslam(geo, np.random.default_rng(3), cfg)
    est = run_fastslam(raw, np.random.default_rng(3),
                       dataclasses.replace(cfg, range_scale=a, range_bias_mean=b))  # fmt: skip
    np.testing.assert_allclose(est.poses, ref.poses, atol=1e-9)
    assert sorted(est.landmarks) == sorted(ref.landmarks) and len(ref.landmarks) > 0
    for i in ref.landmarks:
        np.testing.assert_allclose(est.landmarks[i], ref.landmarks[i], atol=1e-9)

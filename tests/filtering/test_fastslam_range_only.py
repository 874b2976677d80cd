"""Range-only data through FastSLAM 1.0 / 2.0: the shared beacon start-up (Herranz et al. 2016
§4.1-4.2, the EKF's rule) hands every beacon to the per-particle landmark EKFs, and the filter
then tracks the path and maps the beacons."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import slamkit.datasets as ds
from slamkit.calibration import fit_range_model
from slamkit.evaluation import evaluate
from slamkit.filtering.dead_reckoning import dead_reckoning
from slamkit.filtering.fastslam import FastSLAMConfig, Variant, run_fastslam
from tests.helpers.worlds import small_world


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_range_only_fastslam_maps_every_beacon_of_a_small_world(variant: Variant) -> None:
    """Range-only circle (300 steps, σ_r 0.1 m, 5 beacons seen at every step), 50 particles,
    3 seeds: every beacon enters and ends within 0.5 m of the truth, mean pose error below
    0.3 m. Measured: beacons within 0.22 m, mean pose error 0.04-0.12 m (both variants); the
    start-up before 2026-12-13 (3 ranges, no mirror test) put seed 1's beacons 3-6 m off."""
    for seed in range(3):
        log = small_world(np.random.default_rng(300 + seed), steps=300, range_only=True)
        est = run_fastslam(
            log, np.random.default_rng(seed), FastSLAMConfig(particles=50, variant=variant)
        )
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
        est = run_fastslam(
            log, np.random.default_rng(seed), FastSLAMConfig(particles=100, variant=variant)
        )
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
    est = run_fastslam(
        raw, np.random.default_rng(3), dataclasses.replace(cfg, range_scale=a, range_bias_mean=b)
    )
    np.testing.assert_allclose(est.poses, ref.poses, atol=1e-9)
    assert sorted(est.landmarks) == sorted(ref.landmarks) and len(ref.landmarks) > 0
    for i in ref.landmarks:
        np.testing.assert_allclose(est.landmarks[i], ref.landmarks[i], atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_range_only_fastslam_on_plaza1_with_plaza2_range_model(variant: Variant) -> None:
    """Plaza1 (real ranges, 4 beacons), 100 particles, seeds 0-2, with the range model fitted on
    *Plaza2*'s truth (``fit_range_model``: scale 1.070, σ 0.56 m) and the control noise per metre
    travelled (benchmarks/bench_filters.py's grid point σ = (0.05, 0.05, 0.01) per metre): the
    mean aligned ``ate_mean`` and ``map_mean`` beat the published FastSLAM row (Herranz et al. 2016,
    Table V: 1.09 / 1.44 m).

    Measured (benchmarks/results/plaza-fastslam-range-only.md, with
    bench_filters' fit of the same model, 1.0697 / 0.004 / 0.566 m): 1.0 0.60 (0.34-
    0.99) / 0.35 m, 2.0 0.50 (0.35-0.68) / 0.28 m; the grid's other point (0.1, 0.1, 0.02) gives
    0.50 / 0.25 and 0.65 / 0.58 m, so the choice between them is not what passes. With a per-seed
    spread ≤ 0.33 m the 1.0 mean sits ~2.6 standard errors below the ATE bound (false-alarm rate
    ~0.5% under a normal approximation), 2.0 further. Without the range model (loader defaults)
    the same runs score 1.1-1.3 / 2.9-3.0 m."""
    cal = fit_range_model(ds.load("plaza2", seed=0))
    log = ds.load("plaza1", seed=0)
    cfg = FastSLAMConfig(
        particles=100,
        variant=variant,
        range_scale=cal.scale,
        range_bias_mean=cal.offset,
        range_sigma=cal.sigma,
        control_noise_unit="metre",
        control_sigmas=(0.05, 0.05, 0.01),
        control_floor_sigmas=(0.001, 0.001, 0.0001),
    )
    ate, mp = [], []
    for seed in range(3):
        m = evaluate(run_fastslam(log, np.random.default_rng(seed), cfg), log).to_dict()
        ate.append(float(m["ate_mean"]))
        mp.append(float(m["map_mean"]))
    assert np.mean(ate) < 1.09
    assert np.mean(mp) < 1.44

"""Landmarks seen with a per-pass offset (GraphOptions.pass_offset_sigma) and its noise fit."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from slamkit.errors import EstimatorError
from slamkit.smoothing import Isam2Config, SamConfig, build_graph, build_problem, isam2, sam
from slamkit.smoothing.frontend import associations, with_associations
from slamkit.smoothing.noise_fit import fit_noise_scales, group_rows
from slamkit.types import Estimate, Log
from tests.helpers.worlds import GAP, RING, pass_world, small_world

CFG = SamConfig(covariances="none")


# ------------------------------------------------------------------ closed forms


def test_passes_are_the_rows_between_gaps() -> None:
    log = pass_world(np.random.default_rng(0))
    problem = build_problem(log, dataclasses.replace(CFG, pass_offset_sigma=0.2, pass_gap=GAP))
    assert problem.row_pass is not None and problem.pass_owner is not None
    lids = log.measurements.landmark_id[problem.rows]
    assert np.array_equal(problem.pass_owner[problem.row_pass], lids)
    per_landmark = np.bincount(problem.pass_owner)
    assert per_landmark.min() >= 4 and per_landmark.max() <= 5  # a lap each; one split at t = 0
    t = log.measurements.time[problem.rows]
    for p in range(len(problem.pass_owner)):  # a pass: no gap inside, > GAP to the next one
        tp = np.sort(t[problem.row_pass == p])
        assert np.diff(tp).max(initial=0.0) <= GAP
    n = len(problem.pass_owner)
    graph, values = build_graph(problem)
    rows = group_rows(problem)
    assert rows["pass"].stop - rows["pass"].start == 2 * n
    assert graph.size() == 1 + len(problem.odometry) + len(problem.rows) + n
    assert values.size() == len(problem.kept) + len(RING) + n


def test_one_pass_per_landmark_is_the_plain_graph() -> None:
    """With every landmark seen in one pass, its pass variable only repeats the landmark (the
    link's residual is zero at the optimum): poses and landmarks are the plain graph's."""
    log = small_world(np.random.default_rng(1), steps=120)
    plain = sam(log, CFG)
    one = sam(log, dataclasses.replace(CFG, pass_offset_sigma=0.5, pass_gap=1e9))
    np.testing.assert_allclose(one.poses, plain.poses, atol=1e-7)
    for lid, m in plain.landmarks.items():
        np.testing.assert_allclose(one.landmarks[lid], m, atol=1e-7)


def test_tight_pass_links_are_the_plain_graph() -> None:
    """σ_p → 0 ties every pass to its landmark: the plain graph in the limit, the gap shrinking
    as σ_p² (measured: 5.9e-3 m at σ_p = 1e-2, 7.2e-5 at 1e-3; at 1e-6 the normal equations
    are too ill-conditioned for LM to converge in 100 iterations)."""
    log = pass_world(np.random.default_rng(2))
    plain = sam(log, CFG)
    gap = {}
    for sigma in (1e-2, 1e-3, 1e-4):
        tight = sam(log, dataclasses.replace(CFG, pass_offset_sigma=sigma, pass_gap=GAP))
        gap[sigma] = float(np.abs(tight.poses - plain.poses).max())
    assert gap[1e-4] < 1e-5
    assert gap[1e-3] < gap[1e-2] / 30 and gap[1e-4] < gap[1e-3] / 30, gap


def test_pass_options_are_checked() -> None:
    with pytest.raises(EstimatorError, match="pass_offset_sigma"):
        SamConfig(pass_offset_sigma=-0.1)
    with pytest.raises(EstimatorError, match="pass_gap"):
        SamConfig(pass_offset_sigma=0.1, pass_gap=0.0)
    ranges = small_world(np.random.default_rng(3), steps=40, range_only=True)
    with pytest.raises(EstimatorError, match="range-only"):
        build_problem(ranges, dataclasses.replace(CFG, pass_offset_sigma=0.1))


# ------------------------------------------------------------------ equivalence


def test_isam2_equals_batch_sam_with_passes() -> None:
    log = pass_world(np.random.default_rng(4), sigma_p=0.2)
    opts = {"pass_offset_sigma": 0.2, "pass_gap": GAP, "covariances": "none"}
    batch = sam(log, SamConfig(**opts))
    inc = isam2(log, Isam2Config(**opts))
    assert "failure" not in inc.params
    tol = 1e-3  # iSAM2 relinearises selectively: the same minimum to ~1e-4 here
    np.testing.assert_allclose(inc.poses, batch.poses, atol=tol)
    for lid, m in batch.landmarks.items():
        np.testing.assert_allclose(inc.landmarks[lid], m, atol=tol)
    plain = sam(log, CFG)  # and the pass model is not the plain graph there
    assert np.abs(plain.poses - batch.poses).max() > 10 * tol


# ------------------------------------------------------------------ seeded Monte Carlo


@pytest.mark.slow
def test_fit_recovers_the_within_and_between_pass_noise() -> None:
    """Worlds with per-pass offsets σ_p = 0.3 m and white noise as the Log states: the fit's
    third group recovers σ_p² and its measurement group the within-pass variance (scale 1). A
    variance factor with redundancy r has SD ≈ √(2/r): each run is held to 5 SD, the mean of
    σ_p² over the runs to 4 SD of a mean (the pass group's r ≈ 80 on these worlds, so ±16 % per
    run; measured mean 0.88 σ_p², 1.9 SD low)."""
    var_p, var_m = [], []
    sd_p = 0.0
    for seed in range(6):
        log = pass_world(np.random.default_rng(100 + seed), laps=8, sigma_p=0.3)
        fit = fit_noise_scales(
            log,
            dataclasses.replace(CFG, pass_offset_sigma=0.1, pass_gap=GAP),
            rng=np.random.default_rng(seed),
        )
        assert fit.converged
        red = fit.steps[-1].redundancy
        sd_p = float(np.sqrt(2 / red["pass"]))
        var_p.append((fit.pass_offset_sigma / 0.3) ** 2)
        var_m.append(fit.meas_scale**2)
        assert abs(var_p[-1] - 1) < 5 * sd_p, (seed, fit.pass_offset_sigma, red)
        assert abs(var_m[-1] - 1) < 5 * np.sqrt(2 / red["measurement"]), (seed, fit.meas_scale)
    assert abs(np.mean(var_p) - 1) < 4 * sd_p / np.sqrt(len(var_p)), var_p
    assert abs(np.mean(var_m) - 1) < 0.05, var_m
    assert fit.as_options()["pass_offset_sigma"] == fit.pass_offset_sigma


@pytest.mark.slow
def test_the_pass_model_places_the_poses_better_when_passes_are_offset() -> None:
    """Per-pass offsets of 0.3 m against 0.1 m white range noise: the plain graph, which counts
    every row as independent, is farther from the true poses than the pass model on each of
    five seeded worlds (sign test p = 1/32), with the σ_p the world was drawn with."""
    wins = []
    for seed in range(5):
        log = pass_world(np.random.default_rng(200 + seed), laps=8, sigma_p=0.3)
        err = {}
        for name, cfg in (
            ("plain", CFG),
            ("passes", dataclasses.replace(CFG, pass_offset_sigma=0.3, pass_gap=GAP)),
        ):
            est = sam(log, cfg)
            d = est.poses[:, :2] - log.truth.poses[:, :2]
            err[name] = float(np.sqrt(np.mean(np.sum(d**2, axis=1))))
        wins.append(err["passes"] < err["plain"])
    assert all(wins), wins


# ------------------------------------------------------------------ unknown association


def _front_end(sigma_p: float, marginals: str = "joint") -> Isam2Config:
    return Isam2Config(
        covariances="none",
        association="nn",
        assoc_prune=False,
        pass_offset_sigma=sigma_p,
        pass_gap=GAP,
        assoc_marginals=marginals,
    )  # type: ignore[arg-type]


@functools.cache
def _pass_world(seed: int) -> Log:
    """The 4-lap pass world of ``seed`` with offsets of σ_p = 0.3 m per pass."""
    return pass_world(np.random.default_rng(seed), laps=4, sigma_p=0.3)


@functools.cache
def _front_end_run(seed: int, sigma_p: float, marginals: str = "joint") -> Estimate:
    """iSAM2's front end on ``_pass_world(seed)``, told σ_p (0: the plain graph); made once for
    the tests below that score it."""
    return isam2(_pass_world(seed), _front_end(sigma_p, marginals))


@pytest.mark.xdist_group("pass-world-front-ends")
def test_front_end_with_passes_equals_batch_sam_on_its_ids() -> None:
    """The online front end opens a pass by ``pass_index``'s rule, so batch SAM on the ids it
    found (with the same passes) reaches its minimum."""
    log, est = _pass_world(5), _front_end_run(5, 0.3)
    assert "failure" not in est.params
    ids = associations(est)
    batch = sam(
        with_associations(log, ids),
        SamConfig(covariances="none", pass_offset_sigma=0.3, pass_gap=GAP),
    )
    np.testing.assert_allclose(est.poses, batch.poses, atol=1e-3)


@pytest.mark.xdist_group("pass-world-front-ends")
@pytest.mark.parametrize("marginals", ["joint", "independent"])
def test_front_end_predicts_a_new_pass_with_the_offset_covariance(marginals: str) -> None:
    """Either marginal mode: with the offset's covariance added to a new pass's prediction the
    six landmarks stay six; without it, re-observations fall outside the gate and start
    duplicates (measured on this world: 15 plain, 6 with passes, both modes)."""
    n = {sigma: len(_front_end_run(5, sigma, marginals).landmarks) for sigma in (0.0, 0.3)}
    assert n[0.3] == len(RING) < n[0.0], n


@pytest.mark.slow
@pytest.mark.xdist_group("pass-world-front-ends")
def test_front_end_with_passes_pairs_the_reobservations_the_plain_gate_splits() -> None:
    """Offsets of 0.3 m per pass against a 0.1 m range σ, on three 4-lap worlds (each landmark
    seen on 4 passes): the plain front end's gate (C + R) leaves many re-observations outside
    and starts duplicates; with the pass model a new pass is predicted with C + σ_p² I + R and
    every world keeps its six landmarks (measured: 14-15 landmarks plain, 6 with passes; pose
    RMSE 0.42-0.50 m plain, 0.11-0.18 m with passes)."""
    for seed in (5, 6, 7):
        log = _pass_world(seed)
        plain, passes = _front_end_run(seed, 0.0), _front_end_run(seed, 0.3)
        assert len(passes.landmarks) == len(RING) < len(plain.landmarks), seed
        err = {}
        for name, est in (("plain", plain), ("passes", passes)):
            d = est.poses[:, :2] - log.truth.poses[:, :2]
            err[name] = float(np.sqrt(np.mean(np.sum(d**2, axis=1))))
        assert err["passes"] < err["plain"], (seed, err)

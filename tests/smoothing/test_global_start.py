"""SAM's starts that need no good guess (:mod:`slamkit.smoothing.global_start`): the random start
is seeded by the run's generator, stays in the site box, and the global strategy reaches the
default start's minimum from starts where plain Levenberg-Marquardt does not."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X

from slamkit.datasets import load
from slamkit.errors import EstimatorError
from slamkit.experiments.compare import CompareConfig, plan
from slamkit.experiments.methods import get_method, make_config, run_method
from slamkit.smoothing import SamConfig, sam
from slamkit.smoothing.global_start import random_values, site_box
from slamkit.smoothing.graph import build_graph
from slamkit.smoothing.problem import build_problem

#: same minimum: LM stops at 1e-7 relative decrease, distinct basins are whole units of χ² apart
RTOL = 1e-5


@pytest.fixture(scope="module")
def goats16():
    return load("goats16")


@pytest.fixture(scope="module")
def reference(goats16):
    return sam(goats16, SamConfig(covariances="none"))


def test_random_start_is_uniform_over_the_site_box_and_keeps_the_graph(goats16):
    problem = build_problem(goats16, SamConfig())
    _, values = build_graph(problem)
    lo, hi = site_box(problem)
    drawn = random_values(problem, values, np.random.default_rng(0))
    assert drawn.size() == values.size()  # every variable still there, none added
    poses = np.array([drawn.atPose2(X(int(k))).translation() for k in problem.kept])
    heads = np.array([drawn.atPose2(X(int(k))).theta() for k in problem.kept])
    beacons = np.array([drawn.atPoint2(L(i)) for i in problem.landmark_ids])
    for pts in (poses, beacons):
        assert (pts >= lo).all() and (pts <= hi).all()
    # uniform: ~200 poses fill the box and the circle (each half holds 50 % ± 4.5σ)
    n = len(poses)
    tol = 4.5 * np.sqrt(0.25 / n)
    mid = (lo + hi) / 2
    assert np.all(np.abs((poses < mid).mean(0) - 0.5) < tol)
    assert abs((heads < 0).mean() - 0.5) < tol
    dr = problem.dead_reckoning[problem.kept, :2]
    assert (lo < dr.min(0)).all() and (hi > dr.max(0)).all()  # the margin is outside the data


def test_random_start_is_seeded_by_the_run_generator(goats16):
    cfg = SamConfig(covariances="none", initial="random", max_iterations=3)
    a = sam(goats16, cfg, rng=np.random.default_rng(7))
    b = sam(goats16, cfg, rng=np.random.default_rng(7))
    c = sam(goats16, cfg, rng=np.random.default_rng(8))
    assert a.params["initial_error"] == b.params["initial_error"]
    np.testing.assert_array_equal(a.poses, b.poses)
    assert c.params["initial_error"] != a.params["initial_error"]
    # through the registry: the run's seed reaches the start, and the method counts as stochastic
    opts = {"initial": "random", "max_iterations": "3", "covariances": "none"}
    r1 = run_method("sam", goats16, seed=3, options=opts)
    r2 = run_method("sam", goats16, seed=3, options=opts)
    np.testing.assert_array_equal(r1.poses, r2.poses)
    info = get_method("sam")
    assert not info.is_stochastic(goats16)  # the default start draws nothing
    assert info.is_stochastic(goats16, make_config(info, {"initial": "random"}))
    assert info.is_stochastic(goats16, make_config(info, {"initial": "global"}))
    no_draws = make_config(info, {"initial": "global", "global_draws": "0"})
    assert not info.is_stochastic(goats16, no_draws)
    runs = CompareConfig(
        dataset="goats16", methods=("sam",), runs=3, options={"sam": {"initial": "random"}}
    )
    assert [s.run for s in plan(runs, runs.methods, goats16)] == [0, 1, 2]
    once = dataclasses.replace(runs, options={})
    assert [s.run for s in plan(once, once.methods, goats16)] == [0]


def test_a_drawing_start_without_a_generator_is_one_clear_error(goats16):
    with pytest.raises(EstimatorError, match="rng"):
        sam(goats16, SamConfig(initial="random"))
    sam(goats16, SamConfig(initial="global", global_draws=0, covariances="none"))  # draws none


@pytest.mark.slow
def test_global_strategy_reaches_the_minimum_where_plain_lm_from_random_starts_does_not(
    goats16, reference
):
    """Five random starts on goats16. Plain LM from them reached the default's minimum in 0 of 50
    (``benchmarks/results/sam-basin.md``); the test allows 2 of 5, so with a true rate of 10 %
    it fails by chance with probability P(X ≥ 3 | n=5, p=0.1) < 1 %. The strategy must reach
    it every time, also when handed the wrong minimum plain LM found as its start."""
    f0 = reference.params["final_error"]
    plain_hits = 0
    for seed in range(5):
        rng = np.random.default_rng(seed)
        plain = sam(goats16, SamConfig(covariances="none", initial="random"), rng=rng)
        plain_hits += abs(plain.params["final_error"] - f0) <= RTOL * f0
        glob = sam(goats16, SamConfig(covariances="none", initial="global"), rng=rng, start=plain)
        assert abs(glob.params["final_error"] - f0) <= RTOL * f0
        assert glob.params["final_error"] <= plain.params["final_error"] * (1 + RTOL)
        names = [c["start"] for c in glob.params["global_candidates"]]
        assert names == ["chain+grid", "chain+random0", "chain+random1", "given"]
        lm = np.array([glob.landmarks[i] for i in sorted(glob.landmarks)])
        ref = np.array([reference.landmarks[i] for i in sorted(reference.landmarks)])
        assert np.abs(lm - ref).max() < 0.05
    assert plain_hits <= 2

"""Hf SLAM pieces: the IT2 intuitionistic fuzzy system (output, gradients = finite differences,
training, file round trip), cuckoo search (finds a known optimum, bounds, stopping), and Hf SLAM
itself (both switches off = UFastSLAM bit for bit; R converges toward the truth from 4× and ¼).

Seeded Monte Carlo bounds are argued in each test's docstring from measured spreads."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from slamkit.errors import EstimatorError
from slamkit.filtering.cuckoo import CuckooConfig, cuckoo_search, mantegna_sigma, mantegna_steps
from slamkit.filtering.hfslam import HfSLAMConfig, run_hfslam
from slamkit.filtering.ifls import (
    IFLSParams,
    ifls_gradients,
    ifls_output,
    load_ifls,
    save_ifls,
    train_ifls,
)
from slamkit.filtering.ufastslam import UFastSLAMConfig, run_ufastslam


def _random_params(rng: np.random.Generator) -> IFLSParams:
    p = IFLSParams.grid(beta=0.3)
    v = p.to_vector()
    v = v + rng.normal(0, 0.2, v.shape)
    p = p.from_vector(v)
    return dataclasses.replace(
        p,
        s_mu_up=np.abs(p.s_mu_up) + 0.5,
        s_mu_lo=np.abs(p.s_mu_lo) + 0.3,
        s_nu_up=np.abs(p.s_nu_up) + 0.3,
        s_nu_lo=np.abs(p.s_nu_lo) + 0.5,
    )


def test_output_is_eq48_by_hand(rng: np.random.Generator) -> None:
    p = _random_params(rng)
    x = np.array([0.4, -0.7])
    h = 1 - p.pi

    def g(m, s):
        return np.exp(-0.5 * ((x - m) / s) ** 2)

    num_mu = den_mu = num_nu = den_nu = 0.0
    for k in range(len(p.b_mu)):  # rule by rule
        f_mu = np.prod(h * g(p.m_mu[k], p.s_mu_up[k])) + np.prod(h * g(p.m_mu[k], p.s_mu_lo[k]))
        f_nu = np.prod(h * (1 - g(p.m_nu[k], p.s_nu_up[k]))) + np.prod(
            h * (1 - g(p.m_nu[k], p.s_nu_lo[k]))
        )
        num_mu += f_mu * (p.w_mu[k] @ x + p.b_mu[k])
        den_mu += f_mu
        num_nu += f_nu * (p.w_nu[k] @ x + p.b_nu[k])
        den_nu += f_nu
    want = (1 - p.beta) * num_mu / den_mu + p.beta * num_nu / den_nu
    assert ifls_output(p, x) == pytest.approx(want, rel=1e-12)


def test_gradients_match_finite_differences(rng: np.random.Generator) -> None:
    p = _random_params(rng)
    X = rng.normal(0, 1.5, (7, 2))
    F, J = ifls_gradients(p, X)
    np.testing.assert_allclose(F, ifls_output(p, X), rtol=1e-12)
    v = p.to_vector()
    eps = 1e-6
    num = np.empty_like(J)
    for i in range(len(v)):  # parameters, for the check
        d = np.zeros_like(v)
        d[i] = eps
        num[:, i] = (
            ifls_output(p.from_vector(v + d), X) - ifls_output(p.from_vector(v - d), X)
        ) / (2 * eps)
    np.testing.assert_allclose(J, num, atol=1e-7, rtol=1e-5)


def test_initial_grid_is_an_interval_intuitionistic_set(rng: np.random.Generator) -> None:
    """Lower ≤ upper for both MF and NMF and μ + ν ≤ 1 (Definition 4) on the initial grid."""
    from slamkit.filtering.ifls import _forward

    p = IFLSParams.grid()
    q = _forward(p, rng.normal(0, 3, (200, 2)))
    assert (q["mu_lo"] <= q["mu_up"] + 1e-15).all() and (q["nu_lo"] <= q["nu_up"] + 1e-15).all()
    assert (q["mu_up"] + q["nu_lo"] <= 1 + 1e-12).all() and (
        q["mu_lo"] + q["nu_up"] <= 1 + 1e-12
    ).all()
    assert (ifls_output(p, rng.normal(size=(5, 2))) == 0).all()  # zero consequents


def test_training_learns_the_one_step_correction(rng: np.random.Generator) -> None:
    """With e = x₁ + noise the ideal output is F = −x₁ (eqs. 49-52): GD lowers E and the
    trained system's error on fresh inputs is a small fraction of the untrained one."""
    X = np.column_stack([rng.uniform(-3, 1, 400), rng.normal(0, 0.3, 400)])
    e = X[:, 0] + rng.normal(0, 0.05, 400)
    res = train_ifls(IFLSParams.grid(), X, e, epochs=400, eta=0.1)
    assert res.cost[-1] < 0.1 * res.cost[0]
    assert np.all(np.diff(res.cost[:50]) <= 1e-12)  # small steps: monotone at first
    Xt = np.column_stack([rng.uniform(-2.5, 0.5, 100), rng.normal(0, 0.3, 100)])
    err = ifls_output(res.params, Xt) + Xt[:, 0]
    assert np.sqrt(np.mean(err**2)) < 0.2 * np.sqrt(np.mean(Xt[:, 0] ** 2))


def test_file_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    ps = [_random_params(rng), _random_params(rng)]
    path = save_ifls(ps, tmp_path / "p.npz")
    back = load_ifls(path)
    X = rng.normal(size=(4, 2))
    for a, b in zip(ps, back, strict=True):
        np.testing.assert_array_equal(ifls_output(a, X), ifls_output(b, X))
    with pytest.raises(EstimatorError, match="not found"):
        load_ifls(tmp_path / "missing.npz")


def test_mantegna_sigma_closed_form() -> None:
    # β = 1.5: Γ(2.5) sin(0.75π) / (Γ(1.25) · 1.5 · 2^0.25), to the power 2/3
    from math import gamma, pi, sin

    want = (gamma(2.5) * sin(0.75 * pi) / (gamma(1.25) * 1.5 * 2**0.25)) ** (1 / 1.5)
    assert mantegna_sigma(1.5) == pytest.approx(want)
    assert mantegna_sigma(1.5) == pytest.approx(0.6966, abs=1e-4)


def test_levy_steps_are_heavy_tailed(rng: np.random.Generator) -> None:
    """Mantegna steps with β = 1.5 have P(|s| > 10) ≈ 2.6 % (far above a Gaussian's ~0); with
    10⁵ draws the bounds [1 %, 5 %] fail with probability far below 1e-6."""
    s = mantegna_steps(rng, (100_000,), 1.5)
    frac = np.mean(np.abs(s) > 10)
    assert 0.01 < frac < 0.05


def test_cuckoo_finds_a_known_optimum(rng: np.random.Generator) -> None:
    """Maximise −‖x − c‖² (2-D) from 25 nests in [−5, 5]²: the best nest ends within 1e-2 of c,
    inside the bounds."""
    c = np.array([1.3, -2.1])
    nests = rng.uniform(-5, 5, (25, 2))
    res = cuckoo_search(
        lambda x: -((x - c) ** 2).sum(-1), nests, rng, CuckooConfig(iterations=300), -5.0, 5.0
    )
    best = res.nests[np.argmax(res.log_fitness)]
    assert np.linalg.norm(best - c) < 1e-2
    assert (res.nests >= -5).all() and (res.nests <= 5).all()
    assert res.log_fitness.max() >= (-((nests - c) ** 2).sum(-1)).max()  # greedy: never worse


def test_cuckoo_stops_at_threshold(rng: np.random.Generator) -> None:
    nests = rng.uniform(-5, 5, (25, 2))
    res = cuckoo_search(
        lambda x: -(x**2).sum(-1), nests, rng, CuckooConfig(iterations=500, threshold=-0.5)
    )
    assert res.iterations < 500 and res.log_fitness.max() >= -0.5


@pytest.fixture(scope="module")
def floor_log():
    from slamkit.datasets import load

    return load("sim-floor", seed=21)


def test_both_switches_off_equals_ufastslam(floor_log) -> None:
    log = floor_log.replace(
        times=floor_log.times[:61],
        controls=floor_log.controls[:60],
        measurements=floor_log.measurements.select(floor_log.measurements.pose_index <= 60),
        truth=None,
    )
    a = run_ufastslam(log, np.random.default_rng(3), UFastSLAMConfig(particles=8))
    b = run_hfslam(log, np.random.default_rng(3), HfSLAMConfig(particles=8, ifls=False, cso=False))
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.pose_covariances, b.pose_covariances)


@pytest.mark.parametrize("scale", [4.0, 0.25])
def test_R_converges_toward_truth(floor_log, scale: float) -> None:
    """Started with R × 4 or R / 4, the adapted diagonal (the untrained covariance-matching
    systems, cuckoo search on) ends within [0.5, 2] × the true R, and its first value is the
    start. (Measured over 60 runs of three simulations: 0.72-1.28; see the slow test.)"""
    cfg = HfSLAMConfig(particles=30, meas_cov_scale=scale)
    est = run_hfslam(floor_log, np.random.default_rng(0), cfg)
    true = np.diag(floor_log.meas_cov)
    ratio = np.asarray(est.params["R_final"]) / true
    assert (ratio > 0.5).all() and (ratio < 2.0).all()
    start = np.asarray(est.params["R_diag_history"][0]) / true
    assert np.allclose(start, scale)
    m = est.params["metrics"]
    np.testing.assert_allclose([m["r_scale_final_range"], m["r_scale_final_bearing"]], ratio)


#: two seeds here; benchmarks/bench_hfslam.py runs ten (benchmarks/results/hfslam-r-scales.md)
R_SEEDS = range(2)


@pytest.mark.slow
@pytest.mark.parametrize("dataset", ["sim-floor", "sim-large", "sim-webmap"])
def test_R_final_within_a_factor_two_from_either_start(dataset: str, request) -> None:
    """Two seeds × starts of ×0.25 and ×4 of the Log's R (30 particles, the defaults): every
    final diagonal within [0.5, 2] × the true R. Measured over ten seeds (120 values):
    log-scale mean −0.095, sd 0.122, range 0.72-1.28; a bound at ln 0.5 = 4.9 sd below the mean
    (ln 2: 6.5 sd above) fails by chance with probability < 10⁻⁶ per value under a normal
    approximation, < 10⁻⁵ over the 24 values here."""
    from slamkit.datasets import load

    data_dir = request.getfixturevalue("shared_data") if dataset == "sim-webmap" else None
    worst = []
    for seed in R_SEEDS:
        log = load(dataset, seed=seed, data_dir=data_dir)
        true = np.diag(log.meas_cov)
        for scale in (0.25, 4.0):
            cfg = HfSLAMConfig(particles=30, meas_cov_scale=scale)
            est = run_hfslam(log, np.random.default_rng(1000 + seed), cfg)
            worst.append(np.asarray(est.params["R_final"]) / true)
    ratio = np.array(worst)
    assert (ratio > 0.5).all() and (ratio < 2.0).all(), ratio


def test_plot_noise_adaptation_draws_every_diagonal_and_the_truth(rng: np.random.Generator) -> None:
    """One panel per diagonal of R, one line per history (median over runs) and the true value;
    a history of the wrong shape is refused with its label."""
    from matplotlib.figure import Figure

    from slamkit.errors import EvaluationError
    from slamkit.plotting import plot_noise_adaptation

    true = np.array([0.01, 3e-4])
    runs = true * np.exp(rng.normal(0, 0.1, (5, 40, 2)))
    fig = plot_noise_adaptation({"a": runs, "b": runs[0]}, true, times=np.arange(40) * 0.1)
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    for ax, t in zip(fig.axes, true, strict=True):
        ys = [line.get_ydata() for line in ax.get_lines()]
        assert len(ys) == 3  # two histories and the true value
        np.testing.assert_allclose(ys[-1], t)
    with pytest.raises(EvaluationError, match="'bad'"):
        plot_noise_adaptation({"bad": np.ones((40, 3))}, true)


def _floor_prefix(log, n: int):
    return log.replace(
        times=log.times[: n + 1],
        controls=log.controls[:n],
        truth=None,
        measurements=log.measurements.select(log.measurements.pose_index <= n),
    )


@pytest.mark.parametrize("scale", [4.0, 0.25])
def test_ifls_bounds_hold_where_the_unbounded_R_leaves_them(floor_log, scale: float) -> None:
    """Started at R × 4 (or ¼) the unbounded adaptation moves R toward the truth, i.e. below
    ½ (above 2) × its start; with ``ifls_bounds=(0.5, 2)`` every step's R stays in
    [0.5, 2] × R(0) and reaches the bound it was heading for; bounds that never bind, (0, 10¹²),
    change nothing (the floor alone, bit for bit)."""
    log = _floor_prefix(floor_log, 150)
    R0 = scale * np.diag(log.meas_cov)

    def run(bounds):
        cfg = HfSLAMConfig(particles=6, cso=False, meas_cov_scale=scale, ifls_bounds=bounds)
        est = run_hfslam(log, np.random.default_rng(0), cfg)
        return est, np.asarray(est.params["R_diag_history"]) / R0

    free, h_free = run(None)
    toward = h_free.min(0) if scale > 1 else h_free.max(0)
    assert ((toward < 0.5) if scale > 1 else (toward > 2.0)).all()  # precondition: leaves them
    _, h = run((0.5, 2.0))
    assert (h >= 0.5 - 1e-12).all() and (h <= 2.0 + 1e-12).all()
    np.testing.assert_allclose(h[-1], 0.5 if scale > 1 else 2.0)
    same, h_same = run((0.0, 1e12))
    np.testing.assert_array_equal(h_same, h_free)
    np.testing.assert_array_equal(same.poses, free.poses)


@pytest.mark.parametrize("bounds", [(2.0, 4.0), (0.25, 0.5), (-1.0, 4.0), (1.0,), "0.5", "a,b"])
def test_ifls_bounds_must_contain_the_start(bounds) -> None:
    with pytest.raises(EstimatorError, match="ifls_bounds"):
        HfSLAMConfig(ifls_bounds=bounds)  # type: ignore[arg-type]


def test_ifls_bounds_from_the_registry_and_command_line() -> None:
    from slamkit.experiments.methods import get_method, make_config

    info = get_method("hfslam")
    assert make_config(info, {"ifls_bounds": [0.25, 4]}).ifls_bounds == (0.25, 4.0)
    assert make_config(info, {"ifls_bounds": "0.25,4"}).ifls_bounds == (0.25, 4.0)
    assert make_config(info, {"ifls_bounds": "none"}).ifls_bounds is None


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.4, -0.2, 0.1)])
def test_cuckoo_fitness_is_eq54(rng: np.random.Generator, offset) -> None:
    """Eq. 54's bearing-range log-fitness: the numpy expression on non-contiguous views (as
    ``_cuckoo`` passes them), masks and a correlated R⁻¹ included, is −½ Σ νᵀ R⁻¹ ν by a per-row
    loop, and the compiled one-nest fitness equals it."""
    from slamkit.filtering import _hfslam_kernels as hk
    from slamkit.filtering.hfslam_weights import _br_arrays, br_log_fitness_numpy
    from slamkit.geometry import compose, wrap

    N, L, J = 13, 9, 5
    mu_all = rng.uniform(-8, 8, (N, L, 2))
    cols = rng.choice(L, J, replace=False)
    mu = mu_all[:, cols]
    seen = rng.random((N, J)) < 0.7
    z = np.column_stack([rng.uniform(1, 9, J), rng.uniform(-np.pi, np.pi, J)])
    R = np.tile([[0.04, 0.002], [0.002, 0.0025]], (J, 1, 1)) * rng.uniform(0.5, 2, (J, 1, 1))
    Rinv = np.linalg.inv(R)
    off = np.asarray(offset)
    poses = np.column_stack([rng.normal(0, 2, (N, 2)), rng.uniform(-np.pi, np.pi, N)])
    a = br_log_fitness_numpy(mu, seen, Rinv, z, off)(poses)
    lm, rinv, zc = _br_arrays(mu, seen, Rinv, z)
    b = [hk._fitness(*poses[k], k, lm, rinv, zc, off, bool(off.any())) for k in range(N)]
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
    sp = compose(poses, off)
    want = np.zeros(N)
    for k in range(N):  # the reference loop
        for j in range(J):
            if seen[k, j]:
                d = mu[k, j] - sp[k, :2]
                nu = z[j] - [np.hypot(*d), np.arctan2(d[1], d[0]) - sp[k, 2]]
                nu[1] = wrap(nu[1])
                want[k] -= 0.5 * nu @ Rinv[j] @ nu
    assert np.ptp(want) > 1.0
    np.testing.assert_allclose(a, want, rtol=1e-10, atol=1e-10)


def test_r_scales_reach_metrics_json(floor_log, tmp_path: Path) -> None:
    """``slamkit run``'s metrics.json carries Hf SLAM's final R over the Log's R (the run's
    ``params["metrics"]``), and reading the file back keeps them."""
    import json

    from slamkit.evaluation import Metrics
    from slamkit.experiments.runner import head
    from slamkit.experiments.single import run_single

    log = head(floor_log, 80)
    res = run_single(
        "hfslam",
        log,
        tmp_path / "run",
        options={"particles": 5},
        seed=3,
        figure=False,
        say=lambda s: None,
    )
    data = json.loads((res.out / "metrics.json").read_text())
    scale = np.asarray(res.estimate.params["R_final"]) / np.diag(log.meas_cov)
    np.testing.assert_allclose([data["r_scale_final_range"], data["r_scale_final_bearing"]], scale)
    back = Metrics.from_dict(data)
    assert back["r_scale_final_range"] == data["r_scale_final_range"]
    assert back.to_dict() == data

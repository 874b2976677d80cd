"""Hf SLAM's compiled kernels equal their numpy references on the same random numbers: the cuckoo
search of a step (headings across ±π, a sensor offset, a stopping threshold), the adaptation's
rows (plain and differenced, gated), the window's moments, eq. 56's likelihood and the stacked
IFLS output."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from slamkit.datasets import load
from slamkit.filtering import _hfslam_kernels as hk
from slamkit.filtering.hfslam import HfSLAMConfig, _make_runner
from slamkit.filtering.hfslam_adaptation import NoiseAdaptation
from slamkit.filtering.hfslam_weights import step_likelihood
from slamkit.filtering.ifls import IFLSParams, IFLSStack, ifls_output
from slamkit.filtering.ufastslam_updates import StepInnovations, UParticles
from slamkit.models import BearingRangeSensor


@pytest.fixture(scope="module")
def floor_log():
    return load("sim-floor", seed=4)


def _state(rng: np.random.Generator, N: int, L: int, heading: float) -> UParticles:
    """``N`` particles around a pose with heading ``heading``, each with its own noisy copy of
    ``L`` landmarks, most of them seen."""
    st = UParticles.initial([1.0, -2.0, heading], N, L)
    lm = rng.uniform(-10, 10, (L, 2))
    mu = lm + rng.normal(0, 0.2, (N, L, 2))
    seen = rng.random((N, L)) < 0.8
    return dataclasses.replace(st, mu=mu, seen=seen)


def _measure(rng, pose, lm, offset, J):
    sensor = BearingRangeSensor(offset=np.asarray(offset, dtype=float))
    z = np.asarray(sensor.h(pose[None], lm[None]))[0]
    return z + rng.normal(0, [0.1, 0.02], (J, 2))


@pytest.mark.parametrize("heading", [0.3, np.pi - 0.01])
@pytest.mark.parametrize("threshold", [None, 4.0])
def test_cuckoo_step_numba_equals_numpy(
    floor_log, rng: np.random.Generator, heading: float, threshold: float | None
) -> None:
    """One step's search (the runner's ``_cuckoo``) from the same generator state: the compiled
    search gives the numpy one's nests and iteration count; headings near ±π are moved in the
    chart (no nest jumps by 2π) and wrapped back."""
    N, L = 30, 12
    st = _state(rng, N, L, heading)
    cols = np.array([1, 4, 5, 9, 11])
    xs = st.x + rng.normal(0, [0.3, 0.3, 0.05], (N, 3))
    xs[:, 2] = (xs[:, 2] + np.pi) % (2 * np.pi) - np.pi
    R = np.tile(np.diag([0.01, 3e-4]), (len(cols), 1, 1))
    out = {}
    for backend in ("numpy", "numba"):
        cfg = HfSLAMConfig(particles=N, backend=backend, cso_iterations=8, cso_threshold=threshold)
        runner, *_ = _make_runner(floor_log, np.random.default_rng(0), cfg, None)
        z = _measure(
            np.random.default_rng(9), st.x[0], st.mu[0, cols], runner.sensor.offset, len(cols)
        )
        runner.rng = np.random.default_rng(77)
        out[backend] = (runner._cuckoo(st, xs.copy(), cols, z, R), runner.cso_iterations_run)
    (a, ia), (b, ib) = out["numpy"], out["numba"]
    assert ia == ib > 0
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    assert not np.allclose(a, xs)  # the search moved some nests
    assert (np.abs(a[:, 2]) <= np.pi).all()
    dh = np.abs((a[:, 2] - xs[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    assert dh.max() < 0.5  # moved in the chart, not across it


def _batch(rng, N, J, m, p_had=0.7):
    nu = rng.normal(0, 1, (N, J, m)) * np.sqrt([0.02, 5e-4][:m])
    A = rng.normal(0, 1, (N, J, m, m)) * 0.05
    S = (
        np.diag([0.01, 3e-4][:m]) * (1.5 + rng.random((N, J, 1, 1)))
        + A @ np.swapaxes(A, -1, -2) * 0.01
    )
    had = rng.random((N, J)) < p_had
    had[:, 0] = False  # a row no particle has mapped
    return nu, S, had


@pytest.mark.parametrize("innovations", ["plain", "differenced"])
@pytest.mark.parametrize("gate", [None, 0.9])
@pytest.mark.parametrize("m", [1, 2])
def test_adaptation_rows_numba_equal_numpy(
    rng: np.random.Generator, innovations: str, gate: float | None, m: int
) -> None:
    """Three batches through ``NoiseAdaptation.rows`` and ``push`` (a window of 7 rows, overflowed),
    compiled and numpy: the same rows, the same pair memory, the same ``Ĉ`` and ``X``; a row no
    particle has never enters."""
    N, J, L = 9, 6, 8
    cfg = HfSLAMConfig(ifls_window=7, ifls_gate=gate, ifls_innovations=innovations)  # type: ignore[arg-type]
    r0 = np.array([0.01, 3e-4])[:m]
    ad = {c: NoiseAdaptation.start(r0, cfg, N, L, c) for c in (False, True)}
    w = rng.dirichlet(np.ones(N))
    slot = np.tile(rng.permutation(L)[:J], (N, 1))
    ident = slot + 100
    for t in (0.0, 0.5, 1.0, 3.0):  # the last batch is past the pair gap
        nu, S, had = _batch(rng, N, J, m)
        got = {}
        for c, a in ad.items():
            rr, A = a.rows(nu, S, had, w, slot, ident, t, cfg.ifls_pair_gap)
            a.push(rr, A)
            got[c] = (rr, A, *(a.moments_now() if a.size else ()))
        for x, y in zip(got[False], got[True], strict=True):
            np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-15)
        assert len(got[False][0]) <= J - 1
        a, b = ad[False], ad[True]
        assert (a.size, a.pos) == (b.size, b.pos)
        if innovations == "differenced":
            np.testing.assert_array_equal(b.pairs.nu, a.pairs.nu)
            np.testing.assert_array_equal(b.pairs.t, a.pairs.t)
        a.r = b.r = a.r * 1.3  # the next batch is made with another R
    assert ad[False].size > 0


@pytest.mark.parametrize("m", [1, 2])
def test_rows_loglik_equals_numpy(rng: np.random.Generator, m: int) -> None:
    N, J = 11, 5
    inn = StepInnovations()
    for _ in range(2):
        nu, S, had = _batch(rng, N, J, m)
        inn.rows.append(np.arange(J))
        inn.nu.append(nu)
        inn.S.append(S)
        inn.had.append(had)
    a = step_likelihood(inn, N, "numpy")
    b = step_likelihood(inn, N, "numba")
    np.testing.assert_allclose(b, a, rtol=1e-12)
    # eq. 56's p(z | x) by hand for particle 0
    want = 0.0
    for nu, S, had in zip(inn.nu, inn.S, inn.had, strict=True):
        for j in np.flatnonzero(had[0]):
            v, C = nu[0, j], S[0, j]
            want -= 0.5 * (
                v @ np.linalg.solve(C, v) + np.log(np.linalg.det(C)) + m * np.log(2 * np.pi)
            )
    assert a[0] == pytest.approx(want, rel=1e-12)


def test_stacked_ifls_output_equals_each_system(rng: np.random.Generator) -> None:
    """The stacked output (numpy and compiled) = each system's own eq. 48."""
    ps = []
    for _ in range(2):
        p = IFLSParams.grid(beta=0.3)
        v = p.to_vector() + rng.normal(0, 0.2, p.to_vector().shape)
        p = p.from_vector(v)
        ps.append(
            dataclasses.replace(
                p,
                s_mu_up=np.abs(p.s_mu_up) + 0.5,
                s_mu_lo=np.abs(p.s_mu_lo) + 0.3,
                s_nu_up=np.abs(p.s_nu_up) + 0.3,
                s_nu_lo=np.abs(p.s_nu_lo) + 0.5,
            )
        )
    stack = IFLSStack(ps)
    for _ in range(5):
        X = rng.normal(0, 1, (2, 2))
        want = np.array([ifls_output(p, X[i]) for i, p in enumerate(ps)])
        np.testing.assert_allclose(stack.output(X), want, rtol=1e-12)
        np.testing.assert_allclose(hk.ifls_output_stacked(X, *stack.stacked), want, rtol=1e-12)


def test_covariance_matching_systems_output_minus_gain_times_mismatch(
    rng: np.random.Generator,
) -> None:
    """The untrained default: ``F(x) = −gain · x₁`` wherever the inputs are."""
    for gain in (1.0, 0.4):
        p = IFLSParams.covariance_matching(gain)
        X = rng.normal(0, 2, (50, 2))
        np.testing.assert_allclose(ifls_output(p, X), -gain * X[:, 0], rtol=1e-10, atol=1e-12)


def test_whole_run_numba_equals_numpy(floor_log) -> None:
    """200 steps of Hf SLAM with every part on (cuckoo search, differenced gated adaptation)
    from the same seed: trajectory and adapted R of the compiled path = the numpy path's to
    10⁻⁶ relative. Both make the same moves from the same random numbers; the greedy search
    and the weights compound the ~10⁻¹⁶ rounding differences of the two arithmetics (measured
    after 250 steps: 4·10⁻⁸ on log-weights, 3·10⁻⁹ m on poses)."""
    from slamkit.experiments.runner import head
    from slamkit.filtering.hfslam import run_hfslam_traced

    log = head(floor_log, 200)
    out = {}
    for backend in ("numpy", "numba"):
        cfg = HfSLAMConfig(particles=10, backend=backend)
        out[backend] = run_hfslam_traced(log, np.random.default_rng(11), cfg)
    (ea, ta), (eb, tb) = out["numpy"], out["numba"]
    assert ea.params["cso_iterations_run"] == eb.params["cso_iterations_run"] > 0
    np.testing.assert_allclose(eb.poses, ea.poses, rtol=0, atol=1e-6)
    assert len(ta.steps) > 50
    np.testing.assert_allclose(tb.R_diag, ta.R_diag, rtol=1e-6)
    assert np.ptp(ta.R_diag[:, 0]) > 0  # R was adapted


@pytest.mark.parametrize("rank", [3, 2])
def test_log_prior_over_proposal_numba_equals_numpy_and_the_densities(
    rng: np.random.Generator, rank: int
) -> None:
    """The corrected weight's ratio: compiled = numpy, on a full-rank and a rank-2 predicted
    covariance (a 2-D control noise right after a sampled pose); full rank: the two Gaussian
    log-densities themselves; zero where the proposal is the prediction."""
    from scipy.stats import multivariate_normal

    from slamkit.filtering.hfslam_weights import log_prior_over_proposal as ref

    N = 12
    G = rng.normal(0, 0.3, (N, 3, rank))
    P_prior = G @ np.swapaxes(G, -1, -2) + (1e-4 * np.eye(3) if rank == 3 else 0.0)
    K = rng.uniform(0.2, 0.8, (N, 1, 1))
    P_prop = K * P_prior  # inside the prior's range
    x_prior = rng.normal(0, 1, (N, 3))
    x_prop = x_prior + (G @ rng.normal(0, 0.3, (N, rank, 1)))[..., 0]
    x = x_prop + (G @ rng.normal(0, 0.3, (N, rank, 1)))[..., 0]
    a = ref(x.copy(), x_prior, P_prior, x_prop, P_prop)
    b = hk.log_prior_over_proposal(x, x_prior, P_prior, x_prop, P_prop)
    np.testing.assert_allclose(b, a, rtol=1e-8, atol=1e-8)
    assert np.ptp(a) > 0.1
    if rank == 3:
        want = [
            multivariate_normal(x_prior[n], P_prior[n]).logpdf(x[n])
            - multivariate_normal(x_prop[n], P_prop[n]).logpdf(x[n])
            for n in range(N)
        ]
        np.testing.assert_allclose(a, want, rtol=1e-8, atol=1e-8)
    same = hk.log_prior_over_proposal(x, x_prior, P_prior, x_prior.copy(), P_prior)
    np.testing.assert_allclose(same, 0.0, atol=1e-9)

"""HMM core (slamkit.topological.hmm): closed forms, brute force, and hmmlearn equivalence."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from slamkit.errors import EstimatorError
from slamkit.numerics import logsumexp
from slamkit.topological.hmm import (
    HMM,
    DirichletPrior,
    backward,
    baum_welch,
    baum_welch_step,
    expected_counts,
    forward,
    forward_backward,
    online_update,
    scaled_forward_backward,
    shared_expected_counts,
    viterbi,
)


def random_hmm(rng: np.random.Generator, n: int, k: int, zeros: bool = False) -> HMM:
    A = rng.dirichlet(np.ones(n), size=n)
    B = rng.dirichlet(np.ones(k), size=n)
    pi = rng.dirichlet(np.ones(n))
    if zeros:  # forbid some transitions (a topological graph is sparse)
        mask = rng.random((n, n)) < 0.4
        np.fill_diagonal(mask, False)
        A = np.where(mask, 0.0, A)
        A /= A.sum(axis=1, keepdims=True)
    return HMM.from_probs(A, B, pi)


def brute_force(hmm: HMM, obs: np.ndarray) -> tuple[float, tuple[int, ...], float]:
    """Fuentes et al. eq. 1: sum and max over all N^T state sequences."""
    best, best_p, total = (), -np.inf, []
    for path in itertools.product(range(hmm.n_states), repeat=len(obs)):
        lp = hmm.log_pi[path[0]] + hmm.log_B[path[0], obs[0]]
        for t in range(1, len(obs)):
            lp += hmm.log_A[path[t - 1], path[t]] + hmm.log_B[path[t], obs[t]]
        total.append(lp)
        if lp > best_p:
            best, best_p = path, lp
    return float(logsumexp(np.array(total))), best, best_p


# ------------------------------------------------------------------------ closed forms


@pytest.mark.parametrize("zeros", [False, True])
def test_forward_and_viterbi_equal_brute_force(rng: np.random.Generator, zeros: bool) -> None:
    hmm = random_hmm(rng, 3, 4, zeros)
    obs = rng.integers(0, 4, size=6)
    ll, path, lp = brute_force(hmm, obs)
    _, ll_f = forward(hmm, obs)
    vpath, vlp = viterbi(hmm, obs)
    assert ll_f == pytest.approx(ll, abs=1e-12)
    assert tuple(vpath) == path
    assert vlp == pytest.approx(lp, abs=1e-12)


def path_probabilities(hmm: HMM, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every state sequence (N^T, T) and its joint probability P(S, O | λ) by enumeration."""
    paths = np.array(list(itertools.product(range(hmm.n_states), repeat=len(obs))))
    lp = hmm.log_pi[paths[:, 0]] + hmm.log_B[paths, obs[None, :]].sum(axis=1)
    lp += hmm.log_A[paths[:, :-1], paths[:, 1:]].sum(axis=1)
    return paths, np.exp(lp)


@pytest.mark.parametrize("zeros", [False, True])
def test_backward_and_posteriors_equal_brute_force(rng: np.random.Generator, zeros: bool) -> None:
    """β_1(i) = P(o_2..o_T | S_1 = i), γ_t(i) = P(S_t = i | O) and Σ_t ξ_t(i, j) summed over all
    N^T state sequences; the scaled batch E-step gives the same γ and Σ ξ."""
    hmm = random_hmm(rng, 3, 4, zeros)
    obs = rng.integers(0, 4, size=6)
    paths, p = path_probabilities(hmm, obs)
    total = p.sum()
    # β_1(i) = Σ_{paths from i} P(S, O) / (π_i b_i(o_1))
    beta1 = np.bincount(paths[:, 0], weights=p, minlength=3) / (hmm.pi * hmm.B[:, obs[0]])
    np.testing.assert_allclose(np.exp(backward(hmm, obs)[0]), beta1, rtol=1e-10)
    gamma = np.stack([np.bincount(paths[:, t], weights=p, minlength=3) for t in range(6)]) / total
    xi = np.zeros((3, 3))
    for t in range(5):
        np.add.at(xi, (paths[:, t], paths[:, t + 1]), p / total)
    np.testing.assert_allclose(forward_backward(hmm, obs).gamma, gamma, atol=1e-12)
    post = scaled_forward_backward(hmm.log_A, hmm.log_pi, [hmm.log_B[:, obs].T])
    np.testing.assert_allclose(post.gamma[0], gamma, atol=1e-12)
    np.testing.assert_allclose(post.trans, xi, atol=1e-12)
    assert post.loglik[0] == pytest.approx(np.log(total), abs=1e-12)


def test_scaled_batch_e_step_equals_log_space_per_sequence(rng: np.random.Generator) -> None:
    """Sequences of different lengths (1, 7, 300) in one padded batch give each sequence's own
    log-space posteriors and likelihood; the long one would underflow unscaled."""
    hmm = random_hmm(rng, 5, 6, zeros=True)
    seqs = [rng.integers(0, 6, size=n) for n in (1, 7, 300)]
    post = scaled_forward_backward(hmm.log_A, hmm.log_pi, [hmm.log_B[:, o].T for o in seqs])
    for e, o in enumerate(seqs):
        ref = forward_backward(hmm, o)
        np.testing.assert_allclose(post.gamma[e, : len(o)], ref.gamma, atol=1e-10)
        assert not post.gamma[e, len(o) :].any()
        assert post.loglik[e] == pytest.approx(ref.loglik, rel=1e-12)
    assert post.loglik[2] < -300  # exp of it is below the smallest double
    stats = expected_counts(hmm, seqs)
    np.testing.assert_allclose(post.trans, stats.trans, rtol=1e-12)
    np.testing.assert_allclose(stats.trans, sum(expected_counts(hmm, [o]).trans for o in seqs))


def test_two_code_books_are_one_hmm_on_the_product_alphabet(rng: np.random.Generator) -> None:
    """Code books independent given the state are one HMM whose symbol is the pair:
    b_j(k1, k2) = b¹_j(k1) b²_j(k2). The shared E-step's counts and likelihood equal that HMM's,
    and its per-book emission counts are the pair counts' marginals."""
    h1 = random_hmm(rng, 4, 3)
    B2 = rng.dirichlet(np.ones(5), size=4)
    h2 = HMM(h1.log_A, np.log(B2), h1.log_pi)
    prod = HMM.from_probs(h1.A, (h1.B[:, :, None] * B2[:, None, :]).reshape(4, 15), h1.pi)
    seqs = [(rng.integers(0, 3, size=n), rng.integers(0, 5, size=n)) for n in (40, 25)]
    shared = shared_expected_counts([h1, h2], seqs)
    ref = expected_counts(prod, [a * 5 + b for a, b in seqs])
    assert shared.loglik == pytest.approx(ref.loglik, rel=1e-12)
    np.testing.assert_allclose(shared.trans, ref.trans, rtol=1e-10)
    pair = ref.obs.reshape(4, 3, 5)
    np.testing.assert_allclose(shared.obs[0], pair.sum(axis=2), atol=1e-10)
    np.testing.assert_allclose(shared.obs[1], pair.sum(axis=1), atol=1e-10)


def test_likelihood_from_any_time_step(rng: np.random.Generator) -> None:
    """Fuentes et al. eq. 4: Σ_i α_t(i) β_t(i) = P(O | λ) for every t."""
    hmm = random_hmm(rng, 5, 6, zeros=True)
    obs = rng.integers(0, 6, size=40)
    la, ll = forward(hmm, obs)
    lb = backward(hmm, obs)
    np.testing.assert_allclose(logsumexp(la + lb, axis=1), ll, atol=1e-10)
    post = forward_backward(hmm, obs)
    np.testing.assert_allclose(post.gamma.sum(axis=1), 1.0, atol=1e-12)


def test_expected_transitions_equal_explicit_xi(rng: np.random.Generator) -> None:
    hmm = random_hmm(rng, 4, 3)
    obs = rng.integers(0, 3, size=25)
    post = forward_backward(hmm, obs)
    xi = (
        post.log_alpha[:-1, :, None]
        + hmm.log_A[None]
        + (hmm.log_B[:, obs[1:]].T + post.log_beta[1:])[:, None, :]
        - post.loglik
    )
    stats = expected_counts(hmm, [obs])
    np.testing.assert_allclose(stats.trans, np.exp(xi).sum(axis=0), rtol=1e-12, atol=1e-14)
    # Σ_j ξ_t(i, j) = γ_t(i) (Fuentes et al. §4.1)
    np.testing.assert_allclose(stats.trans.sum(axis=1), post.gamma[:-1].sum(axis=0), rtol=1e-12)


def test_baum_welch_does_not_decrease_likelihood(rng: np.random.Generator) -> None:
    hmm = random_hmm(rng, 4, 5)
    seqs = [rng.integers(0, 5, size=60) for _ in range(3)]
    lls = []
    for _ in range(8):
        hmm, ll = baum_welch_step(hmm, seqs)
        lls.append(ll)
    assert np.all(np.diff(lls) >= -1e-9)


def sample(hmm: HMM, n: int, T: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` symbol sequences (n, T) drawn from ``hmm`` (inverse-CDF draws, all sequences at
    once)."""

    def draw(p: np.ndarray) -> np.ndarray:  # one index per row of p by its probabilities
        u = rng.random(len(p))
        return np.minimum((np.cumsum(p, axis=1) < u[:, None]).sum(axis=1), p.shape[1] - 1)

    s = draw(np.broadcast_to(hmm.pi, (n, hmm.n_states)))
    out = np.empty((n, T), dtype=np.int64)
    for t in range(T):
        out[:, t] = draw(hmm.B[s])
        s = draw(hmm.A[s])
    return out


def test_baum_welch_recovers_a_known_model(rng: np.random.Generator) -> None:
    """From 50 sequences of 200 steps of a known 3-state, 4-symbol HMM and a random start, EM
    raises the likelihood at every iteration and recovers A and B (up to relabelling the states)
    within 0.05 in every entry: with ~3000 visits per state an entry's standard error is below
    0.01, so the bound is over 5 standard errors."""
    from scipy.optimize import linear_sum_assignment

    A = np.array([[0.8, 0.15, 0.05], [0.1, 0.8, 0.1], [0.05, 0.15, 0.8]])
    B = np.array([[0.7, 0.2, 0.05, 0.05], [0.05, 0.7, 0.2, 0.05], [0.05, 0.05, 0.2, 0.7]])
    truth = HMM.from_probs(A, B, np.full(3, 1 / 3))
    seqs = [[o] for o in sample(truth, 50, 200, rng)]
    A0 = 0.5 * np.eye(3) + 0.5 * rng.dirichlet(np.ones(3), size=3)  # sticky, else random
    start = HMM.from_probs(A0, rng.dirichlet(np.ones(4), size=3), np.full(3, 1 / 3))
    fit = baum_welch([start], seqs, n_iter=300, tol=1e-7, update="ste")
    assert fit.converged
    assert np.all(np.diff(fit.loglik) >= -1e-9 * np.abs(fit.loglik[1:]))
    assert fit.loglik[-1] > fit.loglik[0] + 100
    h = fit.hmms[0]
    _, perm = linear_sum_assignment(-(B @ h.B.T))  # state i of the truth is state perm[i]
    np.testing.assert_allclose(h.A[np.ix_(perm, perm)], A, atol=0.05)
    np.testing.assert_allclose(h.B[perm], B, atol=0.05)


def test_map_baum_welch_never_lowers_the_posterior(rng: np.random.Generator) -> None:
    """With a Dirichlet prior EM maximises log P(O | λ) + Σ count · log p: that objective never
    falls, for two code books sharing A."""
    h1 = random_hmm(rng, 5, 6)
    h2 = HMM(h1.log_A, np.log(rng.dirichlet(np.ones(4), size=5)), h1.log_pi)
    seqs = [(rng.integers(0, 6, size=80), rng.integers(0, 4, size=80)) for _ in range(3)]
    prior = DirichletPrior(rng.random((5, 5)), (np.full((5, 6), 0.5), np.full((5, 4), 0.5)))
    fit = baum_welch([h1, h2], seqs, prior=prior, n_iter=30, tol=0.0)
    assert len(fit.objective) == 30
    assert np.all(np.diff(fit.objective) >= -1e-9 * np.abs(fit.objective[1:]))
    np.testing.assert_array_equal(fit.hmms[0].log_A, fit.hmms[1].log_A)


def test_online_update_with_full_step_is_batch_em(rng: np.random.Generator) -> None:
    hmm = random_hmm(rng, 4, 5)
    seqs = [rng.integers(0, 5, size=50)]
    running = expected_counts(hmm, [rng.integers(0, 5, size=80)])
    online, _ = online_update(hmm, running, seqs, step_size=1.0, update="ste")
    batch, _ = baum_welch_step(hmm, seqs)
    np.testing.assert_allclose(online.A, batch.A, atol=1e-12)
    np.testing.assert_allclose(online.B, batch.B, atol=1e-12)


def test_bad_observations_are_named() -> None:
    hmm = HMM.from_probs(np.eye(2) * 0.5 + 0.25, np.full((2, 3), 1 / 3), [0.5, 0.5])
    with pytest.raises(EstimatorError, match="symbols must be in 0..2"):
        forward(hmm, np.array([0, 3]))
    with pytest.raises(EstimatorError, match="sums to"):
        HMM.from_probs([[0.5, 0.4], [0.5, 0.5]], np.full((2, 3), 1 / 3), [0.5, 0.5])


# ------------------------------------------------------------------------ hmmlearn equivalence


def _hmmlearn_model(hmm: HMM, n_iter: int = 1):
    hmmlearn_hmm = pytest.importorskip("hmmlearn.hmm")
    m = hmmlearn_hmm.CategoricalHMM(
        n_components=hmm.n_states,
        n_features=hmm.n_symbols,
        n_iter=n_iter,
        tol=-np.inf,
        params="ste",
        init_params="",
        implementation="log",
    )
    m.startprob_ = hmm.pi
    m.transmat_ = hmm.A
    m.emissionprob_ = hmm.B
    return m


@pytest.mark.parametrize("case", range(4))
def test_equal_to_hmmlearn(case: int) -> None:
    rng = np.random.default_rng(100 + case)
    n, k = [(3, 4), (6, 10), (12, 8), (20, 30)][case]
    hmm = random_hmm(rng, n, k, zeros=case % 2 == 1)
    seqs = [rng.integers(0, k, size=int(rng.integers(50, 300))) for _ in range(3)]
    X = np.concatenate(seqs)[:, None]
    lengths = [len(s) for s in seqs]
    ref = _hmmlearn_model(hmm)
    # forward log likelihood
    _, ll = forward(hmm, seqs[0])
    assert abs(ll - ref.score(seqs[0][:, None])) < 1e-9
    # Viterbi path and its probability
    path, lp = viterbi(hmm, seqs[1])
    ref_lp, ref_path = ref.decode(seqs[1][:, None], algorithm="viterbi")
    np.testing.assert_array_equal(path, ref_path)
    assert abs(lp - ref_lp) < 1e-9
    # posteriors
    np.testing.assert_allclose(
        forward_backward(hmm, seqs[2]).gamma, ref.predict_proba(seqs[2][:, None]), atol=1e-9
    )
    # one Baum-Welch step over several sequences
    new, ll_old = baum_welch_step(hmm, seqs)
    ref.fit(X, lengths)
    np.testing.assert_allclose(new.pi, ref.startprob_, atol=1e-9)
    np.testing.assert_allclose(new.A, ref.transmat_, atol=1e-9)
    np.testing.assert_allclose(new.B, ref.emissionprob_, atol=1e-9)
    assert abs(ll_old - ref.monitor_.history[-1]) < 1e-9 * max(1.0, abs(ll_old))

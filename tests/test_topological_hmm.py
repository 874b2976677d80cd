"""HMM core (slamkit.topological.hmm): closed forms, brute force, and hmmlearn equivalence."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from slamkit.errors import EstimatorError
from slamkit.topological.hmm import (
    HMM,
    backward,
    baum_welch_step,
    expected_counts,
    forward,
    forward_backward,
    logsumexp,
    online_update,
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
    """Seed 004 eq. 1: sum and max over all N^T state sequences."""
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


def test_logsumexp_handles_minus_infinity() -> None:
    assert logsumexp(np.array([-np.inf, -np.inf])) == -np.inf
    assert np.isclose(logsumexp(np.array([0.0, -np.inf])), 0.0)
    assert np.isclose(logsumexp(np.log([0.25, 0.75])), 0.0)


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


def test_likelihood_from_any_time_step(rng: np.random.Generator) -> None:
    """Seed 004 eq. 4: Σ_i α_t(i) β_t(i) = P(O | λ) for every t."""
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
    # Σ_j ξ_t(i, j) = γ_t(i) (seed 004 §4.1)
    np.testing.assert_allclose(stats.trans.sum(axis=1), post.gamma[:-1].sum(axis=0), rtol=1e-12)


def test_baum_welch_does_not_decrease_likelihood(rng: np.random.Generator) -> None:
    hmm = random_hmm(rng, 4, 5)
    seqs = [rng.integers(0, 5, size=60) for _ in range(3)]
    lls = []
    for _ in range(8):
        hmm, ll = baum_welch_step(hmm, seqs)
        lls.append(ll)
    assert np.all(np.diff(lls) >= -1e-9)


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

hmmlearn_hmm = pytest.importorskip("hmmlearn.hmm")


def _hmmlearn_model(hmm: HMM, n_iter: int = 1):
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

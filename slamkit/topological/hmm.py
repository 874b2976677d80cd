"""Discrete hidden Markov models in log space: forward, backward, forward-backward, Viterbi,
Baum-Welch (batch and online).

A model ``λ = (A, B, π)`` (seed 004 §3.1) over N hidden states and K observation symbols is kept
as logarithms: ``log_A[i, j] = log P(S_t = j | S_{t−1} = i)``, ``log_B[j, k] = log P(O_t = k |
S_t = j)``, ``log_pi[i] = log P(S_1 = i)``. Zero probabilities are ``−inf`` and handled exactly
(a ``logsumexp`` over all ``−inf`` is ``−inf``, never a NaN).

A recursion in time is a Python loop over t with one ``(N, N)`` numpy expression per step; the
sums over t of the Baum-Welch statistics are matrix products.

References
----------
O. Fuentes, J. Savage, L. Contreras, "A SLAM system based on Hidden Markov Models" (seed 004),
§3.1 eqs. 1-4 (forward, backward, likelihood), §4.1 (ξ, γ and the Baum-Welch re-estimates),
§4.3 (Viterbi).
L. R. Rabiner, "A tutorial on hidden Markov models and selected applications in speech
recognition", Proc. IEEE 77(2), 1989 (seed 004's ref. [15]).
O. Cappé, E. Moulines, "On-line expectation-maximization algorithm for latent data models",
J. R. Stat. Soc. B 71(3), 2009 (the stepwise update used by :func:`online_update`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import EstimatorError

__all__ = [
    "HMM",
    "Posteriors",
    "SufficientStats",
    "backward",
    "baum_welch_step",
    "expected_counts",
    "forward",
    "forward_backward",
    "logsumexp",
    "m_step",
    "online_update",
    "viterbi",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def logsumexp(a: ArrayLike, axis: int | None = None) -> FloatArray:
    """``log Σ exp(a)`` along ``axis``, exact for entries of ``−inf`` (all ``−inf`` gives
    ``−inf``)."""
    x = np.asarray(a, dtype=float)
    m = np.max(x, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(x - m), axis=axis, keepdims=True)) + m
    return np.asarray(np.squeeze(out, axis=axis) if axis is not None else out.reshape(()))


def _log(p: ArrayLike) -> FloatArray:
    with np.errstate(divide="ignore"):
        return np.log(np.asarray(p, dtype=float))


@dataclass(frozen=True, eq=False)
class HMM:
    """A discrete HMM ``λ = (A, B, π)`` held as log probabilities (seed 004 §3.1).

    Build one from probabilities with :meth:`from_probs`. Rows of ``A`` and ``B`` and ``π`` must
    sum to one (checked to 1e-9).
    """

    log_A: FloatArray
    log_B: FloatArray
    log_pi: FloatArray

    def __post_init__(self) -> None:
        A = np.asarray(self.log_A, dtype=float)
        B = np.asarray(self.log_B, dtype=float)
        pi = np.asarray(self.log_pi, dtype=float)
        n = len(pi)
        if A.shape != (n, n) or B.ndim != 2 or B.shape[0] != n:
            raise EstimatorError(
                f"HMM: shapes log_A {A.shape}, log_B {B.shape}, log_pi {pi.shape} do not agree "
                "(need (N, N), (N, K), (N,))"
            )
        for name, arr in (("A", A), ("B", B), ("pi", pi[None, :])):
            if np.isnan(arr).any() or (arr > 1e-12).any():
                raise EstimatorError(f"HMM: log_{name} has NaN or a probability above one")
            s = np.exp(logsumexp(arr, axis=1))
            if np.abs(s - 1.0).max() > 1e-9:
                row = int(np.argmax(np.abs(s - 1.0)))
                raise EstimatorError(f"HMM: row {row} of {name} sums to {s[row]!r}, not 1")
        for name, arr in (("log_A", A), ("log_B", B), ("log_pi", pi)):
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @classmethod
    def from_probs(cls, A: ArrayLike, B: ArrayLike, pi: ArrayLike) -> HMM:
        return cls(_log(A), _log(B), _log(pi))

    @property
    def n_states(self) -> int:
        return len(self.log_pi)

    @property
    def n_symbols(self) -> int:
        return int(self.log_B.shape[1])

    @property
    def A(self) -> FloatArray:
        return np.exp(self.log_A)

    @property
    def B(self) -> FloatArray:
        return np.exp(self.log_B)

    @property
    def pi(self) -> FloatArray:
        return np.exp(self.log_pi)

    def with_pi(self, pi: ArrayLike | None) -> HMM:
        """The same model with initial distribution ``pi`` (``None``: uniform, the kidnapped
        robot's "no initial conditions", seed 004 §5.2)."""
        if pi is None:
            pi = np.full(self.n_states, 1.0 / self.n_states)
        return HMM(self.log_A, self.log_B, _log(pi))

    def check_obs(self, obs: ArrayLike) -> IntArray:
        o = np.asarray(obs)
        if o.ndim != 1 or len(o) == 0 or not np.issubdtype(o.dtype, np.integer):
            raise EstimatorError(
                f"HMM: observations must be a non-empty 1-D integer array, got {o.dtype} {o.shape}"
            )
        if o.min() < 0 or o.max() >= self.n_symbols:
            raise EstimatorError(
                f"HMM: observation symbols must be in 0..{self.n_symbols - 1}, got "
                f"{o.min()}..{o.max()}"
            )
        return o.astype(np.int64)


def forward(hmm: HMM, obs: ArrayLike) -> tuple[FloatArray, float]:
    """Forward algorithm (seed 004 eq. 2): ``log α_t(j)`` (T, N) and ``log P(O | λ)``.

    ``α_1(j) = π_j b_j(o_1)``, ``α_{t+1}(j) = [Σ_i α_t(i) a_ij] b_j(o_{t+1})``;
    ``P(O | λ) = Σ_j α_T(j)``.
    """
    o = hmm.check_obs(obs)
    T, N = len(o), hmm.n_states
    log_alpha = np.empty((T, N))
    log_alpha[0] = hmm.log_pi + hmm.log_B[:, o[0]]
    for t in range(1, T):  # recursion in time
        log_alpha[t] = logsumexp(log_alpha[t - 1][:, None] + hmm.log_A, axis=0)
        log_alpha[t] += hmm.log_B[:, o[t]]
    return log_alpha, float(logsumexp(log_alpha[-1]))


def backward(hmm: HMM, obs: ArrayLike) -> FloatArray:
    """Backward algorithm (seed 004 eq. 3): ``log β_t(i)`` (T, N), ``β_T = 1``,
    ``β_t(i) = Σ_j a_ij b_j(o_{t+1}) β_{t+1}(j)``."""
    o = hmm.check_obs(obs)
    T, N = len(o), hmm.n_states
    log_beta = np.zeros((T, N))
    for t in range(T - 2, -1, -1):  # recursion in time
        log_beta[t] = logsumexp(
            hmm.log_A + (hmm.log_B[:, o[t + 1]] + log_beta[t + 1])[None, :], axis=1
        )
    return log_beta


@dataclass(frozen=True, eq=False)
class Posteriors:
    """Forward-backward results: ``log_alpha``, ``log_beta`` (T, N), ``gamma`` (T, N) =
    ``P(S_t = i | O, λ)`` and the log likelihood."""

    log_alpha: FloatArray
    log_beta: FloatArray
    gamma: FloatArray
    loglik: float


def forward_backward(hmm: HMM, obs: ArrayLike) -> Posteriors:
    """Smoothed state posteriors ``γ_t(i) = α_t(i) β_t(i) / P(O | λ)`` (seed 004 eq. 4 and §4.1)."""
    log_alpha, loglik = forward(hmm, obs)
    log_beta = backward(hmm, obs)
    gamma = np.exp(log_alpha + log_beta - loglik)
    return Posteriors(log_alpha, log_beta, gamma, loglik)


def viterbi(hmm: HMM, obs: ArrayLike) -> tuple[IntArray, float]:
    """Most probable state sequence (seed 004 §4.3): ``P_1(i) = π_i b_i(o_1)``,
    ``P_t(j) = max_i [P_{t−1}(i) a_ij] b_j(o_t)``, back-pointers ``S_t(j) = argmax_i``.

    Returns the path (T,) and ``log max_S P(S, O | λ)``.
    """
    o = hmm.check_obs(obs)
    T, N = len(o), hmm.n_states
    delta = hmm.log_pi + hmm.log_B[:, o[0]]
    back = np.empty((T, N), dtype=np.int64)
    back[0] = 0
    for t in range(1, T):  # recursion in time
        scores = delta[:, None] + hmm.log_A  # (i, j)
        back[t] = np.argmax(scores, axis=0)
        delta = scores[back[t], np.arange(N)] + hmm.log_B[:, o[t]]
    path = np.empty(T, dtype=np.int64)
    path[-1] = int(np.argmax(delta))
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path, float(delta[path[-1]])


@dataclass(frozen=True, eq=False)
class SufficientStats:
    """Expected counts of the E-step over one or more sequences: ``start`` (N,) = Σ γ_1,
    ``trans`` (N, N) = Σ_t ξ_t, ``obs`` (N, K) = Σ_t γ_t 1[o_t = k], with the total log
    likelihood and the number of time steps they summarise."""

    start: FloatArray
    trans: FloatArray
    obs: FloatArray
    loglik: float
    n_steps: int

    def __add__(self, other: SufficientStats) -> SufficientStats:
        return SufficientStats(
            self.start + other.start, self.trans + other.trans, self.obs + other.obs,
            self.loglik + other.loglik, self.n_steps + other.n_steps,
        )  # fmt: skip

    def scaled(self, w: float) -> SufficientStats:
        return SufficientStats(
            w * self.start, w * self.trans, w * self.obs, self.loglik, self.n_steps
        )


def expected_counts(hmm: HMM, sequences: Sequence[ArrayLike]) -> SufficientStats:
    """E-step of Baum-Welch (seed 004 §4.1) summed over ``sequences``.

    ``ξ_t(i, j) = α_t(i) a_ij b_j(o_{t+1}) β_{t+1}(j) / P(O | λ)``; its sum over t is computed as
    ``A ⊙ (Uᵀ diag(w) V)`` with ``U_t = exp(log α_t − m_t)``, ``V_t = exp(b(o_{t+1}) + log β_{t+1}
    − n_t)`` and ``w_t = exp(m_t + n_t − log P)``, shifts ``m_t, n_t`` the row maxima, so nothing
    overflows and no (T, N, N) array is formed.
    """
    N, K = hmm.n_states, hmm.n_symbols
    total: SufficientStats | None = None
    for seq in sequences:  # sequences are independent given λ
        o = hmm.check_obs(seq)
        post = forward_backward(hmm, o)
        trans = np.zeros((N, N))
        if len(o) > 1:
            la = post.log_alpha[:-1]
            lb = hmm.log_B[:, o[1:]].T + post.log_beta[1:]
            m = la.max(axis=1, keepdims=True)
            n = lb.max(axis=1, keepdims=True)
            w = np.exp(m + n - post.loglik)[:, 0]
            U = np.exp(la - m)
            V = np.exp(lb - n)
            trans = hmm.A * ((U * w[:, None]).T @ V)
        obs_counts = np.zeros((N, K))
        np.add.at(obs_counts.T, o, post.gamma)  # Σ_t γ_t(j) 1[o_t = k]
        s = SufficientStats(post.gamma[0].copy(), trans, obs_counts, post.loglik, len(o))
        total = s if total is None else total + s
    if total is None:
        raise EstimatorError("Baum-Welch: no sequences given")
    return total


def _normalise_rows(counts: FloatArray, fallback: FloatArray, what: str) -> FloatArray:
    s = counts.sum(axis=-1, keepdims=True)
    empty = (s <= 0)[..., 0]
    out = np.where(s > 0, counts / np.where(s > 0, s, 1.0), 0.0)
    if empty.any():  # a state never visited keeps its old row (nothing to re-estimate it from)
        out[empty] = fallback[empty]
    if not np.isfinite(out).all():
        raise EstimatorError(f"Baum-Welch: non-finite {what} after the M-step")
    return out


def m_step(
    hmm: HMM,
    stats: SufficientStats,
    *,
    update: str = "ste",
    pseudocount: float = 0.0,
) -> HMM:
    """M-step (seed 004 §4.1): ``π̂ = γ_1 / Σ``, ``â_ij = Σ_t ξ_t(i, j) / Σ_t Σ_j ξ_t(i, j)``,
    ``b̂_j(k) = Σ_t 1[o_t = k] γ_t(j) / Σ_t γ_t(j)``.

    ``update`` names what is re-estimated (``s`` start, ``t`` transitions, ``e`` emissions), as
    hmmlearn's ``params``. ``pseudocount`` is added to every count that is possible under the old
    model (a Dirichlet prior of ``1 + pseudocount``; 0 is the maximum-likelihood step); transitions
    and emissions of probability zero stay zero.
    """
    pi, A, B = hmm.pi, hmm.A, hmm.B
    if "s" in update:
        pi = _normalise_rows((stats.start + pseudocount * (pi > 0))[None, :], pi[None, :], "π")[0]
    if "t" in update:
        A = _normalise_rows(stats.trans + pseudocount * (A > 0), A, "A")
    if "e" in update:
        B = _normalise_rows(stats.obs + pseudocount * (B > 0), B, "B")
    return HMM.from_probs(A, B, pi)


def baum_welch_step(
    hmm: HMM, sequences: Sequence[ArrayLike], *, update: str = "ste", pseudocount: float = 0.0
) -> tuple[HMM, float]:
    """One EM iteration: the re-estimated model and the log likelihood of ``sequences`` under the
    *old* model (as hmmlearn's ``monitor_`` records it)."""
    stats = expected_counts(hmm, sequences)
    return m_step(hmm, stats, update=update, pseudocount=pseudocount), stats.loglik


def online_update(
    hmm: HMM,
    running: SufficientStats,
    batch: Sequence[ArrayLike],
    step_size: float,
    *,
    update: str = "te",
    pseudocount: float = 0.0,
) -> tuple[HMM, SufficientStats]:
    """Stepwise (online) EM on a new mini-batch (seed 004 §4.1: "a mini-batch approach can also be
    used to re-estimate the model every time a batch buffer is filled"; Cappé & Moulines 2009).

    The running statistics, per time step, are blended with the batch's:
    ``s ← (1 − η) s + η s_batch``, each normalised by its number of steps, then scaled back to the
    running count, and the model re-estimated from ``s`` (:func:`m_step`). ``η = step_size`` in
    ``(0, 1]``; ``η = 1`` forgets the past, small η changes the model a little per batch. Only
    the rows and columns of the states the batch visits change materially (seed 004 §4.1 on
    eqs. 5-6).
    """
    if not 0 < step_size <= 1:
        raise EstimatorError(f"online Baum-Welch: step_size must be in (0, 1], got {step_size!r}")
    new = expected_counts(hmm, batch)
    n_run = max(running.n_steps, 1)
    a = running.scaled((1 - step_size) / n_run)
    b = new.scaled(step_size / max(new.n_steps, 1))
    blended = SufficientStats(
        a.start + b.start, a.trans + b.trans, a.obs + b.obs, new.loglik, running.n_steps
    ).scaled(float(n_run))
    return m_step(hmm, blended, update=update, pseudocount=pseudocount), blended

"""Discrete hidden Markov models: forward, backward, forward-backward and Viterbi in log space;
Baum-Welch (batch and online) in scaled probabilities over a batch of sequences.

A model ``λ = (A, B, π)`` (Fuentes, Savage & Contreras, §3.1) over N hidden states and K
observation symbols is kept as logarithms: ``log_A[i, j] = log P(S_t = j | S_{t−1} = i)``,
``log_B[j, k] = log P(O_t = k | S_t = j)``, ``log_pi[i] = log P(S_1 = i)``. Zero probabilities
are ``−inf`` and handled exactly (a ``logsumexp`` over all ``−inf`` is ``−inf``, never a NaN).

A recursion in time is a Python loop over t with one numpy expression per step: ``(N, N)`` for
the log-space decoders, ``(E, N) @ (N, N)`` for the Baum-Welch E-step over E sequences at once
(:func:`scaled_forward_backward`); the sums over t of the statistics are matrix products.
Several HMMs that share the states, A and π and each see their own symbol stream (the dual HMM)
are trained together (:func:`baum_welch`): given the state, the streams are independent.

References
----------
O. Fuentes, J. Savage, L. Contreras, "A SLAM system based on Hidden Markov Models", §3.1
eqs. 1-4 (forward, backward, likelihood), §4.1 (ξ, γ and the Baum-Welch re-estimates), §4.3
(Viterbi).
L. R. Rabiner, "A tutorial on hidden Markov models and selected applications in speech
recognition", Proc. IEEE 77(2), 1989 (their ref. [15]; §V.A the scaled recursions).
O. Cappé, E. Moulines, "On-line expectation-maximization algorithm for latent data models",
J. R. Stat. Soc. B 71(3), 2009 (the stepwise update used by :func:`online_update`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.numerics import logsumexp  # re-exported, and used by the recursions
from slamkit.types import FloatArray, IntArray

__all__ = [
    "HMM",
    "BatchPosteriors",
    "BaumWelchFit",
    "DirichletPrior",
    "Posteriors",
    "SharedStats",
    "SufficientStats",
    "backward",
    "baum_welch",
    "baum_welch_step",
    "emission_logs",
    "expected_counts",
    "forward",
    "forward_backward",
    "logsumexp",
    "m_step",
    "online_update",
    "scaled_forward_backward",
    "shared_expected_counts",
    "shared_m_step",
    "shared_stats_of",
    "symbol_counts",
    "viterbi",
]


def _log(p: ArrayLike) -> FloatArray:
    with np.errstate(divide="ignore"):
        return np.log(np.asarray(p, dtype=float))


@dataclass(frozen=True, eq=False)
class HMM:
    """A discrete HMM ``λ = (A, B, π)`` held as log probabilities (Fuentes et al. §3.1).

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
        robot's "no initial conditions", Fuentes et al. §5.2)."""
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
    """Forward algorithm (Fuentes et al. eq. 2): ``log α_t(j)`` (T, N) and ``log P(O | λ)``.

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
    """Backward algorithm (Fuentes et al. eq. 3): ``log β_t(i)`` (T, N), ``β_T = 1``,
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
    """Smoothed state posteriors ``γ_t(i) = α_t(i) β_t(i) / P(O | λ)`` (Fuentes et al. eq. 4,
    §4.1)."""
    log_alpha, loglik = forward(hmm, obs)
    log_beta = backward(hmm, obs)
    gamma = np.exp(log_alpha + log_beta - loglik)
    return Posteriors(log_alpha, log_beta, gamma, loglik)


def viterbi(hmm: HMM, obs: ArrayLike) -> tuple[IntArray, float]:
    """Most probable state sequence (Fuentes et al. §4.3): ``P_1(i) = π_i b_i(o_1)``,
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
            self.start + other.start,
            self.trans + other.trans,
            self.obs + other.obs,
            self.loglik + other.loglik,
            self.n_steps + other.n_steps,
        )

    def scaled(self, w: float) -> SufficientStats:
        return SufficientStats(
            w * self.start, w * self.trans, w * self.obs, self.loglik, self.n_steps
        )


@dataclass(frozen=True, eq=False)
class BatchPosteriors:
    """Scaled forward-backward over a batch of E sequences padded to the longest, T.

    ``gamma`` (E, T, N) is ``P(S_t = i | O, λ)`` (zero past each sequence's end), ``trans``
    (N, N) is ``Σ_e Σ_t ξ_t(i, j)``, ``loglik`` (E,) the log likelihood of each sequence and
    ``lengths`` (E,) their lengths.
    """

    gamma: FloatArray
    trans: FloatArray
    loglik: FloatArray
    lengths: IntArray


def scaled_forward_backward(
    log_A: ArrayLike, log_pi: ArrayLike, log_b: Sequence[ArrayLike]
) -> BatchPosteriors:
    """The E-step of Baum-Welch for a batch of sequences at once, in scaled probabilities.

    ``log_b[e]`` (T_e, N) holds ``log b_j(o_t)`` of sequence e (for several code books sharing
    the states, the sum of their emission logs). The recursions are Rabiner's (1989, §V.A)
    scaled ones, one ``(E, N) @ (N, N)`` product per time step for the whole batch:
    ``α̂_t = (α̂_{t−1} A) ⊙ b_t / c_t`` with ``c_t`` making ``α̂_t`` sum to one,
    ``β̂_t = A (b_{t+1} ⊙ β̂_{t+1}) / c_{t+1}``; then ``γ_t = α̂_t ⊙ β̂_t``,
    ``ξ_t(i, j) = α̂_t(i) a_ij b_j(o_{t+1}) β̂_{t+1}(j) / c_{t+1}`` and
    ``log P(O | λ) = Σ_t log c_t`` (Fuentes, Savage & Contreras, §4.1). Each ``b_t`` is divided
    by its largest entry first (the shift goes into ``log P``), so nothing underflows however
    long the sequence. A sequence is padded past its end with ``b = 1``, which leaves its
    ``β̂ = 1`` and ``c = 1`` there; the padded steps are masked out of γ and ξ.

    Raises
    ------
    EstimatorError
        When a sequence has probability zero under the model.
    """
    A = np.exp(np.asarray(log_A, dtype=float))
    pi = np.exp(np.asarray(log_pi, dtype=float))
    seqs = [np.asarray(b, dtype=float) for b in log_b]
    if not seqs or any(b.ndim != 2 or len(b) == 0 or b.shape[1] != len(pi) for b in seqs):
        raise EstimatorError(
            f"Baum-Welch: need one or more non-empty (T, {len(pi)}) emission-log arrays"
        )
    lengths = np.array([len(b) for b in seqs], dtype=np.int64)
    E, T, N = len(seqs), int(lengths.max()), len(pi)
    valid = np.arange(T)[None, :] < lengths[:, None]  # (E, T)
    lb = np.zeros((E, T, N))
    for e, b in enumerate(seqs):
        lb[e, : len(b)] = b
    shift = lb.max(axis=2)
    if not np.isfinite(shift).all():
        raise EstimatorError("Baum-Welch: an observation has probability zero in every state")
    b = np.exp(lb - shift[..., None])
    alpha = np.empty((E, T, N))
    c = np.empty((E, T))
    a = pi[None, :] * b[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        for t in range(T):  # recursion in time, vectorised over the batch
            if t > 0:
                a = (alpha[:, t - 1] @ A) * b[:, t]
            c[:, t] = a.sum(axis=1)
            alpha[:, t] = a / c[:, t, None]
    if not (c > 0).all():  # a zero stays zero (or NaN) to the end: report the first
        e, t = np.argwhere(~(c > 0))[0]
        raise EstimatorError(f"Baum-Welch: sequence {e} has probability zero at step {t}")
    beta = np.empty((E, T, N))
    beta[:, -1] = 1.0
    bb = b * 0.0
    for t in range(T - 2, -1, -1):  # recursion in time, vectorised over the batch
        bb[:, t + 1] = b[:, t + 1] * beta[:, t + 1] / c[:, t + 1, None]
        beta[:, t] = bb[:, t + 1] @ A.T
    gamma = np.where(valid[..., None], alpha * beta, 0.0)
    pair = valid[:, 1:]  # ξ_t needs t + 1 inside the sequence
    U = np.where(pair[..., None], alpha[:, :-1], 0.0).reshape(-1, N)
    V = bb[:, 1:].reshape(-1, N)
    trans = A * (U.T @ V)
    loglik = np.where(valid, np.log(c) + shift, 0.0).sum(axis=1)
    return BatchPosteriors(gamma, trans, loglik, lengths)


def emission_logs(hmms: Sequence[HMM], sequence: Sequence[ArrayLike]) -> FloatArray:
    """``Σ_q log b^q_j(o^q_t)`` (T, N) of one sequence observed in every HMM's code book."""
    if len(sequence) != len(hmms):
        raise EstimatorError(
            f"Baum-Welch: a sequence has {len(sequence)} symbol streams, expected {len(hmms)}"
        )
    obs = [h.check_obs(o) for h, o in zip(hmms, sequence, strict=True)]
    if len({len(o) for o in obs}) != 1:
        raise EstimatorError("Baum-Welch: the symbol streams of a sequence differ in length")
    return np.sum([h.log_B[:, o].T for h, o in zip(hmms, obs, strict=True)], axis=0)


def _check_shared(hmms: Sequence[HMM]) -> None:
    if not hmms:
        raise EstimatorError("Baum-Welch: no HMM given")
    h0 = hmms[0]
    for h in hmms[1:]:
        if not (np.array_equal(h.log_A, h0.log_A) and np.array_equal(h.log_pi, h0.log_pi)):
            raise EstimatorError("Baum-Welch: the HMMs must share one transition matrix and π")


@dataclass(frozen=True, eq=False)
class SharedStats:
    """Expected counts of the E-step for HMMs that share states, transition matrix and π and
    each observe their own symbol stream (the dual HMM): ``start`` (N,) = Σ γ_1, ``trans``
    (N, N) = Σ_t ξ_t, ``obs[q]`` (N, K_q) = Σ_t γ_t 1[o^q_t = k], the total log likelihood and
    the number of time steps."""

    start: FloatArray
    trans: FloatArray
    obs: tuple[FloatArray, ...]
    loglik: float
    n_steps: int

    def __add__(self, other: SharedStats) -> SharedStats:
        return SharedStats(
            self.start + other.start,
            self.trans + other.trans,
            tuple(a + b for a, b in zip(self.obs, other.obs, strict=True)),
            self.loglik + other.loglik,
            self.n_steps + other.n_steps,
        )

    def scaled(self, w: float) -> SharedStats:
        """The counts times ``w``, standing for ``w`` times as many steps."""
        obs = tuple(w * a for a in self.obs)
        steps = round(w * self.n_steps)
        return SharedStats(w * self.start, w * self.trans, obs, self.loglik, steps)


def symbol_counts(gamma: ArrayLike, symbols: ArrayLike, n_symbols: int) -> FloatArray:
    """``Σ_t γ_t(j) 1[o_t = k]`` (N, K) of one sequence's posteriors (T, N) and symbols (T,)."""
    g = np.asarray(gamma, dtype=float)
    o = np.asarray(symbols, dtype=np.int64)
    return g.T @ (o[:, None] == np.arange(n_symbols)[None, :])


def shared_stats_of(
    hmms: Sequence[HMM], symbols: Sequence[Sequence[IntArray]], post: BatchPosteriors
) -> SharedStats:
    """The expected counts of :class:`SharedStats` from a batch's posteriors, ``symbols[e][q]``
    the symbols of sequence e in code book q."""
    obs = []
    for q, h in enumerate(hmms):
        counts = np.zeros((h.n_states, h.n_symbols))
        for e, s in enumerate(symbols):
            counts += symbol_counts(post.gamma[e, : len(s[q])], s[q], h.n_symbols)
        obs.append(counts)
    return SharedStats(
        post.gamma[:, 0].sum(axis=0),
        post.trans,
        tuple(obs),
        float(post.loglik.sum()),
        int(post.lengths.sum()),
    )


def shared_expected_counts(
    hmms: Sequence[HMM], sequences: Sequence[Sequence[ArrayLike]]
) -> SharedStats:
    """E-step for HMMs sharing A and π over ``sequences[e][q]`` (sequence e in code book q).

    Given the state, the streams are independent: ``b_j(o_t) = Π_q b^q_j(o^q_t)``. All the
    sequences go through :func:`scaled_forward_backward` as one batch.
    """
    _check_shared(hmms)
    if not sequences:
        raise EstimatorError("Baum-Welch: no sequences given")
    for seq in sequences:
        if len(seq) != len(hmms):
            raise EstimatorError(
                f"Baum-Welch: a sequence has {len(seq)} symbol streams, expected {len(hmms)}"
            )
    symbols = [[h.check_obs(o) for h, o in zip(hmms, seq, strict=True)] for seq in sequences]
    post = scaled_forward_backward(
        hmms[0].log_A, hmms[0].log_pi, [emission_logs(hmms, s) for s in symbols]
    )
    return shared_stats_of(hmms, symbols, post)


def expected_counts(hmm: HMM, sequences: Sequence[ArrayLike]) -> SufficientStats:
    """E-step of Baum-Welch (Fuentes, Savage & Contreras, §4.1) summed over ``sequences``:
    ``ξ_t(i, j) = α_t(i) a_ij b_j(o_{t+1}) β_{t+1}(j) / P(O | λ)``,
    ``γ_t(i) = Σ_j ξ_t(i, j)``, all the sequences in one batch
    (:func:`scaled_forward_backward`)."""
    s = shared_expected_counts([hmm], [[o] for o in sequences])
    return SufficientStats(s.start, s.trans, s.obs[0], s.loglik, s.n_steps)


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
    """M-step (Fuentes et al. §4.1): ``π̂ = γ_1 / Σ``,
    ``â_ij = Σ_t ξ_t(i, j) / Σ_t Σ_j ξ_t(i, j)``, ``b̂_j(k) = Σ_t 1[o_t = k] γ_t(j) / Σ_t γ_t(j)``.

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
    """Stepwise (online) EM on a new mini-batch (Fuentes et al. §4.1: "a mini-batch approach can
    also be used to re-estimate the model every time a batch buffer is filled"; Cappé & Moulines
    2009).

    The running statistics, per time step, are blended with the batch's:
    ``s ← (1 − η) s + η s_batch``, each normalised by its number of steps, then scaled back to the
    running count, and the model re-estimated from ``s`` (:func:`m_step`). ``η = step_size`` in
    ``(0, 1]``; ``η = 1`` forgets the past, small η changes the model a little per batch. Only
    the rows and columns of the states the batch visits change materially
    (Fuentes et al. §4.1 on eqs. 5-6).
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


@dataclass(frozen=True, eq=False)
class DirichletPrior:
    """Pseudo-counts added to the expected counts in the M-step: ``trans`` (N, N) and one
    ``obs`` (N, K_q) per code book. They are a Dirichlet prior with parameters ``1 + count``, so
    EM with them maximises the posterior ``log P(O | λ) + Σ count · log p`` (zero counts: the
    maximum-likelihood step)."""

    trans: FloatArray
    obs: tuple[FloatArray, ...]

    def log_density(self, hmms: Sequence[HMM]) -> float:
        """``Σ count · log p`` over A and every B (terms with a zero count left out)."""
        terms = [(self.trans, hmms[0].log_A), *zip(self.obs, [h.log_B for h in hmms], strict=True)]
        return float(sum(np.sum(np.where(c > 0, c * lp, 0.0)) for c, lp in terms))


def shared_m_step(
    hmms: Sequence[HMM],
    stats: SharedStats,
    prior: DirichletPrior | None = None,
    *,
    update: str = "te",
) -> tuple[HMM, ...]:
    """M-step for HMMs sharing A and π: ``â_ij ∝ Σ_t ξ_t(i, j) + prior``, ``b̂^q_j(k) ∝
    Σ_t γ_t(j) 1[o^q_t = k] + prior`` (Fuentes, Savage & Contreras, §4.1), ``π̂ ∝ γ_1``.

    ``update`` names what is re-estimated (``s`` start, ``t`` transitions, ``e`` emissions). A
    row with no counts at all (a state never visited, no prior) keeps its old values.
    """
    _check_shared(hmms)
    h0 = hmms[0]
    pi, A = h0.pi, h0.A
    if "s" in update:
        pi = _normalise_rows(stats.start[None, :], pi[None, :], "π")[0]
    if "t" in update:
        A = _normalise_rows(stats.trans + (0.0 if prior is None else prior.trans), A, "A")
    out = []
    for q, h in enumerate(hmms):
        B = h.B
        if "e" in update:
            B = _normalise_rows(stats.obs[q] + (0.0 if prior is None else prior.obs[q]), B, "B")
        out.append(HMM.from_probs(A, B, pi))
    return tuple(out)


@dataclass(frozen=True, eq=False)
class BaumWelchFit:
    """The result of :func:`baum_welch`: the fitted HMMs, the log likelihood and the objective
    (log likelihood plus the prior's log density) of the model *entering* each iteration, the
    E-step statistics of the last iteration, and whether the tolerance was met."""

    hmms: tuple[HMM, ...]
    loglik: FloatArray
    objective: FloatArray
    stats: SharedStats
    converged: bool


def baum_welch(
    hmms: Sequence[HMM],
    sequences: Sequence[Sequence[ArrayLike]],
    *,
    prior: DirichletPrior | None = None,
    n_iter: int = 100,
    tol: float = 1e-5,
    update: str = "te",
) -> BaumWelchFit:
    """Baum-Welch (EM) for HMMs sharing A and π, each with its own code book (Fuentes, Savage &
    Contreras, §4.1; Rabiner 1989, §III.C).

    Iterates :func:`shared_expected_counts` and :func:`shared_m_step` until the objective (the
    log likelihood, plus the prior's log density when a prior is given) rises by less than
    ``tol`` per time step, or ``n_iter`` iterations. EM never lowers the objective.
    """
    if n_iter < 1 or tol < 0:
        raise EstimatorError(f"Baum-Welch: need n_iter ≥ 1 and tol ≥ 0, got {n_iter}, {tol}")
    current = tuple(hmms)
    ll: list[float] = []
    obj: list[float] = []
    converged = False
    stats = shared_expected_counts(current, sequences)
    for _ in range(n_iter):
        ll.append(stats.loglik)
        obj.append(stats.loglik + (0.0 if prior is None else prior.log_density(current)))
        if len(obj) > 1 and obj[-1] - obj[-2] < tol * stats.n_steps:
            converged = True
            break
        current = shared_m_step(current, stats, prior, update=update)
        stats = shared_expected_counts(current, sequences)
    return BaumWelchFit(current, np.array(ll), np.array(obj), stats, converged)

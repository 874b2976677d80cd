"""Cuckoo search (Yang & Deb 2009) over a population of nests, vectorised (the Hf SLAM paper,
§2.2 and §3.2, eqs. 10-17, 54-55).

Each iteration, for nests ``x (P, d)`` maximising a log-fitness ``ℓ(x) (P,)``:

1. **Lévy flight** (eqs. 10-12, 15 = 55): steps ``s = u / |v|^{1/β}`` by Mantegna's method,
   ``u ~ N(0, σ_u²)``, ``v ~ N(0, 1)``,
   ``σ_u = (Γ(1+β) sin(πβ/2) / (Γ((1+β)/2) β 2^{(β−1)/2}))^{1/β}``;
   ``x' = x + c₁ s (x − x_best) r``, ``r ~ N(0, 1)`` per dimension, ``c₁ = 0.01``.
2. **Abandonment** (eq. 16): each component of a nest is discovered with probability ``p_a`` and
   then moved by ``r₁ (x_i − x_j)`` with two random permutations ``i, j`` of the nests and
   ``r₁ ~ U(0, 1)`` per nest.
3. **Bounds** (eq. 17): components clipped to ``[X_min, X_max]``.
4. A new position replaces a nest only when its fitness is higher (greedy, as in Yang & Deb).

Stops after ``iterations`` or once the best log-fitness reaches ``threshold`` (the Hf SLAM paper,
§3.2).

Every random number of a search is drawn before it starts, in two calls on the generator
(:func:`raw_cuckoo_draws`), so the numpy loop here and the compiled bearing-range search of
:mod:`slamkit.filtering._hfslam_kernels` consume the same numbers and give the same nests (tested).

References
----------
X.-S. Yang, S. Deb, "Cuckoo search via Lévy flights", NaBIC 2009.
R. N. Mantegna, "Fast, accurate algorithm for numerical simulation of Lévy stable stochastic
processes", Phys. Rev. E 49, 1994.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray

__all__ = [
    "CuckooConfig",
    "CuckooDraws",
    "CuckooResult",
    "cuckoo_draws_from",
    "cuckoo_search",
    "draw_cuckoo",
    "mantegna_sigma",
    "mantegna_steps",
    "raw_cuckoo_draws",
]


@dataclass(frozen=True)
class CuckooConfig:
    """Options of :func:`cuckoo_search`: iterations, discovery probability ``p_a``, step
    coefficient ``c₁`` (eq. 15), Lévy exponent ``β`` (eq. 11), stopping threshold on the best
    log-fitness (None: run all iterations)."""

    iterations: int = 10
    pa: float = 0.25
    c1: float = 0.01
    levy_beta: float = 1.5
    threshold: float | None = None


@dataclass(frozen=True)
class CuckooResult:
    """The nests after the search, their log-fitness, and the iterations run."""

    nests: FloatArray
    log_fitness: FloatArray
    iterations: int


@dataclass(frozen=True)
class CuckooDraws:
    """The random numbers of one search of ``I`` iterations over ``P`` nests of dimension ``d``:
    Mantegna steps ``levy (I, P, d)`` (eq. 11), the normals ``r (I, P, d)`` of eq. 15, the
    discovery mask ``found (I, P, d)`` and the factors ``r1 (I, P)`` of eq. 16, and the two
    permutations of the nests per iteration ``perm_a, perm_b (I, P)``."""

    levy: FloatArray
    r: FloatArray
    found: np.ndarray
    r1: FloatArray
    perm_a: np.ndarray
    perm_b: np.ndarray


@functools.lru_cache(maxsize=8)
def mantegna_sigma(beta: float) -> float:
    """``σ_u`` of Mantegna's method (the Hf SLAM paper, eq. 12)."""
    if not 0.0 < beta <= 2.0:
        raise EstimatorError(f"Lévy exponent β must be in (0, 2], got {beta}")
    num = math.gamma(1 + beta) * math.sin(math.pi * beta / 2)
    den = math.gamma((1 + beta) / 2) * beta * 2 ** ((beta - 1) / 2)
    return float((num / den) ** (1 / beta))


def mantegna_steps(rng: np.random.Generator, shape: tuple[int, ...], beta: float) -> FloatArray:
    """Lévy-stable step lengths ``u / |v|^{1/β}`` (the Hf SLAM paper, eq. 11)."""
    u = rng.normal(0.0, mantegna_sigma(beta), shape)
    v = rng.standard_normal(shape)
    return u / np.abs(v) ** (1.0 / beta)


def raw_cuckoo_draws(
    rng: np.random.Generator, iterations: int, P: int, d: int
) -> tuple[FloatArray, FloatArray]:
    """The two calls on ``rng`` of a search: standard normals ``(3, I, P, d)`` (Mantegna's ``u``
    and ``v``, eq. 15's ``r``) and uniforms ``(I, d + 3, P)`` (the discovery draws per
    component, ``r₁``, and two rows of keys whose ranks are the permutations of eq. 16)."""
    return rng.standard_normal((3, iterations, P, d)), rng.random((iterations, d + 3, P))


def cuckoo_draws_from(g: FloatArray, u: FloatArray, config: CuckooConfig) -> CuckooDraws:
    """:class:`CuckooDraws` from :func:`raw_cuckoo_draws`' arrays: Mantegna's steps
    ``σ_u g₀ / |g₁|^{1/β}`` (eq. 11), ``r = g₂``, discovery ``u < p_a``, ``r₁``, and the ranks of
    the keys (a uniform permutation: the ranks of i.i.d. uniforms)."""
    if not 0.0 <= config.pa <= 1.0:
        raise EstimatorError(f"cuckoo search: p_a must be in [0, 1], got {config.pa}")
    d = g.shape[-1]
    levy = mantegna_sigma(config.levy_beta) * g[0] / np.abs(g[1]) ** (1.0 / config.levy_beta)
    perms = np.argsort(u[:, d + 1 :], axis=-1)  # (I, 2, P)
    found = np.swapaxes(u[:, :d], 1, 2) < config.pa
    c = np.ascontiguousarray
    return CuckooDraws(levy, g[2], c(found), c(u[:, d]), c(perms[:, 0]), c(perms[:, 1]))


def draw_cuckoo(rng: np.random.Generator, config: CuckooConfig, P: int, d: int) -> CuckooDraws:
    """Every random number of a search of ``config.iterations`` over ``P`` nests in ``d``
    dimensions (:class:`CuckooDraws`), in two calls on ``rng`` (:func:`raw_cuckoo_draws`)."""
    return cuckoo_draws_from(*raw_cuckoo_draws(rng, config.iterations, P, d), config)


def _bounds(lower: ArrayLike | None, upper: ArrayLike | None, d: int) -> tuple[FloatArray, ...]:
    lo = np.full(d, -np.inf) if lower is None else np.broadcast_to(np.asarray(lower, float), (d,))
    hi = np.full(d, np.inf) if upper is None else np.broadcast_to(np.asarray(upper, float), (d,))
    return np.ascontiguousarray(lo), np.ascontiguousarray(hi)


def cuckoo_search(
    log_fitness: Callable[[FloatArray], FloatArray],
    nests: ArrayLike,
    rng: np.random.Generator,
    config: CuckooConfig | None = None,
    lower: ArrayLike | None = None,
    upper: ArrayLike | None = None,
    draws: CuckooDraws | None = None,
) -> CuckooResult:
    """Move nests ``(P, d)`` toward high ``log_fitness`` (see the module docstring).

    ``log_fitness`` maps ``(P, d)`` to ``(P,)``: nest ``k`` is always scored by row ``k``, so a
    caller can tie each nest to its own data (a particle to its own map). ``draws``: the search's
    random numbers (default :func:`draw_cuckoo` on ``rng``).
    """
    cfg = config or CuckooConfig()
    x = np.array(nests, dtype=float)
    P, d = x.shape
    dr = draws if draws is not None else draw_cuckoo(rng, cfg, P, d)
    lo, hi = _bounds(lower, upper, d)
    f = np.array(log_fitness(x), dtype=float)
    it = 0
    for it in range(1, cfg.iterations + 1):  # iterations of the search, not particles
        if cfg.threshold is not None and f.max() >= cfg.threshold:
            it -= 1
            break
        i = it - 1
        best = x[int(np.argmax(f))]
        # Lévy flight (eq. 15/55; Mantegna's steps, eq. 11), bounds (eq. 17), greedy replacement.
        step = cfg.c1 * dr.levy[i] * (x - best) * dr.r[i]
        new = np.minimum(np.maximum(x + step, lo), hi)
        fn = np.asarray(log_fitness(new), dtype=float)
        better = fn > f
        np.copyto(x, new, where=better[:, None])
        np.copyto(f, fn, where=better)
        # Abandonment of discovered nests (eq. 16).
        move = dr.r1[i][:, None] * (x[dr.perm_a[i]] - x[dr.perm_b[i]])
        new = np.minimum(np.maximum(x + move * dr.found[i], lo), hi)
        fn = np.asarray(log_fitness(new), dtype=float)
        better = fn > f
        np.copyto(x, new, where=better[:, None])
        np.copyto(f, fn, where=better)
    return CuckooResult(x, f, it)

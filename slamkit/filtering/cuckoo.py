"""Cuckoo search (Yang & Deb 2009) over a population of nests, vectorised (the Hf SLAM paper §2.2
and §3.2, eqs. 10-17, 54-55).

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

Stops after ``iterations`` or once the best log-fitness reaches ``threshold`` (the Hf SLAM paper
§3.2).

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

__all__ = ["CuckooConfig", "CuckooResult", "cuckoo_search", "mantegna_sigma", "mantegna_steps"]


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
    nests: FloatArray
    log_fitness: FloatArray
    iterations: int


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


def cuckoo_search(
    log_fitness: Callable[[FloatArray], FloatArray],
    nests: ArrayLike,
    rng: np.random.Generator,
    config: CuckooConfig | None = None,
    lower: ArrayLike | None = None,
    upper: ArrayLike | None = None,
) -> CuckooResult:
    """Move nests ``(P, d)`` toward high ``log_fitness`` (see the module docstring).

    ``log_fitness`` maps ``(P, d)`` to ``(P,)``: nest ``k`` is always scored by row ``k``, so a
    caller can tie each nest to its own data (a particle to its own map).
    """
    cfg = config or CuckooConfig()
    if not 0.0 <= cfg.pa <= 1.0:
        raise EstimatorError(f"cuckoo search: p_a must be in [0, 1], got {cfg.pa}")
    x = np.array(nests, dtype=float)
    P, d = x.shape
    lo = np.full(d, -np.inf) if lower is None else np.broadcast_to(np.asarray(lower, float), (d,))
    hi = np.full(d, np.inf) if upper is None else np.broadcast_to(np.asarray(upper, float), (d,))
    f = np.array(log_fitness(x), dtype=float)
    sigma_u = mantegna_sigma(cfg.levy_beta)
    inv_beta = 1.0 / cfg.levy_beta
    it = 0
    for it in range(1, cfg.iterations + 1):  # iterations of the search, not particles
        if cfg.threshold is not None and f.max() >= cfg.threshold:
            it -= 1
            break
        best = x[int(np.argmax(f))]
        # Lévy flight (eq. 15/55; Mantegna's steps, eq. 11), bounds (eq. 17), greedy replacement.
        step = rng.normal(0.0, sigma_u, (P, d)) / np.abs(rng.standard_normal((P, d))) ** inv_beta
        new = np.minimum(np.maximum(x + cfg.c1 * step * (x - best) * rng.standard_normal((P, d)),
                                    lo), hi)  # fmt: skip
        fn = np.asarray(log_fitness(new), dtype=float)
        better = fn > f
        np.copyto(x, new, where=better[:, None])
        np.copyto(f, fn, where=better)
        # Abandonment of discovered nests (eq. 16).
        found = rng.random((P, d)) < cfg.pa
        r1 = rng.random((P, 1))
        move = r1 * (x[rng.permutation(P)] - x[rng.permutation(P)])
        new = np.minimum(np.maximum(x + move * found, lo), hi)
        fn = np.asarray(log_fitness(new), dtype=float)
        better = fn > f
        np.copyto(x, new, where=better[:, None])
        np.copyto(f, fn, where=better)
    return CuckooResult(x, f, it)

"""Scan quantisers: code books of K symbols from k-means and from affinity propagation.

Fuentes et al. §4.2.1 represents each lidar reading by one symbol of a finite code book, built by
two clustering methods whose errors differ: k-means ("works well when a large amount of data is used
... highly repeated values will skew the means") and affinity propagation ("based on their
similarity rather than their frequency of appearance"; exemplars are real readings). A reading is
encoded as its nearest centre (Euclidean distance; for affinity propagation the similarity is the
negative squared distance, so nearest exemplar = most similar exemplar).

Both are implemented here in numpy (scikit-learn is not a dependency):

- :func:`kmeans` — k-means++ seeding (Arthur & Vassilvitskii 2007) from the ``rng`` passed in,
  then Lloyd iterations; an emptied cluster is re-seeded at the point farthest from its centre.
- :func:`affinity_propagation` — Frey & Dueck (2007) message passing with damping,
  responsibilities ``r(i,k) ← s(i,k) − max_{k'≠k} [a(i,k') + s(i,k')]`` and availabilities
  ``a(i,k) ← min(0, r(k,k) + Σ_{i'∉{i,k}} max(0, r(i',k)))``, ``a(k,k) ← Σ_{i'≠k} max(0, r(i',k))``.
  The number of exemplars follows from the *preference* (the diagonal of s); :func:`fit_codebook`
  bisects the preference to get close to the requested K, on a random subsample (affinity
  propagation is O(n²) in memory, the "lack of scalability" Fuentes et al. note).

References
----------
Fuentes et al. §4.2.1, Figs. 4-6. B. J. Frey, D. Dueck, "Clustering by passing messages between data
points", Science 315, 2007. D. Arthur, S. Vassilvitskii, "k-means++: the advantages of careful
seeding", SODA 2007.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import EstimatorError

__all__ = [
    "Codebook",
    "QuantiserKind",
    "affinity_propagation",
    "fit_codebook",
    "kmeans",
    "sq_distances",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
QuantiserKind = Literal["kmeans", "affinity"]


def sq_distances(X: ArrayLike, C: ArrayLike) -> FloatArray:
    """Squared Euclidean distances (n, m) between rows of X (n, d) and C (m, d)."""
    x = np.asarray(X, dtype=float)
    c = np.asarray(C, dtype=float)
    d = (x * x).sum(1)[:, None] - 2.0 * x @ c.T + (c * c).sum(1)[None, :]
    return np.maximum(d, 0.0)


def kmeans(
    X: ArrayLike, k: int, rng: np.random.Generator, *, n_iter: int = 100, tol: float = 1e-9
) -> tuple[FloatArray, IntArray]:
    """k-means (k-means++ seeding, Lloyd iterations). Returns centres (k, d) and labels (n,)."""
    x = np.asarray(X, dtype=float)
    n = len(x)
    if not 1 <= k <= n:
        raise EstimatorError(f"k-means: need 1 ≤ k ≤ n = {n} samples, got k = {k}")
    centres = np.empty((k, x.shape[1]))
    centres[0] = x[rng.integers(n)]
    d2 = sq_distances(x, centres[:1])[:, 0]
    for j in range(1, k):  # k-means++: draw with probability ∝ D(x)²
        total = d2.sum()
        i = int(rng.choice(n, p=d2 / total)) if total > 0 else int(rng.integers(n))
        centres[j] = x[i]
        d2 = np.minimum(d2, sq_distances(x, centres[j : j + 1])[:, 0])
    labels = np.zeros(n, dtype=np.int64)
    for _ in range(n_iter):  # Lloyd
        dist = sq_distances(x, centres)
        labels = np.argmin(dist, axis=1)
        counts = np.bincount(labels, minlength=k)
        sums = np.zeros_like(centres)
        np.add.at(sums, labels, x)
        new = np.where(counts[:, None] > 0, sums / np.maximum(counts, 1)[:, None], centres)
        for j in np.flatnonzero(
            counts == 0
        ).tolist():  # re-seed an empty cluster at the worst-fit point
            far = int(np.argmax(dist[np.arange(n), labels]))
            new[j] = x[far]
            labels[far] = j
        shift = float(np.abs(new - centres).max())
        centres = new
        if shift <= tol:
            break
    labels = np.argmin(sq_distances(x, centres), axis=1)
    return centres, labels


def affinity_propagation(
    X: ArrayLike,
    preference: float | None = None,
    *,
    damping: float = 0.7,
    max_iter: int = 400,
    convergence_iter: int = 25,
) -> IntArray:
    """Affinity propagation (Frey & Dueck 2007) on similarities ``s(i,k) = −‖x_i − x_k‖²``.

    Parameters
    ----------
    X : (n, d) array
    preference : float, optional
        ``s(k, k)`` for every k; the median similarity by default (Frey & Dueck's choice).
        Lower gives fewer exemplars.
    damping : float
        Messages are ``λ · old + (1 − λ) · new``.

    Returns
    -------
    (m,) int array
        Indices of the exemplars in ``X`` (sorted). Deterministic: no random tie breaking.
    """
    x = np.asarray(X, dtype=float)
    n = len(x)
    if n < 2:
        return np.zeros(n, dtype=np.int64)
    if not 0.5 <= damping < 1:
        raise EstimatorError(f"affinity propagation: damping must be in [0.5, 1), got {damping}")
    S = -sq_distances(x, x)
    off = ~np.eye(n, dtype=bool)
    pref = float(np.median(S[off])) if preference is None else float(preference)
    np.fill_diagonal(S, pref)
    R = np.zeros((n, n))
    A = np.zeros((n, n))
    rows = np.arange(n)
    stable, last = 0, np.zeros(n, dtype=bool)
    for _ in range(max_iter):
        # responsibilities: r(i,k) = s(i,k) − max_{k' ≠ k} (a(i,k') + s(i,k'))
        AS = A + S
        top = np.argmax(AS, axis=1)
        first = AS[rows, top]
        AS[rows, top] = -np.inf
        second = AS.max(axis=1)
        best = np.repeat(first[:, None], n, axis=1)
        best[rows, top] = second
        R = damping * R + (1 - damping) * (S - best)
        # availabilities
        Rp = np.maximum(R, 0.0)
        Rp[rows, rows] = R[rows, rows]
        col = Rp.sum(axis=0)  # r(k,k) + Σ_{i' ≠ k} max(0, r(i',k))
        Anew = col[None, :] - Rp
        diag = Anew[rows, rows].copy()  # Σ_{i' ≠ k} max(0, r(i',k))
        Anew = np.minimum(Anew, 0.0)
        Anew[rows, rows] = diag
        A = damping * A + (1 - damping) * Anew
        ex = (np.diag(A) + np.diag(R)) > 0
        stable = stable + 1 if np.array_equal(ex, last) else 0
        last = ex
        if stable >= convergence_iter and ex.any():
            break
    idx = np.flatnonzero(last)
    if len(idx) == 0:  # no exemplar emerged: the single most central point
        idx = np.array([int(np.argmax(S.sum(axis=0)))])
    return idx.astype(np.int64)


@dataclass(frozen=True, eq=False)
class Codebook:
    """A code book: ``centres`` (K, d), and the method that built it. ``encode`` maps readings
    (n, d) to symbols (n,) = index of the nearest centre."""

    centres: FloatArray
    method: QuantiserKind

    @property
    def n_symbols(self) -> int:
        return len(self.centres)

    def encode(self, X: ArrayLike) -> IntArray:
        x = np.asarray(X, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.centres.shape[1]:
            raise EstimatorError(
                f"code book ({self.method}): readings must be (n, {self.centres.shape[1]}), "
                f"got {x.shape}"
            )
        out = np.empty(len(x), dtype=np.int64)
        step = max(1, 2_000_000 // max(1, self.n_symbols))
        for lo in range(0, len(x), step):  # bounded memory
            out[lo : lo + step] = np.argmin(sq_distances(x[lo : lo + step], self.centres), axis=1)
        return out


def fit_codebook(
    X: ArrayLike,
    method: QuantiserKind,
    n_symbols: int,
    rng: np.random.Generator,
    *,
    max_samples: int = 800,
    bisections: int = 10,
) -> Codebook:
    """A code book of (about) ``n_symbols`` symbols for the readings ``X`` (n, d).

    ``kmeans``: exactly ``n_symbols`` centres from all readings. ``affinity``: exemplars of a
    random subsample of at most ``max_samples`` readings (drawn from ``rng``); the preference is
    bisected between the smallest similarity and zero for ``bisections`` rounds, keeping the run
    whose exemplar count is closest to ``n_symbols`` (the count may differ a little: affinity
    propagation does not take K as an input).
    """
    x = np.asarray(X, dtype=float)
    if method == "kmeans":
        centres, _ = kmeans(x, n_symbols, rng)
        return Codebook(centres, "kmeans")
    if method != "affinity":
        raise EstimatorError(f"unknown quantiser {method!r}; use 'kmeans' or 'affinity'")
    if len(x) > max_samples:
        x = x[np.sort(rng.choice(len(x), size=max_samples, replace=False))]
    d2 = sq_distances(x, x)
    lo, hi = -float(d2.max()) * 2, 0.0  # preference: lo → few exemplars, hi → many
    best: IntArray | None = None
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        ex = affinity_propagation(x, mid)
        if best is None or abs(len(ex) - n_symbols) < abs(len(best) - n_symbols):
            best = ex
        if len(ex) == n_symbols:
            break
        if len(ex) > n_symbols:
            hi = mid
        else:
            lo = mid
    assert best is not None
    return Codebook(x[best].copy(), "affinity")

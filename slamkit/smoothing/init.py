"""Landmark initialisation without ground truth.

Range-only beacons need a first guess before the graph can be linearised; the truth is never used.

- ``first_seen`` — Herranz et al. 2016, Alg. 3 lines 13-15: the robot position where the beacon was
  first seen. The point is nudged 1 mm along the robot's heading, because the range Jacobian
  ``(m − p)/‖m − p‖`` is undefined at zero distance.
- ``multilateration`` — nonlinear least squares over the first ``window`` observations, from the
  positions the caller passes (dead reckoning for SAM, the online estimate for iSAM2). Started from
  the linear difference-of-squares solution, then Gauss-Newton on ``Σ (‖m − s_i‖ − z_i)²``.
  With a near-straight approach this has a mirror ambiguity the linear solution may pick wrongly;
- ``grid`` — a coarse grid vote resolves it: every grid point around the observation positions is
  scored by a robust (Cauchy) cost of the range residuals, the best is refined by Gauss-Newton.
  Vectorised over the grid.

Bearing-range landmarks are initialised by the inverse sensor model from their first observation.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from slamkit.geometry import FloatArray
from slamkit.types import IntArray

__all__ = [
    "RANGE_INITS",
    "RangeInit",
    "gauss_newton_range",
    "grid_vote",
    "init_range_landmark",
    "multilaterate",
]

RangeInit = Literal["first_seen", "multilateration", "grid"]
RANGE_INITS: tuple[str, ...] = get_args(RangeInit)


def multilaterate(positions: ArrayLike, ranges: ArrayLike) -> FloatArray:
    """Linear least-squares position from ranges (differences of squared range equations).

    ``‖m − s_i‖² = z_i²`` minus the mean equation gives ``2 (s̄ − s_i)ᵀ m = z_i² − z̄² − ‖s_i‖² + mean‖s‖²``,
    linear in ``m``; solved by least squares (needs 3 non-collinear positions).
    """
    s = np.asarray(positions, dtype=float)
    z = np.asarray(ranges, dtype=float)
    sq = (s**2).sum(1)
    A = 2.0 * (s.mean(0) - s)
    b = z**2 - (z**2).mean() - sq + sq.mean()
    m, *_ = np.linalg.lstsq(A, b, rcond=None)
    return m


def gauss_newton_range(
    m0: ArrayLike, positions: ArrayLike, ranges: ArrayLike, iterations: int = 20
) -> FloatArray:
    """Refine ``m`` by Gauss-Newton on ``Σ (‖m − s_i‖ − z_i)²`` (with a step halving guard)."""
    m = np.asarray(m0, dtype=float).copy()
    s = np.asarray(positions, dtype=float)
    z = np.asarray(ranges, dtype=float)

    def cost(p: FloatArray) -> float:
        return float(((np.linalg.norm(p - s, axis=1) - z) ** 2).sum())

    c = cost(m)
    for _ in range(iterations):
        d = m - s
        r = np.linalg.norm(d, axis=1)
        r = np.maximum(r, 1e-9)
        J = d / r[:, None]
        e = r - z
        step, *_ = np.linalg.lstsq(J, -e, rcond=None)
        t = 1.0
        while t > 1e-4:
            cand = m + t * step
            cc = cost(cand)
            if cc <= c:
                break
            t *= 0.5
        else:
            break
        m, c_old, c = cand, c, cc
        if c_old - c < 1e-10 * (1.0 + c_old):
            break
    return m


def _cauchy_cost(G: FloatArray, s: FloatArray, z: FloatArray, scale: float) -> FloatArray:
    """``Σ_i log(1 + ((‖G − s_i‖ − z_i)/scale)²)`` for every point of ``G`` (n, 2)."""
    gx, gy = G[:, :1], G[:, 1:]
    cost = np.zeros(len(G))
    inv = 1.0 / scale
    for i in range(0, len(s), 64):  # chunks of observations bound the memory, grid stays vectorised
        c = slice(i, i + 64)
        # ‖G − s_i‖ as sqrt(dx² + dy²) in place (np.hypot is ~3x slower; equal to rounding)
        d = gx - s[None, c, 0]
        dy = gy - s[None, c, 1]
        np.multiply(d, d, out=d)
        np.multiply(dy, dy, out=dy)
        d += dy
        np.sqrt(d, out=d)
        d -= z[None, c]
        d *= inv
        np.square(d, out=d)
        cost += np.log1p(d, out=d).sum(1)
    return cost


def _lowest(
    G: FloatArray, s: FloatArray, z: FloatArray, scale: float, n: int
) -> tuple[IntArray, FloatArray]:
    """Indices of the ``n`` points of ``G`` with the lowest Cauchy cost, and their costs: the set a
    full evaluation finds (ties aside), with most points scored on part of the votes only.

    Every vote adds a non-negative term, so a point's cost over a subset of the votes is a lower
    bound of its full cost. The ``n`` points lowest on every fourth vote are scored in full; the
    largest of those full costs, ``T``, bounds the true ``n``-th lowest cost from above, so a point
    whose partial cost exceeds ``T`` cannot be among the ``n`` lowest. The other points get the
    remaining votes a quarter at a time, dropped as soon as their partial cost passes ``T``.
    """
    m = len(s)
    if m < 8 or len(G) <= 4 * n:
        c = _cauchy_cost(G, s, z, scale)
        idx = np.argpartition(c, n - 1)[:n]
        return idx, c[idx]
    quarters = [np.arange(q, m, 4) for q in range(4)]
    p = _cauchy_cost(G, s[quarters[0]], z[quarters[0]], scale)
    rest = np.concatenate(quarters[1:])
    cand = np.argpartition(p, n - 1)[:n]
    c_cand = p[cand] + _cauchy_cost(G[cand], s[rest], z[rest], scale)
    T = c_cand.max()
    keep = p <= T
    keep[cand] = False
    alive = np.flatnonzero(keep)
    for q in quarters[1:]:
        p[alive] += _cauchy_cost(G[alive], s[q], z[q], scale)
        alive = alive[p[alive] <= T]
    idx = np.concatenate([cand, alive])
    c = np.concatenate([c_cand, p[alive]])
    k = np.argpartition(c, n - 1)[:n]
    return idx[k], c[k]


def grid_vote(
    positions: ArrayLike,
    ranges: ArrayLike,
    cell: float = 1.0,
    scale: float = 2.0,
    max_votes: int = 200,
    coarse: int = 4,
    keep: float = 0.02,
) -> FloatArray:
    """The grid point minimising the Cauchy cost ``Σ log(1 + (r_i/scale)²)`` of the range residuals.

    The grid covers the observation positions' bounding box grown by the largest range, in cells of
    ``cell`` metres (at most ~40 000 points; the cell grows when the box is larger). At most
    ``max_votes`` observations vote, evenly spaced over the ones given. Coarse to fine: the cost is
    first evaluated on a grid ``coarse`` times coarser; the fine grid is evaluated only in the
    coarse cells (and their half-cell margins) whose cost is among the lowest ``keep`` fraction
    (at least 16 cells), so every basin the coarse grid resolves is searched at full resolution.
    ``coarse=1`` evaluates the whole fine grid. Both stages select by :func:`_lowest` (exact
    bounds that skip most of the votes for points that cannot win).
    """
    s = np.asarray(positions, dtype=float)
    z = np.asarray(ranges, dtype=float)
    if len(s) > max_votes:
        pick = np.linspace(0, len(s) - 1, max_votes).round().astype(int)
        s, z = s[pick], z[pick]
    lo = s.min(0) - z.max()
    hi = s.max(0) + z.max()
    span = hi - lo
    cell = max(cell, float(np.sqrt(span[0] * span[1] / 40_000.0)))
    big = cell * max(int(coarse), 1)
    gx = np.arange(lo[0], hi[0] + big, big)
    gy = np.arange(lo[1], hi[1] + big, big)
    G = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
    if coarse <= 1:
        return G[int(_lowest(G, s, z, scale, 1)[0][0])]
    n_keep = min(len(G), max(16, int(np.ceil(keep * len(G)))))
    best = G[_lowest(G, s, z, scale, n_keep)[0]]
    h = int(coarse) // 2 + 1
    off = cell * np.arange(-h, h + 1)
    offsets = np.stack(np.meshgrid(off, off, indexing="ij"), -1).reshape(-1, 2)
    F = (best[:, None, :] + offsets[None]).reshape(-1, 2)
    # neighbouring kept cells share fine points (the margins overlap): score each point once
    _, first = np.unique(np.round((F - lo) / cell).astype(np.int64), axis=0, return_index=True)
    F = F[np.sort(first)]
    return F[int(_lowest(F, s, z, scale, 1)[0][0])]


def init_range_landmark(
    method: RangeInit,
    positions: ArrayLike,
    ranges: ArrayLike,
    first_heading: float = 0.0,
) -> FloatArray:
    """Initial position of a range-only beacon from its observations (in time order).

    Parameters
    ----------
    method : {'first_seen', 'multilateration', 'grid'}
    positions : (n, 2)
        Sensor positions of the observations (the caller chooses the window).
    ranges : (n,)
    first_heading : float
        Heading at the first observation (only ``first_seen`` reads it).
    """
    s = np.asarray(positions, dtype=float)
    z = np.asarray(ranges, dtype=float)
    if method == "first_seen":
        return s[0] + 1e-3 * np.array([np.cos(first_heading), np.sin(first_heading)])
    if method == "multilateration":
        m0 = multilaterate(s, z) if len(s) >= 3 else s.mean(0) + 1.0
        return gauss_newton_range(m0, s, z)
    if method == "grid":
        return gauss_newton_range(grid_vote(s, z), s, z)
    raise ValueError(f"unknown range initialisation {method!r}; known: {RANGE_INITS}")

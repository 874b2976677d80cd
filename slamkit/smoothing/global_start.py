"""SAM's starts that need no good guess: a random start (the basin test) and the global strategy.

Levenberg-Marquardt finds the minimum of whatever basin it starts in. CORA (Papalia et al. 2024)
reaches the global optimum of range-aided SLAM from random starts through a convex (SDP)
relaxation. SAM's graphs here are simpler: an odometry *chain* (no pose-pose loop closures) plus
ranges or bearing-ranges to a few landmarks, and that structure gives a global strategy that is
two exhaustive steps and a local one:

1. **Poses: the odometry chain.** The prior and the odometry factors form a tree over the poses,
   so their part of the cost has one minimum at zero residual: ``x₀`` at the prior's mean and every
   pose composed from it (the dead reckoning). No start is needed for it, random or not.
2. **Beacons: the grid vote.** Given the poses, each range-only beacon's cost is a function of two
   coordinates, searched exhaustively on a grid (:func:`~slamkit.smoothing.init.grid_vote`), which
   settles its mirror ambiguity; a bearing-range landmark comes from its first sighting.
3. **Joint refinement** by the optimiser, then the beacon re-vote on the solved poses
   (``SamConfig.revote_rounds``) for a beacon left in a wrong basin.

That start is the default one (``initial="dead_reckoning"``); ``initial="global"``
(:func:`solve_global`) adds ``global_draws`` more starts, the same chain with every landmark drawn
uniformly over the site (:func:`random_landmarks`), and the caller's own start where there is one,
solves each and keeps the lowest total error (every candidate's error is in
``params['global_candidates']``). A start given by the user is therefore one candidate, never the
only one: a bad start cannot make the answer worse than the data-derived one.

``initial="random"`` (:func:`random_values`) is the test of the basin: every kept pose and
landmark uniform over the site box (:func:`site_box`), headings uniform, drawn from the run's
``numpy.random.Generator``; SAM then solves from there as from any start.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, P, X

from slamkit.geometry import FloatArray
from slamkit.smoothing.problem import GraphProblem

__all__ = [
    "Candidate",
    "random_landmarks",
    "random_values",
    "site_box",
    "solve_global",
]

#: The site box is the extent of the dead reckoning and the initialised landmarks grown by this
#: fraction of its span on every side (at least ``_MIN_MARGIN`` metres).
SITE_MARGIN = 0.1
_MIN_MARGIN = 1.0


def site_box(problem: GraphProblem, margin: float = SITE_MARGIN) -> tuple[FloatArray, FloatArray]:
    """``(lo, hi)``: the box of the kept poses' dead reckoning and the landmarks' initial
    positions, grown by ``margin`` × its span (at least 1 m) on every side. No truth read."""
    pts = [problem.dead_reckoning[problem.kept, :2]]
    if problem.landmark_init:
        pts.append(np.array(list(problem.landmark_init.values()), dtype=float).reshape(-1, 2))
    xy = np.vstack(pts)
    lo, hi = xy.min(0), xy.max(0)
    pad = np.maximum(margin * (hi - lo), _MIN_MARGIN)
    return lo - pad, hi + pad


def random_landmarks(
    problem: GraphProblem, values: gtsam.Values, rng: np.random.Generator
) -> gtsam.Values:
    """``values`` with every landmark drawn uniformly over :func:`site_box` (a pass variable at
    its landmark); poses and biases kept."""
    lo, hi = site_box(problem)
    out = gtsam.Values(values)
    ids = problem.landmark_ids
    draws = rng.uniform(lo, hi, size=(len(ids), 2))
    at = {}
    for lid, m in zip(ids, draws, strict=True):
        out.update(L(lid), gtsam.Point2(float(m[0]), float(m[1])))
        at[lid] = m
    for p, lid in enumerate(problem.pass_owners):
        out.update(P(p), gtsam.Point2(float(at[lid][0]), float(at[lid][1])))
    return out


def random_values(
    problem: GraphProblem, values: gtsam.Values, rng: np.random.Generator
) -> gtsam.Values:
    """``values`` with every kept pose uniform over :func:`site_box` (heading uniform on
    ``[−π, π)``) and every landmark drawn by :func:`random_landmarks`: a start that carries no
    information (the poses first, then the landmarks, from ``rng``)."""
    lo, hi = site_box(problem)
    out = gtsam.Values(values)
    n = len(problem.kept)
    xy = rng.uniform(lo, hi, size=(n, 2))
    th = rng.uniform(-np.pi, np.pi, size=n)
    for k, (x, y), t in zip(problem.kept.tolist(), xy.tolist(), th.tolist(), strict=True):
        out.update(X(int(k)), gtsam.Pose2(x, y, t))
    return random_landmarks(problem, out, rng)


@dataclass
class Candidate:
    """One start of :func:`solve_global` and where the optimiser took it."""

    name: str
    result: gtsam.Values
    error: float
    iterations: int
    details: dict[str, Any]


#: ``solve(start, name) -> (result, total error, iterations, details)``: one start solved the way
#: SAM solves (the optimiser, then the beacon re-vote rounds).
Solver = Callable[[gtsam.Values, str], tuple[gtsam.Values, float, int, dict[str, Any]]]


def solve_global(
    problem: GraphProblem,
    chain_start: gtsam.Values,
    solve: Solver,
    draws: int,
    rng: np.random.Generator | None,
    given: gtsam.Values | None = None,
) -> tuple[Candidate, list[Candidate]]:
    """The global strategy of the module docstring: ``chain_start`` (odometry chain, grid-voted
    landmarks), ``draws`` starts of the same chain with random landmarks, and ``given`` (a
    caller's start) when there is one, each solved by ``solve``; returns the candidate of lowest
    total error (the first of equals) and every candidate in order.

    ``rng`` is read only for the draws (it may be ``None`` when ``draws`` is 0).
    """
    starts: list[tuple[str, gtsam.Values]] = [("chain+grid", chain_start)]
    if draws > 0:
        if rng is None:
            raise ValueError("solve_global: draws > 0 needs an rng")
        starts += [
            (f"chain+random{i}", random_landmarks(problem, chain_start, rng)) for i in range(draws)
        ]
    if given is not None:
        starts.append(("given", given))
    cands = []
    for name, start in starts:
        result, err, it, details = solve(start, name)
        cands.append(Candidate(name, result, err, it, details))
    best = min(cands, key=lambda c: c.error)
    return best, cands

"""Planning on the topological map: Dijkstra over the transition graph (Fuentes et al. §4.5: "the
topological map used by the Dijkstra algorithm is a version of the HMM's transition matrix ...
Dijkstra route will be then a path containing the sequence of centroids to visit").

The graph is directed: an edge ``i → j`` wherever at least ``min_count`` crossings ``i → j`` were
seen in training (so one-directional nodes stay one-directional). Edge weights: the distance
between the centroids (``distance``), or ``−log a_ij`` (``neg-log-prob``: the most probable route
under the transition matrix).
"""

from __future__ import annotations

from typing import Literal

import networkx as nx
import numpy as np

from slamkit.errors import EstimatorError
from slamkit.topological.training import TopologicalModel

__all__ = ["EdgeWeight", "plan_route", "transition_graph"]

EdgeWeight = Literal["distance", "neg-log-prob"]


def transition_graph(
    model: TopologicalModel, weight: EdgeWeight = "distance", min_count: float = 1.0
) -> nx.DiGraph:
    """The directed transition graph of ``model`` (nodes carry ``pose``)."""
    if weight not in ("distance", "neg-log-prob"):
        raise EstimatorError(f"unknown edge weight {weight!r}; use 'distance' or 'neg-log-prob'")
    g = nx.DiGraph()
    for i, c in enumerate(model.centroids):
        g.add_node(i, pose=c)
    A = model.hmms[0].A
    src, dst = np.nonzero((model.trans_counts >= min_count) & ~np.eye(model.n_states, dtype=bool))
    for i, j in zip(src.tolist(), dst.tolist(), strict=True):
        if weight == "distance":
            w = float(np.hypot(*(model.centroids[j, :2] - model.centroids[i, :2])))
        else:
            w = float(-np.log(A[i, j]))
        g.add_edge(i, j, weight=w)
    return g


def plan_route(
    model: TopologicalModel, start: int, goal: int, weight: EdgeWeight = "distance"
) -> list[int]:
    """The Dijkstra route of states from ``start`` to ``goal`` (both included).

    Raises
    ------
    EstimatorError
        When the goal cannot be reached from the start in the transition graph.
    """
    g = transition_graph(model, weight)
    for name, s in (("start", start), ("goal", goal)):
        if s not in g:
            raise EstimatorError(f"plan_route: {name} state {s} is not in 0..{model.n_states - 1}")
    try:
        return [int(v) for v in nx.dijkstra_path(g, start, goal, weight="weight")]
    except nx.NetworkXNoPath:
        raise EstimatorError(
            f"plan_route: state {goal} cannot be reached from state {start} in the transition graph"
        ) from None

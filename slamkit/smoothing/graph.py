"""Factor-graph building from a :class:`~slamkit.types.Log` (Herranz et al. 2016 §4.3, Alg. 3
lines 1-16).

The graph of Herranz et al. eq. 16: a prior ``φ₀(x₀)`` on the first pose, between factors
``ψ(k−1, k)`` from the odometry, and one factor ``ψ(k_n, b_n)`` per measurement. Its negative log
is the least-squares problem of eq. 19. In three steps:

1. :func:`~slamkit.smoothing.problem.build_problem` (:mod:`.problem`) decimates the poses,
   propagates the odometry (:mod:`.odometry`), checks that every variable is observable and
   initialises the landmarks, with the options of :class:`~slamkit.smoothing.options.GraphOptions`;
2. :class:`~slamkit.smoothing.factors.FactorFactory` (:mod:`.factors`) makes the GTSAM factors,
   one at a time (iSAM2) or all at once;
3. :func:`build_graph` here puts them in one graph with its starting values (dead reckoning, the
   initialised landmarks, zero biases); :func:`start_values` starts it from another estimate.

The CMU loader attaches each range to the nearest pose in time (its own timestamp is kept in
``Measurements.time``); that approximation is accepted (≤ half a step, ≤ 0.15 s on Plaza).
Measured: the σ of the range residual against the truth is 0.5436 m at the attached pose and
0.5407 m at the range's own time on Plaza1 (0.5659 / 0.5611 m on Plaza2), so an
interpolated-pose factor would gain < 0.01 m of σ (``benchmarks/bench_smoothing.py``). The CMU
ranges read ~2.8 m long on average, but as a 7 % scale, not an offset: a range-scale variable
(``range_bias="scale"``) or a known scale (``range_scale``, calibrated by
:func:`slamkit.calibration.fit_range_model` on another run) takes it out.

What a solve gives back (poses, landmarks, biases, marginals) is read by :mod:`.solution`.
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, P, X

from slamkit.geometry import FloatArray
from slamkit.smoothing.factors import FactorFactory
from slamkit.smoothing.problem import X_TAG, GraphProblem
from slamkit.types import Estimate

__all__ = ["build_graph", "insert_pose", "start_values"]


def insert_pose(values: gtsam.Values, k: int, pose: FloatArray) -> None:
    """Insert pose ``x_k``. By keyword: ``Values.insert`` has ~50 overloads and a positional Pose2
    is tried against four numpy-array overloads first (4-6x slower after a large iSAM2 update)."""
    values.insert(X(int(k)), pose2=gtsam.Pose2(float(pose[0]), float(pose[1]), float(pose[2])))


def build_graph(
    problem: GraphProblem,
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The whole graph and its initial values (dead reckoning, initialised landmarks, zero bias)."""
    f = FactorFactory(problem)
    graph = gtsam.NonlinearFactorGraph()
    for fac in f.prior():
        graph.add(fac)
    for i in range(len(problem.odometry)):
        graph.add(f.odometry(i))
    for j in range(len(problem.rows)):
        graph.add(f.measurement(j))
    for p, lid in enumerate(problem.pass_owners):  # after the rows (noise_fit.group_rows' order)
        graph.add(f.pass_link(p, lid))
    values = gtsam.Values()
    kept = problem.kept
    for key, pose in zip(
        (X_TAG | kept.astype(np.uint64)).tolist(),
        problem.dead_reckoning[kept].tolist(),
        strict=True,
    ):
        values.insert(key, pose2=gtsam.Pose2(*pose))  # by keyword: see insert_pose
    for lid, m in problem.landmark_init.items():
        values.insert(L(lid), gtsam.Point2(float(m[0]), float(m[1])))
    for p, lid in enumerate(problem.pass_owners):
        m = problem.landmark_init[lid]
        values.insert(P(p), gtsam.Point2(float(m[0]), float(m[1])))
    for key in problem.bias_keys:
        values.insert(key, float(problem.options.bias_prior_mean))
    return graph, values


def start_values(initial: gtsam.Values, problem: GraphProblem, start: Estimate) -> gtsam.Values:
    """``initial`` with every variable that ``start`` estimates set to its value: the kept poses,
    the landmarks by id and each landmark pass at its landmark (a solve started from another
    estimator's answer, e.g. SAM from its iSAM2 front end's or a noise fit from a front end's)."""
    values = gtsam.Values(initial)
    for k in problem.kept:
        p = start.poses[int(k)]
        values.update(X(int(k)), gtsam.Pose2(float(p[0]), float(p[1]), float(p[2])))
    for lid in problem.landmark_ids:
        m = start.landmarks.get(lid)
        if m is not None:
            values.update(L(lid), gtsam.Point2(float(m[0]), float(m[1])))
    for p, lid in enumerate(problem.pass_owners):  # a pass starts at its landmark
        m = start.landmarks.get(lid)
        if m is not None:
            values.update(P(p), gtsam.Point2(float(m[0]), float(m[1])))
    return values

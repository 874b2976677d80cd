"""SAM: batch smoothing and mapping on GTSAM (Herranz et al. 2016 §4.3, Alg. 3), on known ids.

The whole graph (:mod:`slamkit.smoothing.graph`) is solved at once: the MAP estimate of eq. 18 as
the nonlinear least-squares problem of eq. 19/20, linearised (eq. 21) and solved by
Levenberg-Marquardt or Gauss-Newton with a COLAMD ordering (Alg. 3 lines 17-20). Marginal
covariances come from ``gtsam.Marginals`` in the world frame
(:func:`~slamkit.smoothing.solution.marginal_covariances`). With unknown association,
:func:`slamkit.smoothing.sam` solves this on the ids its iSAM2 front end found.

References
----------
F. Dellaert, M. Kaess, "Square Root SAM: simultaneous localization and mapping via square root
information smoothing", IJRR 25(12), 2006.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, Literal

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, P

from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, compose
from slamkit.models.motion import cumulative_compose
from slamkit.noise import known_scale
from slamkit.progress import steps
from slamkit.smoothing.factors import FactorFactory
from slamkit.smoothing.global_start import random_values, solve_global
from slamkit.smoothing.graph import build_graph, insert_pose, start_values
from slamkit.smoothing.init import gauss_newton_range, grid_vote
from slamkit.smoothing.options import GraphOptions
from slamkit.smoothing.problem import GraphProblem, build_problem, entry_position, require_ids
from slamkit.smoothing.solution import (
    Covariances,
    estimate_params,
    gtsam_failure,
    read_poses,
    read_solution,
    total_error,
)
from slamkit.types import Estimate, Log
from slamkit.validation import check_bounds

__all__ = [
    "Initial",
    "SamConfig",
    "Solve",
    "incremental_initial",
    "profile_heading_bias",
    "revote_beacons",
    "sam_known",
    "solve_batch",
]

Initial = Literal["auto", "dead_reckoning", "incremental", "front_end", "random", "global"]
#: One optimiser run: the graph, the start values handed to GTSAM and the number of factors the
#: graph held then (an incremental start keeps adding to the same graph; its first ``n`` factors
#: are the prefix solved), see ``sam(record=...)``.
Solve = tuple[gtsam.NonlinearFactorGraph, gtsam.Values, int]


@dataclass(frozen=True)
class SamConfig(GraphOptions):
    """Options of :func:`slamkit.smoothing.sam` (graph options:
    :class:`~slamkit.smoothing.options.GraphOptions`).

    optimizer
        ``lm`` (Levenberg-Marquardt) or ``gn`` (Gauss-Newton); COLAMD ordering either way.
    max_iterations, relative_tolerance
        Stopping rule of the optimiser.
    covariances, covariance_stride
        Which marginals to compute (``gtsam.Marginals``; by QR where its Cholesky fails,
        ``params['marginals_factorization']``), and every how many poses.
    initial, initial_chunk
        Where the optimisation starts: ``dead_reckoning`` (Herranz et al. 2016, Alg. 3 lines 9-16),
        ``incremental`` (:func:`incremental_initial`: growing prefixes of the graph, every
        ``initial_chunk`` kept poses, each solved by the same optimiser and extended by the
        odometry) or, with unknown association, ``front_end``: the estimate of the iSAM2 front
        end that found the ids (the same graph, so the batch solve can only refine its
        minimum). ``auto`` (the default) is ``front_end`` with unknown association, which has
        that estimate anyway, and ``dead_reckoning`` with known ids; the config holds the one
        chosen. Where the optimiser cannot take a single step from dead reckoning (zero
        iterations: the estimate would be the start), the incremental start is solved too and
        the lower error kept (``params["initial_fallback"]``). From dead reckoning, Victoria Park's batch solve stopped at 364× its front end's
        error (73 m against the GPS, ``benchmarks/results/cli-victoria-defaults-2026-12-22.md``).
        ``random``: every pose and landmark uniform over the site, headings uniform
        (:func:`~slamkit.smoothing.global_start.random_values`, from the run's generator), the test
        of the basin. ``global``: the global strategy of :mod:`slamkit.smoothing.global_start`,
        the dead-reckoning start plus ``global_draws`` starts with random landmarks (and the front
        end's estimate with unknown association), each solved, the lowest total error kept.
        The final solve is always one batch solve of the whole graph.
    revote_rounds, revote_min_gain
        Escape from a wrong basin of a range-only beacon (:func:`revote_beacons`): after a
        solve, every beacon's grid vote is repeated on the *solved* sensor positions; where it
        lowers that beacon's range cost by more than ``revote_min_gain`` (in units of
        ``Σ r²/σ²``), the beacon is moved there and the graph solved again, at most
        ``revote_rounds`` times (0: off, the seed's single solve). A re-solve is kept only if
        it lowers the total error.
    global_draws
        With ``initial="global"``: how many starts with the landmarks drawn uniformly over the
        site are solved besides the grid-voted one (0: that one only; the draws use the run's
        generator).
    heading_bias_grid
        Candidate heading-rate biases [rad/s] (``GraphOptions.heading_rate_bias``) for a profile
        likelihood: SAM is solved once per candidate, the one with the lowest total error (the
        negative log-likelihood; the noise models do not depend on the bias) and its two
        neighbours are fitted by a parabola, and the final solve uses its vertex (clipped to the
        neighbours). ``None``: off, ``heading_rate_bias`` as given. No truth is read. On the command
        line ``"-0.01,-0.008,...,0.01"``.
    """

    optimizer: Literal["lm", "gn"] = "lm"
    max_iterations: int = 100
    relative_tolerance: float = 1e-7
    covariances: Covariances = "all"
    covariance_stride: int = 1
    initial: Initial = "auto"
    initial_chunk: int = 200
    revote_rounds: int = 0
    revote_min_gain: float = 10.0
    global_draws: int = 2
    heading_bias_grid: tuple[float, ...] | None = None

    @property
    def draws_random(self) -> bool:
        """Whether a solve draws random numbers (a random start, or the global strategy's
        random-landmark starts): the run's generator then matters."""
        return self.initial == "random" or (self.initial == "global" and self.global_draws > 0)

    def __post_init__(self) -> None:
        super().__post_init__()
        grid = self.heading_bias_grid
        if isinstance(grid, str):
            try:
                grid = tuple(float(v) for v in grid.split(",") if v.strip())
            except ValueError:
                raise EstimatorError(f"heading_bias_grid: cannot read {grid!r}") from None
        if grid is not None:
            grid = tuple(sorted(float(v) for v in grid))
            if len(grid) < 3:
                raise EstimatorError(f"heading_bias_grid needs ≥ 3 candidates, got {grid}")
        object.__setattr__(self, "heading_bias_grid", grid)
        if self.initial == "auto":
            start = "dead_reckoning" if self.association == "known" else "front_end"
            object.__setattr__(self, "initial", start)
        check_bounds(
            self,
            {
                "max_iterations": "count",
                "relative_tolerance": "nonnegative",
                "covariance_stride": "count",
                "initial_chunk": "count",
                "revote_rounds": "count0",
                "revote_min_gain": "nonnegative",
                "global_draws": "count0",
            },
        )


def solve_batch(
    graph: gtsam.NonlinearFactorGraph,
    initial: gtsam.Values,
    config: SamConfig,
    where: str,
    record: list[Solve] | None = None,
) -> tuple[gtsam.Values, int]:
    """Optimise with COLAMD ordering; returns the result and the number of iterations.

    ``record`` receives ``(graph, initial, graph.size())`` (the same objects; neither is modified
    here, but a caller may add factors to ``graph`` later)."""
    if record is not None:
        record.append((graph, initial, int(graph.size())))
    if config.optimizer == "lm":
        params: Any = gtsam.LevenbergMarquardtParams()
        params.setOrderingType("COLAMD")
        params.setMaxIterations(config.max_iterations)
        params.setRelativeErrorTol(config.relative_tolerance)
        params.setAbsoluteErrorTol(0.0)
        opt: Any = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    else:
        params = gtsam.GaussNewtonParams()
        params.setOrderingType("COLAMD")
        params.setMaxIterations(config.max_iterations)
        params.setRelativeErrorTol(config.relative_tolerance)
        params.setAbsoluteErrorTol(0.0)
        opt = gtsam.GaussNewtonOptimizer(graph, initial, params)
    try:
        result = opt.optimize()
    except RuntimeError as exc:
        raise gtsam_failure(exc, where) from None
    return result, int(opt.iterations())


def incremental_initial(
    problem: GraphProblem,
    config: SamConfig,
    record: list[Solve] | None = None,
    seconds: dict[str, float] | None = None,
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, int]:
    """A starting point for the batch solve from growing prefixes of the graph.

    Dead reckoning over a long run can start LM in the wrong basin (on Victoria Park it stops at a
    total error ~40× iSAM2's). Here the graph grows by ``initial_chunk`` kept poses at a time: new
    poses are composed from the last solved pose with the odometry, a landmark enters by
    :func:`~slamkit.smoothing.problem.entry_position` (iSAM2's rule, on the current estimate), and
    the prefix is solved by ``config.optimizer``. The last prefix is the whole graph; its start is
    returned (the caller solves it once more, as the batch solve). ``record`` receives the prefix
    solves (:func:`solve_batch`), ``seconds["prefix_optimize"]`` their time inside GTSAM.

    Returns
    -------
    graph, values, solves
        The whole graph (only entered landmarks: a landmark still weak at the end is dropped,
        as in iSAM2), its starting values and the number of prefix solves.
    """
    fac = FactorFactory(problem)
    odo, kept = problem.odometry, problem.kept
    meas = problem.log.measurements
    lids = meas.landmark_id[problem.rows]
    chunk = int(config.initial_chunk)
    ends = np.unique(np.append(kept[chunk::chunk], kept[-1]))
    guess = np.array(problem.dead_reckoning, copy=True)
    guess[0] = problem.log.initial_pose
    graph = gtsam.NonlinearFactorGraph()
    prior = fac.prior()
    graph.add(prior[0])
    bias_prior = dict(zip(problem.bias_keys, prior[1:], strict=True))
    values = gtsam.Values()
    insert_pose(values, 0, guess[0])
    pending: dict[int, list[int]] = {}
    active: set[int] = set()
    n_odo = n_meas = solves = 0

    def add(j: int) -> None:
        pk = fac.entering_pass(j)
        if pk is not None:  # a pass's first row: its variable starts at the landmark's estimate
            values.insert(P(pk), values.atPoint2(L(int(lids[j]))))
            graph.add(fac.pass_link(pk, int(lids[j])))
        graph.add(fac.measurement(j))
        bk = problem.bias_key(int(lids[j])) if problem.range_only[j] else None
        if bk is not None and not values.exists(bk):
            graph.add(bias_prior[bk])
            values.insert(bk, float(config.bias_prior_mean))

    for step in steps(len(ends), "sam (prefix solves)"):
        e = ends[step]
        stop_odo = int(np.searchsorted(kept, e, side="right")) - 1  # odometry factors up to x_e
        if stop_odo > n_odo:  # new poses: the last solved pose composed with the odometry
            new = kept[n_odo + 1 : stop_odo + 1]
            guess[new] = cumulative_compose(guess[kept[n_odo]], odo.delta[n_odo:stop_odo])[1:]
        for i in range(n_odo, stop_odo):
            graph.add(fac.odometry(i))
            k = int(kept[i + 1])
            insert_pose(values, k, guess[k])
        n_odo = max(n_odo, stop_odo)
        stop = int(np.searchsorted(problem.row_pose, e, side="right"))
        for j in range(n_meas, stop):
            lid = int(lids[j])
            if lid in active:
                add(j)
            else:
                pending.setdefault(lid, []).append(j)
        n_meas = stop
        for lid in list(pending):
            m = entry_position(problem, lid, np.asarray(pending[lid]), guess)
            if m is None:
                continue
            values.insert(L(lid), gtsam.Point2(float(m[0]), float(m[1])))
            for j in pending.pop(lid):
                add(j)
            active.add(lid)
        if e == kept[-1]:
            continue  # the whole graph: the caller solves it (the last step, reported as done)
        t0 = time.perf_counter()
        values, _ = solve_batch(
            graph, values, config, f"{problem.log.name}: sam prefix to x{e}", record
        )
        if seconds is not None:
            seconds["prefix_optimize"] = seconds.get("prefix_optimize", 0.0) + (
                time.perf_counter() - t0
            )
        solves += 1
        guess[kept[kept <= e]] = read_poses(values, kept[kept <= e])
    return graph, values, solves


def _range_rows(problem: GraphProblem, values: gtsam.Values) -> dict[int, tuple[Any, Any, float]]:
    """Per range-only beacon: solved sensor positions, corrected ranges (``z/s − b``, or
    ``z/s/(1 + ε)`` with a scale variable) and their σ."""
    log, options = problem.log, problem.options
    meas = log.measurements
    poses = read_poses(values, problem.kept)
    pos_of = np.full(log.num_poses, -1, dtype=np.int64)
    pos_of[problem.kept] = np.arange(len(problem.kept))
    ro = np.flatnonzero(problem.range_only)
    sensor = compose(poses[pos_of[problem.row_pose[ro]]], log.sensor_offset)[:, :2]
    lids = meas.landmark_id[problem.rows[ro]]
    z = meas.range[problem.rows[ro]] / known_scale(options.range_scale)
    sigma = np.sqrt(problem.R[ro, 0, 0]) / known_scale(options.range_scale)
    out: dict[int, tuple[Any, Any, float]] = {}
    for lid in np.unique(lids):
        sel = lids == lid
        bk = problem.bias_key(int(lid))
        b = float(values.atDouble(bk)) if bk is not None and values.exists(bk) else 0.0
        if options.range_bias == "scale":  # z = (1 + ε) d
            zc, sc = z[sel] / (1.0 + b), sigma[sel] / (1.0 + b)
        else:
            zc, sc = z[sel] - b, sigma[sel]
        out[int(lid)] = (sensor[sel], zc, float(np.median(sc)))
    return out


def revote_beacons(
    problem: GraphProblem, values: gtsam.Values, min_gain: float
) -> dict[int, FloatArray]:
    """Range-only beacons whose grid vote on the solved poses beats their solved position.

    A range-only beacon initialised from drifted dead reckoning can settle in the mirror image of
    its true position (observed from near-collinear positions the two are local minima of eq. 19).
    With the other beacons' help the solved poses are better than dead reckoning, so the grid vote
    of :func:`~slamkit.smoothing.init.grid_vote` (refined by Gauss-Newton) is repeated on them,
    the poses held fixed. Returns ``{id: new position}`` for the beacons whose range cost
    ``Σ (‖m − s_i‖ − z_i)²/σ²`` drops by more than ``min_gain`` there.
    """
    out: dict[int, FloatArray] = {}
    for lid, (s, z, sigma) in _range_rows(problem, values).items():
        if not values.exists(L(lid)):
            continue
        cur = np.asarray(values.atPoint2(L(lid)), dtype=float)
        new = gauss_newton_range(grid_vote(s, z), s, z)

        def cost(m: FloatArray, s: Any = s, z: Any = z, sigma: float = sigma) -> float:
            return float((((np.linalg.norm(m - s, axis=1) - z) / sigma) ** 2).sum())

        if cost(cur) - cost(new) > min_gain:
            out[lid] = new
    return out


def _solve_revote(
    problem: GraphProblem,
    graph: gtsam.NonlinearFactorGraph,
    initial: gtsam.Values,
    config: SamConfig,
    where: str,
    solve_log: list[Solve],
    timing: dict[str, float],
) -> tuple[gtsam.Values, float, int, dict[str, Any]]:
    """One start solved as SAM solves: the optimiser, then up to ``config.revote_rounds`` beacon
    re-votes (:func:`revote_beacons`), each kept only if it lowers the total error. Returns the
    result, its total error, the iterations and ``{"revotes": [...]}``; adds the time inside GTSAM
    to ``timing["optimize"]`` and the re-votes' own to ``timing["revote"]``."""
    t2 = time.perf_counter()
    result, iterations = solve_batch(graph, initial, config, where, solve_log)
    timing["optimize"] += time.perf_counter() - t2
    moved: list[dict[str, Any]] = []
    err_result = total_error(graph, result)
    for r in range(max(int(config.revote_rounds), 0)):
        t2 = time.perf_counter()
        new = revote_beacons(problem, result, config.revote_min_gain)
        timing["revote"] += time.perf_counter() - t2
        if not new:
            break
        moved_start = gtsam.Values(result)
        for lid, m in new.items():
            moved_start.update(L(lid), gtsam.Point2(float(m[0]), float(m[1])))
        t2 = time.perf_counter()
        cand, it = solve_batch(graph, moved_start, config, f"{where} re-vote {r + 1}", solve_log)
        timing["optimize"] += time.perf_counter() - t2
        err_cand = total_error(graph, cand)
        gain = err_result - err_cand
        moved.append({"round": r + 1, "beacons": sorted(new), "error_gain": gain})
        if gain <= 0:
            break
        result, iterations, err_result = cand, iterations + it, err_cand
    return result, err_result, iterations, {"revotes": moved}


def profile_heading_bias(
    log: Log,
    config: SamConfig,
    record: list[Solve] | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[float, list[dict[str, float]]]:
    """The heading-rate bias of ``config.heading_bias_grid`` that SAM's total error prefers, refined
    by a parabola through the best candidate and its neighbours (see :class:`SamConfig`)."""
    grid = config.heading_bias_grid
    assert grid is not None
    base = dataclasses.replace(config, heading_bias_grid=None, covariances="none")
    errors = []
    for b in grid:
        est = sam_known(log, dataclasses.replace(base, heading_rate_bias=b), record=record, rng=rng)
        errors.append(float(est.params["final_error"]))
    i = int(np.argmin(errors))
    trace = [{"heading_rate_bias": b, "final_error": e} for b, e in zip(grid, errors, strict=True)]
    if i == 0 or i == len(grid) - 1:
        return float(grid[i]), trace
    x = np.array(grid[i - 1 : i + 2])
    y = np.array(errors[i - 1 : i + 2])
    a, bq, _ = np.polyfit(x, y, 2)
    vertex = -bq / (2 * a) if a > 0 else x[1]
    return float(np.clip(vertex, x[0], x[2])), trace


def sam_known(
    log: Log,
    config: SamConfig,
    *,
    record: list[Solve] | None = None,
    start: Estimate | None = None,
    rng: np.random.Generator | None = None,
) -> Estimate:
    """Batch SAM on ``log``'s landmark ids (Herranz et al. 2016, Alg. 3), the back end of
    :func:`slamkit.smoothing.sam` with known ids and of its unknown association on the ids its
    front end found.

    Poses start from dead reckoning (lines 9-12), range-only beacons from
    ``config.landmark_init`` (lines 13-16; the paper's own rule is ``first_seen``), then the graph
    is optimised (lines 17-20). Skipped poses under decimation are composed from the nearest kept pose
    with the odometry in between. ``step_seconds`` spreads the total wall time evenly over the steps
    (a batch method has no per-step cost).

    ``record``, when given, receives every ``(graph, start values)`` handed to the optimiser, in
    order (prefix solves of an incremental start, the solve, the re-vote solves; with a heading
    bias grid, those of every candidate), so a bare GTSAM loop can replay the same work
    (``benchmarks/bench_smoothing.py``). ``params['seconds']`` splits the wall time:
    ``dead_reckoning``, ``landmark_init`` (beacon grid votes), ``problem`` (the rest of
    :func:`~slamkit.smoothing.problem.build_problem`: odometry covariances, observability), ``graph``
    (GTSAM factors and values), ``optimize`` (inside GTSAM's optimiser, prefix solves included),
    ``revote`` (the re-vote's grid votes and costs, outside GTSAM), ``marginals``, and
    ``build`` / ``solve`` / ``total`` as before. ``start``: the estimate ``initial="front_end"``
    starts from, and one more candidate start of ``initial="global"`` (given by the
    unknown-association path, :func:`~slamkit.smoothing.smoothers.sam_unknown`). ``rng``: the
    generator of ``initial="random"`` and of the global strategy's draws (required by those;
    otherwise unread). With ``initial="global"``, ``params['global_candidates']`` lists every
    start's final error and ``params['global_start']`` names the one kept.

    Raises
    ------
    EstimatorError
        For an unobservable variable (named) or a numerical failure in GTSAM (the variable named).
    """
    if config.association != "known":
        raise EstimatorError(
            f"sam_known: association={config.association!r}; unknown ids go through "
            "slamkit.smoothing.sam, which runs the association front end"
        )
    require_ids(log, "SAM")
    if config.initial == "front_end" and start is None:
        raise EstimatorError(
            "sam: initial='front_end' starts from the iSAM2 front end of an unknown association "
            "(association='nn' or 'jcbb'); with known ids there is none: use 'dead_reckoning' or "
            "'incremental'"
        )
    if config.draws_random and rng is None:
        raise EstimatorError(
            f"sam: initial={config.initial!r} draws random starts: pass rng= (a "
            "numpy.random.Generator; the method registry passes the run's)"
        )
    t0 = time.perf_counter()
    profile: list[dict[str, float]] = []
    if config.heading_bias_grid is not None:
        b, profile = profile_heading_bias(log, config, record, rng)
        config = dataclasses.replace(config, heading_rate_bias=b)
    t_profile = time.perf_counter() - t0
    problem = build_problem(log, config)
    solves = 0
    solve_log: list[Solve] = []  # every optimiser run of this call
    prefix: dict[str, float] = {"prefix_optimize": 0.0}
    t1 = time.perf_counter()
    given: gtsam.Values | None = None
    if config.initial == "incremental":
        graph, initial, solves = incremental_initial(problem, config, solve_log, prefix)
    else:
        graph, initial = build_graph(problem)
        if start is not None and config.initial in ("front_end", "global"):
            given = start_values(initial, problem, start)
            if config.initial == "front_end":
                initial = given
        elif config.initial == "random":
            assert rng is not None
            initial = random_values(problem, initial, rng)
    t_build = time.perf_counter() - t0
    t_graph = time.perf_counter() - t1
    timing = {"optimize": prefix["prefix_optimize"], "revote": 0.0}

    def solve(begin: gtsam.Values, name: str) -> tuple[gtsam.Values, float, int, dict[str, Any]]:
        where = f"{log.name}: sam" + (f" ({name} start)" if name else "")
        return _solve_revote(problem, graph, begin, config, where, solve_log, timing)

    candidates: list[dict[str, Any]] = []
    if config.initial == "global":
        best, cands = solve_global(problem, initial, solve, config.global_draws, rng, given)
        result, err_result, iterations = best.result, best.error, best.iterations
        details = {**best.details, "start": best.name}
        candidates = [
            {"start": c.name, "final_error": c.error, "iterations": c.iterations} for c in cands
        ]
    else:
        result, err_result, iterations, details = solve(initial, "")
    fallback = None
    if config.initial == "dead_reckoning" and iterations == 0 and len(problem.kept) > 1:
        # the optimiser could not take one step from dead reckoning (every trial step raised the
        # error: sim-pythonrobotics' unmodelled yaw-rate offset can do it), so the estimate would
        # be the start itself: the incremental start is solved too and the lower error kept
        kept_graph, kept_initial = graph, initial
        graph, initial, n_prefix = incremental_initial(problem, config, solve_log, prefix)
        cand = solve(initial, "incremental")
        if cand[1] < err_result:
            result, err_result, iterations, details = cand
            solves, fallback = n_prefix, "incremental"
        else:
            graph, initial = kept_graph, kept_initial
    moved = details["revotes"]
    t_opt, t_revote = timing["optimize"], timing["revote"]
    t_solve = time.perf_counter() - t0 - t_build
    sol = read_solution(graph, result, problem, config.covariances, config.covariance_stride)
    total = time.perf_counter() - t0
    if record is not None:
        record.extend(solve_log)
    K = log.num_steps
    seconds = {
        "heading_bias_profile": t_profile,
        **problem.seconds,
        "graph": t_graph - prefix["prefix_optimize"],
        "optimize": t_opt,
        "revote": t_revote,
        "marginals": sol.marginals_seconds,
        "build": t_build,
        "solve": t_solve,
        "total": total,
    }
    extra = {
        "iterations": iterations,
        "initial_prefix_solves": solves,
        "revotes": moved,
        "heading_bias_profile": profile,
        "initial_error": total_error(graph, initial),
        "global_candidates": candidates,
        "global_start": details.get("start"),
        "initial_fallback": fallback,
        "final_error": err_result,
        "range_bias_estimate": sol.biases,
        "marginals_factorization": sol.marginals_factorization,
        "seconds": seconds,
    }
    params = estimate_params(config, problem, extra)
    return sol.estimate(log.times, "sam", np.full(K, total / max(K, 1)), params)

"""Truth-free noise scales for a factor graph: variance component estimation (VCE).

A smoother's MAP depends on how the odometry is weighted against the measurements, i.e. on the
ratio of the two noise levels the Log states. When a dataset's stated noise is a guess (Victoria
Park's 1 m / 3° and 0.05 rad per step are conventions, not measurements), the data can say how
large each group's noise is, with no ground truth involved.

**Model.** Factor group ``g`` (``odometry``: the between factors, noise ``c_o² Σ`` from the
control noise ``Q``; ``measurement``: the landmark factors, noise ``c_m² R``) has its covariance
known up to a factor ``c_g²``. At the least-squares solution with the current factors, with ``A``
the whitened Jacobian of the linearised graph, ``e`` the whitened residual and ``N = AᵀA``,

``E[e_gᵀ e_g] = r_g``,  ``r_g = m_g − tr(A_g N⁻¹ A_gᵀ)``,

the group's *redundancy* (its share of the ``m − n`` degrees of freedom; ``m_g`` its rows). The
Förstner iteration rescales ``c_g² ← c_g² · e_gᵀe_g / r_g``, re-solves, and repeats until the
scales settle; for a linear Gauss-Markov model its fixed point is the REML estimate of the
variance components (Koch 1999 §3.6). Here the graph is re-linearised at every solution.

With ``pass_offset_sigma > 0`` the graph has per-pass landmark variables
(:attr:`~slamkit.smoothing.options.GraphOptions.pass_offset_sigma`) and a third group, ``pass``:
the links ``o_p − l ~ N(0, σ_p² I)``, whose σ_p is fitted the same way (a variance component of
a random effect, as in a one-way ANOVA with unequal group sizes: the measurement group is then
the within-pass scatter, the pass group the between-pass one).

The priors (first pose, bias variables) are not rescaled and not in any group. The odometry
factors' variance floor (``odometry_floor_sigma``) is added after ``Q`` is scaled, so ``c_o``
scales ``Q`` only. Robust kernels re-weight the residuals, which this model does not describe:
they are refused.

**Traces.** ``tr(A_g N⁻¹ A_gᵀ)`` is computed exactly (dense ``N⁻¹``) up to ``exact_max``
variables; above, by Hutchinson's estimator ``E[vᵀ A_g N⁻¹ A_gᵀ v]`` over Rademacher probes ``v``
(a seeded :class:`numpy.random.Generator`), with one sparse LU of ``N`` (SciPy, in a symmetric
order) solving all probes at once. Its standard error is reported per group.

References
----------
W. Förstner, "Ein Verfahren zur Schätzung von Varianz- und Kovarianzkomponenten",
Allgemeine Vermessungs-Nachrichten 86, 1979. K.-R. Koch, *Parameter Estimation and Hypothesis
Testing in Linear Models*, 2nd ed., Springer, 1999 (§3.6, variance components). M. F. Hutchinson,
"A stochastic estimator of the trace of the influence matrix", Commun. Stat. Simul. 18(3), 1989.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy import stats

from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray
from slamkit.smoothing.graph import build_graph, start_values
from slamkit.smoothing.problem import GraphProblem, build_problem
from slamkit.smoothing.sam import SamConfig, solve_batch
from slamkit.types import Estimate, Log

__all__ = [
    "NoiseFit",
    "NoiseFitStep",
    "fit_noise_scales",
    "group_rows",
    "group_traces",
    "lag_one_correlation",
    "tail_fraction",
    "whitened_system",
]


@dataclass(frozen=True)
class NoiseFitStep:
    """One solve of the iteration: the scales it used and what the residuals said."""

    control_scale: float
    meas_scale: float
    rows: dict[str, int]
    chi2: dict[str, float]
    redundancy: dict[str, float]
    #: standard error of each redundancy (0 when the traces were exact)
    redundancy_se: dict[str, float]
    #: lag-one correlation of the whitened residuals (:func:`lag_one_correlation`)
    lag_one: dict[str, float] = field(default_factory=dict)
    #: share of measurement rows beyond the χ²(TAIL_PROB) gate (:func:`tail_fraction`)
    tail: dict[str, float] = field(default_factory=dict)
    #: σ of the per-pass landmark offsets [m] this solve used (0: no pass group)
    pass_offset_sigma: float = 0.0

    def variance_factor(self, group: str) -> float:
        """``e_gᵀe_g / r_g``: 1 when the group's noise is what the factors state."""
        return self.chi2[group] / self.redundancy[group]


@dataclass(frozen=True)
class NoiseFit:
    """Result of :func:`fit_noise_scales`: σ multipliers relative to the Log's ``Q`` and ``R``."""

    control_scale: float
    meas_scale: float
    converged: bool
    steps: list[NoiseFitStep] = field(default_factory=list)
    exact_traces: bool = True
    #: fitted σ of the per-pass landmark offsets [m] (0: the fit had no pass group)
    pass_offset_sigma: float = 0.0

    def as_options(self) -> dict[str, float]:
        """The scales as :class:`~slamkit.smoothing.options.GraphOptions` fields."""
        out = {"control_scale": self.control_scale, "meas_scale": self.meas_scale}
        if self.pass_offset_sigma > 0:
            out["pass_offset_sigma"] = self.pass_offset_sigma
        return out

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def whitened_system(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values
) -> tuple[sp.csr_matrix, FloatArray]:
    """Whitened Jacobian ``A`` (m × n, sparse) and residual ``b`` of ``graph`` linearised at
    ``values``; rows in factor order (GTSAM's ``sparseJacobian_``, whose last column is ``b``).
    ``‖b‖² = 2 · graph.error(values)`` for Gaussian noise models."""
    lin = graph.linearize(values)
    i, j, v = lin.sparseJacobian_()
    i = i.astype(np.int64) - 1
    j = j.astype(np.int64) - 1
    n = int(values.dim())
    m = int(sum(graph.at(k).dim() for k in range(graph.size())))
    is_b = j == n
    A = sp.csr_matrix((v[~is_b], (i[~is_b], j[~is_b])), shape=(m, n))
    b = np.zeros(m)
    np.add.at(b, i[is_b], v[is_b])
    return A, b


def group_rows(problem: GraphProblem) -> dict[str, slice]:
    """Row slices of the groups in :func:`~slamkit.smoothing.graph.build_graph`'s factor order
    (priors, odometry, measurements, and with passes the pass links, group ``pass``)."""
    n_prior = 3 + len(problem.bias_keys)
    n_odo = 3 * len(problem.odometry)
    n_meas = int(np.where(problem.range_only, 1, 2).sum())
    end = n_prior + n_odo + n_meas
    out = {
        "odometry": slice(n_prior, n_prior + n_odo),
        "measurement": slice(n_prior + n_odo, end),
    }
    if problem.pass_owner is not None:
        out["pass"] = slice(end, end + 2 * len(problem.pass_owner))
    return out


def group_traces(
    A: sp.csr_matrix,
    groups: dict[str, slice],
    rng: np.random.Generator,
    *,
    probes: int = 100,
    exact_max: int = 3000,
) -> tuple[dict[str, float], dict[str, float], bool]:
    """``tr(A_g N⁻¹ A_gᵀ)`` per group, its standard error, and whether it is exact."""
    A = A.tocsr()
    N = (A.T @ A).tocsc()
    n = N.shape[0]
    if n <= exact_max:
        # tr(A_g N⁻¹ A_gᵀ) = Σ_ij (N⁻¹)_ij (A_gᵀ A_g)_ij: one dense n × n inverse, and no dense
        # m × n array (A N⁻¹ took 5× the time on sim-floor, and two m × n arrays)
        inv = np.linalg.inv(N.toarray())
        exact = {}
        for g, s in groups.items():
            Ng = (A[s].T @ A[s]).tocoo()
            exact[g] = float(inv[Ng.row, Ng.col] @ Ng.data)
        return exact, dict.fromkeys(groups, 0.0), True
    try:
        # N is symmetric positive (semi)definite: a symmetric fill-reducing order on the diagonal
        # (no pivoting) keeps the factors a third of COLAMD's, and the probes' solves in step
        lu = spla.splu(
            N, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )
    except RuntimeError as exc:  # singular normal matrix
        raise EstimatorError(f"noise fit: the normal matrix cannot be factorised ({exc})") from None
    tr: dict[str, float] = {}
    se: dict[str, float] = {}
    for g, s in groups.items():
        Ag = A[s]
        V = rng.choice(np.array([-1.0, 1.0]), size=(Ag.shape[0], probes))
        Y = np.asarray(Ag.T @ V)
        samples = np.einsum("ij,ij->j", Y, lu.solve(Y))
        tr[g] = float(samples.mean())
        se[g] = float(samples.std(ddof=1) / math.sqrt(probes))
    return tr, se, False


def lag_one_correlation(b: FloatArray, problem: GraphProblem) -> dict[str, float]:
    """Pooled lag-one correlation of the whitened measurement residuals ``b`` (rows of
    :func:`group_rows`): ``Σ e_t e_{t+1} / √(Σ e_t² Σ e_{t+1}²)`` over each component paired with
    the same component of the next observation of the same landmark in time.

    The fit's model has independent errors, and least-squares residuals of independent errors
    are close to uncorrelated where the group's redundancy is near its row count (measurements:
    each landmark takes 2 of many rows), slightly negative. A clearly positive value says the
    errors persist from one observation to the next (a biased trunk centre, a slowly varying
    pose error): more observations then carry less information than the white model gives them.
    Not computed for the odometry: its redundancy is a small share of its rows where the
    landmarks fix the poses, and its residuals are then correlated by the fit itself, whatever
    the errors (measured on the white-noise world of the tests: lag-one 0.7-0.85).
    Empty when range-only and bearing-range rows are mixed.
    """
    rows = group_rows(problem)
    dims = np.where(problem.range_only, 1, 2)
    if not len(dims) or (dims != dims[0]).any():
        return {}
    meas = b[rows["measurement"]].reshape(-1, int(dims[0]))
    lid = problem.log.measurements.landmark_id[problem.rows]
    order = np.lexsort((problem.row_pose, lid))  # by landmark, then in time
    same = lid[order][1:] == lid[order][:-1]
    return {"measurement": _pooled(meas[order][:-1][same], meas[order][1:][same])}


#: the gate of :func:`tail_fraction` (the association's default acceptance probability)
TAIL_PROB = 0.999


def tail_fraction(
    b: FloatArray, problem: GraphProblem, prob: float = TAIL_PROB
) -> dict[str, float]:
    """Share of the measurement rows whose whitened residual ``‖b_i‖²`` exceeds ``χ²_d(prob)``
    (``d`` the row's dimension: 2 bearing-range, 1 range-only).

    Gaussian errors at the stated scale put at most ``1 − prob`` of the rows there (least-squares
    residuals are a little smaller than the errors). A share many times that says the errors
    have heavier tails than the fit's Gaussian model (outliers, wrong pairings): the fitted R
    then describes the core of the residuals, and an association gate at it
    (``assoc_accept_scale``) rejects about this share of the right pairings."""
    rows = group_rows(problem)
    dims = np.where(problem.range_only, 1, 2)
    if not len(dims):
        return {}
    e2 = b[rows["measurement"]] ** 2
    starts = np.concatenate([[0], np.cumsum(dims)[:-1]])
    d2 = np.add.reduceat(e2, starts)
    return {"measurement": float((d2 > stats.chi2.ppf(prob, dims)).mean())}


def _pooled(a: FloatArray, b: FloatArray) -> float:
    den = math.sqrt(float((a * a).sum()) * float((b * b).sum()))
    return float((a * b).sum() / den) if den > 0 else float("nan")


def fit_noise_scales(
    log: Log,
    config: SamConfig | None = None,
    *,
    rng: np.random.Generator,
    max_iterations: int = 20,
    tol: float = 0.005,
    probes: int = 100,
    exact_max: int = 3000,
    start: Estimate | None = None,
    progress: Callable[[NoiseFitStep], None] | None = None,
) -> NoiseFit:
    """Förstner's iteration (module docstring) for ``control_scale`` and ``meas_scale``, and
    for ``pass_offset_sigma`` when ``config`` starts it above 0 (the third group, ``pass``).

    Starts from ``config``'s scales, solves the batch graph, rescales each group by
    ``√(e_gᵀe_g / r_g)`` and stops when neither scale moves by more than ``tol`` (relative).
    The Log's landmark ids are used as given (association ``known``): for unknown association,
    fit on the ids a front end found. ``start``: an estimate on those ids to start the first
    solve from (its kept poses and landmarks) instead of dead reckoning, which on a long run can
    be far from the solution. ``progress`` is called with each solve's step as it ends.

    Raises
    ------
    EstimatorError
        For unknown association, robust kernels, a group without redundancy, or a failed solve.
    """
    config = config or SamConfig(covariances="none")
    for name, count in (("max_iterations", max_iterations), ("probes", probes)):
        if count < 1:  # no solve (nothing to return), or a trace estimated from no probe
            raise EstimatorError(f"fit_noise_scales: {name} must be at least 1, got {count}")
    if not tol > 0:
        raise EstimatorError(f"fit_noise_scales: tol must be > 0, got {tol}")
    if config.association != "known":
        raise EstimatorError(
            "fit_noise_scales needs landmark ids (association='known'); for unknown association "
            "fit on the ids a front end found (slamkit.smoothing.frontend.associations)"
        )
    if config.robust != "none":
        raise EstimatorError(
            f"fit_noise_scales: robust={config.robust!r} re-weights the residuals, which the "
            "variance-component model does not describe; fit with robust='none'"
        )
    c_o, c_m = float(config.control_scale), float(config.meas_scale)
    c_p = float(config.pass_offset_sigma)  # fitted as the third group when > 0
    steps: list[NoiseFitStep] = []
    values: gtsam.Values | None = None
    exact = True
    for it in range(max_iterations):
        cfg = dataclasses.replace(config, control_scale=c_o, meas_scale=c_m, pass_offset_sigma=c_p)
        problem = build_problem(log, cfg)
        graph, initial = build_graph(problem)
        if values is None and start is not None:
            initial = start_values(initial, problem, start)
        values, _ = solve_batch(
            graph, initial if values is None else values, cfg, f"{log.name}: noise fit {it + 1}"
        )
        A, b = whitened_system(graph, values)
        rows = group_rows(problem)
        last = max(s.stop for s in rows.values())
        if A.shape[0] != last:
            raise EstimatorError(  # the factor order of build_graph changed: say so, never guess
                f"noise fit: {A.shape[0]} whitened rows, the groups account for {last}"
            )
        tr, se, exact = group_traces(A, rows, rng, probes=probes, exact_max=exact_max)
        m = {g: s.stop - s.start for g, s in rows.items()}
        chi2 = {g: float(b[s] @ b[s]) for g, s in rows.items()}
        red = {g: m[g] - tr[g] for g in rows}
        bad = [g for g in rows if not red[g] > 0]
        if bad:
            hint = ""
            if "pass" in bad and problem.pass_owner is not None:
                n_lm = len(np.unique(problem.pass_owner))
                hint = (
                    f"; {len(problem.pass_owner)} passes of {n_lm} landmarks: the pass "
                    f"offsets need landmarks seen on several passes (pass_gap "
                    f"{cfg.pass_gap:g} s)"
                )
            raise EstimatorError(f"noise fit: no redundancy in group(s) {bad} (m_g = {m}){hint}")
        step = NoiseFitStep(
            c_o,
            c_m,
            m,
            chi2,
            red,
            se,
            lag_one_correlation(b, problem),
            tail_fraction(b, problem),
            c_p,
        )
        steps.append(step)
        if progress is not None:
            progress(step)
        new_o = c_o * math.sqrt(step.variance_factor("odometry"))
        new_m = c_m * math.sqrt(step.variance_factor("measurement"))
        new_p = c_p * math.sqrt(step.variance_factor("pass")) if "pass" in rows else c_p
        moved = max(
            abs(new_o / c_o - 1.0),
            abs(new_m / c_m - 1.0),
            abs(new_p / c_p - 1.0) if c_p > 0 else 0.0,
        )
        c_o, c_m, c_p = new_o, new_m, new_p
        if moved <= tol:
            return NoiseFit(c_o, c_m, True, steps, exact, c_p)
    return NoiseFit(c_o, c_m, False, steps, exact, c_p)

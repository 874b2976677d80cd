"""Variance component estimation for the smoothers (slamkit.smoothing.noise_fit)."""

from __future__ import annotations

import numpy as np
import pytest

from slamkit.errors import EstimatorError
from slamkit.smoothing import SamConfig, build_graph, build_problem
from slamkit.smoothing.noise_fit import (
    fit_noise_scales,
    group_rows,
    group_traces,
    lag_one_correlation,
    tail_fraction,
    whitened_system,
)
from slamkit.smoothing.sam import solve_batch
from slamkit.types import Log
from tests.helpers.worlds import small_world

CFG = SamConfig(covariances="none")


def _solved(log: Log, cfg: SamConfig = CFG):  # type: ignore[no-untyped-def]
    problem = build_problem(log, cfg)
    graph, values = build_graph(problem)
    values, _ = solve_batch(graph, values, cfg, "test")
    return problem, graph, values


# ------------------------------------------------------------------ closed forms


def test_whitened_system_is_the_linearised_graph() -> None:
    problem, graph, values = _solved(small_world(np.random.default_rng(0), steps=30))
    A, b = whitened_system(graph, values)
    A_dense, b_dense = graph.linearize(values).jacobian()
    assert A.shape == A_dense.shape
    np.testing.assert_allclose(A.toarray(), A_dense, atol=1e-12)
    np.testing.assert_allclose(b, b_dense, atol=1e-12)
    assert b @ b == pytest.approx(2.0 * graph.error(values), rel=1e-10)
    rows = group_rows(problem)
    assert rows["measurement"].stop == A.shape[0]
    assert rows["odometry"].stop - rows["odometry"].start == 3 * 30


def test_leverages_add_up_to_the_number_of_variables() -> None:
    """``Σ_i a_iᵀ N⁻¹ a_i = tr(N⁻¹ N) = n``; the first-pose prior (σ 1e-6) takes 3 of them."""
    problem, graph, values = _solved(small_world(np.random.default_rng(1), steps=40))
    A, _ = whitened_system(graph, values)
    tr, se, exact = group_traces(A, group_rows(problem), np.random.default_rng(0))
    assert exact and se == {"odometry": 0.0, "measurement": 0.0}
    assert tr["odometry"] + tr["measurement"] == pytest.approx(A.shape[1] - 3, abs=1e-6)


def test_meas_scale_multiplies_every_measurement_sigma() -> None:
    log = small_world(np.random.default_rng(2), steps=10)
    base = build_problem(log, CFG).R
    scaled = build_problem(log, SamConfig(covariances="none", meas_scale=0.5)).R
    np.testing.assert_allclose(scaled, 0.25 * base)
    with pytest.raises(EstimatorError, match="meas_scale"):
        SamConfig(meas_scale=0.0)


# ------------------------------------------------------------------ equivalence


def test_traces_equal_the_dense_leverages_and_dense_probe_solves() -> None:
    """Exact traces = the sums of the rows' leverages ``a_iᵀ N⁻¹ a_i`` from a dense solve; the
    probed ones = the same probes (same seed) through a dense solve of ``N``."""
    problem, graph, values = _solved(small_world(np.random.default_rng(4), steps=60))
    A, _ = whitened_system(graph, values)
    rows = group_rows(problem)
    Ad = A.toarray()
    N = Ad.T @ Ad
    lev = np.einsum("ij,ij->i", np.linalg.solve(N, Ad.T).T, Ad)
    exact, _, _ = group_traces(A, rows, np.random.default_rng(0))
    probed, _, _ = group_traces(A, rows, np.random.default_rng(5), probes=7, exact_max=0)
    rng = np.random.default_rng(5)
    for g, s in rows.items():
        assert exact[g] == pytest.approx(lev[s].sum(), rel=1e-9)
        Y = Ad[s].T @ rng.choice(np.array([-1.0, 1.0]), size=(s.stop - s.start, 7))
        ref = np.einsum("ij,ij->j", Y, np.linalg.solve(N, Y)).mean()
        assert probed[g] == pytest.approx(ref, rel=1e-9)


def test_hutchinson_traces_match_the_exact_ones() -> None:
    problem, graph, values = _solved(small_world(np.random.default_rng(3)))
    A, _ = whitened_system(graph, values)
    rows = group_rows(problem)
    exact, _, is_exact = group_traces(A, rows, np.random.default_rng(0))
    probed, se, is_probed = group_traces(A, rows, np.random.default_rng(0), exact_max=0)
    assert is_exact and not is_probed
    for g in rows:
        assert se[g] > 0
        assert abs(probed[g] - exact[g]) <= 4.0 * se[g], (g, probed[g], exact[g], se[g])


# ------------------------------------------------------------------ Monte Carlo


def test_fit_recovers_the_noise_a_log_misstates() -> None:
    """The Log states R 3× and Q 0.5× the σ the data were drawn with; over 10 seeded runs the
    fitted σ multipliers undo that. Per run the measurement σ factor is within 5 standard
    deviations (``√(1/(2 r))``, χ² with ``r`` redundant rows) of the truth; the odometry group has
    little redundancy here (every landmark is seen at every step), so its mean over the runs is
    checked against the spread of the runs."""
    meas, ctrl, sd = [], [], []
    for seed in range(10):
        log = small_world(np.random.default_rng(100 + seed))
        wrong = log.replace(meas_cov=log.meas_cov * 9.0, control_cov=log.control_cov * 0.25)
        fit = fit_noise_scales(wrong, CFG, rng=np.random.default_rng(seed))
        assert fit.converged and fit.exact_traces
        last = fit.steps[-1]
        r = last.redundancy["measurement"]
        assert abs(3.0 * fit.meas_scale - 1.0) <= 5.0 * np.sqrt(1.0 / (2.0 * r)), (seed, fit)
        meas.append(3.0 * fit.meas_scale)
        sd.append(np.sqrt(1.0 / (2.0 * r)))
        ctrl.append(0.5 * fit.control_scale)
    ctrl_a = np.asarray(ctrl)
    assert abs(ctrl_a.mean() - 1.0) <= 4.0 * ctrl_a.std(ddof=1) / np.sqrt(len(ctrl_a)), ctrl
    assert abs(np.mean(meas) - 1.0) <= 4.0 * np.mean(sd) / np.sqrt(len(meas)), meas


def test_fit_refuses_what_its_model_does_not_describe() -> None:
    log = small_world(np.random.default_rng(4), steps=20)
    with pytest.raises(EstimatorError, match="robust"):
        fit_noise_scales(log, SamConfig(robust="huber"), rng=np.random.default_rng(0))
    with pytest.raises(EstimatorError, match="landmark ids"):
        fit_noise_scales(log, SamConfig(association="nn"), rng=np.random.default_rng(0))


def test_gates_follow_the_factors_unless_told_otherwise() -> None:
    """``assoc_meas_scale=None`` gates with the factors' R: the same run as naming that scale.
    Gating with a wider R changes the gates only: batch SAM on that run's ids at the factors' R
    reproduces it (to iSAM2's convergence), at the gates' R it does not."""
    import dataclasses

    from slamkit.smoothing import Isam2Config, isam2, sam
    from slamkit.smoothing.frontend import associations, with_associations

    log = small_world(np.random.default_rng(5), steps=60)
    meas = log.measurements
    hidden = log.replace(measurements=dataclasses.replace(meas, landmark_id=np.full(len(meas), -1)))
    base = Isam2Config(association="nn", covariances="none", meas_scale=0.8)
    a = isam2(hidden, base)
    b = isam2(hidden, dataclasses.replace(base, assoc_meas_scale=0.8))
    np.testing.assert_array_equal(a.poses, b.poses)
    wide = isam2(hidden, dataclasses.replace(base, assoc_meas_scale=1.0))
    known = with_associations(log, associations(wide))
    gap = {
        s: float(
            np.abs(sam(known, SamConfig(covariances="none", meas_scale=s)).poses - wide.poses).max()
        )
        for s in (0.8, 1.0)
    }
    assert gap[0.8] < 1e-3 and gap[1.0] > 10.0 * gap[0.8], gap
    with pytest.raises(EstimatorError, match="assoc_meas_scale"):
        Isam2Config(assoc_meas_scale=-1.0)


def test_lag_one_correlation_tells_persistent_errors_from_white_ones() -> None:
    """White measurement noise: the residuals' lag-one correlation is near zero (|ρ| below 4/√n
    of its pairs). Ranges with an added AR(1) error per landmark (ρ 0.9, σ 0.3 m): clearly
    positive, and the white-model fit inflates R to cover it."""
    import dataclasses

    for seed in range(3):
        log = small_world(np.random.default_rng(seed))
        problem, graph, values = _solved(log)
        _, b = whitened_system(graph, values)
        rho = lag_one_correlation(b, problem)["measurement"]
        pairs = 2 * (len(problem.rows) - 5)  # components × consecutive pairs of 5 landmarks
        assert abs(rho) < 4.0 / np.sqrt(pairs), (seed, rho)
        rng = np.random.default_rng(50 + seed)
        m = log.measurements
        ar = np.zeros(len(m))
        for lid in np.unique(m.landmark_id):
            e = 0.0
            for i in np.flatnonzero(m.landmark_id == lid):  # a recursion in time, per landmark
                e = 0.9 * e + np.sqrt(1 - 0.81) * 0.3 * rng.standard_normal()
                ar[i] = e
        persistent = log.replace(measurements=dataclasses.replace(m, range=m.range + ar))
        fit = fit_noise_scales(persistent, CFG, rng=np.random.default_rng(0))
        assert fit.steps[-1].lag_one["measurement"] > 0.5, fit.steps[-1].lag_one
        assert fit.meas_scale > 1.5


def test_tail_fraction_tells_heavy_tails_from_gaussian_errors() -> None:
    """Gaussian measurement noise: at most 0.1 % of the rows beyond χ²₂(0.999) in expectation
    (residuals are a little smaller than the errors); the bound, 0.1 % + 4 binomial SD of the
    rows, is missed with probability < 1e-4. With 5 % of the rows given a 10 σ range error the
    fit's R grows to cover part of them, yet the share beyond the gate at the fitted R stays
    ≥ 2.5 % (those rows are 7-10 σ out: nearly all of the 5 % should remain beyond it; measured
    4.8-4.9 % with R's σ fitted × 1.84-1.89)."""
    import dataclasses

    for seed in range(3):
        log = small_world(np.random.default_rng(seed))
        problem, graph, values = _solved(log)
        _, b = whitened_system(graph, values)
        n = len(problem.rows)
        share = tail_fraction(b, problem)["measurement"]
        assert share <= 1e-3 + 4.0 * np.sqrt(1e-3 / n), (seed, share, n)
        m = log.measurements
        rng = np.random.default_rng(70 + seed)
        hit = rng.random(len(m)) < 0.05
        sr = np.sqrt(log.meas_cov[0, 0])
        bad = m.range + np.where(hit, 10.0 * sr, 0.0)  # long, so no range goes negative
        fit = fit_noise_scales(
            log.replace(measurements=dataclasses.replace(m, range=bad)),
            CFG,
            rng=np.random.default_rng(0),
        )
        assert fit.steps[-1].tail["measurement"] >= 0.025, (seed, fit.steps[-1].tail, hit.mean())


def test_lag_one_correlation_of_range_only_rows() -> None:
    log = small_world(np.random.default_rng(6), range_only=True)
    problem, graph, values = _solved(log)
    _, b = whitened_system(graph, values)
    rho = lag_one_correlation(b, problem)["measurement"]
    assert abs(rho) < 4.0 / np.sqrt(len(problem.rows) - 5), rho

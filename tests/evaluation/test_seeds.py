"""``slamkit.evaluation.seeds``: statistics over seeded runs and comparisons of two settings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from slamkit.errors import EvaluationError
from slamkit.evaluation import collect_runs, compare_runs, summarise_runs


def test_summary_of_four_runs_is_its_closed_form() -> None:
    """On 1, 2, 3, 4: mean 2.5, SE √(5/3)/2, the t interval with 3 degrees of freedom
    (t₀.₉₇₅ = 3.182446), median 2.5 and two runs at or below 2.5."""
    s = summarise_runs([4.0, 1.0, 3.0, 2.0], reference=2.5)
    se = math.sqrt(5 / 3) / 2
    assert s.mean == pytest.approx(2.5)
    assert s.se == pytest.approx(se)
    assert s.ci_high - s.mean == pytest.approx(3.182446 * se, rel=1e-6)
    assert s.mean - s.ci_low == pytest.approx(3.182446 * se, rel=1e-6)
    assert (s.n, s.median, s.min, s.max, s.at_or_below) == (4, 2.5, 1.0, 4.0, 2)


def test_one_run_has_no_spread_and_no_reference_counts_nothing() -> None:
    s = summarise_runs([3.0])
    assert (s.n, s.mean, s.at_or_below) == (1, 3.0, None)
    assert math.isnan(s.se) and math.isnan(s.ci_low) and math.isnan(s.ci_high)


def test_summary_refuses_no_runs_or_a_nonfinite_score() -> None:
    with pytest.raises(EvaluationError):
        summarise_runs([])
    with pytest.raises(EvaluationError):
        summarise_runs([1.0, np.nan])


def test_interval_covers_the_mean_at_its_level() -> None:
    """Seeded Monte Carlo: over 400 samples of ten normal draws, the 95 % interval covers the
    true mean in a share inside the binomial's 99.9 % range around 0.95 (and the 80 % interval
    likewise around 0.8)."""
    rng = np.random.default_rng(11)
    for level in (0.95, 0.8):
        covered = 0
        for _ in range(400):
            s = summarise_runs(rng.normal(3.0, 2.0, size=10), level=level)
            covered += s.ci_low <= 3.0 <= s.ci_high
        lo, hi = stats.binom.ppf([0.0005, 0.9995], 400, level)
        assert lo <= covered <= hi, (level, covered)


def test_collect_counts_a_reproduced_run_once_and_refuses_a_conflict() -> None:
    """The same run in two files counts once; a failed run is None; a row without a run number
    (a deterministic method's single run) is skipped; the same run with another score is
    refused."""
    rows = [
        {"dataset": "d", "method": "ufastslam", "run": 0, "ate_rmse": 3.0, "status": "ok"},
        {"dataset": "d", "method": "dead-reckoning", "run": "", "ate_rmse": 49.0},
        {"dataset": "d", "method": "ufastslam", "run": 0, "ate_rmse": 3.0, "status": "ok"},
        {"dataset": "d", "method": "ufastslam", "run": 1, "ate_rmse": "", "status": "error"},
        {"dataset": "d", "method": "ufastslam", "run": 2, "ate_rmse": 9.0, "failure": "lost"},
    ]
    runs = collect_runs(rows, "ate_rmse")
    assert runs == {("d", "ufastslam"): {0: 3.0, 1: None, 2: None}}
    rows.append({"dataset": "d", "method": "ufastslam", "run": 0, "ate_rmse": 3.5})
    with pytest.raises(EvaluationError, match="run 0"):
        collect_runs(rows, "ate_rmse")


def test_collect_groups_by_the_fields_or_function_given() -> None:
    rows = [
        {"method": "a", "label": "x", "seed": 0, "v": 1.0},
        {"method": "a", "label": "y", "seed": 0, "v": 2.0},
    ]
    assert collect_runs(rows, "v", ("method", "label"), run="seed") == {
        ("a", "x"): {0: 1.0},
        ("a", "y"): {0: 2.0},
    }
    assert collect_runs(rows, "v", lambda r: f"{r['method']}+{r['label']}", run="seed") == {
        "a+x": {0: 1.0},
        "a+y": {0: 2.0},
    }


def test_unpaired_comparison_leaves_failed_runs_out() -> None:
    c = compare_runs({0: 7.0, 1: 9.0, 2: None}, {0: 5.0, 1: 6.0})
    assert (c.n_a, c.n_b, c.test) == (2, 2, "mann-whitney")
    assert c.mean_diff == pytest.approx(8.0 - 5.5)
    p = stats.mannwhitneyu([7.0, 9.0], [5.0, 6.0], alternative="two-sided").pvalue
    assert c.p_value == pytest.approx(p)


def test_unpaired_false_alarm_rate_is_the_level() -> None:
    """Seeded Monte Carlo: two settings with the same score distribution, 10 runs each, 400
    times: p < 0.05 in a share below the binomial's 99.9 % point at 0.05 (the test's size)."""
    rng = np.random.default_rng(5)
    alarms = 0
    for _ in range(400):
        a, b = rng.gamma(2.0, 1.5, (2, 10))
        alarms += compare_runs(dict(enumerate(a)), dict(enumerate(b))).p_value < 0.05
    assert alarms <= stats.binom.ppf(0.9995, 400, 0.05)


def test_pairing_by_run_finds_a_shift_that_the_data_seeds_hide() -> None:
    """Seeded Monte Carlo: runs whose score is mostly the run's data (a N(0, 3²) part shared by
    both settings) plus a shift of 0.3 and N(0, 0.1²) noise. Paired by run (12 runs), the
    signed-rank test finds the shift at p < 0.01 in at least 95 % of 200 trials (its power there
    is above 0.99); unpaired, the rank test sees an effect of 0.1 SD and alarms in under 20 %."""
    rng = np.random.default_rng(8)
    paired = unpaired = 0
    for _ in range(200):
        data = rng.normal(0.0, 3.0, 12)
        a = dict(enumerate(data + 0.3 + rng.normal(0.0, 0.1, 12)))
        b = dict(enumerate(data + rng.normal(0.0, 0.1, 12)))
        c = compare_runs(a, b, paired=True)
        assert c.test == "wilcoxon" and c.n_a == c.n_b == 12
        paired += c.p_value < 0.01
        unpaired += compare_runs(a, b).p_value < 0.01
    assert paired >= 190
    assert unpaired < 40


def test_paired_comparison_uses_the_shared_runs_only() -> None:
    a = {0: 1.0, 1: 2.0, 2: None, 3: 4.0, 5: 6.0}
    b = {0: 0.5, 1: 1.0, 2: 3.0, 3: 3.0, 4: 9.0}
    c = compare_runs(a, b, paired=True)
    assert (c.n_a, c.n_b) == (3, 3)
    assert c.mean_diff == pytest.approx(np.mean([0.5, 1.0, 1.0]))
    assert compare_runs({0: 1.0, 1: 2.0}, {0: 1.0, 1: 2.0}, paired=True).p_value == 1.0
    with pytest.raises(EvaluationError, match="two runs"):
        compare_runs({0: 1.0, 1: 2.0}, {1: 1.0, 2: 2.0}, paired=True)
    with pytest.raises(EvaluationError):
        compare_runs({0: None}, {0: 1.0})

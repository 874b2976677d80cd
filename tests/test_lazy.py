"""Modules imported at first use behave as the modules themselves, and the evaluator's χ²
quantile, computed without scipy.stats, is scipy.stats' to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from slamkit.evaluation.consistency import chi2_bounds, chi2_quantile
from slamkit.lazy import LazyImport


def test_a_lazy_import_is_the_module_s_object_at_first_use():
    import scipy.stats

    lazy = LazyImport("scipy.stats", "chi2")
    assert "not imported yet" in repr(lazy)
    assert lazy.ppf(0.95, 2) == scipy.stats.chi2.ppf(0.95, 2)
    assert "imported" in repr(lazy) and "not" not in repr(lazy)
    with pytest.raises(AttributeError):
        LazyImport("scipy.stats").no_such_name  # noqa: B018


@pytest.mark.parametrize("dof", [1, 2, 3, 5, 30, 150, 3000])
def test_chi2_quantile_is_scipy_stats_to_the_bit(dof):
    from scipy.stats import chi2

    p = np.concatenate([np.linspace(0.0, 1.0, 1001), [1e-12, 0.025, 0.975, 0.999, 1 - 1e-12]])
    np.testing.assert_array_equal(chi2_quantile(p, dof), chi2.ppf(p, dof))
    dofs = np.array([dof, 2 * dof, 0, -1])
    np.testing.assert_array_equal(chi2_quantile(0.95, dofs), chi2.ppf(0.95, dofs))  # NaN ≤ 0
    np.testing.assert_array_equal(chi2_quantile([-0.1, 1.1], dof), chi2.ppf([-0.1, 1.1], dof))


def test_chi2_bounds_of_50_runs_of_a_3_state_are_the_printed_interval():
    lo, hi = chi2_bounds(50, 3)
    assert round(lo, 3) == 2.360 and round(hi, 3) == 3.716


def test_the_tabulated_chi2_quantiles_are_scipy_s_to_the_bit():
    from scipy.stats import chi2

    from slamkit.evaluation.consistency import _TABULATED

    for (p, dof), value in _TABULATED.items():
        assert value == chi2.ppf(p, dof), (p, dof)
        assert chi2_quantile(p, np.array([dof, dof])).tolist() == [value, value]
    assert chi2_bounds(1, 3) == (_TABULATED[0.025, 3], _TABULATED[0.975, 3])

"""Each figure has the artists it promises (lines, bounds, markers) and saves a non-empty PNG."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure

from slamkit.errors import EvaluationError
from slamkit.evaluation import Metrics, chi2_bounds, evaluate
from slamkit.geometry import compose
from slamkit.plotting import (
    plot_anees,
    plot_error_cdf,
    plot_error_over_time,
    plot_nees,
    plot_trajectories,
)
from slamkit.types import Estimate, Truth

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def results() -> list[Metrics]:
    rng = np.random.default_rng(0)
    n = 120
    inc = np.column_stack([np.full(n - 1, 1.0), np.zeros(n - 1), np.full(n - 1, 0.05)])
    x = [np.zeros(3)]
    for u in inc:
        x.append(compose(x[-1], u))
    true = np.array(x)
    lm = {0: np.array([5.0, 10.0]), 1: np.array([-4.0, 20.0]), 2: np.array([12.0, 3.0])}
    truth = Truth(np.arange(n, dtype=float), true, lm)
    covs = np.tile(np.diag([0.05, 0.05, 0.01]), (n, 1, 1))
    out = []
    for name, scale in [("good", 0.1), ("bad", 0.5)]:
        est = true + rng.normal(0, scale, true.shape)
        est_lm = {b: p + rng.normal(0, scale, 2) for b, p in lm.items()}
        out.append(
            evaluate(
                Estimate(truth.times, est, name, pose_covariances=covs, landmarks=est_lm),
                truth,
                dataset="loop",
            )
        )
    return out


def saved_png(fig: Figure, path) -> bytes:
    fig.savefig(path)
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 5000
    return data


def test_trajectories(results, tmp_path) -> None:
    fig = plot_trajectories(results, path=tmp_path / "traj.png")
    ax = fig.axes[0]
    assert [ln.get_label() for ln in ax.get_lines()] == ["truth", "good", "bad"]
    # true landmarks plus one marker set per estimate
    assert sum(isinstance(c, PathCollection) for c in ax.collections) == 3
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert ax.get_legend() is not None
    assert (tmp_path / "traj.png").read_bytes().startswith(PNG_MAGIC)
    s = results[0].series
    np.testing.assert_allclose(ax.get_lines()[1].get_xydata(), s.est_aligned[:, :2])


@pytest.mark.parametrize("kind", ["ate", "ate_abs", "rel_trans", "rel_rot"])
def test_error_over_time(results, tmp_path, kind) -> None:
    fig = plot_error_over_time(results, kind)
    lines = fig.axes[0].get_lines()
    assert len(lines) == 2 and "[" in fig.axes[0].get_ylabel()
    expected = getattr(results[1].series, kind)
    np.testing.assert_allclose(lines[1].get_ydata(), expected)
    saved_png(fig, tmp_path / f"{kind}.png")


def test_nees_with_bounds(results, tmp_path) -> None:
    fig = plot_nees(results)
    ax = fig.axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert labels[:2] == ["good", "bad"] and "χ² bounds" in labels[2]
    lo, hi = chi2_bounds(1, 3)
    np.testing.assert_allclose(ax.get_lines()[2].get_ydata(), hi)
    np.testing.assert_allclose(ax.get_lines()[3].get_ydata(), lo)
    assert ax.get_yscale() == "log"
    saved_png(fig, tmp_path / "nees.png")


def test_anees_with_bounds(tmp_path) -> None:
    t = np.arange(50.0)
    fig = plot_anees(t, np.full(50, 3.0), runs=50, dof=3)
    lines = fig.axes[0].get_lines()
    np.testing.assert_allclose(lines[1].get_ydata(), 3.716, atol=5e-4)
    np.testing.assert_allclose(lines[2].get_ydata(), 2.360, atol=5e-4)
    assert "50 runs" in fig.axes[0].get_ylabel()
    saved_png(fig, tmp_path / "anees.png")
    with pytest.raises(EvaluationError):
        plot_anees(t, np.ones(3), runs=50)


def test_error_cdf(results, tmp_path) -> None:
    fig = plot_error_cdf(results, "ate")
    lines = fig.axes[0].get_lines()
    assert len(lines) == 2
    for ln, m in zip(lines, results, strict=True):
        y = ln.get_ydata()
        assert y[-1] == pytest.approx(1.0) and np.all(np.diff(y) >= 0)
        assert np.asarray(ln.get_xdata())[-1] == pytest.approx(m.ate_max)
    saved_png(fig, tmp_path / "cdf.png")


def test_records_without_series_are_refused(results) -> None:
    with pytest.raises(EvaluationError, match="no per-row series"):
        plot_error_cdf(Metrics.from_dict(results[0].to_dict()))
    with pytest.raises(EvaluationError, match="labels"):
        plot_trajectories(results, labels=["one"])

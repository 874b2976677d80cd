"""The diagnostics of ``benchmarks/bench_victoria_errors.py`` on synthetic tracks (closed forms)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
Loader = Callable[[str], ModuleType]


def _track(n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """A curving track at 5 Hz: times and poses (x, y, heading)."""
    t = np.arange(n) * 0.2
    th = 0.3 * np.sin(t / 8.0) + t / 20.0
    v = 3.0
    x = np.cumsum(v * np.cos(th) * 0.2)
    y = np.cumsum(v * np.sin(th) * 0.2)
    return t, np.column_stack([x, y, th])


def test_fit_offset_recovers_a_known_antenna_offset(bench_module: Loader) -> None:
    """GPS made exactly from a body point (1.2, -0.4) of a rigidly moved track: fitted back."""
    b = bench_module("bench_victoria_errors")
    _, poses = _track()
    d = np.array([1.2, -0.4])
    c, s = np.cos(0.7), np.sin(0.7)
    gps = b.offset_points(poses, d) @ np.array([[c, -s], [s, c]]).T + [10.0, -5.0]
    np.testing.assert_allclose(b.fit_offset(poses, gps), d, atol=1e-6)
    assert b.aligned_rmse(b.offset_points(poses, d), gps) < 1e-9


def test_gps_residual_flags_a_step_and_not_the_clean_fixes(
    rng: np.random.Generator, bench_module: Loader
) -> None:
    """Clean fixes (σ = 5 cm white noise around a rigid copy of the track) stay under 0.5 m (10 σ;
    a false alarm has probability far below 1e-9); a fix moved 8 m reads over 5 m."""
    b = bench_module("bench_victoria_errors")
    t, poses = _track()
    c, s = np.cos(-1.1), np.sin(-1.1)
    gps = poses[:, :2] @ np.array([[c, -s], [s, c]]).T + [3.0, 4.0]
    gps = gps + 0.05 * rng.standard_normal(gps.shape)
    bad = 200
    gps[bad] += [8.0, 0.0]
    r = b.gps_odometry_residual(t, gps, t, poses[:, :2])
    assert r[bad] > 5.0
    clean = np.delete(r, bad)
    near = np.abs(np.delete(t, bad) - t[bad]) <= b.HALF_WINDOW  # the step leaks into these fits
    assert np.nanmax(clean[~near]) < 0.5
    assert np.nanmedian(clean) < 0.2


def test_episodes_split_on_threshold(bench_module: Loader) -> None:
    b = bench_module("bench_victoria_errors")
    t = np.arange(10.0)
    e = np.array([0, 6, 7, 0, 0, 9, 0, 0, 0, 0], dtype=float)
    eps = b.episodes(t, e, np.zeros((10, 2)), 5.0)
    assert [(x["t_start"], x["t_end"], x["fixes"]) for x in eps] == [(1.0, 2.0, 2), (5.0, 5.0, 1)]
    assert abs(sum(x["share_of_sse"] for x in eps) - 1.0) < 1e-12


def test_markdown_renders_steering_only_and_joint_calibrations(bench_module: Loader) -> None:
    """The result page of a joint (steering, laser yaw) run: its δ × ε grid, from the committed
    session-4 result (the run's own page write once failed on it); a steering-only result keeps
    its one-column table."""
    import json

    b = bench_module("bench_victoria_errors")
    results = BENCH / "results"
    joint = json.loads((results / "victoria-errors-2026-12-13-s4-joint-laser.json").read_text())
    text = b.markdown(joint, "x")
    assert 'steering_offset="laser", laser_yaw="laser"' in text
    c = joint["steering_calibration"]["calibration"]
    assert "| δ \\ ε [rad] | " + " | ".join(f"{e:+.4f}" for e in c["yaws_rad"]) + " |" in text
    for d, row in zip(c["offsets_rad"], c["median_m"], strict=True):
        assert f"\n| {d:+.4f} | " + " | ".join(f"{v:.4f}" for v in row) + " |" in text
    steer = json.loads((results / "victoria-errors-2026-12-13-s3-steer.json").read_text())
    assert "| δ [rad] | median [m] | rms [m] |" in b.markdown(steer, "y")

"""``benchmarks/bench_victoria_steering_walk.py``: the steering offset per window and the
random walk's intensity from the variogram, on planted offsets."""

from __future__ import annotations

import json
from collections.abc import Callable
from types import ModuleType

import numpy as np
import pytest

from slamkit.models.motion import AckermannModel

MODEL = AckermannModel(2.83, H=0.76, a=3.78, b=0.5)  # Victoria's geometry (DESIGN §5)
DT, STEPS = 0.1, 30000


@pytest.fixture
def walk(bench_module: Callable[[str], ModuleType]) -> ModuleType:
    return bench_module("bench_victoria_steering_walk")


def drive(rng: np.random.Generator, offset: np.ndarray) -> tuple[np.ndarray, ...]:
    """3000 s of weaving at about 3 m/s: the recorded controls (white noise σ 0.05 m/s /
    5 mrad), and the heading of the car whose steering is the commanded one plus ``offset``."""
    t = np.arange(STEPS + 1) * DT
    v = 3 + 0.5 * np.sin(2 * np.pi * t[:-1] / 37)
    a = 0.3 * np.sin(2 * np.pi * t[:-1] / 60)
    recorded = np.column_stack([v, a]) + rng.standard_normal((STEPS, 2)) * [0.05, 0.005]
    true = np.column_stack([v, a + offset])
    heading = np.concatenate([[0.0], np.cumsum(MODEL.yaw_rate(true) * DT)])
    return t, recorded, heading


def test_a_constant_offset_is_read_in_every_window(walk: ModuleType) -> None:
    """A constant +10 mrad steering offset: every window reads it to 2 % (the yaw rate's
    curvature in α and the white noise are all that is left), and no window is dropped."""
    t, u, heading = drive(np.random.default_rng(0), np.full(STEPS, 0.01))
    w = walk.window_offsets(t, u, np.full(STEPS, DT), MODEL, heading, 10.0, 5.0)
    assert np.isfinite(w["offset"]).all()
    np.testing.assert_allclose(np.median(w["offset"]), 0.01, rtol=0.02)


def test_slow_windows_are_left_out(walk: ModuleType) -> None:
    t, u, heading = drive(np.random.default_rng(0), np.zeros(STEPS))
    u[:3000, 0] = 0.05  # the first 300 s at 5 cm/s: ∫ ∂ω/∂α dt ≈ 0.2 per window
    w = walk.window_offsets(t, u, np.full(STEPS, DT), MODEL, heading, 10.0, 5.0)
    assert np.isnan(w["offset"][:30]).all() and np.isfinite(w["offset"][30:]).all()


def test_variogram_recovers_a_random_walks_intensity(walk: ModuleType) -> None:
    """Seeded Monte Carlo: a steering offset walking at σ_b = 3e-4 rad/√s under white control
    noise; the robust fit at T = 10 s over lags to 200 s gives σ_b within a factor 2 on each of
    5 seeds and within 20 % in their mean (measured when written: 0.74-1.24, mean 0.96). The
    same drive without the walk reads under a fifth of it."""
    sb = 3e-4
    ratios = []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        t, u, heading = drive(rng, np.cumsum(sb * np.sqrt(DT) * rng.standard_normal(STEPS)))
        w = walk.window_offsets(t, u, np.full(STEPS, DT), MODEL, heading, 10.0, 5.0)
        ratios.append(walk.variogram(w["offset"], 10.0, 20)["robust_sigma_b"] / sb)
    assert all(0.5 < r < 2.0 for r in ratios), ratios
    assert 0.8 < np.mean(ratios) < 1.2, ratios
    t, u, heading = drive(np.random.default_rng(9), np.zeros(STEPS))
    w = walk.window_offsets(t, u, np.full(STEPS, DT), MODEL, heading, 10.0, 5.0)
    assert walk.variogram(w["offset"], 10.0, 20)["robust_sigma_b"] < 0.2 * sb


def test_the_filters_take_the_choice_from_the_result_file(walk: ModuleType, tmp_path) -> None:
    """The filter benchmarks' ``--steering-walk``: numbers, or the real run's fits at the
    choice's window from a result file (the random walk's, or with ``:markov`` the
    Gauss-Markov one's); a file whose first run is not the real one is refused."""
    fits = {"robust_sigma_b": 2e-4, "markov_sigma_b": 5e-4, "markov_tau_s": 20.0}
    runs = [{"label": "real, against SAM", "result": {"windows": [
        {"T": 5.0, "robust_sigma_b": 1.0}, {"T": walk.CHOICE_T, **fits}]}}]  # fmt: skip
    f = tmp_path / "walk.json"
    f.write_text(json.dumps({"runs": runs}))
    assert walk.chosen_walk(str(f)) == {"control_bias_sigmas": (0.0, 2e-4)}
    assert walk.chosen_walk(f"{f}:markov") == {"control_bias_sigmas": (0.0, 5e-4),
                                               "control_bias_tau": 20.0}  # fmt: skip
    assert walk.chosen_walk("3e-4") == {"control_bias_sigmas": (0.0, 3e-4)}
    assert walk.chosen_walk("3e-4,15") == {"control_bias_sigmas": (0.0, 3e-4),
                                           "control_bias_tau": 15.0}  # fmt: skip
    with pytest.raises(ValueError, match="not ':markov'"):
        walk.chosen_walk(f"{f}:gm")
    runs[0]["label"] = "sim seed 1"
    f.write_text(json.dumps({"runs": runs}))
    with pytest.raises(ValueError, match="not the real one"):
        walk.chosen_walk(str(f))


def test_markov_fit_recovers_a_planted_variogram(walk: ModuleType) -> None:
    """Closed form: the variogram of a Gauss-Markov process of intensity 3e-4 rad/√s and
    τ_c = 25 s plus a nugget, sampled at 10-200 s lags, gives back its parameters."""
    tau = np.arange(10.0, 210.0, 10.0)
    y = 8e-6 + (3e-4) ** 2 * 25.0 * -np.expm1(-tau / 25.0)
    fit = walk.markov_fit(tau, y, np.ones_like(tau))
    np.testing.assert_allclose([fit["markov_sigma_b"], fit["markov_tau_s"], fit["markov_nugget"]],
                               [3e-4, 25.0, 8e-6], rtol=1e-4)  # fmt: skip
    np.testing.assert_allclose(fit["markov_sd"], 3e-4 * np.sqrt(12.5), rtol=1e-4)


def test_offset_columns_read_the_carried_steering_offset(
    bench_module: Callable[[str], ModuleType],
) -> None:
    """The filter benchmarks' offset columns: the weighted-mean steering offset's end, least and
    largest value in mrad; nothing for a run without an offset."""
    rw = bench_module("bench_realworld")
    params = {"control_bias_mean": [[0.3, 0.001], [0.3, -0.002], [0.3, 0.0005]]}
    assert rw.offset_columns(params) == pytest.approx(
        {"offset_final_mrad": 0.5, "offset_min_mrad": -2.0, "offset_max_mrad": 1.0})  # fmt: skip
    assert rw.offset_columns({}) == {}

"""The GPS jump rule of the Victoria Park loaders (:func:`slamkit.datasets.victoria.gps_jumps`):
synthetic GPS with planted jumps, steps, gaps and NaNs; the loaders' ``gps_outliers`` option on
small written files; and what it finds on the real ``gps.dat`` / ``aa3_gpsx.mat``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slamkit.datasets.acfr import VICTORIA_FILES
from slamkit.datasets.victoria import (
    GPS_JUMP_TOLERANCE,
    gps_jumps,
    load_victoria_acfr,
    load_victoria_preprocessed,
)
from slamkit.errors import DatasetError

V_MAX = 6.0  # the synthetic vehicle's top speed [m/s]


def drive(rng: np.random.Generator, n: int = 500, sigma: float = 0.5) -> tuple[np.ndarray, ...]:
    """5 Hz fixes of a car on a circle of radius 40 m at 5 m/s (< V_MAX), each axis with
    N(0, sigma²) error. A consecutive pair's distance exceeds the speed bound by more than the 5 m
    tolerance only if the difference of two errors, N(0, 2σ²I), is longer than 5 m: for σ = 0.5 m
    P = exp(−25 / (4σ²)) = exp(−25) ≈ 1.4e-11 per pair, so the chance of a false flag in a run is
    below 1e-8 (the false-alarm rate of the tests below that assert nothing else is flagged)."""
    t = np.arange(n) * 0.2
    a = 5.0 * t / 40.0
    xy = 40.0 * np.column_stack([np.cos(a), np.sin(a)]) + rng.normal(0, sigma, (n, 2))
    return t, xy


def test_planted_jump_is_the_only_fix_flagged(rng):
    t, xy = drive(rng)
    xy[123] += [60.0, -80.0]  # 100 m away and back: impossible at 6 m/s in 0.2 s
    flag = gps_jumps(t, xy, V_MAX)
    assert np.flatnonzero(flag).tolist() == [123]


def test_jump_within_reach_after_a_gap_is_kept(rng):
    """After a 30 s gap the car may be 150 m away (5 m/s); a fix 150 m on is possible, a fix
    250 m away that comes back is not."""
    t, xy = drive(rng)
    t = t.copy()
    t[200:] += 30.0
    xy[200:] += [150.0, 0.0]  # possible: 150 m ≤ 6 m/s · 30.2 s + 5 m
    assert not gps_jumps(t, xy, V_MAX).any()
    xy2 = xy.copy()
    xy2[200] += [0.0, 250.0]  # 250 m from both neighbours: the left one 30.2 s away (≤ 186 m)
    assert np.flatnonzero(gps_jumps(t, xy2, V_MAX)).tolist() == [200]


def test_a_lasting_step_is_not_a_jump(rng):
    """A step (the GPS re-converging 50 m off) fails one side only and is kept."""
    t, xy = drive(rng)
    xy[300:] += [50.0, 0.0]
    assert not gps_jumps(t, xy, V_MAX).any()


def test_endpoints_never_flagged_and_nan_skipped(rng):
    t, xy = drive(rng, n=50)
    xy[0] += [100.0, 0.0]  # one neighbour cannot say which of the two is wrong
    xy[-1] += [100.0, 0.0]
    xy[20] += [0.0, 100.0]
    xy[21] = np.nan  # the jump's right neighbour is the next finite fix
    flag = gps_jumps(t, xy, V_MAX)
    assert np.flatnonzero(flag).tolist() == [20]


def test_tolerance_decides_a_borderline_fix(rng):
    """A 2.5 m blip in 0.2 s at 6 m/s (1.2 m reach): flagged with 1 m tolerance, kept with 5 m."""
    t = np.arange(10) * 0.2
    xy = np.zeros((10, 2))
    xy[5] = [2.5, 0.0]
    assert np.flatnonzero(gps_jumps(t, xy, V_MAX, tolerance=1.0)).tolist() == [5]
    assert not gps_jumps(t, xy, V_MAX, tolerance=GPS_JUMP_TOLERANCE).any()


def test_bad_arguments_raise():
    with pytest.raises(DatasetError, match="v_max"):
        gps_jumps(np.arange(3.0), np.zeros((3, 2)), -1.0)
    with pytest.raises(DatasetError, match="3 times but 2 positions"):
        gps_jumps(np.arange(3.0), np.zeros((2, 2)), 1.0)


def write_run(tmp_path: Path, rng: np.random.Generator) -> list[Path]:
    """A small preprocessed-layout run: 40 s of inputs at 40 Hz, 5 Hz GPS with one planted jump."""
    t_u = np.arange(0, 40, 0.025)
    u = np.column_stack([t_u, np.full(len(t_u), 5.0), np.zeros(len(t_u))])
    t_m = np.arange(0.5, 39.5, 0.5)
    m = np.column_stack(
        [t_m, np.full(len(t_m), 10.0), np.full(len(t_m), 1.5), np.full(len(t_m), 0.3)]
    )
    t_g = np.arange(0, 40, 0.2)
    xy = np.column_stack([5.0 * t_g, np.zeros(len(t_g))]) + rng.normal(0, 0.3, (len(t_g), 2))
    xy[77] += [0.0, 120.0]
    paths = [tmp_path / "measurements.dat", tmp_path / "inputs.dat", tmp_path / "gps.dat"]
    for p, a in zip(paths, (m, u, np.column_stack([t_g, xy])), strict=True):
        np.savetxt(p, a, fmt="%.6f")
    return paths


def test_loader_drops_by_default_and_keeps_on_request(tmp_path, rng):
    files = write_run(tmp_path, rng)
    clean = load_victoria_preprocessed(*files)
    raw = load_victoria_preprocessed(*files, gps_outliers="keep")
    assert raw.truth is not None and clean.truth is not None
    assert len(raw.truth.times) == 200 and len(clean.truth.times) == 199
    assert clean.meta["gps_dropped_jumps"] == 1 and raw.meta["gps_dropped_jumps"] == 0
    assert raw.meta["gps_jumps_found"] == 1
    assert clean.meta["gps_jump_times"] == pytest.approx([77 * 0.2])
    assert 77 * 0.2 not in clean.truth.times.tolist()
    with pytest.raises(DatasetError, match="gps_outliers must be 'drop' or 'keep'"):
        load_victoria_preprocessed(*files, gps_outliers="clip")  # type: ignore[arg-type]


def test_real_victoria_gps_one_impossible_fix(shared_data):
    """On the real run the rule finds one fix, t = 1223.284 s (141 m and 125 m from its
    neighbours), the same fix in both sources (one clock: t = (ms − 20967) / 1000), and the same
    one for any tolerance from 3 m to 90 m."""
    files = [shared_data / f for f in VICTORIA_FILES]
    log = load_victoria_preprocessed(*files)
    assert log.truth is not None and len(log.truth.times) == 4465
    assert log.meta["gps_jump_times"] == pytest.approx([1223.284])
    raw = load_victoria_preprocessed(*files, gps_outliers="keep")
    assert raw.truth is not None and len(raw.truth.times) == 4466
    g = np.loadtxt(files[2])
    for tol in (3.0, 20.0, 90.0):
        flag = gps_jumps(g[:, 0], g[:, 1:], 6.628, tol)
        assert g[flag, 0].tolist() == [1223.284]
    base = shared_data / "victoria_park_acfr"
    acfr = load_victoria_acfr(base / "aa3_dr.mat", base / "aa3_gpsx.mat")
    assert acfr.meta["gps_jump_times"] == pytest.approx([(1223.284 * 1000 + 20967) / 1000])

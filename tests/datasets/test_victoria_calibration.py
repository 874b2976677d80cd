"""The laser-only steering calibration (slamkit.datasets.victoria_calibration) and the
``steering_offset`` option of the Victoria Park loader.

Synthetic runs: an Ackermann car (Victoria's geometry) drives past trees on a jittered grid; the
laser sees them exactly (closed form) or with noise; the steering written to ``inputs.dat`` is
the true steering minus a planted offset δ, so the loader must find +δ. Real file: the shared
``victoria_park_acfr`` preprocessed run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slamkit.datasets import load
from slamkit.datasets.acfr import VICTORIA_FILES
from slamkit.datasets.vehicle_log import build_vehicle_log
from slamkit.datasets.victoria import VICTORIA_VEHICLE, load_victoria_preprocessed
from slamkit.datasets.victoria_calibration import (
    calibrate_steering,
    dead_reckon_offsets,
    placement_spread,
    scan_pairs,
    with_steering_offset,
)
from slamkit.errors import DatasetError
from slamkit.filtering.dead_reckoning import dead_reckoning

DT_IN = 0.025  # s, the ACFR encoder rate
SCAN_EVERY = 8  # a scan every 8 inputs (5 Hz), so scan times are input times


def _true_track(T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Times, speed, true steering and the exact laser poses (zero-order hold, eq. 60)."""
    t = np.arange(0.0, T, DT_IN)
    v = 3.0 + 0.5 * np.sin(2 * np.pi * t / 60.0)
    alpha = 0.05 + 0.12 * np.sin(2 * np.pi * t / 45.0)
    log = build_vehicle_log(
        name="truth",
        source="synthetic",
        geometry=VICTORIA_VEHICLE,
        input_time=t,
        speed=v,
        steering=alpha,
        det_time=[],
        det_range=[],
        det_bearing_laser=[],
        gps_time=None,
        gps_xy=None,
        frame="origin",
    )
    return t, v, alpha, dead_reckon_offsets(log, [0.0])[0]


def _synthetic_files(
    tmp_path: Path,
    delta: float,
    rng: np.random.Generator | None,
    T: float = 200.0,
    sigmas: tuple[float, float] = (0.05, 0.003),
    yaw_error: float = 0.0,
) -> tuple[Path, Path]:
    """``measurements.dat``/``inputs.dat`` of a synthetic run whose steering reads α − δ and
    whose bearings read ``yaw_error`` too large (a rotated laser: the loader must add −it).

    Trees on a 10 m grid jittered by ±2 m; seen within 30 m in the laser's front half-plane;
    range and bearing noise ``sigmas`` (none when ``rng`` is None)."""
    t, v, alpha, poses = _true_track(T)
    grid_rng = np.random.default_rng(7)  # the forest is fixed; ``rng`` draws the noise
    lo, hi = poses[:, :2].min(0) - 35.0, poses[:, :2].max(0) + 35.0
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], 10.0), np.arange(lo[1], hi[1], 10.0))
    trees = np.column_stack([gx.ravel(), gy.ravel()])
    trees = trees + grid_rng.uniform(-2.0, 2.0, trees.shape)
    scan = np.arange(0, len(t), SCAN_EVERY)
    p = poses[scan]
    d = trees[None] - p[:, None, :2]  # (scans, trees, 2)
    r = np.hypot(d[..., 0], d[..., 1])
    b = np.arctan2(d[..., 1], d[..., 0]) - p[:, None, 2]
    b = (b + np.pi) % (2 * np.pi) - np.pi  # body frame
    seen = (r < 30.0) & (np.abs(b) < np.pi / 2 - 0.01)
    si, _ = np.nonzero(seen)
    rr, bb = r[seen], b[seen] + np.pi / 2 + yaw_error  # laser frame 0..π
    if rng is not None:
        rr = rr + sigmas[0] * rng.standard_normal(rr.shape)
        bb = bb + sigmas[1] * rng.standard_normal(bb.shape)
    bb = np.clip(bb, 0.0, np.pi)
    meas = np.column_stack([t[scan][si], rr, bb, np.full(len(rr), 0.3)])
    inputs = np.column_stack([t, v, alpha - delta])
    mp, ip = tmp_path / "measurements.dat", tmp_path / "inputs.dat"
    np.savetxt(mp, meas, fmt="%.9f")
    np.savetxt(ip, inputs, fmt="%.12f")
    return mp, ip


# ---------------------------------------------------------------- closed forms / equivalences


def test_vectorised_dead_reckoning_equals_the_reference_loop(tmp_path: Path) -> None:
    """dead_reckon_offsets (cumulative sums, all offsets at once) = dead_reckoning (the per-step
    AckermannModel.predict loop) on the same log with the steering shifted."""
    mp, ip = _synthetic_files(tmp_path, 0.0, None, T=60.0)
    log = load_victoria_preprocessed(mp, ip, frame="origin")
    offsets = np.array([-0.004, 0.0, 0.0075])
    P = dead_reckon_offsets(log, offsets)
    for k, d in enumerate(offsets):
        ref = dead_reckoning(with_steering_offset(log, float(d))).poses
        np.testing.assert_allclose(P[k, :, :2], ref[:, :2], atol=1e-9)
        dth = np.angle(np.exp(1j * (P[k, :, 2] - ref[:, 2])))
        assert np.abs(dth).max() < 1e-11


def test_exact_detections_coincide_only_at_the_planted_offset(tmp_path: Path) -> None:
    """Noise-free laser: the two placements of every pair are the same tree, so their distance is
    zero (to rounding) at δ and not elsewhere."""
    delta = 0.004
    mp, ip = _synthetic_files(tmp_path, delta, None)
    log = load_victoria_preprocessed(mp, ip, frame="origin")
    a, b = scan_pairs(log, dead_reckon_offsets(log, [delta])[0])
    assert len(a) > 1000
    med, rms = placement_spread(log, a, b, [delta - 0.002, delta, delta + 0.002])
    assert rms[1] < 1e-6
    assert med[0] > 0.02 and med[2] > 0.02


# ---------------------------------------------------------------- recovery with noise


@pytest.mark.parametrize("delta", [-0.0035, 0.0042, 0.0055])
def test_loader_recovers_a_planted_offset_from_noisy_detections(
    tmp_path: Path, rng: np.random.Generator, delta: float
) -> None:
    """Range σ 5 cm, bearing σ 3 mrad: δ̂ within 0.5 mrad (one fine-grid step) of δ. Measured
    over seeds 0-39 for each δ: −3.5 and +5.5 mrad (on the fine grid) came back exactly in all 40;
    +4.2 mrad (between grid values) gave 4.0 in 28 and 4.5 in 12 seeds, error ≤ 0.3 mrad. So the
    false-alarm rate of the bound is below ~1/40 per case (measured, not derived)."""
    mp, ip = _synthetic_files(tmp_path, delta, rng)
    log = load_victoria_preprocessed(mp, ip, steering_offset="laser", frame="origin")
    assert log.meta["steering_offset"] == "laser"
    got = log.meta["steering_offset_rad"]
    assert abs(got - delta) <= 0.0005 + 1e-9
    cal = log.meta["steering_calibration"]
    assert (
        cal["pairs"] > 1000
        and min(cal["median_m"]) == cal["median_m"][cal["offsets_rad"].index(got)]
    )
    raw = load_victoria_preprocessed(mp, ip, frame="origin")
    np.testing.assert_allclose(log.controls[:, 1] - raw.controls[:, 1], got, atol=1e-12)


@pytest.mark.parametrize(("delta", "yaw_error"), [(0.004, 0.02), (-0.002, -0.03)])
def test_loader_recovers_a_planted_steering_offset_and_laser_yaw(
    tmp_path: Path, rng: np.random.Generator, delta: float, yaw_error: float
) -> None:
    """``steering_offset="laser", laser_yaw="laser"``: both from the noisy detections, δ̂ within
    one fine step (0.5 mrad) and ε̂ within one fine step (2.5 mrad) of the planted values; the
    bearings are the recorded ones + ε̂."""
    mp, ip = _synthetic_files(tmp_path, delta, rng, yaw_error=yaw_error)
    log = load_victoria_preprocessed(
        mp, ip, steering_offset="laser", laser_yaw="laser", frame="origin"
    )
    assert log.meta["steering_offset"] == "laser" and log.meta["laser_yaw"] == "laser"
    assert abs(log.meta["steering_offset_rad"] - delta) <= 0.0005 + 1e-9
    assert abs(log.meta["laser_yaw_rad"] + yaw_error) <= 0.0025 + 1e-9
    raw = load_victoria_preprocessed(mp, ip, frame="origin")
    db = np.angle(np.exp(1j * (log.measurements.bearing - raw.measurements.bearing)))
    np.testing.assert_allclose(db, log.meta["laser_yaw_rad"], atol=1e-9)
    # the steering-only calibration on the same rotated laser is pulled off the planted δ
    alone = load_victoria_preprocessed(mp, ip, steering_offset="laser", frame="origin")
    assert abs(alone.meta["steering_offset_rad"] - delta) > 0.0005


def test_laser_yaw_laser_needs_the_steering_calibration(tmp_path: Path) -> None:
    mp, ip = _synthetic_files(tmp_path, 0.0, None, T=30.0)
    with pytest.raises(DatasetError, match="pass steering_offset='laser' too"):
        load_victoria_preprocessed(mp, ip, laser_yaw="laser")
    with pytest.raises(DatasetError, match="laser_yaw must be"):
        load_victoria_preprocessed(mp, ip, laser_yaw=0.5)
    given = load_victoria_preprocessed(mp, ip, laser_yaw=-0.01, frame="origin")
    assert given.meta["laser_yaw"] == "given" and given.meta["laser_yaw_rad"] == -0.01


def test_calibration_refuses_a_minimum_at_the_grid_end(tmp_path: Path) -> None:
    """A planted offset beyond the coarse grid (+15 mrad max) is reported, not clipped."""
    mp, ip = _synthetic_files(tmp_path, 0.03, None, T=120.0)
    log = load_victoria_preprocessed(mp, ip, frame="origin")
    with pytest.raises(DatasetError, match="grid end"):
        calibrate_steering(log)
    wide = calibrate_steering(log, coarse=np.arange(0.0, 0.0501, 0.005))
    assert abs(wide.offset - 0.03) <= 0.0005 + 1e-9


def test_calibration_needs_trunks_seen_twice(tmp_path: Path) -> None:
    mp, ip = _synthetic_files(tmp_path, 0.0, None, T=30.0)
    log = load_victoria_preprocessed(mp, ip, frame="origin")
    empty = log.replace(measurements=log.measurements.select(np.zeros(len(log.measurements), bool)))
    with pytest.raises(DatasetError, match="no trunk seen twice"):
        calibrate_steering(empty)


# ---------------------------------------------------------------- option values


def test_given_offset_is_added_to_every_reading(tmp_path: Path) -> None:
    mp, ip = _synthetic_files(tmp_path, 0.0, None, T=30.0)
    raw = load_victoria_preprocessed(mp, ip)
    given = load_victoria_preprocessed(mp, ip, steering_offset=-0.002)
    np.testing.assert_allclose(given.controls[:, 1] - raw.controls[:, 1], -0.002, atol=1e-12)
    np.testing.assert_array_equal(given.controls[:, 0], raw.controls[:, 0])
    assert (raw.meta["steering_offset"], raw.meta["steering_offset_rad"]) == ("none", 0.0)
    assert (given.meta["steering_offset"], given.meta["steering_offset_rad"]) == ("given", -0.002)
    assert "steering_calibration" not in given.meta


@pytest.mark.parametrize("bad", ["gps", "Laser", True, float("nan"), 0.5, -0.2, None, [0.01]])
def test_bad_steering_offset_names_the_option(tmp_path: Path, bad: object) -> None:
    mp, ip = _synthetic_files(tmp_path, 0.0, None, T=10.0)
    with pytest.raises(DatasetError, match=r"inputs\.dat: steering_offset must be 'laser'"):
        load_victoria_preprocessed(mp, ip, steering_offset=bad)  # type: ignore[arg-type]


# ---------------------------------------------------------------- the real run


@pytest.fixture(scope="module")
def victoria_pair(shared_data: Path):
    files = [shared_data / f for f in VICTORIA_FILES]
    return load_victoria_preprocessed(*files), load_victoria_preprocessed(
        *files, steering_offset="laser"
    )


def test_real_run_laser_offset_is_plausible_and_changes_nothing_else(victoria_pair) -> None:
    """On the real file: a finite offset of a few mrad (inside the coarse grid's interior, so the
    minimum was bracketed), the same poses, detections, GPS and time span as the raw load; only
    the steering column (and the GPS-frame initial heading that depends on it) differ."""
    raw, cal = victoria_pair
    off = cal.meta["steering_offset_rad"]
    assert np.isfinite(off) and -0.0075 <= off <= 0.0125 and off != 0.0
    assert cal.meta["steering_calibration"]["pairs"] > 10000
    assert cal.num_poses == raw.num_poses and len(cal.measurements) == len(raw.measurements)
    np.testing.assert_array_equal(cal.times, raw.times)
    np.testing.assert_array_equal(cal.measurements.range, raw.measurements.range)
    assert cal.truth is not None and raw.truth is not None
    np.testing.assert_array_equal(cal.truth.times, raw.truth.times)
    np.testing.assert_allclose(cal.controls[:, 1] - raw.controls[:, 1], off, atol=1e-12)
    np.testing.assert_array_equal(cal.initial_pose[:2], raw.initial_pose[:2])


def test_registered_variant_is_the_laser_option(victoria_pair, shared_data: Path) -> None:
    _, cal = victoria_pair
    v = load("victoria-park-steer", data_dir=shared_data)
    assert v.name == "victoria-park-steer"
    assert v.meta["steering_offset"] == "laser"
    np.testing.assert_array_equal(v.controls, cal.controls)


def test_registry_option_is_the_loader_argument(victoria_pair, shared_data: Path) -> None:
    """``load("victoria-park", options=...)`` (the CLI's ``--dataset-option``) gives what the
    loader's keyword gives: strings parsed to an offset in radians or ``"laser"``."""
    raw, cal = victoria_pair
    v = load("victoria-park", data_dir=shared_data, options={"steering_offset": "0.003"})
    np.testing.assert_allclose(v.controls[:, 1] - raw.controls[:, 1], 0.003, atol=1e-12)
    assert v.meta["steering_offset_rad"] == 0.003
    laser = load("victoria-park", data_dir=shared_data, options={"steering_offset": "laser"})
    np.testing.assert_array_equal(laser.controls, cal.controls)
    for key, value in (("steering_offset", "left"), ("gps_outliers", "some")):
        with pytest.raises(DatasetError, match=key):
            load("victoria-park", data_dir=shared_data, options={key: value})

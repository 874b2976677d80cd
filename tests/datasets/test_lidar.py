"""The simulated lidar (slamkit.datasets.lidar): closed forms, loop equivalence, noise bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from slamkit.datasets.lidar import cast_rays, scan, segment_blocked
from slamkit.errors import DatasetError
from slamkit.scanlog import LidarSpec

SQUARE = np.array([(0, 0, 4, 0), (4, 0, 4, 4), (4, 4, 0, 4), (0, 4, 0, 0)], dtype=float)


def test_ranges_in_a_square_room_closed_form() -> None:
    """From (1, 2) the walls are 3 m east, 1 m west, 2 m north and south; the beam at 45° meets
    the top wall at 2/sin 45° = 2√2 m (before the east wall at 3/cos 45°)."""
    ang = np.array([[0.0, math.pi, math.pi / 2, -math.pi / 2, math.pi / 4]])
    r, hit = cast_rays([[1.0, 2.0]], ang, SQUARE, 10.0)
    np.testing.assert_allclose(r[0], [3.0, 1.0, 2.0, 2.0, 2 * math.sqrt(2)], atol=1e-12)
    assert hit.all()


def test_no_return_reads_max_range() -> None:
    r, hit = cast_rays([[1.0, 2.0]], np.array([[0.0, math.pi]]), SQUARE, 2.0)
    np.testing.assert_array_equal(r[0], [2.0, 1.0])
    np.testing.assert_array_equal(hit[0], [False, True])
    open_wall = SQUARE[:1]  # only the bottom wall: a beam pointing up never returns
    r, hit = cast_rays([[1.0, 2.0]], np.array([[math.pi / 2]]), open_wall, 5.0)
    assert r[0, 0] == 5.0 and not hit[0, 0]


def _reference(origin: np.ndarray, angle: float, walls: np.ndarray, max_range: float) -> float:
    best = max_range
    d = np.array([math.cos(angle), math.sin(angle)])
    for x0, y0, x1, y1 in walls:
        e = np.array([x1 - x0, y1 - y0])
        w = np.array([x0, y0]) - origin
        den = d[0] * e[1] - d[1] * e[0]
        if abs(den) < 1e-12:
            continue
        t = (w[0] * e[1] - w[1] * e[0]) / den
        u = (w[0] * d[1] - w[1] * d[0]) / den
        if t > 1e-12 and 0 <= u <= 1:
            best = min(best, t)
    return best


def test_vectorised_equals_reference_loop(rng: np.random.Generator) -> None:
    walls = rng.uniform(-5, 5, size=(15, 4))
    origins = rng.uniform(-4, 4, size=(7, 2))
    angles = rng.uniform(-math.pi, math.pi, size=(7, 9))
    r, _ = cast_rays(origins, angles, walls, 8.0, chunk=50)  # small chunks: exercise the loop
    ref = np.array(
        [
            [_reference(o, a, walls, 8.0) for a in row]
            for o, row in zip(origins, angles, strict=True)
        ]
    )
    np.testing.assert_allclose(r, ref, atol=1e-12)


def test_scan_uses_the_sensor_frame() -> None:
    """A lidar mounted 0.5 m ahead and turned by +90° looks along +y of the world when the robot
    heads along +x."""
    spec = LidarSpec(n_beams=1, fov=0.1, max_range=10.0, sigma=0.0, offset=(0.5, 0.0, math.pi / 2))
    r, _ = scan([[1.0, 1.0, 0.0]], SQUARE, spec)
    assert r[0, 0] == pytest.approx(3.0)  # from (1.5, 1) straight up to y = 4


def test_beam_angles() -> None:
    spec = LidarSpec(n_beams=5, fov=math.pi)
    np.testing.assert_allclose(spec.beam_angles, np.linspace(-math.pi / 2, math.pi / 2, 5))
    full = LidarSpec(n_beams=4, fov=2 * math.pi).beam_angles
    np.testing.assert_allclose(np.diff(full), math.pi / 2)
    assert len(np.unique(np.round(np.mod(full, 2 * math.pi), 9))) == 4


def test_noise_is_gaussian_with_the_stated_sigma(rng: np.random.Generator) -> None:
    """Residuals of 20 000 returns: the sample variance lies in its two-sided 99.9 % χ² interval
    (false-alarm rate 0.1 %) and the mean within 3.3 standard errors."""
    spec = LidarSpec(n_beams=200, fov=2 * math.pi, max_range=10.0, sigma=0.05)
    poses = np.column_stack([rng.uniform(1, 3, 100), rng.uniform(1, 3, 100), np.zeros(100)])
    clean, hit = scan(poses, SQUARE, spec)
    noisy, _ = scan(poses, SQUARE, spec, rng)
    res = (noisy - clean)[hit]
    n = len(res)
    var = res.var(ddof=1)
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], n - 1) / (n - 1) * spec.sigma**2
    assert lo < var < hi
    assert abs(res.mean()) < 3.3 * spec.sigma / math.sqrt(n)


def test_segment_blocked() -> None:
    wall = np.array([(2.0, -1.0, 2.0, 1.0)])
    blocked = segment_blocked([[0, 0], [0, 0], [0, 0]], [[4, 0], [1.9, 0], [2, 1]], wall)
    np.testing.assert_array_equal(blocked, [True, False, False])  # an end on the wall is seen


def test_bad_input_is_named() -> None:
    with pytest.raises(DatasetError, match="walls must be"):
        cast_rays([[0, 0]], np.zeros((1, 1)), np.zeros((2, 3)), 1.0)
    with pytest.raises(DatasetError, match="lidar: need n_beams"):
        LidarSpec(n_beams=0)

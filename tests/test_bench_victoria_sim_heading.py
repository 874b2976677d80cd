"""``benchmarks/bench_victoria_sim_heading.py``'s per-window read-out on a planted estimate."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType, SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from test_filtering_ekf import small_world


def test_windows_find_a_planted_turn_and_planted_wrong_rows(
    bench_module: Callable[[str], ModuleType],
) -> None:
    """The truth as the estimate, turned by 0.1 rad and moved 2 m from the middle of the run on,
    with three rows of the second half given another landmark's id: the first window reads no
    error and no wrong row, the windows after the middle the planted turn, offset and rows."""
    b = bench_module("bench_victoria_sim_heading")
    log = small_world(np.random.default_rng(3), steps=200)
    assert log.truth is not None
    t = log.times - log.times[0]
    half = t >= t[-1] / 2
    poses = log.truth.poses.copy()
    poses[half, 2] += 0.1
    poses[half, 0] += 2.0
    ids = log.measurements.landmark_id.copy()  # the simulation's ids, as the benchmark's logs
    tm = t[log.measurements.pose_index]
    late = np.flatnonzero(tm >= t[-1] / 2)[[0, 5, 10]]
    other = np.unique(ids)
    ids[late] = [other[other != ids[j]][0] for j in late]
    est = SimpleNamespace(times=log.times, poses=poses, params={"association_ids": ids})
    w = b.windows(est, log, t[-1] / 4)
    assert w["start_s"][0] == 0.0 and len(w["start_s"]) == 4
    assert w["heading_end_mrad"][0] == 0.0 and w["pos_err_max_m"][0] == 0.0
    np.testing.assert_allclose(w["heading_end_mrad"][2:], 100.0, atol=1e-9)
    np.testing.assert_allclose(w["pos_err_max_m"][2:], 2.0, atol=1e-9)
    assert w["wrong_rows"][:2] == [0, 0] and sum(w["wrong_rows"]) == 3
    assert sum(w["rows"]) == len(ids)

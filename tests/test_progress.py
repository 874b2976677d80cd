"""Progress reporting (slamkit.progress): what the estimators' loops report, and that reporting
changes nothing they compute."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from slamkit.association import hide_associations
from slamkit.experiments.methods import run_method
from slamkit.progress import reporting, steps
from slamkit.types import Log
from tests.helpers.worlds import small_world

_LOG = small_world(np.random.default_rng(1), steps=30)
_RANGE_ONLY = small_world(np.random.default_rng(1), steps=30, range_only=True)
_HIDDEN = hide_associations(_LOG)


def test_steps_is_a_range_unless_someone_listens() -> None:
    assert steps(4, "x") == range(4)
    seen: list[tuple[str, int, int]] = []
    with reporting(lambda s, d, t: seen.append((s, d, t))):
        assert list(steps(3, "a")) == [0, 1, 2]
    assert seen == [("a", 1, 3), ("a", 2, 3), ("a", 3, 3)]
    assert steps(2, "x") == range(2)  # the reporter is gone after the block


def test_inner_reporter_is_replaced_by_the_outer_one_after_its_block() -> None:
    outer: list[int] = []
    inner: list[int] = []
    with reporting(lambda s, d, t: outer.append(d)):
        with reporting(lambda s, d, t: inner.append(d)):
            list(steps(2, "in"))
        list(steps(1, "out"))
    assert inner == [1, 2] and outer == [1]


def test_a_step_is_reported_when_its_body_is_done() -> None:
    seen: list[int] = []
    with reporting(lambda s, d, t: seen.append(d)):
        for k in steps(3, "a"):
            assert seen == list(range(1, k + 1))


# method, log, options, {stage: steps reported}
CASES: list[tuple[str, Log, dict[str, Any], dict[str, int]]] = [
    ("ekf", _LOG, {}, {"ekf": 30}),
    ("ekf", _RANGE_ONLY, {}, {"ekf": 30}),
    ("fastslam1", _LOG, {"particles": 5}, {"fastslam1": 30}),
    ("fastslam2", _HIDDEN, {"association": "ml", "particles": 5}, {"fastslam2": 30}),
    ("ro-fastslam", _RANGE_ONLY, {"particles": 5}, {"ro-fastslam": 30}),
    ("ufastslam", _LOG, {"particles": 5}, {"ufastslam": 30}),
    ("hfslam", _HIDDEN, {"association": "ml", "particles": 5}, {"hfslam": 30}),
    ("isam2", _LOG, {}, {"isam2 (cholesky)": 31}),
    ("isam2", _HIDDEN, {"association": "nn"}, {"isam2 association (cholesky)": 31}),
    ("sam", _HIDDEN, {"association": "nn"}, {"isam2 association (cholesky)": 31}),
    ("sam", _LOG, {"initial": "incremental", "initial_chunk": 10}, {"sam (prefix solves)": 3}),
]


@pytest.mark.parametrize(
    ("method", "log", "options", "expected"),
    CASES,
    ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)],
)
def test_each_loop_reports_every_step_and_computes_the_same(
    method: str, log: Log, options: dict[str, Any], expected: dict[str, int]
) -> None:
    quiet = run_method(method, log, 0, options)
    seen: dict[str, list[tuple[int, int]]] = {}
    with reporting(lambda s, d, t: seen.setdefault(s, []).append((d, t))):
        heard = run_method(method, log, 0, options)
    assert {s: len(v) for s, v in seen.items()} == expected
    for stage, reports in seen.items():
        n = expected[stage]
        assert reports == [(d, n) for d in range(1, n + 1)], stage
    np.testing.assert_array_equal(heard.poses, quiet.poses)
    if quiet.pose_covariances is not None:
        np.testing.assert_array_equal(heard.pose_covariances, quiet.pose_covariances)

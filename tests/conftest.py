"""Shared fixtures: where the real data lives, and seeded generators."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest


def _shared_data_dir() -> Path | None:
    """The project's shared data folder: $SLAMKIT_SHARED_DATA, else ``../shared/data`` beside the
    repository (where CI lays it), else None."""
    env = os.environ.get("SLAMKIT_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parents[2] / "shared" / "data")
    return next((c for c in candidates if c.is_dir()), None)


SHARED_DATA = _shared_data_dir()


#: the BLAS thread limit of an xdist worker, kept for the whole test run
_BLAS_LIMIT = pytest.StashKey[object]()


def pytest_configure(config: pytest.Config) -> None:
    """Under pytest-xdist (the README's ``-n auto``, one worker a core) each worker runs the BLAS
    on one thread: two workers with two BLAS threads each would oversubscribe two cores."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        from threadpoolctl import threadpool_limits

        config.stash[_BLAS_LIMIT] = threadpool_limits(limits=1)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under ``-n N`` (pyproject's ``--dist loadgroup``) a module's tests run on one worker, so
    its module fixtures and cached runs are made once, not once per worker; a test marked
    ``xdist_group(NAME)`` joins the tests of other modules that share its runs instead."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ``shared/data``; the test is skipped (with the reason) when it is absent."""
    if SHARED_DATA is None:
        pytest.skip("shared/data not found beside the repository (set SLAMKIT_SHARED_DATA)")
    return SHARED_DATA


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh generator with a fixed seed for each test."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def plaza1():
    from slamkit.datasets import load

    return load("plaza1")


@pytest.fixture(scope="session")
def plaza2():
    from slamkit.datasets import load

    return load("plaza2")

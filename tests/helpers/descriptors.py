"""Planted descriptors for the ML association steps' tests, and the check of a slot's sums."""

from __future__ import annotations

import numpy as np
import pytest


def planted_descriptors(
    rng: np.random.Generator, N: int, L: int, true_slots: list[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(desc_n, desc_sum, d)`` for an ML step test: 0-4 values per particle and slot about a
    diameter per slot, and the scan's descriptors, one per true slot observed, then a spurious
    row's (0.4) and a row without one (NaN)."""
    diam = rng.uniform(0.1, 1.0, L)
    n_d = rng.integers(0, 5, (N, L))
    d = np.concatenate([diam[true_slots] + rng.normal(0, 0.1, len(true_slots)), [0.4, np.nan]])
    return n_d, n_d * (diam + rng.normal(0, 0.05, (N, L))), d


def check_descriptor_sums(
    before, after, i: int, slot_before: int, slot_after: int, value: float
) -> None:
    """Particle ``i``'s slot took the row's ``value`` (a new slot, ``slot_before < 0``: only it)."""
    assert after.desc_n is not None and after.desc_sum is not None
    n0, s0 = (
        (before.desc_n[i, slot_before], before.desc_sum[i, slot_before])
        if (slot_before >= 0)
        else (0, 0.0)
    )
    has = bool(np.isfinite(value))
    assert after.desc_n[i, slot_after] == n0 + has
    assert after.desc_sum[i, slot_after] == pytest.approx(s0 + (value if has else 0.0))

"""Montemerlo's landmark pruning (2003 §4.3.4): a tentative landmark's counter goes up when it
is seen, down when it is predicted visible but not seen; below zero it is removed.

References
----------
M. Montemerlo, "FastSLAM: a factored solution to the simultaneous localization and mapping
problem with unknown data association", PhD thesis, CMU, 2003 (§4.3.4 feature elimination).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.types import IntArray

__all__ = ["predicted_visible", "update_counters"]


def predicted_visible(z_hat: ArrayLike, max_range: float, fov: float = np.pi) -> NDArray[np.bool_]:
    """Landmarks the sensor should see: predicted range ≤ ``max_range`` and |bearing| ≤ ``fov``."""
    zh = np.asarray(z_hat, dtype=float)
    return np.asarray((zh[..., 0] <= max_range) & (np.abs(zh[..., 1]) <= fov))


def update_counters(
    counts: ArrayLike, seen: ArrayLike, visible: ArrayLike, exists: ArrayLike | None = None
) -> tuple[IntArray, NDArray[np.bool_]]:
    """Montemerlo's feature elimination (2003 §4.3.4), vectorised over particles.

    ``counts`` (..., L) int; ``seen`` (..., L) landmarks paired with a measurement this scan;
    ``visible`` (..., L) those predicted inside the sensor's range and field of view. A seen
    landmark's counter goes up by one, a visible but unseen one's down by one.

    Returns
    -------
    counts (..., L), remove (..., L)
        The new counters and the (existing) landmarks whose counter dropped below zero.
    """
    c = np.asarray(counts, dtype=np.int64)
    s = np.asarray(seen, dtype=bool)
    v = np.asarray(visible, dtype=bool)
    c = c + s.astype(np.int64) - (v & ~s).astype(np.int64)
    remove = c < 0
    if exists is not None:
        remove &= np.asarray(exists, dtype=bool)
    return c, remove

"""Trajectories in TUM format, the one evo and most trajectory tools read (one pose per line,
``timestamp tx ty tz qx qy qz qw``): planar poses get ``z = 0`` and a yaw-only quaternion.

A :class:`~slamkit.types.Log` or an :class:`~slamkit.types.Estimate` is one ``.npz``
(:meth:`~slamkit.types.Log.save`, :func:`~slamkit.types.load_log`, in :mod:`slamkit.types`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import DatasetError

__all__ = ["read_tum", "write_tum"]


def write_tum(path: str | Path, times: ArrayLike, poses: ArrayLike) -> Path:
    """Write planar poses ``(N, 3)`` at ``times`` as a TUM trajectory (z = 0, yaw quaternion)."""
    t = np.asarray(times, dtype=float)
    p = np.asarray(poses, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(t) != len(p):
        raise DatasetError(f"write_tum: need times (N,) and poses (N, 3), got {t.shape}, {p.shape}")
    half = 0.5 * p[:, 2]
    zeros = np.zeros(len(p))
    rows = np.column_stack([t, p[:, 0], p[:, 1], zeros, zeros, zeros, np.sin(half), np.cos(half)])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, rows, fmt="%.9f", header="timestamp tx ty tz qx qy qz qw", comments="# ")
    return path


def read_tum(path: str | Path) -> tuple[Any, Any]:
    """Read a TUM trajectory as ``(times (N,), planar poses (N, 3))`` (yaw from the quaternion)."""
    try:
        rows = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a readable TUM trajectory ({exc})") from None
    if rows.shape[1] != 8:
        raise DatasetError(f"{path}: TUM rows need 8 columns, found {rows.shape[1]}")
    qx, qy, qz, qw = rows[:, 4:8].T
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2))
    return rows[:, 0], np.column_stack([rows[:, 1], rows[:, 2], yaw])

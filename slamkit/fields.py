"""Checks of a record's array fields: the copy into a read-only array of the right dtype and
shape, finiteness, increasing times, symmetric positive semi-definite covariances, JSON-safe
mappings, landmark maps. Each failure is a :class:`~slamkit.DatasetError` naming the source, the
field and the first offending row: what :mod:`slamkit.types`' containers raise when built."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import DatasetError

__all__ = [
    "check_array",
    "check_covariance",
    "check_increasing",
    "field_error",
    "json_safe",
    "landmark_map",
]

FloatArray = NDArray[np.float64]


def field_error(source: str, what: str) -> DatasetError:
    return DatasetError(f"{source}: {what}")


def check_array(
    source: str,
    name: str,
    value: ArrayLike,
    shape: tuple[int | None, ...],
    dtype: type = np.float64,
    *,
    allow_nan: bool = False,
) -> NDArray[Any]:
    """Copy ``value`` into a read-only array of ``dtype`` and check its shape and finiteness.

    ``None`` in ``shape`` matches any length.
    """
    try:
        given = np.asarray(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise field_error(source, f"field '{name}' is not a numeric array ({exc})") from None
    if np.issubdtype(dtype, np.integer) and given.dtype.kind == "f":
        whole = np.isfinite(given) & (given == np.round(given))
        if not whole.all():  # a cast would turn NaN or 2.5 into some integer
            row = int(np.argwhere(~whole)[0][0]) if given.ndim else 0
            raise field_error(source, f"field '{name}' must hold integers (row {row})")
    try:
        arr: NDArray[Any] = np.array(given, dtype=dtype, copy=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise field_error(source, f"field '{name}' is not a numeric array ({exc})") from None
    mismatch = arr.ndim != len(shape) or any(
        s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)
    )
    if mismatch:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise field_error(source, f"field '{name}' has shape {arr.shape}, expected {want}")
    if arr.dtype.kind == "f":
        bad = ~np.isfinite(arr) if not allow_nan else np.isinf(arr)
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise field_error(
                source, f"field '{name}' has a non-finite value in row {row}: {arr[row]}"
            )
    arr.flags.writeable = False
    return arr


def check_increasing(source: str, name: str, t: FloatArray) -> None:
    d = np.diff(t)
    if (d <= 0).any():
        row = int(np.argmax(d <= 0)) + 1
        raise field_error(
            source,
            f"field '{name}' must be strictly increasing; row {row} has t={t[row]!r} "
            f"after t={t[row - 1]!r}",
        )


def check_covariance(
    source: str, name: str, value: ArrayLike, n: int, count: int | None
) -> FloatArray:
    """A covariance ``(n, n)`` or a stack ``(count, n, n)``, symmetric positive semi-definite."""
    arr = np.asarray(value, dtype=float)
    shape: tuple[int | None, ...] = (n, n) if arr.ndim == 2 else (count, n, n)
    arr = check_array(source, name, arr, shape)
    stack = arr.reshape(-1, n, n)
    asym = np.abs(stack - np.swapaxes(stack, -1, -2)).max(axis=(-1, -2))
    scale = np.abs(stack).max(axis=(-1, -2)) + 1e-300
    if (asym > 1e-9 * scale).any():
        row = int(np.argmax(asym > 1e-9 * scale))
        raise field_error(source, f"field '{name}' is not symmetric (row {row})")
    eig_min = np.linalg.eigvalsh(stack).min(axis=-1)
    if (eig_min < -1e-9 * scale).any():
        row = int(np.argmax(eig_min < -1e-9 * scale))
        raise field_error(source, f"field '{name}' is not positive semi-definite (row {row})")
    return arr


def json_safe(source: str, name: str, value: Mapping[str, Any]) -> dict[str, Any]:
    try:
        out: dict[str, Any] = json.loads(json.dumps(dict(value)))
    except (TypeError, ValueError) as exc:
        raise field_error(source, f"field '{name}' must be JSON-serialisable ({exc})") from None
    return out


def landmark_map(
    source: str, name: str, value: Mapping[int, ArrayLike], shape: tuple[int, ...]
) -> dict[int, Any]:
    """Landmark id → read-only array of ``shape``, sorted by id."""
    out = {int(key): check_array(source, f"{name}[{key}]", v, shape) for key, v in value.items()}
    return dict(sorted(out.items()))

"""One ``.npz`` of plain arrays, read without pickles: the container of slamkit's files.

:func:`write_npz` writes named arrays (a mapping goes in as one JSON string, text as a 0-d
string array); :class:`NpzReader` reads them back with ``allow_pickle=False`` and checks the
file's ``format`` tag, turning a missing or malformed field into a
:class:`~slamkit.DatasetError` naming the file and the field.
"""

from __future__ import annotations

import json
import tokenize
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.errors import DatasetError

__all__ = ["NpzReader", "landmarks_to_arrays", "write_npz"]


def landmarks_to_arrays(landmarks: Mapping[int, Any], shape: tuple[int, ...]) -> tuple[Any, Any]:
    """``(ids, values)``: the ids sorted, and the values stacked in that order, each ``shape``."""
    ids = np.array(sorted(landmarks), dtype=np.int64)
    values = np.array([landmarks[i] for i in ids], dtype=float).reshape((len(ids), *shape))
    return ids, values


def write_npz(path: str | Path, arrays: dict[str, Any]) -> Path:
    """Write ``arrays`` to one compressed ``.npz`` (the suffix added if missing), creating the
    folder; returns the path written."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    return path


#: what numpy and zipfile raise on a damaged file: a bad CRC, a truncated member, bad compressed
#: data, an array header numpy cannot parse (its literal goes through Python's tokenizer), a
#: header declaring an impossible size (zipfile reads members lazily: these come as a field is
#: read too)
_DAMAGED = (
    OSError,
    ValueError,
    EOFError,
    SyntaxError,
    MemoryError,
    zipfile.BadZipFile,
    zlib.error,
    tokenize.TokenError,
)


class NpzReader:
    """Reads fields from an ``.npz``, turning absent keys into DatasetError naming file and key."""

    def __init__(self, path: str | Path, fmt: str) -> None:
        self.path = Path(path)
        try:
            self._data = np.load(self.path, allow_pickle=False)
        except FileNotFoundError:
            raise DatasetError(f"{self.path}: no such file") from None
        except _DAMAGED as exc:
            raise DatasetError(f"{self.path}: not a readable .npz file ({exc})") from None
        found = self.text("format")
        if found != fmt:
            raise DatasetError(f"{self.path}: field 'format' is {found!r}, expected {fmt!r}")

    def __contains__(self, key: str) -> bool:
        return key in self._data.files

    def array(self, key: str) -> Any:
        if key not in self._data.files:
            raise DatasetError(f"{self.path}: missing field '{key}'")
        try:
            return self._data[key]
        except _DAMAGED as exc:  # an object array (refused without pickles), damaged bytes
            raise DatasetError(f"{self.path}: field '{key}' cannot be read ({exc})") from None

    def text(self, key: str) -> str:
        arr = self.array(key)
        if arr.dtype.kind != "U" or arr.ndim != 0:
            raise DatasetError(f"{self.path}: field '{key}' must be a string")
        return str(arr)

    def json(self, key: str) -> Any:
        try:
            return json.loads(self.text(key))
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{self.path}: field '{key}' is not valid JSON ({exc})") from None

    def optional(self, key: str) -> Any:
        return self.array(key) if key in self else None

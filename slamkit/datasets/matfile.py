"""Reading MATLAB files and checking time columns, with errors that name file, field and row —
shared by every loader of recorded data."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
from numpy.typing import NDArray

from slamkit.errors import DatasetError

__all__ = ["check_time", "load_mat", "read_mat"]


def load_mat(path: str | Path) -> dict[str, Any]:
    """Every variable of a MATLAB ``.mat`` file (``scipy.io.loadmat``).

    Raises
    ------
    DatasetError
        When the file is absent or not a readable ``.mat`` file.
    """
    path = Path(path)
    try:
        return scipy.io.loadmat(str(path))
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file") from None
    except Exception as exc:  # scipy raises several unrelated types for a corrupt file
        raise DatasetError(
            f"{path}: not a readable MATLAB .mat file ({type(exc).__name__}: {exc})"
        ) from None


def read_mat(path: str | Path, fields: tuple[str, ...]) -> dict[str, Any]:
    """The named variables of a ``.mat`` file; a missing one is a DatasetError listing those
    present."""
    mat = load_mat(path)
    have = [k for k in mat if not k.startswith("__")]
    for f in fields:
        if f not in mat:
            raise DatasetError(
                f"{path}: missing field '{f}' (file has: {', '.join(have) or 'none'})"
            )
    return {f: mat[f] for f in fields}


def check_time(source: str, name: str, t: NDArray[np.float64], strict: bool = True) -> None:
    """Raise DatasetError at the first row where time ``t`` goes backwards (or, when ``strict``,
    stands still)."""
    d = np.diff(t)
    bad = d <= 0 if strict else d < 0
    if bad.any():
        row = int(np.argmax(bad)) + 1
        raise DatasetError(
            f"{source}: field '{name}' time goes backwards at row {row} "
            f"(t={t[row]!r} after t={t[row - 1]!r})"
        )

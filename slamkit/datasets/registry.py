"""The dataset registry: ``load("plaza1")`` and friends.

A dataset is a name, a description and a loader ``(data_dir, seed) -> Log``. Datasets read from
files look in ``data_dir``, then in ``$SLAMKIT_DATA``; a missing file raises
:class:`~slamkit.DataNotFoundError` saying what to get and where to put it. Simulated datasets take
``seed`` (default 0) and are bit-identical for the same seed.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from slamkit.errors import DataNotFoundError, DatasetError
from slamkit.types import Log

__all__ = ["DatasetInfo", "find_data_file", "get", "list_datasets", "load", "register"]

Loader = Callable[[Path | None, int | None], Log]


@dataclass(frozen=True)
class DatasetInfo:
    """A registered dataset.

    ``needs`` lists the files (relative to the data directory) the loader reads; an empty tuple
    means the data ships with an installed package (gtsam) or is simulated.
    ``is_available`` overrides the file check where availability is decided otherwise.
    """

    name: str
    kind: Literal["real", "simulated"]
    description: str
    size: str
    source: str
    loader: Loader
    needs: tuple[str, ...] = ()
    how_to_get: str = ""
    is_available: Callable[[Path | None], bool] | None = field(default=None, compare=False)

    def available(self, data_dir: str | Path | None = None) -> bool:
        """Whether :meth:`load` can run without raising DataNotFoundError."""
        if self.is_available is not None:
            return self.is_available(_as_path(data_dir))
        try:
            for rel in self.needs:
                find_data_file(rel, data_dir, dataset=self.name, how_to_get=self.how_to_get)
        except DataNotFoundError:
            return False
        return True

    def load(self, data_dir: str | Path | None = None, seed: int | None = None) -> Log:
        return self.loader(_as_path(data_dir), seed)


_REGISTRY: dict[str, DatasetInfo] = {}


def _as_path(p: str | Path | None) -> Path | None:
    return None if p is None else Path(p)


def register(info: DatasetInfo) -> DatasetInfo:
    """Add a dataset to the registry (its name must be new)."""
    if info.name in _REGISTRY:
        raise ValueError(f"dataset {info.name!r} is already registered")
    _REGISTRY[info.name] = info
    return info


def list_datasets() -> list[DatasetInfo]:
    """Every registered dataset, real ones first, then by name."""
    return sorted(_REGISTRY.values(), key=lambda d: (d.kind != "real", d.name))


def get(name: str) -> DatasetInfo:
    """The registered dataset ``name``; :class:`DatasetError` listing the known names otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        known = ", ".join(sorted(_REGISTRY))
        raise DatasetError(f"unknown dataset {name!r}; known datasets: {known}") from None


def load(name: str, data_dir: str | Path | None = None, seed: int | None = None) -> Log:
    """Load the registered dataset ``name`` as a :class:`~slamkit.types.Log`.

    Parameters
    ----------
    name : str
        A name from :func:`list_datasets` (``slamkit datasets`` lists them).
    data_dir : path, optional
        Where file-based datasets look first; then ``$SLAMKIT_DATA``.
    seed : int, optional
        Seed of a simulated run (default 0); ignored by recorded datasets.
    """
    return get(name).load(data_dir, seed)


def find_data_file(
    relative: str,
    data_dir: str | Path | None = None,
    *,
    dataset: str = "",
    how_to_get: str = "",
) -> Path:
    """Locate ``relative`` under ``data_dir`` or ``$SLAMKIT_DATA``.

    Raises
    ------
    DataNotFoundError
        Naming every place looked in and, when given, how to obtain the file.
    """
    roots: list[Path] = []
    if data_dir is not None:
        roots.append(Path(data_dir))
    env = os.environ.get("SLAMKIT_DATA")
    if env:
        roots.extend(Path(p) for p in env.split(os.pathsep) if p)
    for root in roots:
        candidate = root / relative
        if candidate.is_file():
            return candidate
    looked = (
        ", ".join(str(r / relative) for r in roots) or "nowhere (no data_dir, $SLAMKIT_DATA unset)"
    )
    what = f"dataset {dataset!r} needs " if dataset else ""
    hint = f" {how_to_get}" if how_to_get else ""
    raise DataNotFoundError(
        f"{what}file '{relative}'; looked in {looked}. Pass --data-dir DIR (or set SLAMKIT_DATA) "
        f"to a folder holding '{relative}'.{hint}"
    )

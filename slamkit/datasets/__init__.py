"""Datasets: the registry (``load("plaza1")``), loaders and converters per source, the simulator,
and file I/O for :class:`~slamkit.types.Log` and :class:`~slamkit.types.Estimate`.

Importing the package imports only the registry; the built-in datasets register on its first
query, and the simulator's names below load when first used.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from slamkit.datasets.registry import (
    DatasetInfo,
    find_data_file,
    get,
    list_datasets,
    load,
    register,
)

if TYPE_CHECKING:
    from slamkit.datasets.simulator import SimConfig, World, drive, simulate
    from slamkit.datasets.worlds import beacon_field

__all__ = [
    "DatasetInfo",
    "SimConfig",
    "World",
    "beacon_field",
    "drive",
    "find_data_file",
    "get",
    "list_datasets",
    "load",
    "register",
    "simulate",
]

#: names exported here from the modules that define them, imported at first use
_LAZY = {
    "SimConfig": "slamkit.datasets.simulator",
    "World": "slamkit.datasets.simulator",
    "drive": "slamkit.datasets.simulator",
    "simulate": "slamkit.datasets.simulator",
    "beacon_field": "slamkit.datasets.worlds",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

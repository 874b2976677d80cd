"""Datasets: the registry (``load("plaza1")``), loaders and converters per source, the simulator,
and file I/O for :class:`~slamkit.types.Log` and :class:`~slamkit.types.Estimate`."""

from slamkit.datasets import builtin as _builtin  # noqa: F401  (registers the built-in datasets)
from slamkit.datasets.registry import (
    DatasetInfo,
    find_data_file,
    get,
    list_datasets,
    load,
    register,
)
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

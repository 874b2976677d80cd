"""Datasets: the registry (``load("plaza1")``), loaders and converters per source, the simulator
and its worlds, TUM trajectory files.

Importing the package registers every built-in dataset: those in the gtsam wheel
(:mod:`.builtin`), the ACFR recordings (:mod:`.acfr`), the simulated home (:mod:`.home`) and the
simulated worlds (:mod:`.worlds`).
"""

from slamkit.datasets import acfr, builtin, home, worlds  # noqa: F401  (each registers its own)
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

"""Registration of the filtering methods: ``ekf``, ``fastslam1``, ``fastslam2``, ``ro-fastslam``.

Each config dataclass has a ``particles`` field, which ``slamkit run --particles N`` sets, and
(ekf, fastslam1/2) an ``association`` field, which ``--association`` sets; every other option (noise overrides, resampling scheme, thresholds) is set with ``--set key=value``.
"""

from __future__ import annotations

import dataclasses

from slamkit.experiments.methods import MethodInfo, register_method
from slamkit.filtering.ekf import EKFConfig, run_ekf
from slamkit.filtering.fastslam import FastSLAMConfig, Variant, run_fastslam
from slamkit.filtering.ro_fastslam import ROFastSLAMConfig, run_ro_fastslam
from slamkit.types import Log


@dataclasses.dataclass(frozen=True)
class FastSLAM1Config(FastSLAMConfig):
    """FastSLAM 1.0 options (see :class:`~slamkit.filtering.fastslam.FastSLAMConfig`)."""

    variant: Variant = "1.0"


@dataclasses.dataclass(frozen=True)
class FastSLAM2Config(FastSLAMConfig):
    """FastSLAM 2.0 options (see :class:`~slamkit.filtering.fastslam.FastSLAMConfig`)."""

    variant: Variant = "2.0"


def _has_known_ids(log: Log) -> bool:
    return bool((log.measurements.landmark_id >= 0).all())


def _associable(log: Log) -> bool:
    """Known ids, or bearing-range data the filter can associate itself (``association``)."""
    return _has_known_ids(log) or not log.range_only


register_method(
    MethodInfo(
        name="ekf",
        family="filter",
        description="EKF-SLAM (seed 003 Alg. 1); range-only beacons enter after a particle "
        "filter converges (one cluster, Mardia's test)",
        config_type=EKFConfig,
        run=lambda log, rng, cfg: run_ekf(log, rng, cfg),
        applies=_associable,
        stochastic=lambda log: bool(log.measurements.range_only.any()),
        unknown_association="nn",
    )
)
register_method(
    MethodInfo(
        name="fastslam1",
        family="filter",
        description="FastSLAM 1.0 (Montemerlo 2002), vectorised over particles",
        config_type=FastSLAM1Config,
        run=lambda log, rng, cfg: run_fastslam(log, rng, cfg),
        applies=_associable,
        stochastic=True,
        unknown_association="ml",
    )
)
register_method(
    MethodInfo(
        name="fastslam2",
        family="filter",
        description="FastSLAM 2.0 (Montemerlo 2003): observation-informed pose proposal",
        config_type=FastSLAM2Config,
        run=lambda log, rng, cfg: run_fastslam(log, rng, cfg),
        applies=_associable,
        stochastic=True,
        unknown_association="ml",
    )
)
register_method(
    MethodInfo(
        name="ro-fastslam",
        family="filter",
        description="range-only FastSLAM with a particle filter per beacon per path particle "
        "(seed 003 Alg. 2)",
        config_type=ROFastSLAMConfig,
        run=lambda log, rng, cfg: run_ro_fastslam(log, rng, cfg),
        applies=lambda log: log.range_only and _has_known_ids(log),
        stochastic=True,
    )
)

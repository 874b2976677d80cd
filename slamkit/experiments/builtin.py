"""Registration of the built-in methods (each estimator module stays unaware of the registry)."""

from __future__ import annotations

from slamkit.experiments.methods import MethodInfo, register_method
from slamkit.filtering.dead_reckoning import DeadReckoningConfig, dead_reckoning

register_method(
    MethodInfo(
        name="dead-reckoning",
        family="baseline",
        description="integrate the controls from the initial pose; covariance F P Fᵀ + G Q Gᵀ",
        config_type=DeadReckoningConfig,
        run=lambda log, rng, cfg: dead_reckoning(log, cfg),
    )
)

from slamkit.experiments import register_filters as _filters  # noqa: E402,F401
from slamkit.experiments import register_smoothing as _smoothing  # noqa: E402,F401
from slamkit.experiments import register_topological as _topological  # noqa: E402,F401
from slamkit.experiments import register_unscented as _unscented  # noqa: E402,F401

"""Registration of the smoothing methods (sam, isam2)."""

from __future__ import annotations

from slamkit.experiments.methods import MethodInfo, register_method
from slamkit.smoothing import Isam2Config, SamConfig, isam2, sam

register_method(
    MethodInfo(
        name="sam",
        family="smoother",
        description="batch SAM on GTSAM (seed 003 Alg. 3): LM/GN with COLAMD, marginals",
        config_type=SamConfig,
        run=lambda log, rng, cfg: sam(log, cfg),
        unknown_association="nn",
    )
)

register_method(
    MethodInfo(
        name="isam2",
        family="smoother",
        description="iSAM2 on GTSAM: incremental updates, online and smoothed estimates",
        config_type=Isam2Config,
        run=lambda log, rng, cfg: isam2(log, cfg),
        unknown_association="nn",
    )
)

"""Factor-graph smoothing on GTSAM (Herranz et al. 2016 §4.3 and Alg. 3; Kaess et al. 2012):
graph building from a :class:`~slamkit.types.Log` (:mod:`.graph`, :mod:`.odometry`), range-only
landmark initialisation without truth (:mod:`.init`), batch SAM (:mod:`.sam`) and incremental
iSAM2 (:mod:`.isam2`) on known ids, the unknown-association front end (:mod:`.frontend`), the
entry that dispatches between them (:mod:`.smoothers`: :func:`sam`, :func:`isam2`) and
truth-free noise scales from the smoother's own residuals (:mod:`.noise_fit`)."""

from slamkit.smoothing.graph import (
    GraphOptions,
    GraphProblem,
    ObservabilityReport,
    build_graph,
    build_problem,
    check_observability,
)
from slamkit.smoothing.isam2 import Isam2Config
from slamkit.smoothing.odometry import compose_covariance, odometry_factors
from slamkit.smoothing.sam import SamConfig
from slamkit.smoothing.smoothers import isam2, sam

__all__ = [
    "GraphOptions",
    "GraphProblem",
    "Isam2Config",
    "ObservabilityReport",
    "SamConfig",
    "build_graph",
    "build_problem",
    "check_observability",
    "compose_covariance",
    "isam2",
    "odometry_factors",
    "sam",
]

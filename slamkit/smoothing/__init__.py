"""Factor-graph smoothing on GTSAM (Herranz et al. 2016 §4.3 and Alg. 3; Kaess et al. 2012).

- Graph building from a :class:`~slamkit.types.Log` (:mod:`.graph`): the options
  (:mod:`.options`), the problem before GTSAM (:mod:`.problem`: decimation, observability,
  landmark initialisation, with :mod:`.odometry` and :mod:`.init`), the factors (:mod:`.factors`).
- The back ends on known ids: batch SAM (:mod:`.sam`) and incremental iSAM2 (:mod:`.isam2`),
  which share what a solve gives back (:mod:`.solution`: poses, landmarks, marginals).
- The unknown-association front end inside the iSAM2 loop (:mod:`.frontend`).
- The entry above them that dispatches known and unknown association (:mod:`.smoothers`:
  :func:`sam`, :func:`isam2`).
- Truth-free noise scales from the smoother's own residuals (:mod:`.noise_fit`).
"""

from slamkit.smoothing.graph import build_graph
from slamkit.smoothing.isam2 import Isam2Config
from slamkit.smoothing.odometry import compose_covariance, odometry_factors
from slamkit.smoothing.options import GraphOptions
from slamkit.smoothing.problem import (
    GraphProblem,
    ObservabilityReport,
    build_problem,
    check_observability,
)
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

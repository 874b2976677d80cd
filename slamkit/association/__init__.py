"""Data association when landmark ids are unknown: the one package both families call.

Every function works on *predicted* measurements, so it does not care where they came from (an
EKF's joint state, one particle's landmark EKFs, iSAM2's marginals). By concept:

- :mod:`.config` — :class:`AssociationConfig` and the outcomes besides a pairing, :data:`NEW`
  (−1, start a landmark) and :data:`REJECT` (−2, ignore the row).
- :mod:`.gating` — :func:`predict` (``ẑ``, Jacobians and the innovation covariance without R,
  with pose-landmark cross terms where the estimator has them), :func:`mahalanobis2` (individual
  compatibility ``D²_ij = ν_ijᵀ S_ij⁻¹ ν_ij`` with the bearing wrapped, vectorised over
  particles) and the χ² :func:`gates`.
- :mod:`.nearest` — :func:`nearest_neighbour` with an acceptance and a new-landmark gate
  (Bailey's ``gate_reject``/``gate_augment``), :func:`greedy_assign` (exclusive, best first) and
  :func:`jcbb` (Neira & Tardós 2001).
- :mod:`.ml` — per-particle maximum likelihood for the FastSLAM family (Montemerlo 2003 §4.3,
  :func:`ml_per_particle`, :func:`ml_scan`) and the particles' landmark bookkeeping after it.
- :mod:`.pruning` — Montemerlo's counters (:func:`update_counters`).
- :mod:`.descriptors` — a scalar the sensor measures of the landmark itself (Victoria Park's
  trunk diameter) as a further cue (:func:`descriptor_d2`, :class:`DescriptorMeans`).
- :mod:`.frontend` — :class:`OnlineAssociator`, the front end of an estimator with one global
  landmark list (iSAM2, an EKF); :func:`associate_known_poses`; :func:`pass_index`.

:func:`hide_associations` (of :mod:`slamkit.types`) hides a Log's ids for a run with unknown
association; scoring an association against the true ids is evaluation
(:mod:`slamkit.evaluation.association`).

Conventions: measurement ``z = (range, bearing)``; R is the measurement noise covariance (the
project's convention); the result of an association is, per measurement, the index of the
landmark among the candidates passed in, :data:`NEW` or :data:`REJECT`.

References
----------
J. Neira, J. D. Tardós, "Data association in stochastic mapping using the joint compatibility
test", IEEE T-RA 17(6), 2001. M. Montemerlo, "FastSLAM: a factored solution to the simultaneous
localization and mapping problem with unknown data association", PhD thesis, CMU, 2003 (§4.3
data association, §4.3.4 feature elimination). T. Bailey, SLAM simulator (``data_associate.m``:
``gate_reject``, ``gate_augment``).
"""

from slamkit.association.config import (
    NEW,
    REJECT,
    AssociationConfig,
    AssociationMethod,
    check_accept_scale,
    check_descriptor_sigma,
)
from slamkit.association.descriptors import (
    DescriptorMeans,
    MLDescriptorTests,
    NNTests,
    add_particle_descriptors,
    descriptor_d2,
    descriptor_gates,
    descriptor_scatter,
    descriptors_after_step,
    descriptors_for,
    ml_with_descriptor,
    particle_descriptors,
    place_new_descriptors,
    with_descriptor,
)
from slamkit.association.frontend import OnlineAssociator, associate_known_poses, pass_index
from slamkit.association.gating import (
    gates,
    innovations,
    like_d2,
    mahalanobis2,
    new_or_reject,
    predict,
)
from slamkit.association.ml import (
    MLScan,
    PairedLandmarks,
    StepAssociation,
    ml_max_range,
    ml_per_particle,
    ml_scan,
    place_new_landmarks,
    scatter_paired,
    trace_associations,
)
from slamkit.association.nearest import best_allowed, greedy_assign, jcbb, nearest_neighbour
from slamkit.association.pruning import predicted_visible, update_counters
from slamkit.types import hide_associations

__all__ = [
    "NEW",
    "REJECT",
    "AssociationConfig",
    "AssociationMethod",
    "DescriptorMeans",
    "MLDescriptorTests",
    "MLScan",
    "NNTests",
    "OnlineAssociator",
    "PairedLandmarks",
    "StepAssociation",
    "add_particle_descriptors",
    "associate_known_poses",
    "best_allowed",
    "check_accept_scale",
    "check_descriptor_sigma",
    "descriptor_d2",
    "descriptor_gates",
    "descriptor_scatter",
    "descriptors_after_step",
    "descriptors_for",
    "gates",
    "greedy_assign",
    "hide_associations",
    "innovations",
    "jcbb",
    "like_d2",
    "mahalanobis2",
    "ml_max_range",
    "ml_per_particle",
    "ml_scan",
    "ml_with_descriptor",
    "nearest_neighbour",
    "new_or_reject",
    "particle_descriptors",
    "pass_index",
    "place_new_descriptors",
    "place_new_landmarks",
    "predict",
    "predicted_visible",
    "scatter_paired",
    "trace_associations",
    "update_counters",
    "with_descriptor",
]

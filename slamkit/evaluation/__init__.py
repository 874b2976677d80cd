"""slamkit.evaluation: one evaluator for filters and smoothers (see docs/evaluation.md).

:func:`evaluate` scores an :class:`~slamkit.types.Estimate` against a
:class:`~slamkit.types.Truth` (or a :class:`~slamkit.types.Log` carrying one) into a
:class:`Metrics` record: absolute trajectory error aligned and unaligned, relative error
(consecutive and by travelled distance), map error, NEES / ANEES / consistency index, runtime;
and an association against the true ids (:func:`score_association`).
Records go to JSON (:meth:`Metrics.to_json`), a DataFrame (:func:`records_to_frame`), CSV
(:func:`records_to_csv`) and markdown (:func:`markdown_table`). Scores over seeded runs are
summarised and compared by :mod:`slamkit.evaluation.seeds`.
"""

from __future__ import annotations

from slamkit.evaluation.association import (
    AssociationScore,
    match_landmark_ids,
    score_association,
)
from slamkit.evaluation.consistency import (
    NeesResult,
    anees,
    body_to_world_covariance,
    chi2_bounds,
    chi2_upper,
    consistency_index,
    covariance_status,
    nees,
    weighted_covariance,
)
from slamkit.evaluation.metrics import (
    FIELDS,
    KEY_FIELDS,
    Metrics,
    Series,
    evaluate,
    evaluate_runs,
)
from slamkit.evaluation.seeds import (
    RunComparison,
    RunSummary,
    collect_runs,
    compare_runs,
    summarise_runs,
)
from slamkit.evaluation.tables import markdown_table, records_to_csv, records_to_frame
from slamkit.evaluation.trajectory import (
    ALIGNMENTS,
    Alignment,
    ErrorStats,
    Matched,
    Matching,
    RelativeError,
    absolute_errors,
    align,
    error_stats,
    map_errors,
    match_landmarks_by_distance,
    match_truth,
    pairs_by_distance,
    pairs_consecutive,
    relative_errors,
)

__all__ = [
    "ALIGNMENTS",
    "FIELDS",
    "KEY_FIELDS",
    "Alignment",
    "AssociationScore",
    "ErrorStats",
    "Matched",
    "Matching",
    "Metrics",
    "NeesResult",
    "RelativeError",
    "RunComparison",
    "RunSummary",
    "Series",
    "absolute_errors",
    "align",
    "anees",
    "body_to_world_covariance",
    "chi2_bounds",
    "chi2_upper",
    "collect_runs",
    "compare_runs",
    "consistency_index",
    "covariance_status",
    "error_stats",
    "evaluate",
    "evaluate_runs",
    "map_errors",
    "markdown_table",
    "match_landmark_ids",
    "match_landmarks_by_distance",
    "match_truth",
    "nees",
    "pairs_by_distance",
    "pairs_consecutive",
    "records_to_csv",
    "records_to_frame",
    "relative_errors",
    "score_association",
    "summarise_runs",
    "weighted_covariance",
]

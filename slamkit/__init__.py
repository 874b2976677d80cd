"""slamkit: SLAM filters and factor-graph smoothers on the same data, scored by one evaluator.

Subpackages: :mod:`slamkit.datasets` (loaders, simulator), :mod:`slamkit.filtering`,
:mod:`slamkit.smoothing`, :mod:`slamkit.evaluation`, :mod:`slamkit.experiments`.
"""

from __future__ import annotations

from slamkit.errors import (
    DataNotFoundError,
    DatasetError,
    EstimatorError,
    EvaluationError,
    SlamkitError,
    SlamkitWarning,
)

__version__ = "0.1.0"

__all__ = [
    "DataNotFoundError",
    "DatasetError",
    "EstimatorError",
    "EvaluationError",
    "SlamkitError",
    "SlamkitWarning",
    "__version__",
]

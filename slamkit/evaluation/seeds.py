"""Statistics over seeded runs: how a score spreads over seeds, and whether two settings differ.

A particle filter's score on one recorded run is a random variable of its seed: on Victoria Park
the spread of FastSLAM's ATE between seeds is metres, so a figure from one or three seeds says
little, and two settings are compared over many seeds each, never seed by seed.

- :func:`collect_runs` gathers one score per (group, run) from result rows (``slamkit
  compare``'s ``results.csv`` rows, or rows of the same fields): a failed run is kept as
  ``None`` (counted, left out of the statistics), and a run found twice must carry the same
  value both times (the same code and seed reproduce), else it is refused.
- :func:`summarise_runs`: n, mean, its standard error and two-sided Student-t interval, median,
  range, and how many runs are at or below a reference figure (e.g. a paper's).
- :func:`compare_runs`: the difference of two settings' means and a two-sided rank test:
  Mann-Whitney U for independent runs (settings that draw their random numbers differently, so
  equal seeds do not pair them), or the Wilcoxon signed-rank test on the per-run differences
  for paired runs (runs that share their data, e.g. run *i* of every method of ``slamkit
  compare`` on a simulated dataset sees the same simulated data).

Rank tests make no normality assumption: scores over seeds are often skewed by a few runs that
diverge.

References
----------
.. [Stu08] "Student" (W. S. Gosset), "The probable error of a mean", Biometrika 6(1), 1908.
.. [MW47] H. B. Mann, D. R. Whitney, "On a test of whether one of two random variables is
   stochastically larger than the other", Ann. Math. Statist. 18(1), 1947.
.. [Wil45] F. Wilcoxon, "Individual comparisons by ranking methods", Biometrics Bulletin 1(6),
   1945.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EvaluationError
from slamkit.lazy import stats  # scipy.stats, imported at first use

K = TypeVar("K", bound=Hashable)

__all__ = [
    "RunComparison",
    "RunSummary",
    "collect_runs",
    "compare_runs",
    "run_failed",
    "summarise_runs",
]


@dataclass(frozen=True)
class RunSummary:
    """A score over ``n`` runs: mean ± standard error (``se``, from the sample SD with
    ``ddof=1``), the two-sided Student-t interval of the mean at ``level``, median and range;
    ``at_or_below`` counts the runs at or below ``reference`` (None without one). With one run
    the standard error and the interval are NaN."""

    n: int
    mean: float
    se: float
    ci_low: float
    ci_high: float
    median: float
    min: float
    max: float
    level: float
    reference: float | None
    at_or_below: int | None

    def as_dict(self) -> dict[str, Any]:
        return {f: getattr(self, f) for f in self.__dataclass_fields__}


@dataclass(frozen=True)
class RunComparison:
    """Setting ``a`` against setting ``b``: run counts, ``mean_a − mean_b`` and the two-sided
    p-value of the rank test named by ``test`` (``mann-whitney`` or ``wilcoxon``)."""

    n_a: int
    n_b: int
    mean_diff: float
    p_value: float
    test: str


def summarise_runs(
    values: ArrayLike, reference: float | None = None, level: float = 0.95
) -> RunSummary:
    """The :class:`RunSummary` of the scores ``values`` (at least one, all finite)."""
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0 or not np.isfinite(x).all():
        raise EvaluationError(f"run statistics need finite scores, got {x.size} values: {x}")
    if not 0.0 < level < 1.0:
        raise EvaluationError(f"run statistics: the interval's level {level} is not in (0, 1)")
    n = x.size
    mean = float(np.mean(x))
    if n > 1:
        se = float(np.std(x, ddof=1) / math.sqrt(n))
        half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * se  # Student 1908
    else:
        se = half = math.nan
    return RunSummary(
        n=n,
        mean=mean,
        se=se,
        ci_low=mean - half,
        ci_high=mean + half,
        median=float(np.median(x)),
        min=float(np.min(x)),
        max=float(np.max(x)),
        level=level,
        reference=reference,
        at_or_below=None if reference is None else int(np.sum(x <= reference)),
    )


def compare_runs(
    a: Mapping[K, float | None], b: Mapping[K, float | None], paired: bool = False
) -> RunComparison:
    """Setting ``a``'s runs against setting ``b``'s, each ``{run: score or None}`` (None: a
    failed run, left out).

    Unpaired (default): every successful run of each, Mann-Whitney U (Mann & Whitney 1947).
    ``paired=True``: the runs both have, by run key, Wilcoxon's signed-rank test on ``a − b``
    (Wilcoxon 1945); the means are then those of the shared runs.
    """
    ok_a = {k: float(v) for k, v in a.items() if v is not None}
    ok_b = {k: float(v) for k, v in b.items() if v is not None}
    if paired:
        shared = sorted(set(ok_a) & set(ok_b), key=repr)
        if len(shared) < 2:
            raise EvaluationError(
                f"a paired comparison needs two runs both settings have, found {len(shared)}"
            )
        x = np.array([ok_a[k] for k in shared])
        y = np.array([ok_b[k] for k in shared])
        d = x - y
        p = 1.0 if np.all(d == 0) else float(stats.wilcoxon(d, alternative="two-sided").pvalue)
        return RunComparison(len(x), len(y), float(np.mean(d)), p, "wilcoxon")
    if not ok_a or not ok_b:
        raise EvaluationError(
            f"a comparison needs runs of both settings, found {len(ok_a)} and {len(ok_b)}"
        )
    x, y = np.array(list(ok_a.values())), np.array(list(ok_b.values()))
    p = float(stats.mannwhitneyu(x, y, alternative="two-sided").pvalue)
    return RunComparison(len(x), len(y), float(np.mean(x) - np.mean(y)), p, "mann-whitney")


def run_failed(row: Mapping[str, Any]) -> bool:
    """Whether a result row records a failed run (``status`` ``error``, or a ``failure``)."""
    return row.get("status") == "error" or bool(row.get("failure"))


def collect_runs(
    rows: Iterable[Mapping[str, Any]],
    column: str,
    group: Sequence[str] | Callable[[Mapping[str, Any]], Hashable] = ("dataset", "method"),
    run: str = "run",
) -> dict[Any, dict[int, float | None]]:
    """``{group: {run: score}}`` from result rows: ``group`` names the fields that tell the
    settings apart (or is a function of the row), ``run`` the field that numbers a setting's
    runs, ``column`` the score (None for a failed run, :func:`run_failed`). Rows without a run
    number (a deterministic method's one run, where rows leave it empty) are skipped. A run that
    appears twice with different scores raises :class:`~slamkit.errors.EvaluationError`."""
    key_of: Callable[[Mapping[str, Any]], Hashable]
    if callable(group):
        key_of = group
    else:
        fields = tuple(group)

        def key_of(row: Mapping[str, Any]) -> Hashable:
            return tuple(row.get(f) for f in fields)

    out: dict[Any, dict[int, float | None]] = {}
    for row in rows:
        if row.get(run) in (None, ""):
            continue
        key, i = key_of(row), int(row[run])
        value = None if run_failed(row) else float(row[column])
        runs = out.setdefault(key, {})
        if i in runs and runs[i] != value:
            raise EvaluationError(
                f"{key}, {run} {i}: {column} is {runs[i]} in one row and {value} in another"
            )
        runs[i] = value
    return out

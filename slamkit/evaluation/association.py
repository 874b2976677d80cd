"""How an association compares with the true ids: the estimated landmark ids of the rows matched
one-to-one to the true ones (Hungarian algorithm on their contingency table), scored
(:func:`score_association`) or used to relabel an estimate's landmarks for its map error
(:func:`match_landmark_ids`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EvaluationError
from slamkit.types import IntArray

__all__ = ["AssociationScore", "match_landmark_ids", "score_association"]


@dataclass(frozen=True)
class AssociationScore:
    """How an association compares with the true ids.

    Estimated ids are matched one-to-one to true ids maximising the number of agreeing rows
    (Hungarian algorithm on the contingency table); ``accuracy`` is the fraction of all rows whose
    estimated id is matched to their true id (rejected rows count as wrong; ``accuracy_accepted``
    leaves them out).
    """

    n: int
    n_correct: int
    n_rejected: int
    accuracy: float
    accuracy_accepted: float
    n_landmarks_true: int
    n_landmarks_estimated: int


def _contingency(est: IntArray, tru: IntArray) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """Estimated and true ids of the rows both give (``≥ 0``), their contingency table and its
    one-to-one matching maximising agreeing rows (Hungarian): ``(e_u, t_u, table, pairs)``,
    ``pairs`` (P, 2) indices into ``e_u`` and ``t_u``."""
    from scipy.optimize import linear_sum_assignment

    ok = (est >= 0) & (tru >= 0)
    e_u, e_i = np.unique(est[ok], return_inverse=True)
    t_u, t_i = np.unique(tru[ok], return_inverse=True)
    table = np.zeros((len(e_u), len(t_u)), np.int64)
    np.add.at(table, (e_i, t_i), 1)
    r, c = linear_sum_assignment(-table)
    return e_u, t_u, table, np.column_stack([r, c]).astype(np.int64)


def _row_ids(estimated: ArrayLike, true_ids: ArrayLike, who: str) -> tuple[IntArray, IntArray]:
    est = np.asarray(estimated, dtype=np.int64)
    tru = np.asarray(true_ids, dtype=np.int64)
    if est.shape != tru.shape:
        raise EvaluationError(f"{who}: {len(est)} estimated ids but {len(tru)} true ids")
    return est, tru


def match_landmark_ids(estimated: ArrayLike, true_ids: ArrayLike) -> dict[int, int]:
    """The true landmark id of each estimated one, from the rows' ids: the one-to-one matching
    that maximises the rows on which they agree (as :func:`score_association` scores it).
    Estimated ids left unmatched (duplicates of a landmark, spurious ones) are not in the dict.
    Rows rejected (``< 0``) or without a true id (``< 0``) take no part."""
    est, tru = _row_ids(estimated, true_ids, "match_landmark_ids")
    e_u, t_u, table, pairs = _contingency(est, tru)
    return {int(e_u[r]): int(t_u[c]) for r, c in pairs if table[r, c] > 0}


def score_association(estimated: ArrayLike, true_ids: ArrayLike) -> AssociationScore:
    """Score per-row estimated landmark ids (``< 0`` = rejected) against the true ids."""
    est, tru = _row_ids(estimated, true_ids, "score_association")
    acc = est >= 0
    n_rej = int((~acc).sum())
    if not acc.any():
        return AssociationScore(len(est), 0, n_rej, 0.0, float("nan"), len(np.unique(tru)), 0)
    e_u, _, table, pairs = _contingency(est, tru)
    correct = int(table[pairs[:, 0], pairs[:, 1]].sum())
    return AssociationScore(
        n=len(est),
        n_correct=correct,
        n_rejected=n_rej,
        accuracy=correct / len(est),
        accuracy_accepted=correct / int(acc.sum()),
        n_landmarks_true=len(np.unique(tru)),
        n_landmarks_estimated=len(e_u),
    )

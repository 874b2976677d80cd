"""One evaluator for filters and smoothers: :func:`evaluate` an :class:`~slamkit.types.Estimate`
against a :class:`~slamkit.types.Truth` (or a :class:`~slamkit.types.Log` that carries one) into a
:class:`Metrics` record with the machine-readable names in docs/evaluation.md; many records to a
pandas DataFrame, CSV or a markdown table.

A metric that cannot be computed (no landmarks in the truth, no covariance, no true headings for
the relative error) is ``None`` in the record and :attr:`Metrics.reasons` says why; never a NaN
passed off as a number.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from slamkit.errors import EvaluationError
from slamkit.evaluation.association import match_landmark_ids
from slamkit.evaluation.consistency import (
    NeesResult,
    anees,
    chi2_bounds,
    chi2_upper,
    consistency_index,
    nees,
)
from slamkit.evaluation.trajectory import (
    ALIGNMENTS,
    Alignment,
    Matched,
    Matching,
    absolute_errors,
    align,
    error_stats,
    map_errors,
    match_landmarks_by_distance,
    match_truth,
    relative_errors,
    resolve_truth,
)
from slamkit.geometry import FloatArray, SE2Alignment, align_se2, pose_residual
from slamkit.types import Estimate, Log, Truth

__all__ = [
    "FIELDS",
    "KEY_FIELDS",
    "Metrics",
    "Series",
    "evaluate",
    "evaluate_runs",
]

Value = float | int | str | None

#: The names in docs/evaluation.md, used everywhere (JSON keys, CSV columns).
KEY_FIELDS: tuple[str, ...] = (
    "ate_mean",
    "ate_rmse",
    "ate_p90",
    "ate_abs_mean",
    "rel_trans_mean",
    "rel_trans_p90",
    "rel_rot_mean",
    "rel_rot_p90",
    "map_mean",
    "nees_mean",
    "anees",
    "ci_mean",
    "runtime_s",
)

_STATS = ("n", "mean", "rmse", "median", "p90", "max", "std")

#: Every field of a record, in order.
FIELDS: tuple[str, ...] = (
    # identity
    "method",
    "dataset",
    "seed",
    "poses",
    "alignment",
    "matching",
    "alpha",
    # matching
    "n_poses",
    "n_truth",
    "n_matched",
    "n_truth_outside",
    "n_truth_unknown",
    # alignment used
    "align_theta",
    "align_tx",
    "align_ty",
    # absolute trajectory error (aligned, then unaligned)
    *(f"ate_{s}" for s in _STATS),
    *(f"ate_abs_{s}" for s in _STATS),
    # relative error, consecutive relations
    "rel_n",
    *(f"rel_trans_{s}" for s in _STATS[1:]),
    *(f"rel_rot_{s}" for s in _STATS[1:]),
    "rel_eps",
    # relative error by travelled distance
    "rel_dist_delta_m",
    "rel_dist_n",
    *(f"rel_dist_trans_{s}" for s in _STATS[1:]),
    *(f"rel_dist_rot_{s}" for s in _STATS[1:]),
    "rel_dist_eps",
    # map
    *(f"map_{s}" for s in _STATS),
    "map_n_missing",
    "map_n_extra",
    "map_matching",
    # consistency
    "nees_n",
    "nees_dof",
    "nees_mean",
    "nees_median",
    "nees_p90",
    "nees_frac_above",
    "nees_n_missing",
    "nees_n_singular",
    "nees_first_invalid",
    "anees",
    "anees_runs",
    "anees_lo",
    "anees_hi",
    "anees_frac_inside",
    "ci_mean",
    "ci_median",
    "ci_max",
    "ci_frac_above_1",
    # runtime
    "runtime_s",
    "runtime_step_mean",
    "runtime_step_median",
    "runtime_step_p90",
    "runtime_step_max",
)


@dataclass(frozen=True, eq=False)
class Series:
    """Per-row arrays behind a record (for plots): all indexed like the matched truth rows."""

    times: FloatArray
    est: FloatArray  # (N, 3) estimate at the truth rows, unaligned
    est_aligned: FloatArray  # (N, 3) after the alignment
    true: FloatArray  # (N, 3)
    ate: FloatArray  # aligned position error per row
    ate_abs: FloatArray  # unaligned
    nees: FloatArray | None  # NaN where the covariance was unusable (counted in the record)
    nees_dof: np.ndarray | None
    ci: FloatArray | None
    rel_times: FloatArray | None  # time of the second pose of each consecutive relation
    rel_trans: FloatArray | None
    rel_rot: FloatArray | None
    landmarks: dict[int, FloatArray] = field(default_factory=dict)  # aligned estimates
    true_landmarks: dict[int, FloatArray] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Metrics:
    """One evaluation record.

    ``values`` maps every name of :data:`FIELDS` to a number, a string or ``None``; for each
    ``None`` of a metric, ``reasons`` says why it could not be computed. Fields read as attributes
    too (``m.ate_mean``). ``series`` holds the per-row arrays for plots (not serialised).
    ``extras``: figures the estimator reports about its own run (``Estimate.params["metrics"]``,
    e.g. Hf SLAM's ``r_scale_final_range``), serialised beside the fields.
    """

    values: Mapping[str, Value]
    reasons: Mapping[str, str] = field(default_factory=dict)
    series: Series | None = None
    extras: Mapping[str, Value] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Value:
        values = self.__dict__.get("values", {})
        if name in values:
            return values[name]
        extras = self.__dict__.get("extras", {})
        if name in extras:
            return extras[name]
        raise AttributeError(name)

    def __getitem__(self, name: str) -> Value:
        if name not in self.values and name in self.extras:
            return self.extras[name]
        return self.values[name]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: every field (``None`` where not computable), the extras, ``reasons``."""
        out: dict[str, Any] = {k: self.values.get(k) for k in FIELDS}
        out.update({k: v for k, v in self.extras.items() if k not in out and k != "reasons"})
        out["reasons"] = dict(self.reasons)
        return out

    def to_json(self, path: str | Path | None = None) -> str:
        """The record as JSON text, written to ``path`` when given."""
        text = json.dumps(self.to_dict(), indent=2, allow_nan=False)
        if path is not None:
            Path(path).write_text(text + "\n")
        return text

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Metrics:
        reasons = dict(data.get("reasons", {}))
        extras = {k: v for k, v in data.items() if k not in FIELDS and k != "reasons"}
        return cls({k: data.get(k) for k in FIELDS}, reasons, extras=extras)

    @classmethod
    def from_json(cls, path: str | Path) -> Metrics:
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise EvaluationError(f"{path}: not a readable metrics JSON file ({exc})") from None
        return cls.from_dict(data)


# --------------------------------------------------------------------------------------------
# building a record


class _Record:
    """Accumulates values and reasons; numbers are checked finite on the way in."""

    def __init__(self) -> None:
        self.values: dict[str, Value] = dict.fromkeys(FIELDS)
        self.reasons: dict[str, str] = {}

    def set(self, name: str, value: Value) -> None:
        if name not in self.values:
            raise KeyError(f"not a metrics field: {name}")
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            raise EvaluationError(f"metric {name} came out non-finite ({value}); this is a bug")
        self.values[name] = value

    def update(self, values: Mapping[str, Value]) -> None:
        for k, v in values.items():
            self.set(k, v)

    def unavailable(self, names: Iterable[str], reason: str) -> None:
        for n in names:
            self.values[n] = None
            self.reasons[n] = reason


def _prefixed(prefix: str, stats: Sequence[str] = _STATS) -> list[str]:
    return [f"{prefix}_{s}" for s in stats]


def _stats_values(prefix: str, errors: FloatArray, stats: Sequence[str] = _STATS) -> dict:
    d = error_stats(errors).as_dict(prefix)
    return {k: d[k] for k in _prefixed(prefix, stats)}


def _nees_of(matched: Matched) -> NeesResult | None:
    """NEES per matched row: 3-dof where the true heading is known, 2-dof position form else."""
    if matched.est_cov is None:
        return None
    e3 = pose_residual(matched.est, matched.true)
    full = matched.has_headings
    values = np.full(len(matched), np.nan)
    dof = np.where(full, 3, 2)
    status = np.zeros(len(matched), dtype=int)
    if full.any():
        r = nees(e3[full], matched.est_cov[full])
        values[full], status[full] = r.values, r.status
    if (~full).any():
        r = nees(e3[~full, :2], matched.est_cov[~full][:, :2, :2])
        values[~full], status[~full] = r.values, r.status
    return NeesResult(values=values, dof=dof, status=status)


def _landmarks_by_true_id(
    estimate: Estimate, truth: Truth | Log, tr: Truth, T: SE2Alignment
) -> tuple[dict[int, Any], int, str, str]:
    """The estimate's landmarks keyed by true id, how many were left unmatched, how they were
    matched (``map_matching``) and why.

    - ``"ids"``: the estimate uses the truth's ids (known association).
    - ``"rows"``: an estimator that associated the rows itself (``params['association_ids']``)
      numbers its landmarks in its own order, so comparing ids with the truth's is meaningless.
      With a true id per row (``Truth.association``, or a Log's own ids) its ids are matched to
      the true ones by the rows (:func:`~slamkit.evaluation.association.match_landmark_ids`).
    - ``"distance"``: without a true id per row (the Car Park's surveyed beacons) the landmarks,
      moved by the trajectory's alignment ``T``, are matched one-to-one to the true ones by
      distance (:func:`~slamkit.evaluation.trajectory.match_landmarks_by_distance`). This pairs
      each true landmark with the nearest estimate it can have, so it is the kinder reading of a
      map with duplicates; ``map_n_extra`` counts the estimates left over."""
    own = estimate.params.get("association_ids")
    if own is None:
        return dict(estimate.landmarks), 0, "ids", ""
    rows = tr.association
    if rows is None and isinstance(truth, Log):
        rows = truth.measurements.landmark_id
    if rows is None or len(rows) != len(own) or not (np.asarray(rows) >= 0).any():
        relabel = match_landmarks_by_distance(estimate.landmarks, tr.landmarks, T)
        why = (
            "the estimate's landmark ids are its own (it associated the rows itself) and the "
            "truth gives no true id per row, so its landmarks were matched one-to-one to the "
            "true ones by distance after the trajectory's alignment (Hungarian)"
        )
        how = "distance"
    else:
        relabel = match_landmark_ids(own, rows)
        why = (
            "estimated landmarks matched to true ids through the rows' associations (one-to-one, "
            "most agreeing rows)"
        )
        how = "rows"
    matched = {relabel[k]: v for k, v in estimate.landmarks.items() if k in relabel}
    return matched, len(estimate.landmarks) - len(matched), how, why


def evaluate(
    estimate: Estimate,
    truth: Truth | Log,
    alignment: Alignment = "se2",
    *,
    matching: Matching = "auto",
    poses: Literal["poses", "online"] = "poses",
    delta_m: float = 10.0,
    alpha: float = 0.05,
    dataset: str | None = None,
    check_units: bool = True,
) -> Metrics:
    """Score one estimate against its truth (see docs/evaluation.md).

    Parameters
    ----------
    estimate : Estimate
    truth : Truth or Log
        Dense true poses (one per estimate time) or sparse positions (GPS: headings NaN, its own
        timestamps; the estimate is interpolated there, see
        :func:`~slamkit.evaluation.trajectory.match_truth`).
    alignment : {"se2", "first", "none"}
        How the estimate is put in the truth's frame for the aligned ATE and the map error. The
        unaligned ATE (``ate_abs_*``) and the NEES are always computed in the estimator's frame.
    matching : {"auto", "index", "time"}
    poses : {"poses", "online"}
        Score the smoothed trajectory or the online one (``Estimate.online_poses``; its NEES then
        uses ``online_pose_covariances``, what the estimator claimed at the time).
    delta_m : float
        Travelled distance [m] of the ``rel_dist_*`` relations.
    alpha : float
        Significance of the χ² tests (NEES above ``χ²_{n,1−α}``, CI, ANEES bounds).
    dataset : str, optional
        Name recorded in the record (default: the log's name, or the truth's source).

    Returns
    -------
    Metrics
        ``ate_*``: ``e_k = ‖T(p̂_k) − p_k‖`` after alignment ``T`` (Herranz et al. 2016, eq. 23;
        mean, RMSE, median, p90, max, std); ``ate_abs_*`` the same unaligned. ``rel_*``: consecutive
        relations, ``rel_dist_*``: relations every ``delta_m`` metres of true path; translational
        ``‖t(δ⁻¹ ⊕ δ̂)‖`` [m] and rotational ``|wrap θ(δ⁻¹ ⊕ δ̂)|`` [rad] parts, and
        ``rel_eps = (1/N) Σ trans² + rot²`` (Herranz et al. 2016, eq. 24). ``map_*``: ``‖T(m̂_b) −
        m_b‖`` (``map_matching``: estimates paired with true landmarks by id, through the rows, or
        by distance; see ``_landmarks_by_true_id``).
        ``nees_*`` (Herranz et al. 2016, eq. 25), ``ci_*`` (eq. 27); ``anees`` is the time mean of
        the per-step ANEES over the runs in the record (a single run: M = 1, so it equals
        ``nees_mean``; see :func:`evaluate_runs`). ``runtime_*`` [s] from ``step_seconds``.

    Raises
    ------
    EvaluationError
        Empty truth, mismatched lengths, no time overlap, wrong units (see ``match_truth``).

    Notes
    -----
    A truth with landmark positions but no known pose (beacons surveyed in their own frame, no
    record of where the vehicle was) scores only the map: ``se2`` then fits the rigid motion to
    the estimated landmarks themselves (``align_*``), the ``map_*`` errors are what that fit leaves
    (``2N − 3`` degrees of freedom for N landmarks, so lower than against an independent frame),
    and every pose metric is ``None`` with its reason; ``first`` has no pose to align on.
    """
    if alignment not in ALIGNMENTS:
        raise EvaluationError(f"evaluate: unknown alignment {alignment!r}; use one of {ALIGNMENTS}")
    tr = resolve_truth(truth)
    name = dataset or (truth.name if isinstance(truth, Log) else tr.source)
    if not tr.known.any() and tr.landmarks:
        return _evaluate_map_only(estimate, truth, tr, alignment, poses, alpha, name)
    matched = match_truth(estimate, tr, matching=matching, poses=poses, check_units=check_units)
    rec = _Record()
    rec.update(
        {
            "method": estimate.method,
            "dataset": name,
            "seed": estimate.seed,
            "poses": poses,
            "alignment": alignment,
            "matching": matched.mode,
            "alpha": float(alpha),
            "n_poses": len(estimate.times),
            "n_truth": matched.n_truth,
            "n_matched": len(matched),
            "n_truth_outside": matched.n_outside,
            "n_truth_unknown": matched.n_unknown,
        }
    )
    if estimate.seed is None:
        rec.reasons["seed"] = "the estimate records no seed (deterministic, or not given)"

    # absolute trajectory error
    T: SE2Alignment = align(matched, alignment)
    rec.update({"align_theta": T.theta, "align_tx": T.t[0], "align_ty": T.t[1]})
    ate = absolute_errors(matched, T)
    ate_abs = absolute_errors(matched, None)
    rec.update(_stats_values("ate", ate))
    rec.update(_stats_values("ate_abs", ate_abs))

    rel_times, rel_trans, rel_rot = _relative_section(rec, matched, delta_m)
    _map_section(rec, estimate, truth, tr, T)
    nr, ci = _consistency_section(rec, matched, poses, alpha)
    _runtime_section(rec, estimate.step_seconds)

    est_lm = {b: T.apply_points(np.asarray(p)) for b, p in estimate.landmarks.items()}
    series = Series(
        times=matched.times,
        est=matched.est,
        est_aligned=T.apply_poses(matched.est),
        true=matched.true,
        ate=ate,
        ate_abs=ate_abs,
        nees=None if nr is None else nr.values,
        nees_dof=None if nr is None else nr.dof,
        ci=ci,
        rel_times=rel_times,
        rel_trans=rel_trans,
        rel_rot=rel_rot,
        landmarks=est_lm,
        true_landmarks={b: np.asarray(p) for b, p in tr.landmarks.items()},
    )
    return Metrics(rec.values, rec.reasons, series, _extras(estimate))


def _extras(estimate: Estimate) -> dict[str, Value]:
    """The estimator's own figures (``params["metrics"]``: name → number or string)."""
    given = estimate.params.get("metrics") or {}
    if not isinstance(given, Mapping):
        raise EvaluationError(f"{estimate.method}: params['metrics'] must be a mapping")
    out: dict[str, Value] = {}
    for k, v in given.items():
        if k in FIELDS or k == "reasons":
            raise EvaluationError(f"{estimate.method}: params['metrics'] names the field {k!r}")
        out[str(k)] = v if v is None or isinstance(v, str) else float(v)
    return out


def _evaluate_map_only(
    estimate: Estimate,
    truth: Truth | Log,
    tr: Truth,
    alignment: Alignment,
    poses: str,
    alpha: float,
    name: str,
) -> Metrics:
    """The record against a truth of landmarks only (see :func:`evaluate`, Notes)."""
    if alignment == "first":
        raise EvaluationError(
            f"evaluate {estimate.method} against {tr.source}: 'first' alignment needs a true pose "
            "and the truth has landmark positions only; use alignment='se2' or 'none'"
        )
    rec = _Record()
    rec.update(
        {
            "method": estimate.method,
            "dataset": name,
            "seed": estimate.seed,
            "poses": poses,
            "alignment": alignment,
            "matching": "landmarks",
            "alpha": float(alpha),
            "n_poses": len(estimate.times),
            "n_truth": len(tr.times),
            "n_matched": 0,
            "n_truth_outside": 0,
            "n_truth_unknown": len(tr.times),
        }
    )
    if estimate.seed is None:
        rec.reasons["seed"] = "the estimate records no seed (deterministic, or not given)"
    no_pose = "the truth has no pose (landmark positions only)"
    pose_fields = [f for f in FIELDS if f.startswith(("ate_", "rel_"))]
    rec.unavailable(pose_fields, no_pose)
    rec.unavailable(_NEES_NAMES, no_pose)
    landmarks, unmatched, how, why = _landmarks_by_true_id(
        estimate, truth, tr, SE2Alignment.identity()
    )
    if how == "distance":  # pairing by distance needs the frame the alignment would give
        landmarks, unmatched = {}, len(estimate.landmarks)
        why = (
            "the estimate's landmark ids are its own and no row carries a true id; without a "
            "true pose to align by, its landmarks cannot be paired with the true ones"
        )
    common = sorted(set(landmarks) & set(tr.landmarks))
    counts = map_errors(landmarks, tr.landmarks)  # which ids pair up does not depend on T
    rec.update(
        {
            "map_n_missing": len(counts.missing),
            "map_n_extra": len(counts.extra) + unmatched,
            "map_matching": how,
        }
    )
    T = SE2Alignment.identity()
    map_names = _prefixed("map")
    if alignment == "se2" and len(common) < 2:
        rec.unavailable(
            ["align_theta", "align_tx", "align_ty", *map_names],
            f"{len(common)} estimated landmark(s) with a true position: a rigid fit needs two",
        )
    else:
        if alignment == "se2":
            T = align_se2(
                np.array([landmarks[b] for b in common]),
                np.array([tr.landmarks[b] for b in common]),
            )
            rec.reasons["align_theta"] = (
                f"fitted to the {len(common)} estimated landmarks with a "
                "true position (the truth has no pose)"
            )
        rec.update({"align_theta": T.theta, "align_tx": T.t[0], "align_ty": T.t[1]})
        m = map_errors(landmarks, tr.landmarks, T)
        if m.ids.size == 0:
            rec.unavailable(map_names, why or "no estimated landmark id has a true position")
        else:
            rec.update(_stats_values("map", m.errors))
            rec.reasons["map_mean"] = (
                f"after a rigid fit to these {m.ids.size} landmarks themselves "
                f"({2 * m.ids.size - 3} degrees of freedom left)"
                if alignment == "se2"
                else "unaligned: the estimate's frame against the truth's"
            ) + (f"; {why}" if why else "")
    _runtime_section(rec, estimate.step_seconds)
    n = len(estimate.times)
    nan = np.full(n, np.nan)
    series = Series(
        times=estimate.times,
        est=estimate.poses,
        est_aligned=T.apply_poses(estimate.poses),
        true=np.full((n, 3), np.nan),
        ate=nan,
        ate_abs=nan,
        nees=None,
        nees_dof=None,
        ci=None,
        rel_times=None,
        rel_trans=None,
        rel_rot=None,
        landmarks={b: T.apply_points(np.asarray(p)) for b, p in estimate.landmarks.items()},
        true_landmarks={b: np.asarray(p) for b, p in tr.landmarks.items()},
    )
    return Metrics(rec.values, rec.reasons, series, _extras(estimate))


def _relative_section(
    rec: _Record, matched: Matched, delta_m: float
) -> tuple[FloatArray | None, FloatArray | None, FloatArray | None]:
    """The ``rel_*`` (consecutive) and ``rel_dist_*`` (every ``delta_m`` of true path) relations,
    between the matched rows with a true heading; returns the consecutive relations' times and
    translational and rotational errors (``None`` without two such rows)."""
    rel_names = [
        "rel_n",
        *_prefixed("rel_trans", _STATS[1:]),
        *_prefixed("rel_rot", _STATS[1:]),
        "rel_eps",
    ]
    dist_names = [
        "rel_dist_delta_m",
        "rel_dist_n",
        *_prefixed("rel_dist_trans", _STATS[1:]),
        *_prefixed("rel_dist_rot", _STATS[1:]),
        "rel_dist_eps",
    ]
    full = matched.has_headings
    if full.sum() < 2:
        reason = "the truth has fewer than two poses with a known heading (positions only)"
        rec.unavailable(rel_names + dist_names, reason)
        return None, None, None
    if not full.all():
        rec.reasons["rel_n"] = (
            f"relations only between the {int(full.sum())} matched rows with a true heading"
        )
    est_f, true_f = matched.est[full], matched.true[full]
    rel = relative_errors(est_f, true_f, "consecutive")
    rec.set("rel_n", rel.n)
    rec.update(_stats_values("rel_trans", rel.trans, _STATS[1:]))
    rec.update(_stats_values("rel_rot", rel.rot, _STATS[1:]))
    rec.set("rel_eps", rel.eps)
    rec.set("rel_dist_delta_m", float(delta_m))
    dist = relative_errors(est_f, true_f, "distance", delta=delta_m)
    rec.set("rel_dist_n", dist.n)
    if dist.n == 0:
        rec.unavailable(
            dist_names[2:], f"the true path never spans {delta_m} m between matched poses"
        )
    else:
        rec.update(_stats_values("rel_dist_trans", dist.trans, _STATS[1:]))
        rec.update(_stats_values("rel_dist_rot", dist.rot, _STATS[1:]))
        rec.set("rel_dist_eps", dist.eps)
    return matched.times[full][rel.j], rel.trans, rel.rot


def _map_section(
    rec: _Record, estimate: Estimate, truth: Truth | Log, tr: Truth, T: SE2Alignment
) -> None:
    """The ``map_*`` errors, after the trajectory's alignment ``T``."""
    landmarks, unmatched, how, why = _landmarks_by_true_id(estimate, truth, tr, T)
    m = map_errors(landmarks, tr.landmarks, T)
    rec.update(
        {
            "map_n_missing": len(m.missing),
            "map_n_extra": len(m.extra) + unmatched,
            "map_matching": how,
        }
    )
    if why:
        rec.reasons["map_mean"] = why
    map_names = _prefixed("map")
    if not tr.landmarks:
        rec.unavailable(map_names, "the truth has no landmarks")
    elif not estimate.landmarks:
        rec.unavailable(map_names, "the estimate has no landmarks")
    elif m.ids.size == 0:
        rec.unavailable(map_names, why or "no estimated landmark id has a true position")
    else:
        rec.update(_stats_values("map", m.errors))


#: the consistency section of :data:`FIELDS` (NEES, ANEES, consistency index)
_NEES_NAMES = list(FIELDS[FIELDS.index("nees_n") : FIELDS.index("ci_frac_above_1") + 1])


def _consistency_section(
    rec: _Record, matched: Matched, poses: str, alpha: float
) -> tuple[NeesResult | None, FloatArray | None]:
    """The ``nees_*``, ``anees*`` and ``ci_*`` values, unaligned (the estimator's frame, anchored
    by the prior at the true pose); returns the per-row NEES and consistency index."""
    nr = _nees_of(matched)
    if nr is None:
        what = "online pose covariances" if poses == "online" else "pose covariances"
        rec.unavailable(_NEES_NAMES, f"the estimate has no {what}")
        return None, None
    dofs = sorted({int(d) for d in nr.dof})
    rec.update(
        {
            "nees_dof": "/".join(map(str, dofs)),
            "nees_n_missing": nr.n_missing,
            "nees_n_singular": nr.n_singular,
            "nees_first_invalid": nr.first_invalid,
        }
    )
    if nr.first_invalid is None:
        rec.reasons["nees_first_invalid"] = "every covariance is usable"
    else:
        rec.reasons["nees_first_invalid"] = (
            f"{nr.n_missing} missing and {nr.n_singular} singular covariances excluded; "
            f"first at matched row {nr.first_invalid} (t={matched.times[nr.first_invalid]:.6g} s)"
        )
    ok = nr.valid
    if not ok.any():
        rec.set("nees_n", 0)
        rec.unavailable(
            [n for n in _NEES_NAMES if n not in rec.values or rec.values[n] is None],
            "no usable covariance (all missing or singular)",
        )
        return nr, None
    v, d = nr.values[ok], nr.dof[ok]
    ci = consistency_index(nr.values, nr.dof, alpha)
    table = {n: chi2_bounds(1, n, alpha) for n in dofs}
    lo = np.array([table[int(n)][0] for n in d])
    hi = np.array([table[int(n)][1] for n in d])
    rec.update(
        {
            "nees_n": int(ok.sum()),
            "nees_mean": float(v.mean()),
            "nees_median": float(np.median(v)),
            "nees_p90": float(np.percentile(v, 90)),
            "nees_frac_above": float(np.mean(v > chi2_upper(d, alpha))),
            "anees": float(v.mean()),
            "anees_runs": 1,
            "anees_lo": float(lo.mean()),
            "anees_hi": float(hi.mean()),
            "anees_frac_inside": float(np.mean((v >= lo) & (v <= hi))),
            "ci_mean": float(ci[ok].mean()),
            "ci_median": float(np.median(ci[ok])),
            "ci_max": float(ci[ok].max()),
            "ci_frac_above_1": float(np.mean(ci[ok] > 1)),
        }
    )
    if len(dofs) > 1:
        rec.reasons["anees_lo"] = "mean of the per-step bounds (mixed 2/3-dof rows)"
    return nr, ci


def _runtime_section(rec: _Record, secs: FloatArray | None) -> None:
    """The ``runtime_*`` values [s] from the estimate's ``step_seconds``."""
    rt_names = [
        "runtime_s",
        "runtime_step_mean",
        "runtime_step_median",
        "runtime_step_p90",
        "runtime_step_max",
    ]
    if secs is None:
        rec.unavailable(rt_names, "the estimate has no step_seconds")
    elif secs.size == 0:
        rec.set("runtime_s", 0.0)
        rec.unavailable(rt_names[1:], "the estimate has no steps")
    else:
        rec.update(
            {
                "runtime_s": float(secs.sum()),
                "runtime_step_mean": float(secs.mean()),
                "runtime_step_median": float(np.median(secs)),
                "runtime_step_p90": float(np.percentile(secs, 90)),
                "runtime_step_max": float(secs.max()),
            }
        )


def evaluate_runs(
    estimates: Sequence[Estimate],
    truth: Truth | Log,
    alignment: Alignment = "se2",
    **kwargs: Any,
) -> tuple[Metrics, list[Metrics]]:
    """Evaluate M Monte Carlo runs of one method on one truth.

    Returns a summary record (the mean over runs of every numeric per-run metric, with ``anees``
    the time mean of the per-step ANEES over the M runs and its two-sided bounds
    ``chi2_bounds(M, n, alpha)``) and the per-run records.

    Raises
    ------
    EvaluationError
        No runs, or runs whose NEES rows do not line up.
    """
    if not estimates:
        raise EvaluationError("evaluate_runs: no estimates given")
    runs = [evaluate(e, truth, alignment, **kwargs) for e in estimates]
    rec = _Record()
    for k in FIELDS:
        vals = [r.values[k] for r in runs]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            rec.set(k, float(np.mean(vals)))  # type: ignore[arg-type]
        elif all(v == vals[0] for v in vals):
            rec.set(k, vals[0])
        else:
            rec.unavailable([k], "differs between runs (or missing in some)")
    rec.unavailable(["seed"], "a summary over runs with their own seeds")
    for k, why in runs[0].reasons.items():
        if rec.values.get(k) is None:
            rec.reasons.setdefault(k, why)
    M = len(runs)
    series = [r.series for r in runs]
    if any(s is None or s.nees is None for s in series):
        rec.unavailable(
            ["anees", "anees_lo", "anees_hi", "anees_frac_inside"],
            "some runs have no pose covariances",
        )
    else:
        lengths = {len(s.nees) for s in series if s is not None and s.nees is not None}
        if len(lengths) != 1:
            raise EvaluationError(
                f"evaluate_runs: the runs have different numbers of matched rows {sorted(lengths)}"
            )
        stack = np.stack([s.nees for s in series if s is not None and s.nees is not None])
        dof = series[0].nees_dof  # type: ignore[union-attr]
        assert dof is not None
        ok = np.isfinite(stack).all(axis=0)
        if not ok.any():
            rec.unavailable(
                ["anees", "anees_lo", "anees_hi", "anees_frac_inside"],
                "no step has a usable covariance in every run",
            )
        else:
            a = anees(stack[:, ok])
            alpha = float(kwargs.get("alpha", 0.05))
            table = {int(n): chi2_bounds(M, int(n), alpha) for n in np.unique(dof[ok])}
            bounds = np.array([table[int(n)] for n in dof[ok]])
            rec.update(
                {
                    "anees": float(a.mean()),
                    "anees_runs": M,
                    "anees_lo": float(bounds[:, 0].mean()),
                    "anees_hi": float(bounds[:, 1].mean()),
                    "anees_frac_inside": float(np.mean((a >= bounds[:, 0]) & (a <= bounds[:, 1]))),
                }
            )
            if not ok.all():
                rec.reasons["anees"] = (
                    f"{int((~ok).sum())} steps without a usable covariance in some run excluded"
                )
    return Metrics(rec.values, rec.reasons, None), runs

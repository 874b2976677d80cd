"""Trajectory and map errors: matching an estimate to its truth, alignment, absolute trajectory
error, relative (Burgard/Kümmerle) error and map error (see docs/evaluation.md).

Everything here is pure numpy on arrays shaped ``(N, ...)``; nothing prints or plots.

References
----------
.. [H16] F. Herranz, A. Llamazares, E. Molinos, M. Ocaña, M. A. Sotelo, "WiFi SLAM algorithms: an
   experimental comparison", Robotica 34(4), 2016, eqs. 23-24 and Fig. 3.
.. [B09] W. Burgard et al., "A comparison of SLAM algorithms based on a graph of relations",
   IROS 2009; R. Kümmerle et al., "On measuring the accuracy of SLAM algorithms", Autonomous
   Robots 27(4), 2009.
.. [U91] S. Umeyama, "Least-squares estimation of transformation parameters between two point
   patterns", IEEE TPAMI 13(4), 1991.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import EvaluationError, SlamkitError
from slamkit.geometry import FloatArray, SE2Alignment, align_se2, between, wrap
from slamkit.types import Estimate, Log, Truth

__all__ = [
    "ALIGNMENTS",
    "Alignment",
    "ErrorStats",
    "MapErrors",
    "Matched",
    "Matching",
    "Relations",
    "RelativeError",
    "absolute_errors",
    "align",
    "error_stats",
    "map_errors",
    "match_landmarks_by_distance",
    "match_truth",
    "pairs_by_distance",
    "pairs_consecutive",
    "relative_errors",
    "resolve_truth",
]

Alignment = Literal["none", "se2", "first"]
ALIGNMENTS: tuple[str, ...] = get_args(Alignment)
#: ``index``: truth row k is estimate pose k (equal lengths required); ``time``: interpolate the
#: estimate at the truth's timestamps; ``auto``: ``index`` when the timestamps coincide.
Matching = Literal["auto", "index", "time"]
Relations = Literal["consecutive", "distance"]

#: Timestamps closer than this [s] are the same instant.
TIME_TOL = 1e-6
#: Ratio of time spans or position extents beyond which two inputs are taken to be in different
#: units (ms vs s, cm/mm vs m).
UNIT_RATIO = 50.0


# --------------------------------------------------------------------------------------------
# summary statistics


@dataclass(frozen=True)
class ErrorStats:
    """Summary of a set of non-negative errors."""

    n: int
    mean: float
    rmse: float
    median: float
    p90: float
    max: float
    std: float

    def as_dict(self, prefix: str) -> dict[str, float | int]:
        return {
            f"{prefix}_n": self.n,
            f"{prefix}_mean": self.mean,
            f"{prefix}_rmse": self.rmse,
            f"{prefix}_median": self.median,
            f"{prefix}_p90": self.p90,
            f"{prefix}_max": self.max,
            f"{prefix}_std": self.std,
        }


def error_stats(errors: ArrayLike) -> ErrorStats:
    """Mean, RMSE, median, 90th percentile (linear interpolation), max and population std.

    Raises
    ------
    EvaluationError
        If ``errors`` is empty or not finite.
    """
    e = np.asarray(errors, dtype=float).ravel()
    if e.size == 0:
        raise EvaluationError("error_stats: no errors to summarise")
    if not np.isfinite(e).all():
        raise EvaluationError(f"error_stats: {int((~np.isfinite(e)).sum())} non-finite errors")
    return ErrorStats(
        n=int(e.size),
        mean=float(e.mean()),
        rmse=float(np.sqrt(np.mean(e**2))),
        median=float(np.median(e)),
        p90=float(np.percentile(e, 90)),
        max=float(e.max()),
        std=float(e.std()),
    )


# --------------------------------------------------------------------------------------------
# matching an estimate to its truth


@dataclass(frozen=True, eq=False)
class Matched:
    """Estimate and truth at common instants.

    Attributes
    ----------
    times : (N,) array
        The truth's timestamps that fall in the estimate's time span and have a known position.
    est : (N, 3) array
        The estimate at ``times`` (interpolated when ``mode == "time"``).
    true : (N, 3) array
        The truth; heading NaN where unknown (e.g. GPS).
    est_cov : (N, 3, 3) array or None
        The covariance of ``est`` (``online_pose_covariances`` when scoring the online poses) at
        ``times`` (element-wise linear interpolation between
        the two neighbouring poses when interpolated, a convex combination, so still PSD).
    est_index : (N,) array
        Fractional index into the estimate's poses of each matched row.
    mode : "index" or "time"
    n_truth : int
        Rows in the truth.
    n_outside : int
        Truth rows outside the estimate's time span (excluded).
    n_unknown : int
        Truth rows inside the span with an unknown position (excluded).
    """

    times: FloatArray
    est: FloatArray
    true: FloatArray
    est_cov: FloatArray | None
    est_index: FloatArray
    mode: Literal["index", "time"]
    n_truth: int
    n_outside: int
    n_unknown: int

    @property
    def has_headings(self) -> NDArray[np.bool_]:
        """Boolean mask of matched rows with a known true heading."""
        return np.isfinite(self.true[:, 2])

    def __len__(self) -> int:
        return len(self.times)


def resolve_truth(truth: Truth | Log) -> Truth:
    """The :class:`Truth` itself, or a log's truth (``EvaluationError`` if it has none)."""
    if isinstance(truth, Log):
        if truth.truth is None:
            raise EvaluationError(f"dataset {truth.name!r} has no ground truth to evaluate against")
        return truth.truth
    if not isinstance(truth, Truth):
        raise EvaluationError(f"truth must be a Truth or a Log, got {type(truth).__name__}")
    return truth


def _interp_poses(t_est: FloatArray, poses: FloatArray, t: FloatArray) -> FloatArray:
    """Estimate at times ``t``: positions linearly, headings on the circle (shortest arc)."""
    x = np.interp(t, t_est, poses[:, 0])
    y = np.interp(t, t_est, poses[:, 1])
    th = wrap(np.interp(t, t_est, np.unwrap(poses[:, 2])))
    return np.stack([x, y, th], -1)


def _check_units(est: Estimate, truth: Truth, where: str) -> None:
    """Catch inputs in different units: degrees for radians, ms for s, cm or mm for m."""
    for name, th in (("estimate", est.poses[:, 2]), ("truth", truth.poses[:, 2])):
        finite = th[np.isfinite(th)]
        if finite.size and np.abs(finite).max() > 2 * np.pi + 1e-6:
            raise EvaluationError(
                f"{where}: {name} headings reach {np.abs(finite).max():.4g}, outside [-2π, 2π]: "
                "headings must be in radians (degrees given?); wrap unwrapped headings with "
                "slamkit.geometry.wrap, or pass check_units=False"
            )
    span_e = float(est.times[-1] - est.times[0])
    span_t = float(truth.times[-1] - truth.times[0])
    if min(span_e, span_t) > 0 and max(span_e, span_t) / min(span_e, span_t) > UNIT_RATIO:
        raise EvaluationError(
            f"{where}: the estimate spans {span_e:.6g} s and the truth {span_t:.6g} s; "
            "time units differ (ms vs s?)"
        )
    known = truth.poses[truth.known, :2]
    if len(known) >= 2:
        ext_t = float(np.ptp(known, axis=0).max())
        ext_e = float(np.ptp(est.poses[:, :2], axis=0).max())
        if min(ext_e, ext_t) > 0 and max(ext_e, ext_t) / min(ext_e, ext_t) > UNIT_RATIO:
            raise EvaluationError(
                f"{where}: the estimate's positions extend over {ext_e:.6g} and the truth's over "
                f"{ext_t:.6g}; length units differ (mm/cm vs m?). Pass check_units=False if the "
                "estimate really diverged that far"
            )


def match_truth(
    estimate: Estimate,
    truth: Truth | Log,
    *,
    matching: Matching = "auto",
    poses: Literal["poses", "online"] = "poses",
    check_units: bool = True,
) -> Matched:
    """Pair an estimate with its truth, at the truth's timestamps.

    Dense truth (one row per estimate pose, same timestamps) is matched by index; sparse truth
    (e.g. GPS) by interpolating the estimate at the truth's times (positions linearly, headings on
    the circle). Truth rows outside the estimate's time span, or with an unknown position, are
    excluded and counted.

    Parameters
    ----------
    estimate : Estimate
    truth : Truth or Log
    matching : {"auto", "index", "time"}
    poses : {"poses", "online"}
        Which of the estimate's trajectories to score (``online_poses``: the estimate of pose k
        available at time k).
    check_units : bool
        Reject inputs whose headings, time spans or position extents suggest different units.

    Raises
    ------
    EvaluationError
        Empty truth, mismatched lengths under ``matching="index"``, no time overlap, no known
        truth position, wrong units, or a missing online trajectory.
    """
    tr = resolve_truth(truth)
    where = f"evaluate {estimate.method} against {tr.source}"
    if matching not in get_args(Matching):
        raise EvaluationError(f"{where}: unknown matching {matching!r}; use one of auto/index/time")
    if len(tr.times) == 0:
        raise EvaluationError(f"{where}: the truth is empty")
    if not tr.known.any():
        raise EvaluationError(f"{where}: the truth has no known position")
    if len(estimate.times) == 0:
        raise EvaluationError(f"{where}: the estimate is empty")
    if poses == "online":
        if estimate.online_poses is None:
            raise EvaluationError(f"{where}: the estimate has no online poses")
        est_poses, cov = estimate.online_poses, estimate.online_pose_covariances
    elif poses == "poses":
        est_poses, cov = estimate.poses, estimate.pose_covariances
    else:
        raise EvaluationError(f"{where}: unknown poses {poses!r}; use 'poses' or 'online'")
    if check_units:
        _check_units(estimate, tr, where)
    n_truth = len(tr.times)
    same_times = n_truth == len(estimate.times) and bool(
        np.all(np.abs(tr.times - estimate.times) <= TIME_TOL)
    )
    if matching == "index" and n_truth != len(estimate.times):
        raise EvaluationError(
            f"{where}: mismatched lengths: {len(estimate.times)} estimated poses but "
            f"{n_truth} truth rows (matching='index' pairs them one to one; use matching='time')"
        )
    if matching == "index" or (matching == "auto" and same_times):
        known = tr.known
        idx = np.flatnonzero(known)
        return Matched(
            times=tr.times[idx],
            est=np.array(est_poses[idx]),
            true=np.array(tr.poses[idx]),
            est_cov=None if cov is None else np.array(cov[idx]),
            est_index=idx.astype(float),
            mode="index",
            n_truth=n_truth,
            n_outside=0,
            n_unknown=int((~known).sum()),
        )
    t0, t1 = estimate.times[0] - TIME_TOL, estimate.times[-1] + TIME_TOL
    inside = (tr.times >= t0) & (tr.times <= t1)
    if not inside.any():
        raise EvaluationError(
            f"{where}: no time overlap: the estimate covers [{estimate.times[0]:.6g}, "
            f"{estimate.times[-1]:.6g}] s, the truth [{tr.times[0]:.6g}, {tr.times[-1]:.6g}] s"
        )
    use = inside & tr.known
    if not use.any():
        raise EvaluationError(f"{where}: no known truth position inside the estimate's time span")
    t = np.clip(tr.times[use], estimate.times[0], estimate.times[-1])
    n = len(estimate.times)
    frac = np.interp(t, estimate.times, np.arange(n, dtype=float))
    est_at = (
        np.array(est_poses[:1]).repeat(len(t), 0)
        if n == 1
        else _interp_poses(estimate.times, np.asarray(est_poses), t)
    )
    est_cov = None
    if cov is not None:
        lo = np.floor(frac).astype(int)
        hi = np.minimum(lo + 1, n - 1)
        w = (frac - lo)[:, None, None]
        est_cov = (1.0 - w) * cov[lo] + w * cov[hi]
    return Matched(
        times=tr.times[use],
        est=est_at,
        true=np.array(tr.poses[use]),
        est_cov=est_cov,
        est_index=frac,
        mode="time",
        n_truth=n_truth,
        n_outside=int((~inside).sum()),
        n_unknown=int((inside & ~tr.known).sum()),
    )


# --------------------------------------------------------------------------------------------
# alignment and absolute error


def align(matched: Matched, alignment: Alignment = "se2") -> SE2Alignment:
    """The rigid motion that maps the estimate onto the truth (see docs/evaluation.md).

    ``none``: identity. ``se2``: least-squares rotation and translation of the estimated positions
    onto the true ones, no scale ([U91] eqs. 34-42 via :func:`slamkit.geometry.align_se2`).
    ``first``: the motion that puts the first matched estimated pose on the first true pose (needs
    the true heading there).
    """
    where = "align"
    if alignment == "none":
        return SE2Alignment.identity()
    if alignment == "se2":
        if len(matched) < 2:
            raise EvaluationError(f"{where}: se2 alignment needs ≥ 2 matched poses, got 1")
        try:
            return align_se2(matched.est[:, :2], matched.true[:, :2])
        except SlamkitError as exc:
            raise EvaluationError(f"{where}: {exc}") from None
    if alignment == "first":
        true0, est0 = matched.true[0], matched.est[0]
        if not np.isfinite(true0[2]):
            raise EvaluationError(
                f"{where}: 'first' alignment needs the true heading at t={matched.times[0]:.6g} s, "
                "which is unknown; use alignment='se2'"
            )
        # T ⊕ est0 = true0  ⇒  T = true0 ⊕ est0⁻¹
        theta = float(wrap(true0[2] - est0[2]))
        c, s = np.cos(theta), np.sin(theta)
        t = true0[:2] - np.array([[c, -s], [s, c]]) @ est0[:2]
        return SE2Alignment(theta, (float(t[0]), float(t[1])))
    raise EvaluationError(f"{where}: unknown alignment {alignment!r}; use one of {ALIGNMENTS}")


def absolute_errors(matched: Matched, transform: SE2Alignment | None = None) -> FloatArray:
    """Per-row position errors ``e_k = ‖T(p̂_k) − p_k‖`` (Herranz et al. 2016, eq. 23 before the
    mean)."""
    est = matched.est[:, :2] if transform is None else transform.apply_points(matched.est[:, :2])
    d = est - matched.true[:, :2]
    return np.hypot(d[:, 0], d[:, 1])


# --------------------------------------------------------------------------------------------
# relative error


def pairs_consecutive(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Relations ``(k, k+1)`` for ``k = 0..n-2``."""
    i = np.arange(max(n - 1, 0))
    return i, i + 1


def pairs_by_distance(positions: ArrayLike, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive relations spanning at least ``delta`` metres of travelled path.

    Starting at pose 0, the next pose is the first one at which the path travelled since the last
    selected pose reaches ``delta``; relations join successive selected poses. These are the
    semantics of evo's ``filter_pairs_by_path`` with ``all_pairs=False`` (``delta_unit=m``).
    """
    p = np.asarray(positions, dtype=float)
    if delta <= 0:
        raise EvaluationError(f"relative error: the distance delta must be positive, got {delta}")
    if len(p) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    steps = np.hypot(*np.diff(p[:, :2], axis=0).T)
    ids = [0]
    acc = 0.0
    # A running sum that resets at each selected pose: a scalar recursion along the path (one
    # pass over the poses, not over particles), kept as a loop for exact float agreement.
    for k, s in enumerate(steps.tolist(), start=1):
        acc += s
        if acc >= delta:
            ids.append(k)
            acc = 0.0
    sel = np.asarray(ids)
    return sel[:-1], sel[1:]


@dataclass(frozen=True, eq=False)
class RelativeError:
    """Relative errors of relations ``(i, j)`` (Herranz et al. 2016, eq. 24, [B09]).

    ``trans`` and ``rot`` are ``‖t(E)‖`` and ``|wrap θ(E)|`` per relation with
    ``E = δ_ij⁻¹ ⊕ δ̂_ij``; ``eps`` the squared form ``(1/N) Σ (trans² + rot²)``.
    """

    i: np.ndarray
    j: np.ndarray
    trans: FloatArray
    rot: FloatArray

    @property
    def n(self) -> int:
        return len(self.i)

    @property
    def eps(self) -> float:
        return float(np.mean(self.trans**2 + self.rot**2))


def relative_errors(
    est: ArrayLike,
    true: ArrayLike,
    relations: Relations = "consecutive",
    *,
    delta: float = 10.0,
    pairs_from: Literal["truth", "estimate"] = "truth",
) -> RelativeError:
    """Relative pose errors of an estimated trajectory against the true one.

    For each relation ``(i, j)``: ``δ_ij = x_i⁻¹ ⊕ x_j`` from the truth, ``δ̂_ij`` likewise from
    the estimate, ``E = δ_ij⁻¹ ⊕ δ̂_ij`` (Herranz et al. 2016, eq. 24; [B09]). Independent of the
    global frame.

    Parameters
    ----------
    est, true : (N, 3) arrays
        Corresponding poses; the true headings must be known.
    relations : {"consecutive", "distance"}
        ``(k, k+1)``, or relations by travelled distance ``delta`` [m]
        (:func:`pairs_by_distance`, on the path of ``pairs_from``).
    """
    x_hat = np.asarray(est, dtype=float)
    x = np.asarray(true, dtype=float)
    if x.shape != x_hat.shape or x.ndim != 2 or x.shape[1] != 3:
        raise EvaluationError(
            f"relative error: need two (N, 3) arrays of equal shape, got {x_hat.shape}, {x.shape}"
        )
    if not np.isfinite(x).all():
        raise EvaluationError("relative error: the true poses must be fully known (headings too)")
    if relations == "consecutive":
        i, j = pairs_consecutive(len(x))
    elif relations == "distance":
        i, j = pairs_by_distance(x if pairs_from == "truth" else x_hat, delta)
    else:
        raise EvaluationError(f"relative error: unknown relations {relations!r}")
    d_true = between(x[i], x[j])
    d_est = between(x_hat[i], x_hat[j])
    E = between(d_true, d_est)  # δ⁻¹ ⊕ δ̂
    return RelativeError(i=i, j=j, trans=np.hypot(E[:, 0], E[:, 1]), rot=np.abs(wrap(E[:, 2])))


# --------------------------------------------------------------------------------------------
# map error


@dataclass(frozen=True, eq=False)
class MapErrors:
    """Per-landmark errors for the landmarks both estimated and known."""

    ids: np.ndarray
    errors: FloatArray
    missing: tuple[int, ...]  # true landmarks with no estimate
    extra: tuple[int, ...]  # estimated landmarks with no truth


def map_errors(
    landmarks: Mapping[int, ArrayLike],
    true_landmarks: Mapping[int, ArrayLike],
    transform: SE2Alignment | None = None,
) -> MapErrors:
    """``‖T(m̂_b) − m_b‖`` for every landmark id with both an estimate and a truth, after the
    trajectory's alignment ``T`` (see docs/evaluation.md)."""
    common = sorted(set(landmarks) & set(true_landmarks))
    missing = tuple(sorted(set(true_landmarks) - set(landmarks)))
    extra = tuple(sorted(set(landmarks) - set(true_landmarks)))
    if not common:
        return MapErrors(np.zeros(0, int), np.zeros(0), missing, extra)
    m_hat = np.array([np.asarray(landmarks[b], float) for b in common])
    m = np.array([np.asarray(true_landmarks[b], float) for b in common])
    if transform is not None:
        m_hat = transform.apply_points(m_hat)
    d = m_hat - m
    return MapErrors(np.array(common), np.hypot(d[:, 0], d[:, 1]), missing, extra)


def match_landmarks_by_distance(
    landmarks: Mapping[int, ArrayLike],
    true_landmarks: Mapping[int, ArrayLike],
    transform: SE2Alignment | None = None,
) -> dict[int, int]:
    """The true id of each estimated landmark, for estimates whose ids mean nothing to the truth
    and no row says which is which: the one-to-one pairing of ``T(m̂)`` with the true positions
    that minimises the summed distance (Hungarian, ``scipy.optimize.linear_sum_assignment``).
    With more estimates than true landmarks those the pairing leaves over are not in the dict,
    with fewer some true landmarks stay unpaired; an estimate with a non-finite position is not
    paired. No distance gate: a far pair is scored as far."""
    from scipy.optimize import linear_sum_assignment

    est_ids = [b for b in landmarks if np.isfinite(np.asarray(landmarks[b], float)).all()]
    true_ids = list(true_landmarks)
    if not est_ids or not true_ids:
        return {}
    m_hat = np.array([np.asarray(landmarks[b], float) for b in est_ids]).reshape(-1, 2)
    m = np.array([np.asarray(true_landmarks[b], float) for b in true_ids]).reshape(-1, 2)
    if transform is not None:
        m_hat = transform.apply_points(m_hat)
    dist = np.linalg.norm(m_hat[:, None, :] - m[None, :, :], axis=-1)
    r, c = linear_sum_assignment(dist)
    return {int(est_ids[i]): int(true_ids[j]) for i, j in zip(r, c, strict=True)}

"""What a solve gives back, in slamkit's terms: the kept poses and every skipped one between
them, the landmarks and the range-bias variables (:func:`read_poses`, :func:`fill_skipped`,
:func:`read_landmarks`, :func:`read_biases`), the marginal covariances in the world frame
``(Δx, Δy, Δθ)`` that the NEES reads (:func:`marginal_covariances`, the inverse of the Hessian,
Herranz et al. 2016 eq. 25), the total error, the estimate's params, and GTSAM's failures as an
:class:`~slamkit.errors.EstimatorError` naming the variable. Shared by SAM and iSAM2.
"""

from __future__ import annotations

import dataclasses
import re
import time
from dataclasses import dataclass
from typing import Any, Literal

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, rotation
from slamkit.smoothing.odometry import compose_from_anchor
from slamkit.smoothing.problem import X_TAG, GraphProblem, key_name
from slamkit.types import Estimate, IntArray

__all__ = [
    "Covariances",
    "Solved",
    "body_to_world",
    "estimate_params",
    "fill_skipped",
    "gtsam_failure",
    "marginal_covariances",
    "read_biases",
    "read_landmarks",
    "read_poses",
    "read_solution",
    "total_error",
]

Covariances = Literal["none", "landmarks", "poses", "all"]


def body_to_world(P: FloatArray, theta: FloatArray) -> FloatArray:
    """Pose covariances from GTSAM's body-frame tangent to world ``(Δx, Δy, Δθ)`` (for NEES)."""
    J = np.zeros((*np.shape(theta), 3, 3))
    J[..., :2, :2] = rotation(theta)
    J[..., 2, 2] = 1.0
    S = J @ P @ np.swapaxes(J, -1, -2)
    return 0.5 * (S + np.swapaxes(S, -1, -2))


def read_poses(values: gtsam.Values, kept: IntArray) -> FloatArray:
    """Poses ``(n, 3)`` of the kept pose keys.

    When ``values`` holds exactly these poses (every Pose2 in our graphs is an ``x`` key, kept is
    increasing and Values are ordered by key), GTSAM's ``extractPose2`` reads them in one call;
    otherwise pose by pose.
    """
    kept = np.asarray(kept, dtype=np.uint64)
    keys = np.asarray(values.keys(), dtype=np.uint64)
    pose_keys = keys[(keys >> np.uint64(56)) == np.uint64(ord("x"))]
    if np.array_equal(pose_keys, X_TAG | kept):
        allp = gtsam.utilities.extractPose2(values)
        if len(allp) == len(kept):
            return np.array(allp, dtype=float).reshape(len(kept), 3)
    out = np.empty((len(kept), 3))
    for i, k in enumerate(kept):
        p = values.atPose2(X(int(k)))
        out[i] = (p.x(), p.y(), p.theta())
    return out


def read_landmarks(values: gtsam.Values, ids: list[int]) -> dict[int, FloatArray]:
    """The positions of the landmarks ``ids`` that ``values`` holds."""
    return {
        lid: np.asarray(values.atPoint2(L(lid)), dtype=float)
        for lid in ids
        if values.exists(L(lid))
    }


def read_biases(values: gtsam.Values, keys: list[int]) -> dict[str, float]:
    """The range-bias (or scale) variables ``keys`` that ``values`` holds, by name."""
    return {key_name(k): float(values.atDouble(k)) for k in keys if values.exists(k)}


def fill_skipped(problem: GraphProblem, kept_poses_est: FloatArray) -> FloatArray:
    """All K+1 poses: kept ones as estimated, skipped ones composed from the nearest kept pose with
    the odometry in between (forwards from the previous one or backwards from the next)."""
    K1 = problem.log.num_poses
    kept = problem.kept
    if len(kept) == K1:
        return kept_poses_est
    idx = np.arange(K1)
    j = np.clip(np.searchsorted(kept, idx), 1, len(kept) - 1)
    prev, nxt = kept[j - 1], kept[j]
    use_next = (nxt - idx) < (idx - prev)
    anchor_pos = np.where(use_next, j, j - 1)
    anchor_pos = np.where(np.isin(idx, kept), np.searchsorted(kept, idx), anchor_pos)
    anchor = kept[anchor_pos]
    return compose_from_anchor(kept_poses_est[anchor_pos], anchor, problem.dead_reckoning)


_SYMBOL = re.compile(r"\(Symbol: ([a-zA-Z]\d+)\)")


def gtsam_failure(exc: Exception, where: str) -> EstimatorError:
    """An :class:`EstimatorError` naming the variable GTSAM complained about."""
    text = str(exc)
    m = _SYMBOL.search(text)
    var = m.group(1) if m else "unknown variable"
    first = next((line for line in text.strip().splitlines() if line.strip()), type(exc).__name__)
    return EstimatorError(f"{where}: GTSAM failed near variable {var}: {first.strip()}")


class _QRMarginals:
    """``gtsam.Marginals.marginalCovariance`` by QR: the graph linearised and eliminated by QR
    into a Bayes tree, and each variable's marginal taken from it by QR too (the tree's own
    ``marginalCovariance`` eliminates the shortcuts by Cholesky, and fails where
    ``gtsam.Marginals`` did)."""

    def __init__(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        gfg = graph.linearize(values)
        order = gtsam.Ordering.ColamdGaussianFactorGraph(gfg)
        self.tree = gfg.eliminateMultifrontal(order, gtsam.EliminateQR)

    def marginalCovariance(self, key: int) -> FloatArray:  # gtsam.Marginals' name
        info = self.tree.marginalFactor(key, gtsam.EliminateQR).information()
        return np.asarray(np.linalg.inv(info), dtype=float)


def marginal_covariances(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    problem: GraphProblem,
    which: Covariances,
    stride: int = 1,
    factorization: Literal["auto", "cholesky", "qr"] = "auto",
) -> tuple[FloatArray | None, dict[int, FloatArray], str | None]:
    """World-frame pose covariances ``(K+1, 3, 3)`` (NaN where not computed), landmark ones, and
    the elimination that gave them (``None`` with ``which="none"``).

    ``factorization``: ``cholesky`` (``gtsam.Marginals``), ``qr`` (the graph linearised at
    ``values`` and eliminated by QR into a Bayes tree, whose marginals are the same to round-off:
    tested), or ``auto``, Cholesky and QR where Cholesky fails (an iSAM2 run that needed QR can
    reach a final graph whose information matrix Cholesky cannot factor: Victoria Park
    undecimated, near a landmark).
    """
    if which == "none":
        return None, {}, None

    def read(marg: Any) -> tuple[FloatArray | None, dict[int, FloatArray]]:
        lm_cov: dict[int, FloatArray] = {}
        if which in ("landmarks", "all"):
            for lid in problem.landmark_ids:
                if not values.exists(L(lid)):  # never entered (incremental start)
                    continue
                lm_cov[lid] = np.asarray(marg.marginalCovariance(L(lid)))
        pose_cov = None
        if which in ("poses", "all"):
            pose_cov = np.full((problem.log.num_poses, 3, 3), np.nan)
            kept = problem.kept
            sel = kept[:: max(int(stride), 1)]
            if sel[-1] != kept[-1]:
                sel = np.append(sel, kept[-1])
            body = np.stack([np.asarray(marg.marginalCovariance(X(int(k)))) for k in sel])
            theta = np.array([values.atPose2(X(int(k))).theta() for k in sel])
            pose_cov[sel] = body_to_world(body, theta)
        return pose_cov, lm_cov

    where = f"{problem.log.name}: marginals"
    if factorization != "qr":  # GTSAM eliminates lazily: a failure can come from any read
        try:
            return (*read(gtsam.Marginals(graph, values)), "cholesky")
        except RuntimeError as exc:
            if factorization != "auto":
                raise gtsam_failure(exc, where) from None
    try:
        return (*read(_QRMarginals(graph, values)), "qr")
    except RuntimeError as exc:
        raise gtsam_failure(exc, f"{where} (QR)") from None


def total_error(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> float:
    """``Σ ½‖e‖²_Σ`` (robust-weighted where kernels are set), GTSAM's ``graph.error``."""
    return float(graph.error(values))


def estimate_params(config: Any, problem: GraphProblem, extra: dict[str, Any]) -> dict[str, Any]:
    params: dict[str, Any] = dataclasses.asdict(config)
    params.update(
        {
            "num_pose_variables": len(problem.kept),
            "num_measurement_factors": len(problem.rows),
            "landmarks": problem.landmark_ids,
            "observability": problem.report.as_params(),
            "range_time_attachment": "nearest pose (Measurements.time keeps the true time)",
        }
    )
    params.update(extra)
    return params


@dataclass(frozen=True)
class Solved:
    """What the values of a solve give its Estimate (:func:`read_solution`)."""

    poses: FloatArray  # (K+1, 3): the kept poses, the skipped ones composed in between
    pose_covariances: FloatArray | None  # (K+1, 3, 3) world frame, NaN where not computed
    landmarks: dict[int, FloatArray]
    landmark_covariances: dict[int, FloatArray]
    biases: dict[str, float]  # the range-bias (or scale) variables, by name
    marginals_factorization: str | None  # the elimination that gave the marginals
    marginals_seconds: float

    def estimate(
        self,
        times: FloatArray,
        method: str,
        step_seconds: FloatArray,
        params: dict[str, Any],
        online_poses: FloatArray | None = None,
        online_pose_covariances: FloatArray | None = None,
    ) -> Estimate:
        """The Estimate of this solution (``online_poses``: what was known when, if the method
        has it)."""
        return Estimate(
            times=times,
            poses=self.poses,
            method=method,
            pose_covariances=self.pose_covariances,
            landmarks=self.landmarks,
            landmark_covariances=self.landmark_covariances,
            online_poses=online_poses,
            online_pose_covariances=online_pose_covariances,
            step_seconds=step_seconds,
            params=params,
        )


def read_solution(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    problem: GraphProblem,
    which: Covariances,
    stride: int = 1,
    factorization: Literal["auto", "cholesky", "qr"] = "auto",
) -> Solved:
    """Every pose, the landmarks, the biases and the marginals ``which`` (every ``stride`` kept
    poses, by ``factorization``: :func:`marginal_covariances`) of a solve's ``values``."""
    poses = fill_skipped(problem, read_poses(values, problem.kept))
    t0 = time.perf_counter()
    pose_cov, lm_cov, used = marginal_covariances(
        graph, values, problem, which, stride, factorization
    )
    seconds = time.perf_counter() - t0
    return Solved(
        poses,
        pose_cov,
        read_landmarks(values, problem.landmark_ids),
        lm_cov,
        read_biases(values, problem.bias_keys),
        used,
        seconds,
    )

"""A simulated run on a recorded route: the recording's controls replayed through a landmark
map (:func:`simulate_replay`), with the simulator's three steps (truth from the commanded
controls, noisy recorded controls, noisy measurements of the visible landmarks; see
:mod:`slamkit.datasets.simulator`), and landmarks moved from one trajectory's frame onto
another's (:func:`reanchor_landmarks`, e.g. a SLAM map onto the dead reckoning of its controls).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.association import pass_index
from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray, wrap
from slamkit.models import BearingRangeSensor
from slamkit.types import Log, Measurements, Truth

__all__ = ["reanchor_landmarks", "simulate_replay"]


def simulate_replay(
    log: Log,
    landmarks: ArrayLike,
    rng: np.random.Generator,
    *,
    max_range: float,
    min_range: float = 0.0,
    fov: float = math.pi,
    detection_probability: float | Literal["match", "match-range"] = 1.0,
    range_bin: float = 2.0,
    outlier_fraction: float = 0.0,
    outlier_scale: float = 10.0,
    pass_offset_sigma: float = 0.0,
    pass_gap: float = 30.0,
    name: str | None = None,
    seed: int | None = None,
) -> Log:
    """A simulated run that replays a recorded ``log``'s controls through a landmark map.

    The same three steps as :func:`simulate`, with the route taken from the recording instead of
    a waypoint controller:

    1. **Truth**: the recorded controls ``log.controls``, taken as the commanded ones, integrated
       noise-free with the log's own motion model (``motion_model(log.motion)``) from
       ``log.initial_pose`` over ``log.dt`` — the recording's dead reckoning.
    2. **Recorded controls**: truth controls + ``N(0, Q)`` with ``Q = log.control_cov``.
    3. **Measurements** at the poses where ``log`` has measurements (the recording's sensor
       times), from ``pose ⊕ log.sensor_offset``, of every landmark with true range in
       ``[min_range, max_range]`` and ``|bearing| ≤ fov``, each kept with probability
       ``detection_probability``: a number; ``"match"``: the recording's number of rows over the
       number of visible landmark-pose pairs (capped at 1), so the replay has as many rows as
       the recording on average; ``"match-range"``: the same per range bin of width
       ``range_bin`` [m], so the replay's ranges follow the recording's histogram (a detector
       that misses distant trunks more often). Range and bearing get ``N(0, R)`` noise with
       ``R = log.meas_cov`` (one 2 × 2 R; a per-row R is rejected). Rows carry the true
       landmark ids (a filter with unknown association ignores them). No clutter. With
       ``outlier_fraction > 0`` the noise is a contaminated Gaussian: each row, with that
       probability, has its ``N(0, R)`` error multiplied by ``outlier_scale`` (heavy tails, as
       a detector's occasional bad trunk centre; ``meta['outlier_rows']`` counts them). With
       ``pass_offset_sigma > 0`` each landmark is measured, on each *pass* (its rows split where
       consecutive ones are more than ``pass_gap`` s apart), at its position plus an offset
       ``N(0, pass_offset_sigma² I)`` [m] drawn for that pass: errors that persist for a pass
       and differ between passes (as a trunk's detected centre moving with the side it is seen
       from); ``meta['passes']`` counts the passes.

    Randomness from ``rng`` only, in this order: control noise ``(K, c)``, detection draws,
    measurement noise, then (only when ``outlier_fraction > 0``) the outlier draws and (only
    when ``pass_offset_sigma > 0``) the pass offsets — a seed gives bit-identical logs, and the
    same log as before these options without them.

    Returns
    -------
    Log
        ``control_cov``/``meas_cov`` = the recording's (the true simulation noise),
        ``truth`` = the true poses and the landmarks by id, ``meta`` what was replayed.
    """
    from slamkit.models.motion import motion_model

    where = f"simulate_replay({log.name!r})"
    lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    if not np.isfinite(lm).all():
        raise DatasetError(f"{where}: landmarks must be finite")
    if not (max_range > min_range >= 0) or not (0 < fov <= math.pi):
        raise DatasetError(
            f"{where}: need max_range > min_range ≥ 0 and 0 < fov ≤ π, got "
            f"{max_range!r}, {min_range!r}, {fov!r}"
        )
    if detection_probability not in ("match", "match-range") and not (
        0.0 < float(detection_probability) <= 1.0
    ):
        raise DatasetError(
            f"{where}: detection_probability must be in (0, 1], got {detection_probability!r}"
        )
    R = np.asarray(log.meas_cov, dtype=float)
    if R.shape != (2, 2):
        raise DatasetError(f"{where}: needs one (2, 2) meas_cov, got shape {R.shape}")
    Q = np.asarray(log.control_cov, dtype=float)
    model = motion_model(log.motion)
    commanded = np.asarray(log.controls, dtype=float)
    poses = model.integrate(log.initial_pose, commanded, log.dt)
    K, c = commanded.shape
    L = np.linalg.cholesky(Q)  # (c, c) or (K, c, c)
    normal = rng.standard_normal((K, c))
    noise = normal @ L.T if Q.ndim == 2 else np.einsum("kij,kj->ki", L, normal)
    controls = commanded + noise

    idx = np.unique(log.measurements.pose_index)
    sensor = BearingRangeSensor(log.sensor_offset)
    parts = []
    chunk = max(1, 1_000_000 // max(len(lm), 1))
    for lo in range(0, len(idx) if len(lm) else 0, chunk):
        z = sensor.h(poses[idx[lo : lo + chunk]][:, None, :], lm[None, :, :])  # (T, L, 2)
        visible = (z[..., 0] <= max_range) & (z[..., 0] >= min_range) & (np.abs(z[..., 1]) <= fov)
        t_c, l_c = np.nonzero(visible)  # sorted by pose, then landmark id
        parts.append((idx[lo + t_c], l_c, z[t_c, l_c, 0], z[t_c, l_c, 1]))
    if parts:
        p_i, l_i, r, b = (np.concatenate(a) for a in zip(*parts, strict=True))
    else:
        p_i = l_i = np.zeros(0, np.int64)
        r = b = np.zeros(0)
    visible_rows = len(r)
    if detection_probability == "match-range":  # per range bin: recorded rows / visible pairs
        if not range_bin > 0:
            raise DatasetError(f"{where}: range_bin must be positive, got {range_bin!r}")
        edges = np.arange(0.0, max_range + range_bin, range_bin)
        rec = np.histogram(log.measurements.range, edges)[0]
        vis = np.histogram(r, edges)[0]
        p_bin = np.minimum(1.0, rec / np.maximum(vis, 1))
        p_row = p_bin[np.clip(np.searchsorted(edges, r, side="right") - 1, 0, len(p_bin) - 1)]
        p_d = float(p_row.mean()) if len(p_row) else 0.0
    else:
        p_d = (
            min(1.0, len(log.measurements) / max(visible_rows, 1))
            if detection_probability == "match"
            else float(detection_probability)
        )
        p_row = np.full(len(r), p_d)
    keep = rng.random(len(r)) < p_row
    p_i, l_i, r, b = p_i[keep], l_i[keep], r[keep], b[keep]
    if not (pass_offset_sigma >= 0 and pass_gap > 0):
        raise DatasetError(
            f"{where}: need pass_offset_sigma ≥ 0 and pass_gap > 0, got "
            f"{pass_offset_sigma!r}, {pass_gap!r}"
        )
    if not (0.0 <= outlier_fraction < 1.0 and outlier_scale > 0):
        raise DatasetError(
            f"{where}: need 0 ≤ outlier_fraction < 1 and outlier_scale > 0, got "
            f"{outlier_fraction!r}, {outlier_scale!r}"
        )
    e = rng.standard_normal((len(r), 2)) @ np.linalg.cholesky(R).T
    outliers = np.zeros(len(r), bool)
    if outlier_fraction > 0:
        outliers = rng.random(len(r)) < outlier_fraction
        e[outliers] *= outlier_scale
    n_passes = 0
    if pass_offset_sigma > 0 and len(r):
        pass_of, n_passes = pass_index(l_i, log.times[p_i], pass_gap)
        offset = pass_offset_sigma * rng.standard_normal((n_passes, 2))
        z = sensor.h(poses[p_i], lm[l_i] + offset[pass_of])  # the pass's centre, seen from there
        r, b = z[:, 0], z[:, 1]
    r, b = r + e[:, 0], wrap(b + e[:, 1])
    ok = r >= 0
    p_i, l_i, r, b, outliers = p_i[ok], l_i[ok], r[ok], b[ok], outliers[ok]
    label = name or f"{log.name}-replay"
    meas = Measurements(
        p_i.astype(np.int64), l_i.astype(np.int64), r, b, log.times[p_i], source=label
    )
    meta: dict[str, Any] = {
        "source": f"simulated: replay of {log.name!r} controls through {len(lm)} landmarks",
        "replayed": log.name,
        "seed": seed,
        "controls": "recorded controls of the replayed log (= truth) + N(0, control_cov)",
        "max_range": max_range,
        "min_range": min_range,
        "fov_half_angle": fov,
        "detection_probability": p_d,  # mean over the visible pairs
        "detection_rule": str(detection_probability),
        "visible_rows": visible_rows,
        "observation_poses": len(idx),
        "num_landmarks": len(lm),
        "dropped_negative_ranges": int((~ok).sum()),
        "clutter": "none",
        "outlier_fraction": outlier_fraction,
        "outlier_scale": outlier_scale,
        "outlier_rows": int(outliers.sum()),
        "pass_offset_sigma": pass_offset_sigma,
        "pass_gap": pass_gap,
        "passes": n_passes,
    }
    return Log(
        name=label,
        times=log.times,
        controls=controls,
        motion=log.motion,
        control_cov=Q,
        measurements=meas,
        meas_cov=R,
        initial_pose=np.asarray(log.initial_pose),
        initial_cov=np.asarray(log.initial_cov),
        sensor_offset=np.asarray(log.sensor_offset),
        truth=Truth(log.times, poses, {i: p for i, p in enumerate(lm)}, source=label),
        meta=meta,
    )


def reanchor_landmarks(
    landmarks: ArrayLike, from_poses: ArrayLike, to_poses: ArrayLike, stride: int = 1
) -> FloatArray:
    """Move landmarks from one trajectory's frame onto another's, each by its nearest pose.

    Landmark ``m`` is expressed in the frame of the pose ``k`` of ``from_poses`` nearest to it
    (positions only; every ``stride``-th pose searched) and placed at the same body-frame
    offset from ``to_poses[k]``: ``m' = t'_k + R(θ'_k) R(θ_k)ᵀ (m − t_k)``. With ``from_poses``
    a SLAM estimate and ``to_poses`` the dead reckoning of the same controls, the landmarks sit
    where the dead-reckoned vehicle passes them as the estimated one did.

    Returns
    -------
    (L, 2) array
    """
    lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    a = np.asarray(from_poses, dtype=float)[::stride]
    b = np.asarray(to_poses, dtype=float)[::stride]
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3 or len(a) == 0:
        raise DatasetError(
            f"reanchor_landmarks: need two (K, 3) trajectories of one length, got "
            f"{np.shape(from_poses)} and {np.shape(to_poses)}"
        )
    k = np.empty(len(lm), dtype=np.int64)
    chunk = max(1, 2_000_000 // len(a))
    for lo in range(0, len(lm), chunk):  # bound the (L, K) distance array
        d = lm[lo : lo + chunk, None, :] - a[None, :, :2]
        k[lo : lo + chunk] = np.argmin((d**2).sum(-1), axis=1)
    ca, sa = np.cos(a[k, 2]), np.sin(a[k, 2])
    dx, dy = lm[:, 0] - a[k, 0], lm[:, 1] - a[k, 1]
    lx, ly = ca * dx + sa * dy, -sa * dx + ca * dy  # R(θ_k)ᵀ (m − t_k)
    cb, sb = np.cos(b[k, 2]), np.sin(b[k, 2])
    return np.column_stack([b[k, 0] + cb * lx - sb * ly, b[k, 1] + sb * lx + cb * ly])

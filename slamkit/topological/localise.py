"""Localisation on a trained topological map: online decoding, the dual HMM, odometry correction.

- **Online decoding** (the filter): at step t, the state estimate uses symbols up to t only —
  either the forward algorithm's most probable state ``argmax_i α_t(i)`` from a uniform π (the
  kidnapped robot, Fuentes et al. §5.2: "no initial conditions information is used"), or the last
  state of a Viterbi path over a buffer of the last M symbols (Fuentes et al. §4.3, "the Viterbi
  buffer").
- **Smoothing**: one Viterbi path over the whole run (Fuentes et al. §4.3).
- **Dual HMM** (Fuentes et al. §4.2.1, §5.2): the k-means and affinity-propagation HMMs decode
  independently; an estimate is *trusted* where they agree.
- **Odometry correction** (Fuentes et al. §4.4, §5.5): wheel odometry is reset to the mean crossing
  pose of ``i → j`` (the "transition point") when a trusted transition ``i → j`` is decoded (both
  HMMs agree at t−1 and at t, on different states, and the crossing was seen in training); between
  resets the odometry increments are applied to the last reset. Before the first reset the
  estimate is the centroid of the decoded state (the "quantisation error" of the first kidnapped
  estimates, Fuentes et al. §5.5).
- **Model selection** (Fuentes et al. §3.1): the forward log likelihood of each HMM on a window.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import EstimatorError
from slamkit.geometry import between, compose
from slamkit.models import motion_model
from slamkit.topological.hmm import HMM, forward, viterbi
from slamkit.topological.training import TopologicalModel
from slamkit.types import Log

__all__ = [
    "Decoder",
    "Localisation",
    "correct_odometry",
    "decode_online",
    "localise",
    "select_model",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Decoder = Literal["forward", "viterbi-buffer"]


def decode_online(
    hmm: HMM, obs: ArrayLike, decoder: Decoder = "forward", buffer: int = 20
) -> IntArray:
    """The online state estimate at every step from the symbols up to it (uniform π at t = 0)."""
    o = hmm.check_obs(obs)
    if decoder == "forward":
        log_alpha, _ = forward(hmm, o)  # α_t uses o_1..o_t only
        return np.argmax(log_alpha, axis=1).astype(np.int64)
    if decoder != "viterbi-buffer":
        raise EstimatorError(f"unknown decoder {decoder!r}; use 'forward' or 'viterbi-buffer'")
    if buffer < 1:
        raise EstimatorError(f"Viterbi buffer must be ≥ 1, got {buffer}")
    out = np.empty(len(o), dtype=np.int64)
    for t in range(len(o)):  # one Viterbi over the last `buffer` symbols per step
        path, _ = viterbi(hmm, o[max(0, t - buffer + 1) : t + 1])
        out[t] = path[-1]
    return out


def select_model(hmms: Sequence[HMM], obs: Sequence[ArrayLike]) -> tuple[int, FloatArray]:
    """Index of the HMM with the largest forward log likelihood of its own symbols, and the
    log likelihoods (Fuentes et al. §3.1: "used as a metric to decide which model to use")."""
    ll = np.array([forward(h, o)[1] for h, o in zip(hmms, obs, strict=True)])
    return int(np.argmax(ll)), ll


def correct_odometry(
    log: Log,
    states: ArrayLike,
    trusted: ArrayLike,
    model: TopologicalModel,
    *,
    min_crossings: int = 1,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Poses (K+1, 3) from wheel odometry reset at trusted transitions (Fuentes et al. §4.4).

    Returns the poses and a mask of the steps at which a reset happened.
    """
    s = np.asarray(states, dtype=np.int64)
    ok = np.asarray(trusted, dtype=bool)
    n = log.num_poses
    if s.shape != (n,) or ok.shape != (n,):
        raise EstimatorError(f"{log.name}: states and trusted must have {n} entries")
    odo = motion_model(log.motion).integrate(log.initial_pose, log.controls, log.dt)
    rel = between(odo[:-1], odo[1:])  # odometry increments, independent of the start
    tp = model.tpoints
    reset = np.zeros(n, dtype=bool)
    poses = np.empty((n, 3))
    anchored = False
    poses[0] = model.centroids[s[0]]
    for k in range(1, n):  # recursion in time
        i, j = s[k - 1], s[k]
        if ok[k] and ok[k - 1] and i != j and model.tp_counts[i, j] >= min_crossings:
            poses[k] = tp[i, j]
            reset[k] = anchored = True
        elif anchored:
            poses[k] = compose(poses[k - 1], rel[k - 1])
        else:
            poses[k] = model.centroids[j]
    return poses, reset


@dataclass(frozen=True, eq=False)
class Localisation:
    """Per-HMM online and smoothed states, the trusted masks, and the corrected poses."""

    online_states: tuple[IntArray, ...]
    smoothed_states: tuple[IntArray, ...]
    online_trusted: NDArray[np.bool_]
    smoothed_trusted: NDArray[np.bool_]
    online_poses: FloatArray
    smoothed_poses: FloatArray
    online_resets: NDArray[np.bool_]
    smoothed_resets: NDArray[np.bool_]
    step_seconds: FloatArray


def localise(
    log: Log,
    scans: ArrayLike,
    model: TopologicalModel,
    *,
    n_hmms: int = 2,
    decoder: Decoder = "forward",
    buffer: int = 20,
) -> Localisation:
    """Localise a run on ``model`` from its scans (K+1, B) and odometry, with no initial state.

    ``n_hmms = 1`` uses the first HMM alone (every estimate trusted); ``2`` the dual HMM.
    """
    import time

    if not 1 <= n_hmms <= len(model.hmms):
        raise EstimatorError(f"need 1 ≤ n_hmms ≤ {len(model.hmms)}, got {n_hmms}")
    t0 = time.perf_counter()
    symbols = model.encode(scans)[:n_hmms]
    hmms = model.hmms[:n_hmms]
    online = tuple(decode_online(h, o, decoder, buffer) for h, o in zip(hmms, symbols, strict=True))
    t_online = time.perf_counter() - t0
    smoothed = tuple(viterbi(h, o)[0] for h, o in zip(hmms, symbols, strict=True))

    def agree(paths: tuple[IntArray, ...]) -> NDArray[np.bool_]:
        return np.all([p == paths[0] for p in paths], axis=0)

    on_ok, sm_ok = agree(online), agree(smoothed)
    on_poses, on_reset = correct_odometry(log, online[0], on_ok, model)
    sm_poses, sm_reset = correct_odometry(log, smoothed[0], sm_ok, model)
    secs = np.full(log.num_steps, t_online / max(log.num_steps, 1))
    return Localisation(
        online, smoothed, on_ok, sm_ok, on_poses, sm_poses, on_reset, sm_reset, secs
    )

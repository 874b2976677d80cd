"""Real-data check: the ACFR Sydney Car Park laser scans quantised and localised by an HMM.

``data_set.mat`` holds 586 laser scans (361 beams over 180°, metres, 81.91 = no return) with
``TimeLaser``, and GPS positions (``GPSLat``/``GPSLon``, already local metres in this copy) with
``TimeGPS``. No heading is recorded, so the states are centroids of positions only
(``theta_scale = 0``). The GPS, linearly interpolated to the scan times, labels the scans.

The check (:func:`carpark_check`): train states, transitions, code books and emissions on the first
``train_share`` of the scans, then decode the rest online (forward algorithm, uniform π) and by
Viterbi, and score the decoded states against the states of the GPS positions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from slamkit.errors import DatasetError
from slamkit.topological.hmm import HMM, viterbi
from slamkit.topological.localise import decode_online
from slamkit.topological.quantise import QuantiserKind, fit_codebook
from slamkit.topological.training import (
    assign_states,
    emission_counts,
    fit_states,
    transition_counts,
)
from slamkit.types import FloatArray

__all__ = ["CarparkCheck", "carpark_check", "load_carpark_scans"]

NO_RETURN = 81.91


def load_carpark_scans(
    path: str | Path, clip: float = 30.0
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Scan times (T,), scans (T, 361) clipped at ``clip`` m (no return → ``clip``) and GPS
    positions (T, 2) interpolated at the scan times (scans outside the GPS span are dropped)."""
    from slamkit.datasets.matfile import read_mat

    path = Path(path)
    d = read_mat(path, ("Laser", "TimeLaser", "TimeGPS", "GPSLon", "GPSLat"))
    try:
        laser = np.asarray(d["Laser"], dtype=float)
        t = np.asarray(d["TimeLaser"], dtype=float).ravel()
        tg = np.asarray(d["TimeGPS"], dtype=float).ravel()
        gx = np.asarray(d["GPSLon"], dtype=float).ravel()
        gy = np.asarray(d["GPSLat"], dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: a Car Park field is not numeric ({exc})") from None
    if laser.shape[0] != len(t):
        raise DatasetError(f"{path}: Laser has {laser.shape[0]} rows but TimeLaser {len(t)}")
    keep = (t >= tg[0]) & (t <= tg[-1])
    scans = np.minimum(np.where(laser >= NO_RETURN - 1e-6, clip, laser), clip)[keep]
    xy = np.column_stack([np.interp(t[keep], tg, gx), np.interp(t[keep], tg, gy)])
    return t[keep], scans, xy


@dataclass(frozen=True)
class CarparkCheck:
    """Scores of :func:`carpark_check`: per-step state accuracy of the test part for each
    quantiser (online forward and Viterbi), the dual HMM's trusted share and precision, the
    chance level (share of the most frequent test state), and the sizes."""

    online_acc: dict[str, float]
    viterbi_acc: dict[str, float]
    dual_trusted: float
    dual_precision: float
    chance: float
    n_train: int
    n_test: int
    n_symbols: dict[str, int]


def carpark_check(
    path: str | Path,
    rng: np.random.Generator,
    *,
    n_states: int = 10,
    n_symbols: int = 12,
    train_share: float = 0.6,
    pseudocount: float = 0.1,
    floor: float = 1e-3,
    quantisers: tuple[QuantiserKind, ...] = ("kmeans", "affinity"),
) -> CarparkCheck:
    """Train on the first part of the Car Park run and localise the rest (see the module
    docstring). Draws from ``rng``: the state k-means, then each quantiser."""
    _, scans, xy = load_carpark_scans(path)
    poses = np.column_stack([xy, np.zeros(len(xy))])
    n_tr = int(train_share * len(scans))
    centroids = fit_states(poses[:n_tr], n_states, 0.0, rng)
    states = assign_states(poses, centroids, 0.0)
    counts = transition_counts([states[:n_tr]], n_states)
    c = counts + pseudocount * ((counts > 0) | np.eye(n_states, dtype=bool)) + floor
    A = c / c.sum(axis=1, keepdims=True)
    pi = np.full(n_states, 1.0 / n_states)
    online: dict[str, NDArray[np.int64]] = {}
    smoothed: dict[str, NDArray[np.int64]] = {}
    sizes: dict[str, int] = {}
    for q in quantisers:
        cb = fit_codebook(scans[:n_tr], q, n_symbols, rng, max_samples=n_tr)
        sym = cb.encode(scans)
        e = emission_counts([states[:n_tr]], [sym[:n_tr]], n_states, cb.n_symbols) + pseudocount
        hmm = HMM.from_probs(A, e / e.sum(axis=1, keepdims=True), pi)
        online[q] = decode_online(hmm, sym[n_tr:], "forward")
        smoothed[q] = viterbi(hmm, sym[n_tr:])[0]
        sizes[q] = cb.n_symbols
    truth = states[n_tr:]
    acc_on = {q: float((v == truth).mean()) for q, v in online.items()}
    acc_vi = {q: float((v == truth).mean()) for q, v in smoothed.items()}
    trusted = np.all([v == online[quantisers[0]] for v in online.values()], axis=0)
    prec = float((online[quantisers[0]] == truth)[trusted].mean()) if trusted.any() else 0.0
    chance = float(np.bincount(truth, minlength=n_states).max() / len(truth))
    return CarparkCheck(
        acc_on, acc_vi, float(trusted.mean()), prec, chance, n_tr, len(truth), sizes
    )

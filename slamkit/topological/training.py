"""Training a topological map and its (dual) HMM from exploration runs (seed 004 §3, §4.1, §5.2).

1. **States** (seed 004 §3.1: "each node or state is the centroid of the free region surrounding
   it; orientation is also accounted for with a scaling factor"): k-means on the labelled poses
   embedded as ``(x, y, s cos θ, s sin θ)`` (the heading enters through its unit vector scaled by
   ``theta_scale`` s [m], so headings near ±π are close); a centroid's heading is the angle of
   its mean unit vector.
2. **Transitions** (§4.1, ``â_ij = S_ij / S_i``): counts of consecutive state pairs along the
   labelled training sequences, plus ``pseudocount`` on every observed pair and on the diagonal,
   plus a uniform ``floor`` (so a wrongly decoded start can still recover), rows normalised.
3. **Transition points** (§4.4: "transitions happen in a normally distributed point ... this
   value is used as the correction value on trusted transitions"): the mean pose (circular mean
   heading) at which the training runs crossed from state i to state j.
4. **Code books** (§4.2.1): one per quantiser (k-means, affinity propagation) over the scans.
5. **Emissions**: ``b_j(k)`` = share of the training scans in state j encoded as symbol k, with
   ``pseudocount`` added to every symbol. One emission matrix per code book, all sharing the
   transition matrix — the dual HMM (§4.2.1 "Dual-HMM", §5.3).

Labels: seed 004 §5.2 labels the training scans with wheel odometry of short episodes that restart
at known places ("this serves as ground truth"). ``labels="truth"`` uses the simulator's true
poses for the training runs (the ideal of that episodic odometry); ``labels="odometry"`` integrates
each training run's recorded controls from its known start. The evaluation run never enters
training.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slamkit.errors import EstimatorError
from slamkit.models import motion_model
from slamkit.scanlog import ScanLog
from slamkit.topological.hmm import HMM, SufficientStats
from slamkit.topological.quantise import Codebook, QuantiserKind, fit_codebook, kmeans

__all__ = [
    "LabelSource",
    "TopologicalModel",
    "TrainingConfig",
    "add_states",
    "assign_states",
    "emission_counts",
    "fit_states",
    "labelled_poses",
    "mean_transition_points",
    "pose_features",
    "train",
    "transition_counts",
    "transition_points",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
LabelSource = Literal["truth", "odometry"]


@dataclass(frozen=True)
class TrainingConfig:
    """Options of :func:`train`.

    n_states : int
        Number of hidden states (pose centroids); seed 004 §3.1 calls it a scale hyperparameter.
    n_symbols : int
        Code-book size K of each quantiser.
    theta_scale : float
        Scale s [m] of the heading's unit vector in the state embedding.
    quantisers : tuple of {"kmeans", "affinity"}
        One emission matrix per quantiser; the first is the single HMM, the first two the dual.
    pseudocount : float
        Added to observed transitions, self-transitions and every emission count.
    floor : float
        Added to every transition count (any-to-any), relative to one observed transition.
    labels : {"truth", "odometry"}
        Pose labels of the training scans (see the module docstring).
    ap_max_samples : int
        Subsample size for affinity propagation.
    """

    n_states: int = 40
    n_symbols: int = 32
    theta_scale: float = 1.0
    quantisers: tuple[QuantiserKind, ...] = ("kmeans", "affinity")
    pseudocount: float = 0.1
    floor: float = 1e-3
    labels: LabelSource = "truth"
    ap_max_samples: int = 800


def pose_features(poses: ArrayLike, theta_scale: float) -> FloatArray:
    """``(x, y, s cos θ, s sin θ)`` (n, 4) of poses (n, 3)."""
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    return np.column_stack(
        [p[:, 0], p[:, 1], theta_scale * np.cos(p[:, 2]), theta_scale * np.sin(p[:, 2])]
    )


def _features_to_poses(f: FloatArray) -> FloatArray:
    return np.column_stack([f[:, 0], f[:, 1], np.arctan2(f[:, 3], f[:, 2])])


def fit_states(
    poses: ArrayLike, n_states: int, theta_scale: float, rng: np.random.Generator
) -> FloatArray:
    """State centroids (N, 3) by k-means on :func:`pose_features` (seed 004 §3.1)."""
    centres, _ = kmeans(pose_features(poses, theta_scale), n_states, rng)
    return _features_to_poses(centres)


def assign_states(poses: ArrayLike, centroids: ArrayLike, theta_scale: float) -> IntArray:
    """Index of the nearest centroid (in the embedding) of every pose."""
    from slamkit.topological.quantise import sq_distances

    f = pose_features(poses, theta_scale)
    c = pose_features(centroids, theta_scale)
    return np.argmin(sq_distances(f, c), axis=1).astype(np.int64)


def transition_counts(sequences: Sequence[ArrayLike], n_states: int) -> FloatArray:
    """Counts ``S_ij`` of ``i → j`` between consecutive entries (seed 004 §4.1)."""
    counts = np.zeros((n_states, n_states))
    for s in sequences:
        s = np.asarray(s, dtype=np.int64)
        np.add.at(counts, (s[:-1], s[1:]), 1.0)
    return counts


def emission_counts(
    states: Sequence[ArrayLike], symbols: Sequence[ArrayLike], n_states: int, n_symbols: int
) -> FloatArray:
    """Counts of symbol k seen in state j."""
    counts = np.zeros((n_states, n_symbols))
    for s, o in zip(states, symbols, strict=True):
        np.add.at(counts, (np.asarray(s, np.int64), np.asarray(o, np.int64)), 1.0)
    return counts


def transition_points(
    pose_seqs: Sequence[ArrayLike], state_seqs: Sequence[ArrayLike], n_states: int
) -> tuple[FloatArray, FloatArray]:
    """Sums of the ``i → j`` crossing poses as ``(x, y, cos θ, sin θ)`` (N, N, 4) and their
    counts (N, N). A crossing between poses t−1 (in i) and t (in j) is placed at their midpoint.
    :func:`mean_transition_points` turns the sums into poses."""
    sums = np.zeros((n_states, n_states, 4))
    counts = np.zeros((n_states, n_states))
    for p, s in zip(pose_seqs, state_seqs, strict=True):
        p = np.asarray(p, dtype=float)
        s = np.asarray(s, dtype=np.int64)
        t = np.flatnonzero(s[1:] != s[:-1]) + 1
        mid = 0.5 * (p[t - 1, :2] + p[t, :2])
        th = p[t - 1, 2] + 0.5 * np.angle(np.exp(1j * (p[t, 2] - p[t - 1, 2])))
        np.add.at(sums, (s[t - 1], s[t]), np.column_stack([mid, np.cos(th), np.sin(th)]))
        np.add.at(counts, (s[t - 1], s[t]), 1.0)
    return sums, counts


def mean_transition_points(sums: FloatArray, counts: FloatArray) -> FloatArray:
    """Mean crossing poses (N, N, 3) from :func:`transition_points`' sums; NaN where unseen."""
    with np.errstate(invalid="ignore", divide="ignore"):
        m = sums / counts[..., None]
    out = np.stack([m[..., 0], m[..., 1], np.arctan2(m[..., 3], m[..., 2])], axis=-1)
    out[counts == 0] = np.nan
    return out


@dataclass(frozen=True, eq=False)
class TopologicalModel:
    """A trained topological map and its HMMs.

    ``centroids`` (N, 3) the states' poses; ``hmms`` one per code book, all with the same
    ``log_A`` (the dual HMM shares one transition matrix, seed 004 §5.2) and uniform π;
    ``trans_counts`` (N, N) and ``emission_counts`` (per code book, (N, K)) the raw counts the
    matrices came from (kept for adding states); ``tp_sums`` (N, N, 4) / ``tp_counts`` (N, N)
    the transition-point sums (:func:`transition_points`); ``tpoints`` their means.
    """

    centroids: FloatArray
    theta_scale: float
    codebooks: tuple[Codebook, ...]
    hmms: tuple[HMM, ...]
    trans_counts: FloatArray
    emission_counts: tuple[FloatArray, ...]
    tp_sums: FloatArray
    tp_counts: FloatArray
    config: TrainingConfig = field(default_factory=TrainingConfig)

    @property
    def n_states(self) -> int:
        return len(self.centroids)

    @property
    def tpoints(self) -> FloatArray:
        """Mean pose of each ``i → j`` crossing (N, N, 3), NaN where never seen."""
        return mean_transition_points(self.tp_sums, self.tp_counts)

    def stats(self, q: int = 0) -> SufficientStats:
        """The smoothed counts HMM ``q`` was built from, as Baum-Welch sufficient statistics, so
        :func:`~slamkit.topological.hmm.m_step` of them gives the model back and
        :func:`~slamkit.topological.hmm.online_update` refines it from the training counts."""
        cfg = self.config
        n = self.n_states
        trans = self.trans_counts + cfg.pseudocount * (
            (self.trans_counts > 0) | np.eye(n, dtype=bool)
        )
        return SufficientStats(
            start=np.full(n, 1.0 / n),
            trans=trans + cfg.floor,
            obs=self.emission_counts[q] + cfg.pseudocount,
            loglik=float("nan"),
            n_steps=int(self.trans_counts.sum()),
        )

    def encode(self, scans: ArrayLike) -> tuple[IntArray, ...]:
        """Symbols of ``scans`` (T, B) in every code book."""
        return tuple(cb.encode(scans) for cb in self.codebooks)

    def states_of(self, poses: ArrayLike) -> IntArray:
        return assign_states(poses, self.centroids, self.theta_scale)


def _transition_matrix(counts: FloatArray, pseudocount: float, floor: float) -> FloatArray:
    c = counts + pseudocount * ((counts > 0) | np.eye(len(counts), dtype=bool)) + floor
    return c / c.sum(axis=1, keepdims=True)


def _emission_matrix(counts: FloatArray, pseudocount: float) -> FloatArray:
    c = counts + pseudocount
    return c / c.sum(axis=1, keepdims=True)


def labelled_poses(run: ScanLog, labels: LabelSource) -> FloatArray:
    """The pose labels of a training run: its truth, or its odometry from the known start."""
    log = run.log
    if labels == "truth":
        if log.truth is None:
            raise EstimatorError(f"{log.name}: labels='truth' needs a training run with truth")
        return np.asarray(log.truth.poses)
    if labels != "odometry":
        raise EstimatorError(f"unknown label source {labels!r}; use 'truth' or 'odometry'")
    return motion_model(log.motion).integrate(log.initial_pose, log.controls, log.dt)


def _build(
    centroids: FloatArray,
    codebooks: tuple[Codebook, ...],
    runs: Sequence[ScanLog],
    config: TrainingConfig,
    prior: TopologicalModel | None = None,
) -> TopologicalModel:
    n = len(centroids)
    poses = [labelled_poses(r, config.labels) for r in runs]
    states = [assign_states(p, centroids, config.theta_scale) for p in poses]
    symbols = [tuple(cb.encode(r.scans) for cb in codebooks) for r in runs]
    trans = transition_counts(states, n)
    emis = [
        emission_counts(states, [s[q] for s in symbols], n, cb.n_symbols)
        for q, cb in enumerate(codebooks)
    ]
    tp_sums, tp_counts = transition_points(poses, states, n)
    if prior is not None:  # keep the old counts; only add the new runs' (seed 004 §5.4)
        m = prior.n_states
        trans[:m, :m] += prior.trans_counts
        for q in range(len(emis)):
            emis[q][:m] += prior.emission_counts[q]
        tp_sums[:m, :m] += prior.tp_sums
        tp_counts[:m, :m] += prior.tp_counts
    A = _transition_matrix(trans, config.pseudocount, config.floor)
    pi = np.full(n, 1.0 / n)
    hmms = tuple(HMM.from_probs(A, _emission_matrix(e, config.pseudocount), pi) for e in emis)
    return TopologicalModel(
        centroids=centroids,
        theta_scale=config.theta_scale,
        codebooks=codebooks,
        hmms=hmms,
        trans_counts=trans,
        emission_counts=tuple(emis),
        tp_sums=tp_sums,
        tp_counts=tp_counts,
        config=config,
    )


def train(
    runs: Sequence[ScanLog], config: TrainingConfig, rng: np.random.Generator
) -> TopologicalModel:
    """Train states, transitions, code books and emissions from exploration runs.

    Draws from ``rng``: the state k-means, then each quantiser in ``config.quantisers`` order.
    """
    if not runs:
        raise EstimatorError("topological training: no training runs given")
    if not config.quantisers:
        raise EstimatorError("topological training: need at least one quantiser")
    poses = np.vstack([labelled_poses(r, config.labels) for r in runs])
    centroids = fit_states(poses, config.n_states, config.theta_scale, rng)
    scans = np.vstack([r.scans for r in runs])
    codebooks = tuple(
        fit_codebook(scans, q, config.n_symbols, rng, max_samples=config.ap_max_samples)
        for q in config.quantisers
    )
    return _build(centroids, codebooks, runs, config, None)


def add_states(
    model: TopologicalModel,
    runs: Sequence[ScanLog],
    n_new: int,
    rng: np.random.Generator,
    *,
    novelty: float | None = None,
) -> TopologicalModel:
    """Grow the map with ``n_new`` states for a newly explored area, keeping the old states,
    code books and counts (seed 004 §5.4: "new graphs (or states) can be added after an initial
    HMM was found ... there is no need to retrain the whole model").

    The new centroids are k-means centres of the new runs' poses that are farther than
    ``novelty`` (in the state embedding; default: twice the median distance of the new poses to
    their nearest old centroid among those already covered, i.e. within the old map) from every
    old centroid. The new runs' transitions and emissions are then *added* to the old counts; the
    old code books are reused unchanged.
    """
    from slamkit.topological.quantise import sq_distances

    cfg = model.config
    poses = np.vstack([labelled_poses(r, cfg.labels) for r in runs])
    f = pose_features(poses, model.theta_scale)
    d = np.sqrt(sq_distances(f, pose_features(model.centroids, model.theta_scale)).min(axis=1))
    if novelty is None:
        novelty = 2.0 * float(np.median(d[d <= np.quantile(d, 0.5)]))
    far = f[d > novelty]
    if len(far) < n_new:
        raise EstimatorError(
            f"add_states: only {len(far)} new poses lie farther than {novelty:.3g} from the old "
            f"states; cannot place {n_new} new states"
        )
    centres, _ = kmeans(far, n_new, rng)
    centroids = np.vstack([model.centroids, _features_to_poses(centres)])
    return _build(centroids, model.codebooks, runs, cfg, prior=model)

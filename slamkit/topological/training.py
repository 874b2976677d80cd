"""Training a topological map and its (dual) HMM from exploration runs (Fuentes, Savage &
Contreras, §3, §4.1, §5.2).

1. **States** (§3.1: "each node or state is the centroid of the free region surrounding it;
   orientation is also accounted for with a scaling factor"): k-means on the labelled poses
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
6. **Baum-Welch** (``fit="baum-welch"``, §4.1: the counts "serve as an initial estimation"):
   EM from the counted model on the training runs, each step observed through its symbols in
   every code book (all sharing A) and its labelled pose, whose spread grows with the
   dead-reckoning variance since the run's known start (:func:`fit_baum_welch`); the smoothing
   of steps 2 and 5 is the Dirichlet prior (MAP-EM). EM re-estimates A, the B's and the
   centroids, then the transition points are re-taken.
7. **Online refinement** (:func:`refine_online`, §4.1, §5.4): the model re-estimated as new runs
   arrive, from their symbols alone (no pose labels): stepwise EM on running statistics.

Labels: Fuentes et al. (§4.1, §5.2) label the training scans with the wheel odometry of short
episodes that restart at known places ("this serves as ground truth"). ``labels="odometry"``
does that: each training run is one episode, its recorded controls integrated from its known
start pose (``log.initial_pose``), so nothing but what a robot records is used.
``labels="truth"`` uses the simulator's true poses instead (the ideal of that odometry, only
available in simulation). The evaluation run never enters training.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.models import motion_model
from slamkit.scanlog import ScanLog
from slamkit.topological.hmm import (
    HMM,
    DirichletPrior,
    SharedStats,
    SufficientStats,
    emission_logs,
    scaled_forward_backward,
    shared_m_step,
    shared_stats_of,
)
from slamkit.topological.quantise import Codebook, QuantiserKind, fit_codebook, kmeans
from slamkit.types import FloatArray, IntArray

__all__ = [
    "FitKind",
    "LabelSource",
    "TopologicalModel",
    "TrainingConfig",
    "add_states",
    "assign_states",
    "emission_counts",
    "fit_baum_welch",
    "fit_states",
    "labelled_poses",
    "mean_transition_points",
    "pose_features",
    "pose_log_likelihood",
    "refine_online",
    "train",
    "transition_counts",
    "transition_points",
]

LabelSource = Literal["truth", "odometry"]
FitKind = Literal["counts", "baum-welch"]


@dataclass(frozen=True)
class TrainingConfig:
    """Options of :func:`train`.

    n_states : int
        Number of hidden states (pose centroids); Fuentes et al. §3.1 call it a scale
        hyperparameter.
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
    fit : {"counts", "baum-welch"}
        A and B from the labelled counts, or Baum-Welch started from them.
    n_iter, tol : int, float
        Baum-Welch's iteration cap and its tolerance on the objective's rise per time step.
    pose_sigma : float
        Standard deviation [m] of a labelled pose about its state's centre in Baum-Welch
        (:func:`fit_baum_welch`).
    """

    n_states: int = 40
    n_symbols: int = 32
    theta_scale: float = 1.0
    quantisers: tuple[QuantiserKind, ...] = ("kmeans", "affinity")
    pseudocount: float = 0.1
    floor: float = 1e-3
    labels: LabelSource = "truth"
    ap_max_samples: int = 800
    fit: FitKind = "counts"
    n_iter: int = 100
    tol: float = 1e-5
    pose_sigma: float = 0.25

    def __post_init__(self) -> None:
        from slamkit.validation import check_bounds

        if self.fit not in ("counts", "baum-welch"):
            raise EstimatorError(f"unknown fit {self.fit!r}; use 'counts' or 'baum-welch'")
        if self.labels not in ("truth", "odometry"):
            raise EstimatorError(f"unknown label source {self.labels!r}; use 'truth' or 'odometry'")
        check_bounds(
            self,
            {
                "n_states": "count",
                "n_symbols": "count",
                "theta_scale": "nonnegative",
                "pseudocount": "nonnegative",
                "floor": "nonnegative",
                "ap_max_samples": "count",
                "n_iter": "count",
                "tol": "nonnegative",
                "pose_sigma": "sigma",
            },
        )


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
    """State centroids (N, 3) by k-means on :func:`pose_features` (Fuentes et al. §3.1)."""
    centres, _ = kmeans(pose_features(poses, theta_scale), n_states, rng)
    return _features_to_poses(centres)


def assign_states(poses: ArrayLike, centroids: ArrayLike, theta_scale: float) -> IntArray:
    """Index of the nearest centroid (in the embedding) of every pose."""
    from slamkit.topological.quantise import sq_distances

    f = pose_features(poses, theta_scale)
    c = pose_features(centroids, theta_scale)
    return np.argmin(sq_distances(f, c), axis=1).astype(np.int64)


def transition_counts(sequences: Sequence[ArrayLike], n_states: int) -> FloatArray:
    """Counts ``S_ij`` of ``i → j`` between consecutive entries (Fuentes et al. §4.1)."""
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
    ``log_A`` (the dual HMM shares one transition matrix, Fuentes et al. §5.2) and uniform π;
    ``trans_counts`` (N, N) and ``emission_counts`` (per code book, (N, K)) the counts the
    matrices came from (labelled counts, or Baum-Welch's expected counts), and ``prior`` the
    smoothing added to them (``A ∝ trans_counts + prior.trans``, ``B_q ∝ emission_counts[q] +
    prior.obs[q]``); ``tp_sums`` (N, N, 4) / ``tp_counts`` (N, N) the transition-point sums
    (:func:`transition_points`); ``tpoints`` their means.
    """

    centroids: FloatArray
    theta_scale: float
    codebooks: tuple[Codebook, ...]
    hmms: tuple[HMM, ...]
    trans_counts: FloatArray
    emission_counts: tuple[FloatArray, ...]
    tp_sums: FloatArray
    tp_counts: FloatArray
    prior: DirichletPrior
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
        n = self.n_states
        return SufficientStats(
            start=np.full(n, 1.0 / n),
            trans=self.trans_counts + self.prior.trans,
            obs=self.emission_counts[q] + self.prior.obs[q],
            loglik=float("nan"),
            n_steps=round(float(self.trans_counts.sum())),
        )

    def shared_stats(self) -> SharedStats:
        """The counts of all code books (without the prior) as running statistics of
        :func:`refine_online`."""
        n = self.n_states
        steps = round(float(self.trans_counts.sum()))
        return SharedStats(
            np.full(n, 1.0 / n), self.trans_counts, self.emission_counts, float("nan"), steps
        )

    def encode(self, scans: ArrayLike) -> tuple[IntArray, ...]:
        """Symbols of ``scans`` (T, B) in every code book."""
        return tuple(cb.encode(scans) for cb in self.codebooks)

    def states_of(self, poses: ArrayLike) -> IntArray:
        return assign_states(poses, self.centroids, self.theta_scale)


def _normalised(counts: FloatArray) -> FloatArray:
    return counts / counts.sum(axis=1, keepdims=True)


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
    pattern = (trans > 0) | np.eye(n, dtype=bool)  # pairs that get the pseudocount
    if prior is not None:  # keep the old counts; only add the new runs' (Fuentes et al. §5.4)
        m = prior.n_states
        pattern[:m, :m] |= prior.prior.trans > prior.config.floor
        trans[:m, :m] += prior.trans_counts
        for q in range(len(emis)):
            emis[q][:m] += prior.emission_counts[q]
        tp_sums[:m, :m] += prior.tp_sums
        tp_counts[:m, :m] += prior.tp_counts
    smoothing = DirichletPrior(
        config.pseudocount * pattern + config.floor,
        tuple(np.full(e.shape, float(config.pseudocount)) for e in emis),
    )
    A = _normalised(trans + config.pseudocount * pattern + config.floor)
    pi = np.full(n, 1.0 / n)
    hmms = tuple(HMM.from_probs(A, _normalised(e + config.pseudocount), pi) for e in emis)
    return TopologicalModel(
        centroids=centroids,
        theta_scale=config.theta_scale,
        codebooks=codebooks,
        hmms=hmms,
        trans_counts=trans,
        emission_counts=tuple(emis),
        tp_sums=tp_sums,
        tp_counts=tp_counts,
        prior=smoothing,
        config=config,
    )


def _with_counts(
    model: TopologicalModel, hmms: tuple[HMM, ...], stats: SharedStats
) -> TopologicalModel:
    """``model`` with new HMMs and the expected counts they were re-estimated from."""
    return replace(model, hmms=hmms, trans_counts=stats.trans, emission_counts=stats.obs)


def pose_log_likelihood(
    features: FloatArray, centres: FloatArray, variance: ArrayLike
) -> FloatArray:
    """``log N(f_t; c_j, v_t I)`` (T, N) of the 4-D embedded poses ``features`` (T, 4) about
    the centres (N, 4), ``variance`` v_t (T,) or scalar: the labelled pose of a training step
    as an observation of its state (:func:`fit_baum_welch`)."""
    from slamkit.topological.quantise import sq_distances

    v = np.broadcast_to(np.asarray(variance, dtype=float), (len(features),))[:, None]
    return -0.5 * sq_distances(features, centres) / v - 2.0 * np.log(v)


def odometry_variance(run: ScanLog) -> FloatArray:
    """Position variance [m²] (K+1,) of dead reckoning from the run's known start: the mean of
    the x and y variances of ``P_{k+1} = F P_k Fᵀ + G Q Gᵀ`` (``Q = log.control_cov``) along the
    odometry (zero at the start)."""
    log = run.log
    model = motion_model(log.motion)
    poses = model.integrate(log.initial_pose, log.controls, log.dt)
    F, G = model.jacobians(poses[:-1], log.controls, log.dt)
    GQG = G @ np.asarray(log.control_cov, dtype=float) @ np.swapaxes(G, -1, -2)
    P = np.zeros((3, 3))
    out = np.zeros(len(poses))
    for k in range(len(F)):  # recursion in time
        P = F[k] @ P @ F[k].T + GQG[k]
        out[k + 1] = 0.5 * (P[0, 0] + P[1, 1])
    return out


def _label_variance(run: ScanLog, cfg: TrainingConfig) -> FloatArray:
    """``σ² + `` the dead-reckoning variance of odometry labels (zero for truth), (K+1,)."""
    n = run.log.num_poses
    return cfg.pose_sigma**2 + (odometry_variance(run) if cfg.labels == "odometry" else np.zeros(n))


def fit_baum_welch(model: TopologicalModel, runs: Sequence[ScanLog]) -> TopologicalModel:
    """Baum-Welch on the labelled training runs, from the counted ``model`` (Fuentes et al.
    §4.1: the training set pairs each scan with "an odometry-based pose vector or hidden state";
    the counts "serve as an initial estimation").

    A training step's observation is its symbol in every code book *and* its labelled pose:
    ``b_j(o_t, x_t) = Π_q b^q_j(o^q_t) · N(f(x_t); c_j, σ² I)``, f the state embedding
    (:func:`pose_features`), c_j state j's centre there, ``σ = config.pose_sigma`` [m]. EM then
    re-estimates A and every B (with ``model.prior``, MAP-EM) and the centres (the γ / v_t
    weighted means of the labelled poses, the heading part put back on its circle: the
    Gaussian M-step on the states' poses), and stops when the objective
    (log likelihood plus the prior's log density) rises by less than ``config.tol`` per step,
    or after ``config.n_iter`` iterations. As σ → 0 the posteriors become the nearest-centroid
    labels and EM becomes counting (hard EM: the counts at those labels, the centres the means
    of their poses, alternately, as k-means); as σ grows the pose labels weigh less and
    the fit approaches plain Baum-Welch on the symbols, which is free to give a state a
    meaning other than its place. π stays uniform; the transition points are re-taken at the
    crossings of the fitted model's most probable states (argmax γ) along the labelled poses.
    ``trans_counts`` / ``emission_counts`` become the expected counts.
    """
    cfg = model.config
    symbols = [model.encode(r.scans) for r in runs]
    poses = [labelled_poses(r, cfg.labels) for r in runs]
    feats = [pose_features(p, cfg.theta_scale) for p in poses]
    var = [_label_variance(r, cfg) for r in runs]
    centres = pose_features(model.centroids, cfg.theta_scale)
    hmms = model.hmms
    last = -np.inf
    for _ in range(cfg.n_iter):
        log_b = [
            emission_logs(hmms, s) + pose_log_likelihood(f, centres, v)
            for s, f, v in zip(symbols, feats, var, strict=True)
        ]
        post = scaled_forward_backward(hmms[0].log_A, hmms[0].log_pi, log_b)
        stats = shared_stats_of(hmms, symbols, post)
        objective = stats.loglik + model.prior.log_density(hmms)
        if objective - last < cfg.tol * stats.n_steps:
            break
        last, fit_stats = objective, stats
        hmms = shared_m_step(hmms, stats, model.prior, update="te")
        # centres: the γ / v_t-weighted means of the labelled poses (the Gaussian M-step)
        w = np.vstack(
            [
                post.gamma[e, : len(f)] / v[:, None]
                for e, (f, v) in enumerate(zip(feats, var, strict=True))
            ]
        )  # (ΣT, N)
        mass = w.sum(axis=0)
        new = (w.T @ np.vstack(feats)) / np.where(mass > 0, mass, 1.0)[:, None]
        # a state is a pose: its heading part back onto the circle of radius theta_scale
        centres = pose_features(
            _features_to_poses(np.where(mass[:, None] > 0, new, centres)), cfg.theta_scale
        )
    states = [np.argmax(post.gamma[e, : len(p)], axis=1) for e, p in enumerate(poses)]
    tp_sums, tp_counts = transition_points(poses, states, model.n_states)
    fitted = replace(
        model, centroids=_features_to_poses(centres), tp_sums=tp_sums, tp_counts=tp_counts
    )
    return _with_counts(fitted, hmms, fit_stats)  # the counts hmms were estimated from


def refine_online(
    model: TopologicalModel,
    runs: Sequence[ScanLog],
    *,
    memory: float = float("inf"),
) -> TopologicalModel:
    """Re-estimate A and every B as new episodes arrive (Fuentes et al. §4.1: "a mini-batch
    approach can also be used to re-estimate the model every time a batch buffer is filled";
    §5.4 "online improvement").

    ``runs`` are new exploration episodes, in order of arrival, labelled as the training runs
    were (``model.config.labels``: odometry from each run's known start). Each is one mini-batch
    of stepwise EM (Cappé & Moulines 2009): its expected counts ``s_b`` under the current model,
    each step observed through its symbols and its labelled pose as in :func:`fit_baum_welch`,
    are added to the running counts ``s`` (the model's own, :meth:`TopologicalModel.shared_stats`,
    standing for T_s steps) as ``s ← s · min(1, memory / T_s) + s_b``, and A and B re-estimated
    from ``s`` plus the model's prior: the batch's weight is ``η = T_b / (min(T_s, memory) +
    T_b)``. With ``memory = ∞`` this is incremental EM, every step ever seen weighing the same;
    a finite ``memory`` [steps] forgets the past at that rate, for a world that changes. The
    crossings of the batch's most probable states are added to the transition points; the
    centroids stay.

    Fuentes et al. name a gradient-descent Baum-Welch (their eqs. 5-6) and mini-batches but give
    no step size, batch size, way of keeping the rows stochastic, nor what labels the new data
    carry. This is the mini-batch form, whose steps keep every row a distribution by
    construction, one episode a batch. The pose labels are not optional: refining on symbols
    alone (runs of unknown start) lets EM give states meanings other than their places — over
    100 kidnapped runs on sim-home it took the online state accuracy from 0.69 to 0.49.
    """
    if not memory > 0:
        raise EstimatorError(f"online refinement: memory must be > 0, got {memory!r}")
    cfg = model.config
    centres = pose_features(model.centroids, cfg.theta_scale)
    hmms = model.hmms
    running = model.shared_stats()
    tp_sums, tp_counts = model.tp_sums.copy(), model.tp_counts.copy()
    for run in runs:  # one mini-batch per episode, in order of arrival
        symbols = model.encode(run.scans)
        poses = labelled_poses(run, cfg.labels)
        log_b = emission_logs(hmms, symbols) + pose_log_likelihood(
            pose_features(poses, cfg.theta_scale), centres, _label_variance(run, cfg)
        )
        post = scaled_forward_backward(hmms[0].log_A, hmms[0].log_pi, [log_b])
        batch = shared_stats_of(hmms, [symbols], post)
        running = running.scaled(min(1.0, memory / max(running.n_steps, 1))) + batch
        hmms = shared_m_step(hmms, running, model.prior, update="te")
        sums, counts = transition_points([poses], [np.argmax(post.gamma[0], axis=1)], len(centres))
        tp_sums += sums
        tp_counts += counts
    return _with_counts(replace(model, tp_sums=tp_sums, tp_counts=tp_counts), hmms, running)


def train(
    runs: Sequence[ScanLog], config: TrainingConfig, rng: np.random.Generator
) -> TopologicalModel:
    """Train states, transitions, code books and emissions from exploration runs; with
    ``config.fit == "baum-welch"`` the counted model is then the start of Baum-Welch
    (:func:`fit_baum_welch`) on the same runs.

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
    model = _build(centroids, codebooks, runs, config, None)
    return fit_baum_welch(model, runs) if config.fit == "baum-welch" else model


def add_states(
    model: TopologicalModel,
    runs: Sequence[ScanLog],
    n_new: int,
    rng: np.random.Generator,
    *,
    novelty: float | None = None,
) -> TopologicalModel:
    """Grow the map with ``n_new`` states for a newly explored area, keeping the old states,
    code books and counts (Fuentes et al. §5.4: "new graphs (or states) can be added after an
    initial HMM was found ... there is no need to retrain the whole model").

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

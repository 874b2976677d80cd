"""The ``hmm`` and ``dual-hmm`` methods: train on separate exploration runs of the same world,
localise the evaluation run with no initial state, return an :class:`~slamkit.types.Estimate`.

``Estimate.poses`` come from the whole-run Viterbi paths (the smoother), ``online_poses`` from the
online decoder (the filter); both are state centroids with the odometry correction of
:func:`~slamkit.topological.localise.correct_odometry`. The training runs are ``sim-home`` runs
with seeds ``training_seed, training_seed + 1, …`` (the evaluation run's own seed is skipped), so
the model depends on the config only; it is cached per config.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from slamkit.datasets.home import WORLD_NAME, load_home, scans_for
from slamkit.errors import EstimatorError
from slamkit.topological.localise import Decoder, localise
from slamkit.topological.quantise import QuantiserKind
from slamkit.topological.training import (
    FitKind,
    LabelSource,
    TopologicalModel,
    TrainingConfig,
    train,
)
from slamkit.types import Estimate, Log
from slamkit.validation import check_bounds

__all__ = ["HMMConfig", "TrainingKind", "applies", "run_hmm", "trained_home_model"]

#: How the model is trained: ``"truth"`` counts on the simulator's true poses (simulation only);
#: ``"odometry"`` counts on each training run's odometry from its known start; ``"baum-welch"``
#: those odometry counts as the start of Baum-Welch on the runs' symbols (Fuentes et al. §4.1).
TrainingKind = Literal["truth", "odometry", "baum-welch"]
_TRAINING: dict[str, tuple[LabelSource, FitKind]] = {
    "truth": ("truth", "counts"),
    "odometry": ("odometry", "counts"),
    "baum-welch": ("odometry", "baum-welch"),
}


@dataclass(frozen=True)
class HMMConfig:
    """Options of the ``hmm`` / ``dual-hmm`` methods.

    n_states, n_symbols, theta_scale : see :class:`TrainingConfig`.
    training : {"truth", "odometry", "baum-welch"}
        See :data:`TrainingKind`; only ``"truth"`` needs the training runs' true poses. The
        default is Baum-Welch, Fuentes et al.'s own pipeline, which runs on what a robot
        records; on held-out sim-home runs it localises better than the odometry counts it
        starts from (see ``benchmarks/bench_topological_training.py``).
    n_training_runs, training_rooms : exploration episodes (random routes of ``training_rooms``
        destinations from a random known start) used for training: short, so that their
        odometry labels stay reliable.
    training_seed : int
        Seed of the first training run and of the training's own generator.
    decoder : {"forward", "viterbi-buffer"}
        Online decoder: the forward filter, or Viterbi over a sliding buffer.
    buffer : int
        Length (steps) of the ``viterbi-buffer`` decoder's buffer.
    dual : bool
        Use the dual HMM (k-means + affinity propagation); set by the method name.
    """

    n_states: int = 40
    n_symbols: int = 32
    theta_scale: float = 1.0
    training: TrainingKind = "baum-welch"
    n_training_runs: int = 25
    training_rooms: int = 3
    training_seed: int = 10_000
    decoder: Decoder = "forward"
    buffer: int = 20
    dual: bool = False

    def __post_init__(self) -> None:
        check_bounds(
            self,
            {
                "n_states": "count",
                "n_symbols": "count",
                "theta_scale": "positive",
                "n_training_runs": "count",
                "training_rooms": "count",
                "training_seed": "seed",
                "buffer": "count",
            },
        )
        if self.training not in _TRAINING:
            raise EstimatorError(
                f"unknown training {self.training!r}; use one of {', '.join(_TRAINING)}"
            )

    @property
    def labels(self) -> LabelSource:
        """The pose labels the training uses (``"truth"`` or ``"odometry"``)."""
        return _TRAINING[self.training][0]


@dataclass(frozen=True)
class DualHMMConfig(HMMConfig):
    """Options of ``dual-hmm`` (see :class:`HMMConfig`)."""

    dual: bool = True


def applies(log: Log) -> bool:
    """The HMM methods need scans: a ``sim-home`` log with its seed in ``meta``."""
    return log.meta.get("world") == WORLD_NAME and log.meta.get("seed") is not None


@functools.lru_cache(maxsize=4)
def trained_home_model(
    config: TrainingConfig, n_runs: int, n_rooms: int, seed: int, skip: int | None
) -> TopologicalModel:
    """The model trained on ``n_runs`` ``sim-home`` exploration runs (seeds from ``seed``,
    skipping ``skip``), with ``default_rng(seed)`` for the training's own draws."""
    seeds = [s for s in range(seed, seed + n_runs + 1) if s != skip][:n_runs]
    runs = [load_home(s, n_rooms=n_rooms) for s in seeds]
    return train(runs, config, np.random.default_rng(seed))


def run_hmm(log: Log, rng: np.random.Generator, config: HMMConfig) -> Estimate:
    """Localise a ``sim-home`` log with the single or dual HMM (``rng`` is unused: the method is
    deterministic given its config)."""
    if not applies(log):
        raise EstimatorError(f"{log.name}: the HMM methods need a {WORLD_NAME} log (with scans)")
    run = scans_for(log)
    seed = int(log.meta["seed"])
    quantisers: tuple[QuantiserKind, ...] = ("kmeans", "affinity") if config.dual else ("kmeans",)
    tcfg = TrainingConfig(
        n_states=config.n_states,
        n_symbols=config.n_symbols,
        theta_scale=config.theta_scale,
        quantisers=quantisers,
        labels=config.labels,
        fit=_TRAINING[config.training][1],
    )
    skip = (
        seed
        if config.training_seed <= seed < config.training_seed + config.n_training_runs + 1
        else None
    )
    model = trained_home_model(
        tcfg, config.n_training_runs, config.training_rooms, config.training_seed, skip
    )
    loc = localise(
        log,
        run.scans,
        model,
        n_hmms=2 if config.dual else 1,
        decoder=config.decoder,
        buffer=config.buffer,
    )
    name = "dual-hmm" if config.dual else "hmm"
    return Estimate(
        times=log.times,
        poses=loc.smoothed_poses,
        method=name,
        online_poses=loc.online_poses,
        step_seconds=loc.step_seconds,
        params={
            **asdict(config),
            "online_resets": int(loc.online_resets.sum()),
            "smoothed_resets": int(loc.smoothed_resets.sum()),
            "online_trusted_share": float(loc.online_trusted.mean()),
        },
    )

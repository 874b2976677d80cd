"""Registration of the topological methods (``hmm``, ``dual-hmm``; Fuentes, Savage & Contreras)."""

from __future__ import annotations

from slamkit.experiments.methods import MethodInfo, register_method
from slamkit.topological.method import DualHMMConfig, HMMConfig, applies, run_hmm

register_method(
    MethodInfo(
        name="hmm",
        family="topological",
        description="topological HMM (Fuentes et al.): pose-centroid states, k-means lidar "
        "symbols, trained by Baum-Welch from odometry-labelled runs (or counts, option training), "
        "forward filter / Viterbi smoother from an unknown start, odometry reset at transitions",
        config_type=HMMConfig,
        run=lambda log, rng, cfg: run_hmm(log, rng, cfg),
        applies=applies,
    )
)
register_method(
    MethodInfo(
        name="dual-hmm",
        family="topological",
        description="dual HMM (Fuentes et al. §5.3): k-means and affinity-propagation symbols "
        "share one transition matrix; odometry corrected only where both agree",
        config_type=DualHMMConfig,
        run=lambda log, rng, cfg: run_hmm(log, rng, cfg),
        applies=applies,
    )
)

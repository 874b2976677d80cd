"""The built-in methods, registered by name: each names its config by where it is and imports its
estimator only when it runs, so listing the methods (or running one) loads no other estimator's
module — GTSAM for the smoothers, numba for the unscented filters' kernels, the topological
training — and each estimator module stays unaware of the registry.

Option flags of ``slamkit run``: ``--particles N`` sets ``particles`` (every filter has one, the
EKF ignores it), ``--association`` sets ``association`` where the config has it, and Hf SLAM's
``--no-ifls`` / ``--no-cso`` set ``ifls`` / ``cso`` to false; every other option is
``--set key=value``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from slamkit.experiments.methods import MethodInfo, register_method

if TYPE_CHECKING:
    import numpy as np

    from slamkit.types import Estimate, Log


def _has_known_ids(log: Log) -> bool:
    return bool((log.measurements.landmark_id >= 0).all())


def _associable(log: Log) -> bool:
    """Known ids, or bearing-range data the filter can associate itself (``association``)."""
    return _has_known_ids(log) or not log.range_only


def _bearing_range(log: Log) -> bool:
    """The unscented filters: bearing-range logs, with or without ids (``association="ml"``).

    They also run on range-only data (beacons started by a shared particle filter), but that
    path measured poor and slow (sim-beacons seed 1, 30 particles: ATE 3.0 m against dead
    reckoning's 0.96 m, 69 s a run), so range-only logs are not offered to ``run``/``compare``;
    call :func:`~slamkit.filtering.ufastslam.run_ufastslam` directly to use it.
    """
    return not log.measurements.range_only.any()


def _dead_reckoning(log: Log, rng: np.random.Generator, cfg: Any) -> Estimate:
    from slamkit.filtering.dead_reckoning import dead_reckoning

    return dead_reckoning(log, cfg)


def _ekf(log: Log, rng: np.random.Generator, cfg: Any) -> Estimate:
    from slamkit.filtering.ekf import run_ekf

    return run_ekf(log, rng, cfg)


def _fastslam(log: Log, rng: np.random.Generator, cfg: Any) -> Estimate:
    from slamkit.filtering.fastslam import run_fastslam

    return run_fastslam(log, rng, cfg)


def _ro_fastslam(log: Log, rng: np.random.Generator, cfg: Any) -> Estimate:
    from slamkit.filtering.ro_fastslam import run_ro_fastslam

    return run_ro_fastslam(log, rng, cfg)


def _ufastslam(log: Log, rng: np.random.Generator, cfg: Any) -> Estimate:
    from slamkit.filtering.ufastslam import run_ufastslam

    return run_ufastslam(log, rng, cfg)


def _hfslam(log: Log, rng: np.random.Generator, cfg: Any) -> Estimate:
    from slamkit.filtering.hfslam import run_hfslam

    return run_hfslam(log, rng, cfg)


def _sam(log: Log, rng: np.random.Generator, cfg: Any) -> Estimate:
    from slamkit.smoothing.smoothers import sam

    return sam(log, cfg, rng=rng)


def _isam2(log: Log, rng: np.random.Generator, cfg: Any) -> Estimate:
    from slamkit.smoothing.smoothers import isam2

    return isam2(log, cfg)


def _hmm(log: Log, rng: np.random.Generator, cfg: Any) -> Estimate:
    from slamkit.topological.method import run_hmm

    return run_hmm(log, rng, cfg)


def _hmm_applies(log: Log) -> bool:
    from slamkit.topological.method import applies

    return applies(log)


def _ekf_draws(log: Log, cfg: Any) -> bool:
    """The EKF draws random numbers only to start range-only beacons."""
    return bool(log.measurements.range_only.any())


def _sam_draws(log: Log, cfg: Any) -> bool:
    """SAM draws random numbers only for a random start or the global strategy's draws."""
    return bool(cfg.draws_random)


_FILTERS = "slamkit.experiments.fastslam_configs"

for _info in (
    MethodInfo(
        name="dead-reckoning",
        family="baseline",
        description="integrated controls from the initial pose; P = F P Fᵀ + G Q Gᵀ",
        config="slamkit.filtering.dead_reckoning:DeadReckoningConfig",
        run=_dead_reckoning,
    ),
    MethodInfo(
        name="ekf",
        family="filter",
        description="EKF-SLAM; range-only beacons start in a particle filter (Herranz 2016)",
        config="slamkit.filtering.ekf:EKFConfig",
        run=_ekf,
        applies=_associable,
        stochastic=_ekf_draws,
        unknown_association="nn",
    ),
    MethodInfo(
        name="fastslam1",
        family="filter",
        description="FastSLAM 1.0 (Montemerlo et al. 2002), vectorised over particles",
        config=f"{_FILTERS}:FastSLAM1Config",
        run=_fastslam,
        applies=_associable,
        stochastic=True,
        unknown_association="ml",
    ),
    MethodInfo(
        name="fastslam2",
        family="filter",
        description="FastSLAM 2.0 (Montemerlo et al. 2003): observation-informed proposal",
        config=f"{_FILTERS}:FastSLAM2Config",
        run=_fastslam,
        applies=_associable,
        stochastic=True,
        unknown_association="ml",
    ),
    MethodInfo(
        name="ro-fastslam",
        family="filter",
        description="range-only FastSLAM, beacon filters per path particle (Herranz 2016)",
        config="slamkit.filtering.ro_fastslam:ROFastSLAMConfig",
        run=_ro_fastslam,
        applies=lambda log: log.range_only and _has_known_ids(log),
        stochastic=True,
    ),
    MethodInfo(
        name="ufastslam",
        family="filter",
        description="UFastSLAM (Kim et al. 2008): UKF proposal and landmark updates",
        config="slamkit.filtering.ufastslam:UFastSLAMConfig",
        run=_ufastslam,
        applies=_bearing_range,
        stochastic=True,
        unknown_association="ml",
    ),
    MethodInfo(
        name="iufastslam",
        family="filter",
        description="IUFastSLAM (Yan, Zhao & Xiao 2011): UFastSLAM, iterated UKF updates",
        config="slamkit.filtering.ufastslam:IUFastSLAMConfig",
        run=_ufastslam,
        applies=_bearing_range,
        stochastic=True,
        unknown_association="ml",
    ),
    MethodInfo(
        name="hfslam",
        family="filter",
        description="Hf SLAM: UFastSLAM + fuzzy R adaptation (ifls) + cuckoo search (cso)",
        config="slamkit.filtering.hfslam:HfSLAMConfig",
        run=_hfslam,
        applies=_bearing_range,
        stochastic=True,
        unknown_association="ml",
    ),
    MethodInfo(
        name="sam",
        family="smoother",
        description="batch SAM on GTSAM (Dellaert & Kaess 2006): LM/GN, COLAMD, marginals",
        config="slamkit.smoothing.sam:SamConfig",
        run=_sam,
        stochastic=_sam_draws,
        unknown_association="nn",
    ),
    MethodInfo(
        name="isam2",
        family="smoother",
        description="iSAM2 on GTSAM (Kaess et al. 2012): online and smoothed estimates",
        config="slamkit.smoothing.isam2:Isam2Config",
        run=_isam2,
        unknown_association="nn",
    ),
    MethodInfo(
        name="hmm",
        family="topological",
        description="topological HMM (Fuentes et al.): place states, lidar symbols, Baum-Welch",
        config="slamkit.topological.method:HMMConfig",
        run=_hmm,
        applies=_hmm_applies,
    ),
    MethodInfo(
        name="dual-hmm",
        family="topological",
        description="dual HMM (Fuentes et al.): two symbol sets share one transition matrix",
        config="slamkit.topological.method:DualHMMConfig",
        run=_hmm,
        applies=_hmm_applies,
    ),
):
    register_method(_info)

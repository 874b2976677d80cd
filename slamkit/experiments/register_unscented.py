"""Registration of the unscented filters: ``ufastslam``, ``iufastslam``, ``hfslam``.

``--particles N`` sets ``particles``; Hf SLAM's ablation switches are the options ``ifls`` and
``cso`` (``--set ifls=false`` / ``--set cso=false``; the CLI flags ``--no-ifls``/``--no-cso`` map to
them). ``--association ml`` sets ``association`` (per-particle maximum likelihood; default
``known``).
"""

from __future__ import annotations

from slamkit.experiments.methods import MethodInfo, register_method
from slamkit.filtering.hfslam import HfSLAMConfig, run_hfslam
from slamkit.filtering.ufastslam import IUFastSLAMConfig, UFastSLAMConfig, run_ufastslam
from slamkit.types import Log


def _applies(log: Log) -> bool:
    """Bearing-range logs, with or without ids (``association="ml"`` associates them).

    The filters also run on range-only data (beacons started by a shared particle filter), but
    that path measured poor and slow (sim-beacons seed 1, 30 particles: ATE 3.0 m against dead
    reckoning's 0.96 m, 69 s a run), so range-only logs are not offered to ``run``/``compare``;
    call :func:`~slamkit.filtering.ufastslam.run_ufastslam` directly to use it.
    """
    return not log.measurements.range_only.any()


register_method(
    MethodInfo(
        name="ufastslam",
        family="filter",
        description="UFastSLAM (seed 000 §2.3, Kim et al. 2008): UKF proposal and landmark "
        "updates, vectorised over particles and sigma points",
        config_type=UFastSLAMConfig,
        run=lambda log, rng, cfg: run_ufastslam(log, rng, cfg),
        applies=_applies,
        stochastic=True,
        unknown_association="ml",
    )
)
register_method(
    MethodInfo(
        name="iufastslam",
        family="filter",
        description="IUFastSLAM (seed 001): UFastSLAM with iterated UKF path and landmark updates",
        config_type=IUFastSLAMConfig,
        run=lambda log, rng, cfg: run_ufastslam(log, rng, cfg),
        applies=_applies,
        stochastic=True,
        unknown_association="ml",
    )
)
register_method(
    MethodInfo(
        name="hfslam",
        family="filter",
        description="Hf SLAM (seed 000 §3): UFastSLAM + IT2 intuitionistic fuzzy R adaptation "
        "(ifls) + cuckoo search before weighting (cso)",
        config_type=HfSLAMConfig,
        run=lambda log, rng, cfg: run_hfslam(log, rng, cfg),
        applies=_applies,
        stochastic=True,
        unknown_association="ml",
    )
)

"""The config of ``iufastslam``: UFastSLAM's, with the iterated updates on."""

from __future__ import annotations

import dataclasses

from slamkit.filtering.ufastslam import UFastSLAMConfig

__all__ = ["IUFastSLAMConfig"]


@dataclasses.dataclass(frozen=True)
class IUFastSLAMConfig(UFastSLAMConfig):
    """IUFastSLAM options: UFastSLAM with 3 IUKF iterations (Yan, Zhao & Xiao 2011, §III.A).

    iterations : int
        Iterations of the iterated UKF path and landmark updates (1 = UFastSLAM).
    """

    iterations: int = 3

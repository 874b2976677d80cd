"""The configs of ``fastslam1`` and ``fastslam2``: FastSLAM's, with the variant set by the name."""

from __future__ import annotations

import dataclasses

from slamkit.filtering.fastslam import FastSLAMConfig, Variant

__all__ = ["FastSLAM1Config", "FastSLAM2Config"]


@dataclasses.dataclass(frozen=True)
class FastSLAM1Config(FastSLAMConfig):
    """FastSLAM 1.0 options (see :class:`~slamkit.filtering.fastslam.FastSLAMConfig`).

    variant : {"1.0", "2.0"}
        The pose proposal: ``1.0`` samples the motion model (Montemerlo et al. 2002), ``2.0``
        also conditions it on the step's observations (Montemerlo et al. 2003); set by the
        method's name.
    """

    variant: Variant = "1.0"


@dataclasses.dataclass(frozen=True)
class FastSLAM2Config(FastSLAMConfig):
    """FastSLAM 2.0 options (see :class:`~slamkit.filtering.fastslam.FastSLAMConfig`).

    variant : {"1.0", "2.0"}
        The pose proposal: ``2.0`` conditions it on the step's observations (Montemerlo et al.
        2003), ``1.0`` samples the motion model (Montemerlo et al. 2002); set by the method's
        name.
    """

    variant: Variant = "2.0"

"""A Log with the lidar scans taken along it (:class:`ScanLog`), and the scanner that took them
(:class:`LidarSpec`): what topological SLAM trains and localises on, whatever made the scans
(the simulated lidar of :mod:`slamkit.datasets.lidar`, a recording).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray
from slamkit.types import Log

__all__ = ["LidarSpec", "ScanLog"]


@dataclass(frozen=True)
class LidarSpec:
    """A planar scanning range finder.

    Parameters
    ----------
    n_beams : int
        Beams per scan, evenly spread over ``[-fov/2, fov/2]`` (both ends included).
    fov : float
        Full field of view [rad] (a Hokuyo UTM-30LX covers 270°).
    max_range : float
        Range limit [m]; no return reads ``max_range``.
    sigma : float
        σ of the range noise of a return [m].
    offset : (x, y, θ)
        The lidar's pose in the body frame.
    """

    n_beams: int = 108
    fov: float = 1.5 * math.pi
    max_range: float = 6.0
    sigma: float = 0.02
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.n_beams < 1 or not (0 < self.fov <= 2 * math.pi):
            raise DatasetError(
                f"lidar: need n_beams ≥ 1 and 0 < fov ≤ 2π, got {self.n_beams!r}, {self.fov!r}"
            )
        if not self.max_range > 0 or self.sigma < 0:
            raise DatasetError(
                f"lidar: need max_range > 0 and sigma ≥ 0, got {self.max_range!r}, {self.sigma!r}"
            )
        object.__setattr__(self, "offset", tuple(float(v) for v in self.offset))

    @property
    def beam_angles(self) -> FloatArray:
        """Beam directions in the sensor frame (B,) [rad]."""
        if self.n_beams == 1:
            return np.zeros(1)
        if math.isclose(self.fov, 2 * math.pi):  # all round: do not repeat the first beam
            return np.asarray(
                -math.pi + np.arange(self.n_beams) * (2 * math.pi / self.n_beams), dtype=np.float64
            )
        return np.linspace(-self.fov / 2, self.fov / 2, self.n_beams)


@dataclass(frozen=True, eq=False)
class ScanLog:
    """A Log with the lidar scans taken at its poses.

    ``scans`` (K+1, B) ranges [m] at every pose (``max_range`` = no return), ``beam_angles`` (B,)
    in the lidar frame, ``lidar`` the sensor, ``walls`` the segments the scans were cast against
    and ``places`` the route's places.
    """

    log: Log
    scans: FloatArray
    beam_angles: FloatArray
    lidar: LidarSpec
    walls: FloatArray
    places: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.scans.shape != (self.log.num_poses, len(self.beam_angles)):
            raise DatasetError(
                f"{self.log.name}: scans have shape {self.scans.shape}, expected "
                f"({self.log.num_poses}, {len(self.beam_angles)})"
            )

    @property
    def max_range(self) -> float:
        return self.lidar.max_range

"""The GOATS 2014 AUV runs shipped with GTSAM (``goats_15.pyfg``, ``goats_16.pyfg``): an autonomous
underwater vehicle ranging to acoustic beacons, as range-aided SLAM problems in PyFG.

What the files hold (checked on the files themselves):

- ``VERTEX_SE2`` values are the odometry integrated from the origin (to print precision, 5e-10 m),
  and every timestamp is 0: the files carry no pose truth and no times. PyFactorGraph's GOATS
  parser derived the odometry from the vehicle's INS positions and headings between the poses
  that have ranges, so each pose is a ranging instant, not a fixed time step.
- ``VERTEX_XY`` values are the beacons' positions in a world frame hundreds of metres from the
  origin (goats_15: 3 beacons around (240..730, 170..430) m; goats_16: 4), not in the odometry
  frame: the rigid motion between the two frames is unknown (fitting one to the ranges leaves
  6-8 m RMS range residuals on the dead reckoning, against the stated 0.75 m).
- Noise as the files state it: odometry σ = 0.02 m per axis and 0.002 rad per step (covariance
  ``diag(4e-4, 4e-4, 4e-6)``), range σ = 0.75 m (``0.5625``), the same for every edge: values the
  parser sets, not fitted.

The Log: odometry chain from the origin (σ 0.01 prior, the file has none), range-only rows to the
beacons with their ids (association known), ``times[k] = k``. Its truth is the beacon positions
only (``Truth.landmarks``; every true pose NaN), so the evaluator scores the map after a rigid fit
of the estimated beacons to the given ones (``map_*``; with 3 or 4 beacons the fit leaves 3 or 5
degrees of freedom, so it flatters) and has no ATE. Nothing here looks at the beacons to set up an
estimator.
"""

from __future__ import annotations

from pathlib import Path

from slamkit.datasets.pyfg import read_pyfg
from slamkit.types import Log

__all__ = ["GOATS_FILES", "load_goats"]

#: Run number → the file in the gtsam wheel.
GOATS_FILES = {15: "goats_15.pyfg", 16: "goats_16.pyfg"}


def load_goats(path: str | Path, number: int) -> Log:
    """GOATS run ``number`` (15 or 16) read from ``path`` (the file in the gtsam wheel,
    ``GOATS_FILES[number]``), as described in the module docstring.

    Raises
    ------
    DatasetError
        If the file is not a readable PyFG file.
    """
    log = read_pyfg(path, name=f"goats{number}", truth="landmarks")
    meta = dict(log.meta)
    meta.update(
        truth="beacon positions only (a world frame apart from the odometry's); no pose truth",
        vertex_poses="the odometry integrated from the origin (dropped)",
    )
    return log.replace(meta=meta)

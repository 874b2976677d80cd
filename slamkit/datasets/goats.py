"""The GOATS 2014 AUV runs shipped with GTSAM (``goats_15.pyfg``, ``goats_16.pyfg``): an autonomous
underwater vehicle ranging to acoustic beacons, as range-aided SLAM problems in PyFG.

What the files hold (checked on the files themselves, and against the copies of the same runs
in CORA's experiment repository, ``MarineRoboticsGroup/cora-experiments``,
``data/goats/goats_1{5,6}/factor_graph.pyfg``, and PyFactorGraph's GOATS parser,
``py_factor_graph/parsing/parse_goats_data.py``):

- **Odometry**: the parser takes the relative pose between consecutive rows of the vehicle's
  log (INS position ``insXYZ`` and yaw ``insRPY_3``), so the ``EDGE_SE2`` records are exact
  increments of the INS track, written in the frame of the earlier pose as the format and this
  reader have it (composing them gives the ``VERTEX_SE2`` values to 5e-10 m). Each pose is a row
  of the log: 1-144 s apart (median 7 s / 6 s), 0.02-91 m (median 4.7 / 4.3 m). The yaw is not
  the direction of travel (it is a compass-style heading: on goats_16 the travel direction is
  ``π/2 − yaw`` within a median 0.28 rad), which changes no position, since the increments are
  taken from the same positions and yaws they are composed with.
- **Noise**: ``diag(4e-4, 4e-4, 4e-6)`` per step (σ 0.02 m, 0.002 rad) and range σ 0.75 m, the
  same for every edge whatever its length or duration: constants of the converter, not fitted.
- **Ranges**: the parser's filtered acoustic ranges (slant ranges, used as planar distances), one
  row per beacon that answered at that log row, attached to that row's pose; every pose but one
  has 1-4.
- **In the file shipped with GTSAM** the poses are re-based to the first INS pose at the origin
  and every timestamp is 0: no pose truth, no times. The ``VERTEX_XY`` values are the beacons'
  positions in the world frame of the vehicle's log (hundreds of metres from the origin; they
  are not fixed in the graph: no ``VERTEX_XY:PRIOR``). CORA's copy has the same edges, ranges
  and beacons, the times, and pose vertices at the vehicle's ``iNav_GT`` positions in that
  world frame, against which CORA's GOATS results are scored (trajectory error after an Umeyama
  fit), so those results measure the trajectory, not the map, and are not comparable with the
  map-only score of this Log.
- **No reference fits the ranges at the stated σ**: against the ``iNav_GT`` positions and the
  given beacons the ranges leave 6.1 m / 7.6 m RMS residuals (per-beacon means from −7.8 to
  +8.1 m, spread 3.6-8.7 m); the INS track is 4.8 m / 9.4 m RMS from ``iNav_GT`` after a rigid
  fit and its steps are 6 % / 10 % shorter. So SAM's misfit on these files (total error tens of
  times its degrees of freedom, a map several metres off the given beacons) is what the data
  hold, not the reader: SAM's trajectory is 5.6 m / 9.6 m RMS from ``iNav_GT``, the INS track's
  4.8 m / 9.4 m, and the given beacons are no metre-level truth either.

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

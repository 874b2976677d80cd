"""PyFG, the range-aided SLAM text format of PyFactorGraph and CORA (Papalia et al. 2024), 2-D.

One record per line, fields separated by single spaces, covariances (not information) as the
upper triangle row by row; variables are named by a letter and an index (``A12``: robot ``A``,
pose 12; ``L3``: landmark 3). The 2-D records, as the reference reader and writer (PyFactorGraph's
``pyfg_text``) and CORA's parser define them, and what each becomes in a
:class:`~slamkit.types.Log`:

==========================================================  =========================================
record                                                      Log
==========================================================  =========================================
``VERTEX_SE2 t A<k> x y θ``                                  pose k; ``t`` → ``times[k]`` (when the
                                                            stamps increase); the value → truth or
                                                            nothing (``truth=``)
``VERTEX_XY L<j> x y``                                       landmark j; the value → truth or nothing
``VERTEX_SE2:PRIOR t A<0> x y θ Σ(6)``                       ``initial_pose``, ``initial_cov``
``EDGE_SE2 t A<k> A<k+1> dx dy dθ Σ(6)``                     ``controls[k]``, ``control_cov[k]``
``EDGE_SE2_XY t A<k> L<j> x y Σ(3)``                         range-bearing row (``R = J Σ Jᵀ``)
``EDGE_RANGE t A<k> L<j> r σ²``                              range-only row, ``R[0, 0] = σ²``
``VERTEX_XY:PRIOR``, pose-pose ``EDGE_RANGE``, loop-closing  no place in a Log: an error, or dropped
``EDGE_SE2``, a prior on another pose                        and counted with ``strict=False``
==========================================================  =========================================

The reference writer puts the *true* values in the vertices (``true_x``, ``true_theta``; CORA
ignores them), but files in the wild also carry initial guesses there (the GOATS files shipped with
GTSAM hold the dead reckoning), hence ``truth="auto"``
(:func:`~slamkit.datasets.graph_text.graph_to_log`). The odometry covariance is the start-frame
one of CORA's measurement model, the Log's own (no conversion).

Lost on writing: the motion model (controls become odometry increments), the sensor offset
(folded into the points; a range-only row needs none), descriptors, the truth's association and
sparse truth poses, ``meta``; rows of unknown association cannot be written (a PyFG edge names
its landmark).
"""

from __future__ import annotations

import re
from collections.abc import Hashable
from pathlib import Path
from typing import Literal

import numpy as np

from slamkit.datasets.graph_text import Edge as _Edge
from slamkit.datasets.graph_text import (
    Line,
    PoseGraph,
    Sighting,
    TruthMode,
    export_graph,
    fmt,
    fmt_all,
    graph_to_log,
    read_lines,
    upper_triangle,
)
from slamkit.errors import DatasetError
from slamkit.geometry import wrap
from slamkit.types import Log

__all__ = ["read_pyfg", "write_pyfg"]

_NAME = re.compile(r"^([A-Za-z])(\d+)$")

#: field layouts of the 2-D records (after the tag)
_LAYOUT: dict[str, tuple[str, ...]] = {
    "VERTEX_SE2": ("t", "name", "x", "y", "theta"),
    "VERTEX_XY": ("name", "x", "y"),
    "VERTEX_SE2:PRIOR": ("t", "name", "x", "y", "theta", *(["cov"] * 6)),
    "VERTEX_XY:PRIOR": ("t", "name", "x", "y", *(["cov"] * 3)),
    "EDGE_SE2": ("t", "from", "to", "dx", "dy", "dtheta", *(["cov"] * 6)),
    "EDGE_SE2_XY": ("t", "pose", "landmark", "x", "y", *(["cov"] * 3)),
    "EDGE_RANGE": ("t", "from", "to", "range", "variance"),
}
_3D = (
    "VERTEX_SE3:QUAT",
    "VERTEX_XYZ",
    "EDGE_SE3:QUAT",
    "EDGE_SE3_XYZ",
    "VERTEX_SE3:QUAT:PRIOR",
    "VERTEX_XYZ:PRIOR",
)


def _name(line: Line, i: int, what: str) -> tuple[str, int]:
    m = _NAME.match(line.fields[i])
    if m is None:
        raise line.error(
            f"field '{what}' is {line.fields[i]!r}, not a variable name (a letter and an index)"
        )
    return m.group(1), int(m.group(2))


def read_pyfg(
    path: str | Path,
    *,
    name: str | None = None,
    truth: TruthMode = "auto",
    robot: str | None = None,
    strict: bool = True,
) -> Log:
    """Read a 2-D PyFG file as a Log (see the module docstring for the mapping).

    Parameters
    ----------
    path : path
    name : str, optional
        The Log's name (default: the file's stem).
    truth : {"auto", "vertices", "landmarks", "none"}
        What the vertex values are (:func:`~slamkit.datasets.graph_text.graph_to_log`).
    robot : str, optional
        The letter of the robot to read from a multi-robot file (required there).
    strict : bool
        Refuse records a Log cannot carry (default); with ``False`` drop them and count them in
        ``meta['dropped']``.

    Raises
    ------
    DatasetError
        One line naming the file, the line number and the field: an unknown or 3-D record, a
        wrong field count, a non-number, a covariance that is not positive definite, a name
        used twice or never defined, a broken odometry chain, or (``strict``) a record with no
        place in a Log.
    """
    path = Path(path)
    lines = list(read_lines(path))
    graph = PoseGraph(str(path), strict=strict)
    for line in lines:
        if line.tag in _3D:
            raise line.error("3-D PyFG records are not supported (a Log is planar)")
        layout = _LAYOUT.get(line.tag)
        if layout is None:
            raise line.error(f"unknown record type; 2-D PyFG has {', '.join(_LAYOUT)}")
        line.need(layout)
    poses = [ln for ln in lines if ln.tag == "VERTEX_SE2"]
    pose_names = {ln.fields[1] for ln in poses}
    robots = sorted({_name(ln, 1, "name")[0] for ln in poses})
    if robot is None and len(robots) > 1:
        raise DatasetError(f"{path}: the file holds robots {', '.join(robots)}: pass robot=...")
    if robot is not None and robot not in robots:
        raise DatasetError(f"{path}: no robot {robot!r}; the file holds {', '.join(robots)}")
    me = robot or (robots[0] if robots else "")
    landmarks: dict[str, int] = {}
    for ln in lines:
        if ln.tag == "VERTEX_SE2":
            letter, k = _name(ln, 1, "name")
            if letter == me:
                graph.add_pose(k, ln.numbers(2, ("x", "y", "theta")), ln.number(0, "t"), ln)
        elif ln.tag == "VERTEX_XY":
            letter, j = _name(ln, 0, "name")
            if ln.fields[0] in landmarks or j in landmarks.values():
                raise ln.error(f"landmark {ln.fields[0]} is defined twice (or its index is reused)")
            landmarks[ln.fields[0]] = j
            graph.add_landmark(j, ln.numbers(1, ("x", "y")), ln)
    if not graph.pose_lines:
        raise DatasetError(f"{path}: no VERTEX_SE2 record: nothing to read")

    def pose_key(ln: Line, i: int, what: str) -> Hashable | None:
        letter, k = _name(ln, i, what)
        if letter != me:
            return None
        if k not in graph.pose_lines:
            raise ln.error(f"field '{what}' names pose {ln.fields[i]}, which no VERTEX_SE2 defines")
        return k

    def landmark_id(ln: Line, i: int, what: str) -> int:
        if ln.fields[i] not in landmarks:
            raise ln.error(f"field '{what}' names {ln.fields[i]}, which no VERTEX_XY defines")
        return landmarks[ln.fields[i]]

    for ln in lines:
        tag, t = ln.tag, None
        if tag in ("VERTEX_SE2", "VERTEX_XY"):
            continue
        t = ln.number(0, "t")
        if tag == "VERTEX_SE2:PRIOR":
            key = pose_key(ln, 1, "name")
            if key is None:
                graph.unsupported(ln, "a record of another robot")
            elif graph.prior is not None:
                raise ln.error(
                    f"a second pose prior (the first is on line {graph.prior[3].lineno})"
                )
            else:
                mean = ln.numbers(2, ("x", "y", "theta"))
                graph.prior = (key, mean, ln.matrix(5, 3, "cov"), ln)
        elif tag == "VERTEX_XY:PRIOR":
            graph.unsupported(ln, "a landmark prior (a known anchor)")
        elif tag == "EDGE_SE2":
            a, b = pose_key(ln, 1, "from"), pose_key(ln, 2, "to")
            if a is None or b is None:
                graph.unsupported(ln, "a record of another robot")
                continue
            z = ln.numbers(3, ("dx", "dy", "dtheta"))
            graph.edges.append(_Edge(a, b, z, ln.matrix(6, 3, "cov"), ln))
        elif tag == "EDGE_SE2_XY":
            key = pose_key(ln, 1, "pose")
            j = landmark_id(ln, 2, "landmark")
            if key is None:
                graph.unsupported(ln, "a record of another robot")
                continue
            xy = ln.numbers(3, ("x", "y"))
            graph.sightings.append(Sighting(key, j, xy, ln.matrix(5, 2, "cov"), t, ln))
        elif tag == "EDGE_RANGE":
            for i, what in ((1, "from"), (2, "to")):
                if ln.fields[i] not in landmarks and ln.fields[i] not in pose_names:
                    raise ln.error(
                        f"field '{what}' names {ln.fields[i]}, which no VERTEX_SE2 or VERTEX_XY "
                        "defines"
                    )
            first, second = ln.fields[1] in landmarks, ln.fields[2] in landmarks
            if first == second:
                what = "two landmarks" if first else "two poses"
                graph.unsupported(ln, f"a range between {what} (a Log ranges poses to landmarks)")
                continue
            p, q = (2, 1) if first else (1, 2)
            key = pose_key(ln, p, "from" if p == 1 else "to")
            j = landmark_id(ln, q, "from" if q == 1 else "to")
            if key is None:
                graph.unsupported(ln, "a record of another robot")
                continue
            r = ln.number(3, "range")
            var = ln.number(4, "variance")
            if r < 0 or var <= 0:
                field, value = ("range", r) if r < 0 else ("variance", var)
                raise ln.error(f"field '{field}' must be {'≥ 0' if r < 0 else '> 0'}, got {value}")
            graph.sightings.append(Sighting(key, j, np.array([r]), np.array([[var]]), t, ln))
    order = sorted(graph.pose_lines, key=lambda k: int(k))  # type: ignore[call-overload]
    return graph_to_log(
        graph,
        order,
        name=name or path.stem,
        truth=truth,
        odometry_frame="start",
        meta={"source": str(path), "format": "pyfg", "robot": me},
    )


def write_pyfg(
    log: Log,
    path: str | Path,
    *,
    vertices: Literal["auto", "truth", "dead-reckoning"] = "auto",
    floor_sigma: float = 1e-4,
) -> Path:
    """Write ``log`` as a 2-D PyFG file that the reference parser and CORA read.

    Poses are ``A0..AK`` at ``times``, landmarks ``L<id>``; the first pose carries the Log's
    prior; ``vertices`` chooses the vertex values (``auto``: the truth when the Log has a full
    true pose at every pose time, else the dead reckoning; landmarks without truth get their
    first-sighting guess, which :func:`read_pyfg` recognises as no truth).

    Raises
    ------
    DatasetError
        For a row of unknown association, a range-only row from an offset sensor, or a singular
        odometry covariance.
    """
    path = Path(path)
    g = export_graph(log, f"write_pyfg {path}", vertices=vertices, floor_sigma=floor_sigma)
    meas = g.meas
    if (meas.landmark_id < 0).any():
        row = int(np.argmax(meas.landmark_id < 0))
        raise DatasetError(
            f"write_pyfg {path}: measurement row {row} has no landmark id (unknown association); "
            "a PyFG edge must name its landmark"
        )
    out: list[str] = []
    for k, (t, p) in enumerate(zip(g.times, g.poses, strict=True)):
        out.append(f"VERTEX_SE2 {fmt(t)} A{k} {fmt_all(p[:2])} {fmt(float(wrap(p[2])))}")
    for j, xy in g.landmarks.items():
        out.append(f"VERTEX_XY L{j} {fmt_all(xy)}")
    out.append(
        f"VERTEX_SE2:PRIOR {fmt(g.times[0])} A0 {fmt_all(g.prior_mean)} "
        f"{fmt_all(upper_triangle(g.prior_cov))}"
    )
    for k in range(len(g.delta)):
        out.append(
            f"EDGE_SE2 {fmt(g.times[k + 1])} A{k} A{k + 1} {fmt_all(g.delta[k])} "
            f"{fmt_all(upper_triangle(g.delta_cov[k]))}"
        )
    for i in range(len(meas)):
        k, j, t = int(meas.pose_index[i]), int(meas.landmark_id[i]), meas.time[i]
        if np.isnan(meas.bearing[i]):
            out.append(f"EDGE_RANGE {fmt(t)} A{k} L{j} {fmt(meas.range[i])} {fmt(g.range_var[i])}")
        else:
            out.append(
                f"EDGE_SE2_XY {fmt(t)} A{k} L{j} {fmt_all(g.point[i])} "
                f"{fmt_all(upper_triangle(g.point_cov[i]))}"
            )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out) + "\n")
    return path

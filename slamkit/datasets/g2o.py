"""g2o's planar text format (Kümmerle et al. 2011), as g2o's ``types_slam2d`` write it and GTSAM's
``readG2o`` reads it.

One record per line; vertices and landmarks share one id space; every edge carries its
*information* matrix (the inverse covariance) as the upper triangle row by row, with the error on
the right of the measurement (``z ⊕ e``, the translation error in the end pose's frame). The
records read, and what each becomes in a :class:`~slamkit.types.Log`:

==============================================================  =====================================
record                                                          Log
==============================================================  =====================================
``VERTEX_SE2 id x y θ``                                          a pose, sorted by id → ``0..K``; the
                                                                value → nothing (the initial
                                                                estimate) unless ``truth=``
``VERTEX_XY id x y``                                             landmark ``id``; the value likewise
``EDGE_SE2 i j dx dy dθ I(6)``                                   ``controls[k]``; ``control_cov[k] =
                                                                J⁻¹ I⁻¹ J⁻ᵀ`` (end → start frame)
``EDGE_SE2_XY i l x y I(3)``                                     range-bearing row, ``R = J I⁻¹ Jᵀ``
``LANDMARK2 i l x y I(3)``                                       the same (a non-g2o tag of the
                                                                reduced files shipped with GTSAM;
                                                                its landmark ids have their own
                                                                space, as in GTSAM's ``LANDMARK``)
``DATA_FEATURE_POINTXY 0 2 x y I(3)``                            a row of unknown association
                                                                (landmark id −1) seen from the
                                                                ``VERTEX_SE2`` before it
``EDGE_PRIOR_SE2 id x y θ I(6)``                                 ``initial_pose``, ``initial_cov``
``FIX id``                                                       noted in ``meta['prior']``
loop-closing ``EDGE_SE2``, other g2o types                       an error, or dropped and counted
                                                                with ``strict=False``
==============================================================  =====================================

There are no timestamps: pose ``k`` is at ``times[k] = k``. g2o has no planar range edge, so a
range-only row cannot be written; GTSAM's ``readG2o`` (4.3) reads the vertices and ``EDGE_SE2``
only, skipping the point edges, and drops every edge after a ``FIX`` line, so the writer writes
the prior as ``EDGE_PRIOR_SE2`` and no ``FIX``.

Lost on writing: timestamps, the motion model (controls become odometry increments), the sensor
offset (folded into the points), descriptors, the truth's association, ``meta``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from slamkit.datasets.graph_text import (
    Edge,
    Line,
    PoseGraph,
    Sighting,
    TruthMode,
    congruence,
    export_graph,
    fmt,
    fmt_all,
    graph_to_log,
    inverse_matrix,
    read_lines,
    right_perturbation_jacobian,
    upper_triangle,
)
from slamkit.errors import DatasetError
from slamkit.geometry import wrap
from slamkit.types import Log

__all__ = ["read_g2o", "write_g2o"]

_LAYOUT: dict[str, tuple[str, ...]] = {
    "VERTEX_SE2": ("id", "x", "y", "theta"),
    "VERTEX_XY": ("id", "x", "y"),
    "EDGE_SE2": ("from", "to", "dx", "dy", "dtheta", *(["info"] * 6)),
    "EDGE_SE2_XY": ("pose", "landmark", "x", "y", *(["info"] * 3)),
    "LANDMARK2": ("pose", "landmark", "x", "y", *(["info"] * 3)),
    "DATA_FEATURE_POINTXY": ("appearance_dim", "position_dim", "x", "y", *(["info"] * 3)),
    "EDGE_PRIOR_SE2": ("id", "x", "y", "theta", *(["info"] * 6)),
    "FIX": ("id",),
}
_3D = (
    "VERTEX_SE3:QUAT",
    "EDGE_SE3:QUAT",
    "VERTEX_TRACKXYZ",
    "EDGE_SE3_TRACKXYZ",
    "VERTEX3",
    "EDGE3",
)


def _covariance(line: Line, start: int, n: int) -> np.ndarray:
    """The covariance of an information matrix in the record (refused unless positive definite)."""
    return inverse_matrix(line.matrix(start, n, "info"))


def read_g2o(
    path: str | Path,
    *,
    name: str | None = None,
    truth: TruthMode = "none",
    strict: bool = True,
) -> Log:
    """Read a planar g2o file as a Log (see the module docstring for the mapping).

    Parameters
    ----------
    path : path
    name : str, optional
        The Log's name (default: the file's stem).
    truth : {"none", "auto", "vertices", "landmarks"}
        What the vertex values are; g2o's are the optimiser's initial estimate, so ``none`` by
        default (:func:`~slamkit.datasets.graph_text.graph_to_log`).
    strict : bool
        Refuse records a Log cannot carry (default); with ``False`` drop them and count them in
        ``meta['dropped']``.

    Raises
    ------
    DatasetError
        One line naming the file, the line number and the field: a wrong field count, a
        non-number, an information matrix that is not positive definite, an id used for a pose
        and a landmark, a broken odometry chain, a 3-D record, or (``strict``) a record with no
        place in a Log.
    """
    path = Path(path)
    lines = list(read_lines(path))
    graph = PoseGraph(str(path), strict=strict)
    pose_ids: set[int] = set()
    landmark_ids: set[int] = set()
    for ln in lines:
        if ln.tag in _3D:
            raise ln.error("3-D g2o records are not supported (a Log is planar)")
        layout = _LAYOUT.get(ln.tag)
        if layout is None:
            graph.unsupported(ln, f"a record type without a place in a Log ({ln.tag})")
            continue
        ln.need(layout)
        if ln.tag in ("VERTEX_SE2", "EDGE_PRIOR_SE2", "FIX"):
            pose_ids.add(ln.integer(0, "id"))
        elif ln.tag == "EDGE_SE2":
            pose_ids.update((ln.integer(0, "from"), ln.integer(1, "to")))
        elif ln.tag == "VERTEX_XY":
            landmark_ids.add(ln.integer(0, "id"))
        elif ln.tag in ("EDGE_SE2_XY", "LANDMARK2"):
            pose_ids.add(ln.integer(0, "pose"))
            if ln.tag == "EDGE_SE2_XY":  # LANDMARK2 numbers its landmarks apart, as GTSAM does
                landmark_ids.add(ln.integer(1, "landmark"))
    both = sorted(pose_ids & landmark_ids)
    if both:
        raise DatasetError(f"{path}: id {both[0]} is used for a pose and a landmark")
    if not pose_ids:
        raise DatasetError(f"{path}: no pose (VERTEX_SE2 or EDGE_SE2): nothing to read")

    last_pose: int | None = None
    vertex_lines: dict[int, Line] = {}
    for ln in lines:
        tag = ln.tag
        if tag == "VERTEX_SE2":
            last_pose = ln.integer(0, "id")
            vertex_lines[last_pose] = ln
            graph.add_pose(last_pose, ln.numbers(1, ("x", "y", "theta")), None, ln)
        elif tag == "VERTEX_XY":
            graph.add_landmark(ln.integer(0, "id"), ln.numbers(1, ("x", "y")), ln)
        elif tag == "EDGE_SE2":
            z = ln.numbers(2, ("dx", "dy", "dtheta"))
            a, b = ln.integer(0, "from"), ln.integer(1, "to")
            graph.edges.append(Edge(a, b, z, _covariance(ln, 5, 3), ln))
        elif tag in ("EDGE_SE2_XY", "LANDMARK2"):
            xy = ln.numbers(2, ("x", "y"))
            key, lid = ln.integer(0, "pose"), ln.integer(1, "landmark")
            graph.sightings.append(Sighting(key, lid, xy, _covariance(ln, 4, 2), None, ln))
        elif tag == "DATA_FEATURE_POINTXY":
            if ln.fields[0] != "0" or ln.fields[1] != "2":
                raise ln.error(
                    f"fields 'appearance_dim position_dim' are {ln.fields[0]} {ln.fields[1]}; "
                    "a point feature has 0 2"
                )
            if last_pose is None:
                raise ln.error("a feature before any VERTEX_SE2 (it belongs to the vertex before)")
            xy = ln.numbers(2, ("x", "y"))
            graph.sightings.append(Sighting(last_pose, -1, xy, _covariance(ln, 4, 2), None, ln))
        elif tag == "EDGE_PRIOR_SE2":
            if graph.prior is not None:
                raise ln.error(
                    f"a second pose prior (the first is on line {graph.prior[3].lineno})"
                )
            mean = ln.numbers(1, ("x", "y", "theta"))
            Jinv = inverse_matrix(right_perturbation_jacobian(mean))
            graph.prior = (ln.integer(0, "id"), mean, congruence(Jinv, _covariance(ln, 4, 3)), ln)
        elif tag == "FIX":
            graph.fixed.append((ln.integer(0, "id"), ln))
    return graph_to_log(
        graph,
        sorted(pose_ids),
        name=name or path.stem,
        truth=truth,
        odometry_frame="end",
        meta={"source": str(path), "format": "g2o", "pose_ids": "file ids sorted, renumbered 0..K"},
    )


def write_g2o(
    log: Log,
    path: str | Path,
    *,
    vertices: Literal["auto", "truth", "dead-reckoning"] = "auto",
    floor_sigma: float = 1e-4,
) -> Path:
    """Write ``log`` as a planar g2o file that g2o and GTSAM's ``readG2o`` read.

    Landmarks keep their ids; pose ``k`` gets id ``n + k`` with ``n`` one past the largest
    landmark id, so the two never clash and :func:`read_g2o` gives the same ids back. The vertex
    values are the initial estimate g2o expects: ``auto`` writes the truth when the Log has a full
    true pose at every pose time (else the dead reckoning) and the true landmark positions (else
    the first-sighting guess). Rows of unknown association become ``DATA_FEATURE_POINTXY`` after
    their pose's vertex.

    Raises
    ------
    DatasetError
        For a range-only row (g2o has no planar range edge) or a singular covariance.
    """
    path = Path(path)
    g = export_graph(log, f"write_g2o {path}", vertices=vertices, floor_sigma=floor_sigma)
    meas = g.meas
    if meas.range_only.any():
        row = int(np.argmax(meas.range_only))
        raise DatasetError(
            f"write_g2o {path}: measurement row {row} is range-only; g2o has no planar range "
            "edge (write PyFG instead)"
        )
    base = max(g.landmarks, default=-1) + 1
    info = inverse_matrix(g.point_cov) if len(meas) else np.zeros((0, 2, 2))
    unknown = meas.landmark_id < 0
    out: list[str] = []
    for k, p in enumerate(g.poses):
        out.append(f"VERTEX_SE2 {base + k} {fmt_all(p[:2])} {fmt(float(wrap(p[2])))}")
        for i in np.flatnonzero(unknown[meas.at_pose(k)]) + meas.at_pose(k).start:
            out.append(
                f"DATA_FEATURE_POINTXY 0 2 {fmt_all(g.point[i])} {fmt_all(upper_triangle(info[i]))}"
            )
    for j, xy in g.landmarks.items():
        out.append(f"VERTEX_XY {j} {fmt_all(xy)}")
    prior_cov = congruence(right_perturbation_jacobian(g.prior_mean), g.prior_cov)
    if np.linalg.eigvalsh(prior_cov).min() <= 0:
        raise DatasetError(
            f"write_g2o {path}: the initial covariance is singular; an information "
            "matrix needs a positive definite one"
        )
    prior_info = inverse_matrix(prior_cov)
    out.append(
        f"EDGE_PRIOR_SE2 {base} {fmt_all(g.prior_mean)} {fmt_all(upper_triangle(prior_info))}"
    )
    if len(g.delta):
        edge_info = inverse_matrix(congruence(right_perturbation_jacobian(g.delta), g.delta_cov))
    for k in range(len(g.delta)):
        out.append(
            f"EDGE_SE2 {base + k} {base + k + 1} {fmt_all(g.delta[k])} "
            f"{fmt_all(upper_triangle(edge_info[k]))}"
        )
    for i in np.flatnonzero(~unknown):
        k, j = int(meas.pose_index[i]), int(meas.landmark_id[i])
        out.append(
            f"EDGE_SE2_XY {base + k} {j} {fmt_all(g.point[i])} {fmt_all(upper_triangle(info[i]))}"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out) + "\n")
    return path

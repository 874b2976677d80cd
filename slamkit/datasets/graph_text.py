"""What the planar graph text formats (PyFG, g2o) share: reading records with errors that name the
file, line and field, and turning a pose graph into a :class:`~slamkit.types.Log` and back.

A 2-D graph file holds pose vertices, landmark vertices, relative-pose edges, pose-landmark
measurements (a point in the pose's frame, or a range) and sometimes a prior on the first pose.
A Log holds one odometry chain and measurement rows, so the mapping is (the readers in
:mod:`slamkit.datasets.pyfg` and :mod:`slamkit.datasets.g2o` fill a :class:`PoseGraph`):

- poses, sorted by the format's key (PyFG: the index in ``A12``; g2o: the vertex id) → pose
  ``0..K``; the edge from pose ``k`` to pose ``k+1`` → ``controls[k]`` (motion model
  ``odometry``) and ``control_cov[k]``. Every consecutive pair needs exactly one such edge; any
  other pose-pose edge (a loop closure) has no place in a Log.
- a point ``(x, y)`` in the pose's frame with covariance ``Σ`` → a range-bearing row
  ``r = ‖(x, y)‖``, ``b = atan2(y, x)`` with ``R = J Σ Jᵀ``, ``J = ∂(r, b)/∂(x, y)`` (first
  order; the writer inverts it at the same point, so a round trip is exact to print precision).
- a range ``r`` with variance ``σ²`` → a range-only row (bearing NaN, ``R = diag(σ², 1)``; the
  bearing variance is unused).
- the vertex values → the Log's truth, or nothing (see ``truth`` in :func:`graph_to_log`).

Odometry covariance conventions differ by format and are converted on the way in and out: the Log's
``control_cov`` is the covariance of the increment ``(dx, dy, dθ)`` added in the start pose's frame
(:mod:`slamkit.types`); g2o's ``EDGE_SE2`` (like GTSAM's ``BetweenFactor``) puts the error on the
right, ``z ⊕ e``, so its translation error is in the end pose's frame:
``Σ_e = J Q Jᵀ`` with ``J = blockdiag(R(θ_z)ᵀ, 1)``. PyFG's ``EDGE_SE2`` follows the start-frame
model of CORA (Papalia et al. 2024), ``t_j = t_i + R_i t_ij + ε``, which is the Log's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray, rotation, transform_points, wrap
from slamkit.models import motion_model
from slamkit.models.motion import cumulative_compose
from slamkit.types import Log, Measurements, MotionSpec, Truth

__all__ = [
    "DEFAULT_PRIOR_SIGMAS",
    "Edge",
    "GraphExport",
    "Line",
    "PoseGraph",
    "Sighting",
    "TruthMode",
    "congruence",
    "export_graph",
    "first_sightings",
    "fmt",
    "fmt_all",
    "graph_to_log",
    "inverse_matrix",
    "point_to_range_bearing",
    "range_bearing_to_point",
    "read_lines",
    "right_perturbation_jacobian",
    "symmetric_from_upper",
    "upper_triangle",
]

#: How vertex values are read: ``vertices`` (truth: pose and landmark vertices), ``landmarks``
#: (only the landmark vertices are truth), ``none``, or ``auto`` (see :func:`graph_to_log`).
TruthMode = Literal["auto", "vertices", "landmarks", "none"]
TRUTH_MODES: tuple[str, ...] = ("auto", "vertices", "landmarks", "none")

#: Prior σ (x, y [m], θ [rad]) on the first pose of a file that gives none.
DEFAULT_PRIOR_SIGMAS = (0.01, 0.01, 0.01)

#: Vertex values within this fraction of the run's extent (plus the same in metres) of what the
#: odometry and the measurements alone give are taken to be that initial guess, not truth. Print
#: rounding stays far below it (g2o's six significant digits: 5e-4 m on a 217 m run).
GUESS_RTOL = 1e-4
#: The same for headings [rad].
GUESS_ATOL_THETA = 1e-3

#: The bearing variance put on range-only rows (unused by every estimator).
RANGE_ONLY_BEARING_VAR = 1.0


# --------------------------------------------------------------------------------------------
# records


@dataclass(frozen=True)
class Line:
    """One record: ``tag`` and its whitespace-separated fields, with where it came from."""

    path: str
    lineno: int
    tag: str
    fields: tuple[str, ...]

    def error(self, what: str) -> DatasetError:
        return DatasetError(f"{self.path}: line {self.lineno}: {self.tag}: {what}")

    def need(self, layout: Sequence[str]) -> None:
        """Refuse a record whose field count is not ``len(layout)``, naming the layout."""
        if len(self.fields) != len(layout):
            raise self.error(
                f"needs {len(layout)} fields ({' '.join(layout)}), found {len(self.fields)}"
            )

    def number(self, i: int, name: str) -> float:
        token = self.fields[i]
        try:
            value = float(token)
        except ValueError:
            raise self.error(f"field '{name}' is {token!r}, not a number") from None
        if not np.isfinite(value):
            raise self.error(f"field '{name}' is {token!r}, not a finite number")
        return value

    def numbers(self, start: int, names: Sequence[str]) -> FloatArray:
        return np.array([self.number(start + i, n) for i, n in enumerate(names)])

    def integer(self, i: int, name: str) -> int:
        token = self.fields[i]
        if not token.isdigit():
            raise self.error(f"field '{name}' is {token!r}, not a non-negative integer id")
        return int(token)

    def matrix(self, start: int, n: int, name: str, *, positive: bool = True) -> FloatArray:
        """The symmetric ``(n, n)`` matrix whose upper triangle, row by row, starts at ``start``;
        with ``positive``, refuse one that is not positive definite (naming the field)."""
        names = [f"{name}[{i}{j}]" for i in range(n) for j in range(i, n)]
        M = symmetric_from_upper(self.numbers(start, names), n)
        if positive and np.linalg.eigvalsh(M).min() <= 0:
            raise self.error(f"field '{name}' is not positive definite: {M.tolist()}")
        return M


def read_lines(path: str | Path) -> Iterator[Line]:
    """The records of a text file (blank lines and ``#`` comments skipped).

    Raises
    ------
    DatasetError
        If the file cannot be read.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{p}: cannot read ({exc})") from None
    for lineno, raw in enumerate(text.splitlines(), 1):
        parts = raw.split()
        if parts and not parts[0].startswith("#"):
            yield Line(str(p), lineno, parts[0], tuple(parts[1:]))


def symmetric_from_upper(values: ArrayLike, n: int) -> FloatArray:
    """The symmetric matrix whose upper triangle, row by row, is ``values``."""
    M = np.zeros((n, n))
    M[np.triu_indices(n)] = np.asarray(values, dtype=float)
    return M + np.triu(M, 1).T


def upper_triangle(M: ArrayLike) -> FloatArray:
    """The upper triangle of a square matrix, row by row (the layout of both formats)."""
    M = np.asarray(M, dtype=float)
    return M[np.triu_indices(M.shape[-1])]


# --------------------------------------------------------------------------------------------
# Cartesian ↔ polar measurements


def _polar_jacobian(xy: FloatArray) -> FloatArray:
    """``∂(r, b)/∂(x, y)`` at points ``(..., 2)``."""
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    r = np.sqrt(r2)
    J = np.empty((*xy.shape[:-1], 2, 2))
    J[..., 0, 0], J[..., 0, 1] = x / r, y / r
    J[..., 1, 0], J[..., 1, 1] = -y / r2, x / r2
    return J


def point_to_range_bearing(xy: ArrayLike, cov: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Points ``(M, 2)`` in the sensor frame with covariances ``(M, 2, 2)`` as ``(M, 2)``
    range-bearing and ``R = J Σ Jᵀ`` (``J = ∂(r, b)/∂(x, y)``, first order)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    cov = np.asarray(cov, dtype=float).reshape(-1, 2, 2)
    rb = np.stack([np.hypot(xy[:, 0], xy[:, 1]), np.arctan2(xy[:, 1], xy[:, 0])], -1)
    J = _polar_jacobian(xy)
    R = J @ cov @ np.swapaxes(J, -1, -2)
    return rb, 0.5 * (R + np.swapaxes(R, -1, -2))


def range_bearing_to_point(rb: ArrayLike, R: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The inverse of :func:`point_to_range_bearing`: ``Σ = J⁻¹ R J⁻ᵀ`` at the same point."""
    rb = np.asarray(rb, dtype=float).reshape(-1, 2)
    R = np.asarray(R, dtype=float).reshape(-1, 2, 2)
    xy = rb[:, :1] * np.stack([np.cos(rb[:, 1]), np.sin(rb[:, 1])], -1)
    Jinv = inverse_matrix(_polar_jacobian(xy))
    S = Jinv @ R @ np.swapaxes(Jinv, -1, -2)
    return xy, 0.5 * (S + np.swapaxes(S, -1, -2))


def right_perturbation_jacobian(delta: FloatArray) -> FloatArray:
    """``blockdiag(R(θ)ᵀ, 1)`` per increment ``(..., 3)``: maps a start-frame covariance of the
    increment to the end-frame one of a right-perturbation edge (see the module docstring)."""
    J = np.zeros((*delta.shape[:-1], 3, 3))
    J[..., :2, :2] = np.swapaxes(rotation(delta[..., 2]), -1, -2)
    J[..., 2, 2] = 1.0
    return J


def inverse_matrix(M: ArrayLike) -> FloatArray:
    """``M⁻¹`` of a square matrix or a stack of them."""
    return np.asarray(np.linalg.inv(np.asarray(M, dtype=float)), dtype=np.float64)


def congruence(J: FloatArray, P: FloatArray) -> FloatArray:
    """``J P Jᵀ``, symmetrised."""
    S = J @ P @ np.swapaxes(J, -1, -2)
    return 0.5 * (S + np.swapaxes(S, -1, -2))


# --------------------------------------------------------------------------------------------
# the pose graph a reader fills


@dataclass(frozen=True)
class Edge:
    a: Hashable
    b: Hashable
    z: FloatArray
    cov: FloatArray  # the Log's convention: start-frame covariance of (dx, dy, dθ)
    line: Line


@dataclass(frozen=True)
class Sighting:
    pose: Hashable
    landmark: int  # -1: unknown
    value: FloatArray  # (2,) point in the pose frame, or (1,) range
    cov: FloatArray  # (2, 2) or (1, 1)
    time: float | None
    line: Line


@dataclass
class PoseGraph:
    """The content of a graph file a Log can carry, filled record by record by a reader.

    ``strict``: a record the Log cannot carry raises; otherwise it is dropped and counted in
    ``dropped`` (by what it is), which ends up in ``Log.meta['dropped']``.
    """

    source: str
    strict: bool = True
    pose_values: dict[Hashable, FloatArray] = field(default_factory=dict)
    pose_times: dict[Hashable, float] = field(default_factory=dict)
    pose_lines: dict[Hashable, Line] = field(default_factory=dict)
    landmark_values: dict[int, FloatArray] = field(default_factory=dict)
    edges: list[Edge] = field(default_factory=list)
    sightings: list[Sighting] = field(default_factory=list)
    prior: tuple[Hashable, FloatArray, FloatArray, Line] | None = None
    fixed: list[tuple[Hashable, Line]] = field(default_factory=list)
    dropped: dict[str, int] = field(default_factory=dict)

    def unsupported(self, line: Line, what: str) -> None:
        """A record with no place in a Log: raise (strict) or count it."""
        if self.strict:
            raise line.error(f"{what}; read with strict=False to drop such records")
        self.dropped[what] = self.dropped.get(what, 0) + 1

    def add_pose(self, key: Hashable, value: FloatArray | None, time: float | None, line: Line):
        if key in self.pose_lines:
            first = self.pose_lines[key].lineno
            raise line.error(f"pose {key!r} is defined twice (first on line {first})")
        self.pose_lines[key] = line
        if value is not None:
            self.pose_values[key] = value
        if time is not None:
            self.pose_times[key] = time

    def add_landmark(self, lid: int, value: FloatArray, line: Line) -> None:
        if lid in self.landmark_values:
            raise line.error(f"landmark {lid} is defined twice")
        self.landmark_values[lid] = value


def _chain(graph: PoseGraph, order: Sequence[Hashable]) -> tuple[FloatArray, FloatArray]:
    """Controls ``(K, 3)`` and their covariances from the edges between consecutive poses."""
    index = {key: k for k, key in enumerate(order)}
    K = len(order) - 1
    z = np.full((K, 3), np.nan)
    cov = np.zeros((K, 3, 3))
    lines: dict[int, Line] = {}
    for e in graph.edges:
        for key in (e.a, e.b):
            if key not in index:
                raise e.line.error(f"pose {key!r} is not a pose of the file")
        k = index[e.a]
        if index[e.b] != k + 1:
            graph.unsupported(
                e.line,
                "a pose-pose edge other than odometry between consecutive poses "
                "(a loop closure; a Log holds one odometry chain)",
            )
            continue
        if k in lines:
            raise e.line.error(
                f"a second odometry edge {e.a!r} → {e.b!r} (the first is on line {lines[k].lineno})"
            )
        lines[k] = e.line
        z[k], cov[k] = e.z, e.cov
    missing = [k for k in range(K) if k not in lines]
    if missing:
        k = missing[0]
        raise DatasetError(
            f"{graph.source}: no odometry edge from pose {order[k]!r} to pose {order[k + 1]!r} "
            f"({len(missing)} missing in all): the poses must form one chain"
        )
    return z, cov


def _collapse(stack: FloatArray) -> FloatArray:
    """One matrix when every one of a stack is the same (to 1e-12 relative, the rounding of a
    frame change), else the stack."""
    if len(stack) and np.allclose(stack, stack[0], rtol=1e-12, atol=1e-12 * np.abs(stack).max()):
        return np.array(stack[0])
    return stack


def _extent(poses: FloatArray) -> float:
    return float(np.abs(poses[:, :2]).max()) if len(poses) else 0.0


def _are_guesses(values: FloatArray, guesses: FloatArray, extent: float, angle: bool) -> bool:
    """Whether ``values`` equal ``guesses`` to print precision (see :data:`GUESS_RTOL`)."""
    tol = GUESS_RTOL * (1.0 + extent)
    d = np.abs(values[:, :2] - guesses[:, :2])
    if d.size and d.max() > tol:
        return False
    return (
        not angle
        or not len(values)
        or bool(np.abs(wrap(values[:, 2] - guesses[:, 2])).max() <= GUESS_ATOL_THETA)
    )


def first_sightings(
    poses: FloatArray, meas: Measurements, offset: FloatArray
) -> dict[int, FloatArray]:
    """The position of each landmark from its first row seen from ``poses``: the point for a
    range-bearing row, the range straight ahead of the sensor for a range-only one. This is the
    deterministic initial guess :func:`export_graph` writes for a landmark without truth, and the
    one :func:`graph_to_log` recognises as no truth."""
    out: dict[int, FloatArray] = {}
    lids = meas.landmark_id
    for lid in np.unique(lids[lids >= 0]):
        row = int(np.argmax(lids == lid))
        b = 0.0 if np.isnan(meas.bearing[row]) else float(meas.bearing[row])
        r = float(meas.range[row])
        local = transform_points(offset, [r * np.cos(b), r * np.sin(b)])
        out[int(lid)] = transform_points(poses[meas.pose_index[row]], local)
    return out


def graph_to_log(
    graph: PoseGraph,
    order: Sequence[Hashable],
    *,
    name: str,
    truth: TruthMode,
    odometry_frame: Literal["start", "end"],
    meta: dict[str, object],
) -> Log:
    """The Log of a filled :class:`PoseGraph` whose poses, sorted, are ``order``.

    Parameters
    ----------
    truth : {"auto", "vertices", "landmarks", "none"}
        What the vertex values are. ``vertices``: the true poses (NaN rows for poses without a
        vertex) and landmark positions; ``landmarks``: only the landmark vertices are truth;
        ``none``: they are initial guesses and are dropped. ``auto`` takes the pose vertices as
        truth unless they are the dead reckoning of the file's own odometry from the first vertex,
        and the landmark vertices unless every one is its first-sighting guess from the pose
        vertices (:func:`first_sightings`), both to print precision: such values carry nothing the
        odometry and measurements do not, so they cannot be truth. ``meta['truth']`` records what
        was decided.
    odometry_frame : {"start", "end"}
        The frame of the edges' translation error: ``end`` (g2o) is converted to the Log's
        ``start`` (see the module docstring).
    """
    src = graph.source
    if truth not in TRUTH_MODES:
        raise DatasetError(f"{src}: unknown truth mode {truth!r}; use one of {TRUTH_MODES}")
    if not order:
        raise DatasetError(f"{src}: no poses")
    K = len(order) - 1
    z, cov = _chain(graph, order)
    if odometry_frame == "end" and K:
        cov = congruence(inverse_matrix(right_perturbation_jacobian(z)), cov)
    index = {key: k for k, key in enumerate(order)}

    # times
    stamps = [graph.pose_times.get(key) for key in order]
    real_times = all(t is not None for t in stamps) and (
        K == 0 or bool((np.diff(np.asarray(stamps, dtype=float)) > 0).all())
    )
    times = np.asarray(stamps, dtype=float) if real_times else np.arange(K + 1, dtype=float)
    meta = dict(meta)
    if not real_times:
        meta["time_unit"] = "pose index (the file's timestamps are absent or not increasing)"

    # the prior
    x0 = graph.pose_values.get(order[0], np.zeros(3))
    P0 = np.diag(np.square(DEFAULT_PRIOR_SIGMAS))
    if graph.prior is not None:
        key, mean, pcov, line = graph.prior
        if key != order[0]:
            graph.unsupported(line, "a prior on a pose other than the first")
        else:
            x0, P0 = mean, pcov
            meta["prior"] = "from the file"
    if "prior" not in meta:
        fixed = " (the file holds it fixed)" if any(k == order[0] for k, _ in graph.fixed) else ""
        meta["prior"] = (
            f"none in the file{fixed}: the first vertex (or the origin) with σ = "
            f"{DEFAULT_PRIOR_SIGMAS}"
        )

    # measurements
    rows = sorted(graph.sightings, key=lambda s: index.get(s.pose, -1))
    for s in rows:
        if s.pose not in index:
            raise s.line.error(f"pose {s.pose!r} is not a pose of the file")
    m = len(rows)
    pose_index = np.array([index[s.pose] for s in rows], dtype=np.int64)
    lid = np.array([s.landmark for s in rows], dtype=np.int64)
    rng, brg = np.zeros(m), np.full(m, np.nan)
    R = np.zeros((m, 2, 2))
    R[:, 1, 1] = RANGE_ONLY_BEARING_VAR
    point = np.array([s.value.size == 2 for s in rows], dtype=bool)
    for i, s in enumerate(rows):
        if not point[i]:
            rng[i], R[i, 0, 0] = s.value[0], s.cov[0, 0]
    if point.any():
        xy = np.array([s.value for s, p in zip(rows, point, strict=True) if p])
        sxy = np.array([s.cov for s, p in zip(rows, point, strict=True) if p])
        at_origin = np.hypot(xy[:, 0], xy[:, 1]) == 0
        if at_origin.any():
            bad = [s for s, p in zip(rows, point, strict=True) if p][int(np.argmax(at_origin))]
            raise bad.line.error("the point is at the pose itself: it has no bearing")
        rb, Rp = point_to_range_bearing(xy, sxy)
        rng[point], brg[point], R[point] = rb[:, 0], rb[:, 1], Rp
    row_time = np.array(
        [s.time if (real_times and s.time is not None) else times[index[s.pose]] for s in rows],
        dtype=float,
    )
    meas = Measurements(pose_index, lid, rng, brg, row_time, source=src)

    # truth
    controls = z
    verts = np.full((K + 1, 3), np.nan)
    for key, v in graph.pose_values.items():
        verts[index[key]] = v
    has_vert = np.isfinite(verts).all(axis=1)
    pose_truth = truth == "vertices"
    lm_truth = truth in ("vertices", "landmarks")
    if truth == "auto":
        dr = cumulative_compose(verts[0] if has_vert[0] else x0, controls)
        extent = _extent(dr)
        pose_truth = bool(has_vert.any()) and not _are_guesses(
            verts[has_vert], dr[has_vert], extent, angle=True
        )
        guess_from = np.where(has_vert[:, None], verts, dr)
        guesses = first_sightings(guess_from, meas, np.zeros(3))
        ids = [i for i in graph.landmark_values if i in guesses]
        lm_truth = bool(graph.landmark_values) and (
            len(ids) < len(graph.landmark_values)
            or not _are_guesses(
                np.array([graph.landmark_values[i] for i in ids]),
                np.array([guesses[i] for i in ids]),
                max(extent, _extent(np.array([graph.landmark_values[i] for i in ids]))),
                angle=False,
            )
        )
    has_truth = (pose_truth and has_vert.any()) or (lm_truth and graph.landmark_values)
    truth_obj = None
    if has_truth:
        truth_obj = Truth(
            times,
            verts if pose_truth else np.full((K + 1, 3), np.nan),
            dict(graph.landmark_values) if lm_truth else {},
            source=src,
        )
    meta["truth"] = {
        (True, True): "pose and landmark vertices",
        (True, False): "pose vertices (landmark vertices are initial guesses)",
        (False, True): "landmark vertices only (pose vertices absent or the dead reckoning)",
        (False, False): "none (vertex values are absent or initial guesses)",
    }[(bool(pose_truth and has_vert.any()), bool(lm_truth and graph.landmark_values))]
    if graph.dropped:
        meta["dropped"] = dict(graph.dropped)
    meta.setdefault("source", src)
    return Log(
        name=name,
        times=times,
        controls=controls,
        motion=MotionSpec("odometry"),
        control_cov=_collapse(cov) if K else np.diag(np.square(DEFAULT_PRIOR_SIGMAS)),
        measurements=meas,
        meas_cov=_collapse(R) if m else np.diag([1.0, RANGE_ONLY_BEARING_VAR]),
        initial_pose=x0,
        initial_cov=P0,
        truth=truth_obj,
        meta=meta,
    )


# --------------------------------------------------------------------------------------------
# a Log as a pose graph, for the writers


@dataclass(frozen=True, eq=False)
class GraphExport:
    """A Log as a writer sees it (every array in the Log's conventions).

    ``poses`` are the vertex values (truth or dead reckoning, ``vertex_values`` says which);
    ``delta``/``delta_cov`` the per-step increments and their start-frame covariances;
    ``landmarks`` a position per measured or true landmark id (truth where known, else the
    first-sighting guess); ``point``/``point_cov`` the range-bearing rows as points in the body
    frame (NaN for range-only rows).
    """

    times: FloatArray
    poses: FloatArray
    vertex_values: str
    delta: FloatArray
    delta_cov: FloatArray
    prior_mean: FloatArray
    prior_cov: FloatArray
    landmarks: dict[int, FloatArray]
    meas: Measurements
    point: FloatArray
    point_cov: FloatArray
    range_var: FloatArray


def export_graph(
    log: Log,
    where: str,
    *,
    vertices: Literal["auto", "truth", "dead-reckoning"] = "auto",
    floor_sigma: float = 1e-4,
    error: Callable[[str], DatasetError] | None = None,
) -> GraphExport:
    """The Log's content as a writer needs it.

    ``vertices``: ``auto`` writes the true poses when the Log has a heading and a position for
    every pose at the pose times, else the dead reckoning from the initial pose; ``truth``
    requires them. Controls of a velocity or Ackermann model become their body-frame increments
    ``f(0, u, dt)`` with covariance ``G Q Gᵀ + floor_sigma² I`` (rank-deficient without the floor).
    The sensor offset is folded into the points (exact); a range-only row needs a sensor at the
    body origin. A Log whose ranges read ``r = s·d`` (``range_scale`` s, e.g. Plaza's calibrated
    1.07) is written as the ranges ``r / s`` with σ / s, which neither format can scale: the
    same factors, so a solver reading the file solves the graph slamkit's smoothers do.
    """
    fail = error or (lambda what: DatasetError(f"{where}: {what}"))
    K = log.num_steps
    model = motion_model(log.motion)
    zero = np.zeros((K, 3))
    delta = model.predict(zero, log.controls, log.dt)
    Q = np.broadcast_to(log.control_cov, (K, log.motion.control_dim, log.motion.control_dim))
    if log.motion.kind == "odometry":
        cov = np.array(Q)
    else:
        _, G = model.jacobians(zero, log.controls, log.dt)
        cov = congruence(G, Q) + floor_sigma**2 * np.eye(3)
    singular = np.linalg.eigvalsh(cov).min(axis=-1) <= 0 if K else np.zeros(0, bool)
    if singular.any():
        k = int(np.argmax(singular))
        raise fail(
            f"the odometry covariance of step {k} is singular ({cov[k].tolist()}); both "
            "formats need a positive definite one"
        )
    dr = cumulative_compose(log.initial_pose, delta)
    tr = log.truth
    dense = (
        tr is not None
        and len(tr.times) == len(log.times)
        and bool(np.allclose(tr.times, log.times, rtol=0, atol=1e-9))
        and bool(np.isfinite(tr.poses).all())
    )
    if vertices == "truth" and not dense:
        raise fail("vertices='truth' needs a true pose (with heading) at every pose time")
    use_truth = dense and vertices != "dead-reckoning"
    poses = np.array(tr.poses) if use_truth and tr is not None else dr
    meas = log.measurements
    if log.range_scale != 1.0:  # r = s·d + v is the range r/s = d + v/s the formats hold
        meas = dataclasses.replace(meas, range=meas.range / log.range_scale)
    off = log.sensor_offset
    ro = np.asarray(meas.range_only, dtype=bool)
    if ro.any() and np.hypot(off[0], off[1]) > 0:
        raise fail(
            f"range-only rows from a sensor at {off[:2].tolist()} off the body origin "
            "cannot be written as pose-landmark ranges"
        )
    R = np.broadcast_to(log.meas_cov, (len(meas), 2, 2))
    if log.range_scale != 1.0:
        unscale = np.diag([1.0 / log.range_scale, 1.0])
        R = unscale @ R @ unscale
    point = np.full((len(meas), 2), np.nan)
    point_cov = np.full((len(meas), 2, 2), np.nan)
    if (~ro).any():
        xy, S = range_bearing_to_point(np.stack([meas.range, meas.bearing], -1)[~ro], R[~ro])
        rot = rotation(off[2])
        point[~ro] = transform_points(off, xy)
        point_cov[~ro] = congruence(np.broadcast_to(rot, S.shape), S)
    landmarks = first_sightings(poses, meas, off)
    if tr is not None:
        landmarks.update({int(i): np.asarray(p) for i, p in tr.landmarks.items()})
    return GraphExport(
        times=log.times,
        poses=poses,
        vertex_values="truth" if use_truth else "dead-reckoning",
        delta=delta,
        delta_cov=cov,
        prior_mean=log.initial_pose,
        prior_cov=log.initial_cov,
        landmarks=dict(sorted(landmarks.items())),
        meas=meas,
        point=point,
        point_cov=point_cov,
        range_var=np.array(R[:, 0, 0]),
    )


def fmt(x: float) -> str:
    """A number as both formats write it: 12 significant digits, no negative zero."""
    s = f"{float(x):.12g}"
    return "0" if s == "-0" else s


def fmt_all(values: ArrayLike) -> str:
    return " ".join(fmt(v) for v in np.asarray(values, dtype=float).ravel())

"""The built-in simulated worlds, registered as ``sim-*`` datasets.

========================  ======================================================================
``sim-floor``             the Hf SLAM paper §4 / Table 1 "floor": 17 features, 18 waypoints,
                          16 × 17 m, Ackermann car, range-bearing sensor with 15 m range.
``sim-large``             the Hf SLAM paper §4 / Table 1 "Victoria Park" simulation: 73 features,
                          79 waypoints, 250 × 300 m, 30 m range.
``sim-pythonrobotics``    PythonRobotics' FastSLAM set-up: 8 landmarks, unicycle circle,
                          DT 0.1 s, 500 steps, 20 m range (``shared/data/pythonrobotics_sim``).
``sim-webmap``            Tim Bailey's ``example_webmap`` (35 landmarks, 17 waypoints) with his
                          configuration values, read from a data directory.
``sim-beacons``           a range-only beacon field (:func:`beacon_field`; any number of
                          beacons for cost-against-size studies; 16 registered).
========================  ======================================================================

The Hf SLAM paper does not print its maps: the floor and large layouts here are **ours**, built by a
fixed construction (no random draw, nothing depends on the run's seed): a closed tour of waypoints
evenly spaced along a smooth closed curve through the area, the vehicle starting on the last
waypoint and heading for the first, so the tour closes a loop; features placed evenly along the
tour, alternately left and right of it at a few fixed lateral offsets, so the vehicle sees several
at a time.

A registered loader takes ``(data_dir, seed)``; ``seed=None`` means 0, and the run is
``simulate(world, numpy.random.default_rng(seed))``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from slamkit.datasets.registry import DatasetInfo, find_data_file, register
from slamkit.datasets.simulator import (
    OpenLoop,
    SensorSpec,
    SimConfig,
    Vehicle,
    WaypointFollower,
    World,
    simulate,
)
from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray
from slamkit.types import Log

__all__ = [
    "BAILEY_WEBMAP_FILE",
    "bailey_world",
    "beacon_field",
    "floor_world",
    "large_world",
    "pythonrobotics_world",
    "read_bailey_map",
    "webmap_world",
    "write_bailey_map",
]

DEG = math.pi / 180.0

# --------------------------------------------------------------------------------------------
# fixed layout construction


def _resample_closed(
    points: FloatArray, n: int, phase: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """``n`` points evenly spaced by arc length along the closed polyline ``points``, starting at
    fraction ``phase`` of the length, and the unit left normals there."""
    closed = np.vstack([points, points[:1]])
    seg = np.diff(closed, axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    target = (phase + np.arange(n) / n) % 1.0 * s[-1]
    i = np.clip(np.searchsorted(s, target, side="right") - 1, 0, len(seg) - 1)
    f = (target - s[i]) / (s[i + 1] - s[i])
    pts = closed[i] + f[:, None] * seg[i]
    tangent = seg[i] / np.hypot(seg[i, 0], seg[i, 1])[:, None]
    return pts, np.column_stack([-tangent[:, 1], tangent[:, 0]])


def _tour_world_layout(
    curve: FloatArray, n_waypoints: int, n_features: int, offsets: Sequence[float]
) -> tuple[FloatArray, FloatArray, tuple[float, float, float]]:
    """Waypoints along ``curve``, features beside it, and the start pose (see module docstring)."""
    wp, _ = _resample_closed(curve, n_waypoints, phase=1.0 / n_waypoints)
    pts, normal = _resample_closed(curve, n_features, phase=0.5 / n_features)
    side = np.where(np.arange(n_features) % 2 == 0, 1.0, -1.0)
    lateral = side * np.resize(np.asarray(offsets, dtype=float), n_features)
    features = pts + lateral[:, None] * normal
    start = wp[-1]
    heading = math.atan2(wp[0, 1] - start[1], wp[0, 0] - start[0])
    return wp, features, (float(start[0]), float(start[1]), heading)


def _superellipse(
    centre: tuple[float, float], a: float, b: float, p: float, n: int = 2000
) -> FloatArray:
    """``|x/a|^p + |y/b|^p = 1`` about ``centre`` (a rounded rectangle for p = 4)."""
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    return np.column_stack(
        [
            centre[0] + a * np.sign(c) * np.abs(c) ** (2.0 / p),
            centre[1] + b * np.sign(s) * np.abs(s) ** (2.0 / p),
        ]
    )


def _lobed(
    lobes: int, amplitude: float, size: tuple[float, float], margin: float, n: int = 4000
) -> FloatArray:
    """``r(φ) = 1 + amplitude cos(lobes φ)``, stretched to fill ``size`` less ``margin``."""
    phi = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    r = 1.0 + amplitude * np.cos(lobes * phi)
    pts = np.column_stack([r * np.cos(phi), r * np.sin(phi)])
    lo, hi = pts.min(0), pts.max(0)
    return (pts - lo) / (hi - lo) * (np.asarray(size) - 2 * margin) + margin


# --------------------------------------------------------------------------------------------
# the Hf SLAM paper §4: the floor and the large area

#: The Hf SLAM paper §4: σ_v = 0.2 m/s, σ_steer = 3° (control); σ_r = 0.1 m, σ_b = 1° (sensor); max
#: steer 25°, max steer rate 15°/s (the text's units are garbled; read so); wheelbase 1 m (the
#: text's "wheel diameter of 1 m", read as the wheelbase).
HF_PAPER_CONTROL_SIGMAS = (0.2, 3.0 * DEG)
HF_PAPER_RANGE_SIGMA = 0.1
HF_PAPER_BEARING_SIGMA = 1.0 * DEG
HF_PAPER_MAX_STEER = 25.0 * DEG
HF_PAPER_MAX_STEER_RATE = 15.0 * DEG
HF_PAPER_WHEELBASE = 1.0
#: The Hf SLAM paper's experiments ran on PythonRobotics' code: its control period, one observation
#: a step.
HF_PAPER_DT = 0.1


def _paper_car_world(
    name: str,
    wp: FloatArray,
    features: FloatArray,
    start: tuple[float, float, float],
    speed: float,
    max_range: float,
    area: str,
) -> World:
    """A tour of the Hf SLAM paper's simulations: its Ackermann car (steering limits, noise, dt)
    and bearing-range sensor to ``max_range`` on our layout ``wp``, ``features``, ``start``."""
    return World(
        name=name,
        landmarks=features,
        waypoints=wp,
        vehicle=Vehicle(
            "ackermann",
            speed,
            HF_PAPER_MAX_STEER,
            HF_PAPER_MAX_STEER_RATE,
            wheelbase=HF_PAPER_WHEELBASE,
        ),
        controller=WaypointFollower(at_waypoint=1.0, n_loops=1),
        sensor=SensorSpec("bearing-range", max_range, HF_PAPER_RANGE_SIGMA, HF_PAPER_BEARING_SIGMA),
        control_sigmas=HF_PAPER_CONTROL_SIGMAS,
        dt=HF_PAPER_DT,
        initial_pose=start,
        source=f"the Hf SLAM paper §4 / Table 1 {area} (noise and limits); layout by slamkit",
    )


def floor_world(speed: float = 1.0) -> World:
    """``sim-floor``: the Hf SLAM paper, Table 1 "floor" — 17 features, 18 waypoints, 16 × 17 m,
    15 m range.

    Layout (ours, fixed): the waypoints lie evenly along a rounded rectangle (superellipse,
    p = 4, semi-axes 5.5 × 6 m about (8, 8.5)) inside the 16 × 17 m area ``[0, 16] × [0, 17]``;
    the features beside it at 1-2 m, alternately left and right. The Hf SLAM paper's noise and
    steering limits; all-round field of view (PythonRobotics' sensor).

    ``speed`` is 1 m/s, below the Hf SLAM paper's 3 m/s maximum: a car steering at 15°/s cannot
    follow waypoints 2.2 m apart that fast. Measured with :func:`drive`: at 3 m/s it overshoots the
    corners and circles back, leaving the area by 4 m (x from −4.3 to 18.4 m); at 2 m/s it orbits
    waypoint 9 for ever; at 1.5 and 1 m/s it follows the tour (270 and 398 steps).
    """
    wp, features, start = _tour_world_layout(
        _superellipse((8.0, 8.5), 5.5, 6.0, 4.0), 18, 17, (1.5, 2.0, 1.0)
    )
    return _paper_car_world("sim-floor", wp, features, start, speed, 15.0, "floor")


def large_world(speed: float = 3.0) -> World:
    """``sim-large``: the Hf SLAM paper, Table 1 "Victoria Park" simulation — 73 features, 79
    waypoints, 250 × 300 m, 30 m range.

    Layout (ours, fixed): the waypoints lie evenly (≈ 9.7 m apart, a 765 m tour) along a
    three-lobed curve ``r = 1 + 0.3 cos 3φ`` stretched over ``[20, 230] × [20, 280]``; the
    features beside it at 6-15 m, alternately left and right, inside ``[0, 250] × [0, 300]``.
    The Hf SLAM paper's noise and limits, its 3 m/s speed, all-round field of view.
    """
    wp, features, start = _tour_world_layout(
        _lobed(3, 0.3, (250.0, 300.0), 20.0), 79, 73, (8.0, 12.0, 6.0, 15.0)
    )
    return _paper_car_world("sim-large", wp, features, start, speed, 30.0, "large area")


# --------------------------------------------------------------------------------------------
# PythonRobotics


#: PythonRobotics FastSLAM 1.0/2.0 landmarks (shared/data/pythonrobotics_sim/PARAMS.md).
PYTHONROBOTICS_LANDMARKS = (
    (10.0, -2.0),
    (15.0, 10.0),
    (15.0, 15.0),
    (10.0, 20.0),
    (3.0, 15.0),
    (-5.0, 20.0),
    (-5.0, 5.0),
    (-10.0, 15.0),
)


def pythonrobotics_world() -> World:
    """``sim-pythonrobotics``: PythonRobotics' FastSLAM simulation (``PARAMS.md``).

    Unicycle, DT = 0.1 s, 500 steps; ``(v, ω) = 0`` for ``t ≤ 3 s`` then ``(1 m/s, 0.1 rad/s)``
    (a circle; here the first 30 steps are still, with ``t_k = k · DT``; PythonRobotics' summed
    ``time += DT`` passes 3.0 one step earlier, so it has 29); 8 landmarks with known ids; range-bearing, 20 m range, all round, every step.
    PythonRobotics names the noises the other way round (its R is our Q):

    - true control noise (their ``R_SIM``) Q = diag(0.5 m/s, 10°/s)², plus their constant yaw-rate
      offset 0.01 rad/s on every recorded ω (``control_bias``, not part of Q);
    - true measurement noise (their ``Q_SIM``) R = diag(0.3 m, 2°)²;
    - their filter assumes Q = diag(1.0 m/s, 20°/s)² and R = diag(3.0 m, 10°)²
      (``filter_*_sigmas``; ``SimConfig(declared_noise="filter")`` puts them in the Log).
    """
    return World(
        name="sim-pythonrobotics",
        landmarks=np.array(PYTHONROBOTICS_LANDMARKS),
        waypoints=np.zeros((0, 2)),
        vehicle=Vehicle("unicycle", speed=1.0, max_steer=0.1, max_steer_rate=1.0),
        controller=OpenLoop(segments=((0.0, 0.0, 0.0), (3.0, 1.0, 0.1)), n_steps=500),
        sensor=SensorSpec("bearing-range", 20.0, 0.3, 2.0 * DEG),
        control_sigmas=(0.5, 10.0 * DEG),
        dt=0.1,
        control_bias=(0.0, 0.01),
        filter_control_sigmas=(1.0, 20.0 * DEG),
        filter_meas_sigmas=(3.0, 10.0 * DEG),
        source="PythonRobotics FastSLAM1/2 @ b38c510 (shared/data/pythonrobotics_sim/PARAMS.md)",
    )


# --------------------------------------------------------------------------------------------
# Tim Bailey's simulator and its map files

#: Where ``sim-webmap`` looks (relative to the data directory).
BAILEY_WEBMAP_FILE = "bailey_example_webmap/example_webmap.mat"
_BAILEY_HOW_TO_GET = (
    "Get Tim Bailey's example map 'example_webmap.mat' (an ASCII file despite its name; e.g. "
    "bushuhui/fastslam data/example_webmap.mat on GitHub) and put it in "
    "DATA_DIR/bailey_example_webmap/."
)


def read_bailey_map(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """Read one of Bailey's ASCII map files: ``(landmarks (N, 2), waypoints (M, 2))``.

    The format (the ``.mat`` files of bushuhui/fastslam are text, not MATLAB): ``#`` comment
    lines (the first is ``#type columns rows``), then blocks, each a header ``name columns rows``
    followed by ``rows`` lines of ``columns`` numbers; blank lines are ignored. Blocks ``lm``
    (landmarks) and ``wp`` (waypoints), both with 2 columns, are required.

    Raises
    ------
    DataNotFoundError
        If the file does not exist.
    DatasetError
        Naming the file and line for a malformed header, a row with the wrong number of columns or
        a non-number, a block shorter than its header says, a repeated block, or a missing
        ``lm``/``wp`` block.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        from slamkit.errors import DataNotFoundError

        raise DataNotFoundError(f"{path}: no such Bailey map file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read as a text map file ({exc})") from None
    blocks: dict[str, FloatArray] = {}
    lines = [(n + 1, line.split()) for n, line in enumerate(text.splitlines())]
    lines = [(n, tok) for n, tok in lines if tok and not tok[0].startswith("#")]
    i = 0
    while i < len(lines):
        n, tok = lines[i]
        if len(tok) != 3 or not tok[1].isdigit() or not tok[2].isdigit():
            raise DatasetError(
                f"{path}:{n}: expected a block header 'name columns rows', got {' '.join(tok)!r}"
            )
        name, cols, rows = tok[0], int(tok[1]), int(tok[2])
        if name in blocks:
            raise DatasetError(f"{path}:{n}: block '{name}' appears twice")
        data = np.empty((rows, cols))
        for r in range(rows):
            i += 1
            if i >= len(lines):
                raise DatasetError(
                    f"{path}: block '{name}' (line {n}) promises {rows} rows but the file ends "
                    f"after {r}"
                )
            m, vals = lines[i]
            if len(vals) != cols:
                raise DatasetError(
                    f"{path}:{m}: block '{name}' row {r} has {len(vals)} values, expected {cols}"
                )
            try:
                data[r] = [float(v) for v in vals]
            except ValueError:
                raise DatasetError(
                    f"{path}:{m}: block '{name}' row {r} is not numeric: {' '.join(vals)!r}"
                ) from None
            if not np.isfinite(data[r]).all():
                raise DatasetError(f"{path}:{m}: block '{name}' row {r} is not finite")
        blocks[name] = data
        i += 1
    for name, label in (("lm", "landmarks"), ("wp", "waypoints")):
        if name not in blocks:
            raise DatasetError(
                f"{path}: no '{name}' block ({label}); found {sorted(blocks) or 'no blocks'}"
            )
        if blocks[name].shape[1] != 2:
            raise DatasetError(
                f"{path}: block '{name}' has {blocks[name].shape[1]} columns, expected 2 (x y)"
            )
    return blocks["lm"], blocks["wp"]


def write_bailey_map(path: str | Path, landmarks: ArrayLike, waypoints: ArrayLike) -> Path:
    """Write landmarks and waypoints in Bailey's ASCII map format (read by
    :func:`read_bailey_map`); numbers are written with ``repr`` so they read back exactly."""
    path = Path(path)
    out = ["#type columns rows"]
    for name, arr in (("lm", landmarks), ("wp", waypoints)):
        a = np.asarray(arr, dtype=float).reshape(-1, 2)
        out.append(f"{name} 2 {len(a)}")
        out.extend(f"{float(x)!r} {float(y)!r}" for x, y in a)
        out.append("")
    path.write_text("\n".join(out), encoding="utf-8")
    return path


def bailey_world(
    landmarks: ArrayLike,
    waypoints: ArrayLike,
    name: str = "sim-webmap",
    source: str = "Tim Bailey's simulator",
) -> World:
    """A world with Tim Bailey's simulator configuration (``CONFIG_VALUES.md``).

    V = 3 m/s, MAXG = 30°, RATEG = 20°/s, wheelbase 4 m, DT_CONTROLS = 0.025 s, observations every
    8th step (DT_OBSERVE = 0.2 s), σV = 0.3 m/s, σG = 3°, MAX_RANGE = 30 m with his semicircular
    field of view (landmarks in front of the vehicle: half-angle 90°), σR = 0.1 m, σB = 1°,
    AT_WAYPOINT = 1 m, NUMBER_LOOPS = 2, start at the origin heading along x. The truth is
    integrated with :class:`~slamkit.models.AckermannModel` (rear-axle kinematics,
    ``θ̇ = v tan α / L``), not Bailey's front-wheel variant, so the filters' model is exact.
    """
    return World(
        name=name,
        landmarks=np.asarray(landmarks, dtype=float),
        waypoints=np.asarray(waypoints, dtype=float),
        vehicle=Vehicle("ackermann", 3.0, 30.0 * DEG, 20.0 * DEG, wheelbase=4.0),
        controller=WaypointFollower(at_waypoint=1.0, n_loops=2),
        sensor=SensorSpec("bearing-range", 30.0, 0.1, 1.0 * DEG, fov=math.pi / 2, observe_every=8),
        control_sigmas=(0.3, 3.0 * DEG),
        dt=0.025,
        source=source,
    )


def webmap_world(data_dir: str | Path | None = None) -> World:
    """``sim-webmap``: Bailey's ``example_webmap`` map (35 landmarks, 17 waypoints) with
    :func:`bailey_world`'s configuration, read from ``data_dir`` (then ``$SLAMKIT_DATA``).

    Raises
    ------
    DataNotFoundError
        When ``bailey_example_webmap/example_webmap.mat`` is in neither place.
    """
    path = find_data_file(
        BAILEY_WEBMAP_FILE, data_dir, dataset="sim-webmap", how_to_get=_BAILEY_HOW_TO_GET
    )
    lm, wp = read_bailey_map(path)
    return bailey_world(lm, wp, "sim-webmap", source=f"Tim Bailey's simulator, map {path.name}")


# --------------------------------------------------------------------------------------------
# range-only beacon fields


def _halton(n: int, base: int) -> FloatArray:
    """The first ``n`` points (from index 1) of the van der Corput sequence in ``base``."""
    out = np.zeros(n)
    idx = np.arange(1, n + 1)
    f = 1.0
    while (idx > 0).any():
        f /= base
        out += f * (idx % base)
        idx //= base
    return out


def beacon_field(
    n_beacons: int,
    *,
    spacing: float = 15.0,
    max_range: float = 30.0,
    range_sigma: float = 0.5,
    control_sigmas: tuple[float, float] = (0.05, 2.0 * DEG),
    speed: float = 1.0,
    dt: float = 0.1,
    observe_every: int = 5,
    name: str | None = None,
) -> World:
    """A range-only field of ``n_beacons`` beacons, for cost-against-size studies.

    The beacons fill a square of side ``spacing · √n`` (constant density: one per
    ``spacing²``) at the points of the 2-D Halton sequence (bases 2, 3) — a fixed, evenly spread
    layout for any ``n``, not a random draw. A unicycle drives a closed lawn-mower tour: an even
    number of lanes at most ``max_range`` apart across the square, then back along the left edge
    to the start, so every beacon comes within range. Ranges (no bearing, all round) are taken
    every ``observe_every`` steps with noise σ = ``range_sigma``; the defaults (0.5 m, 2 Hz,
    1 m/s) are ours, loosely UWB-like.
    """
    if n_beacons < 1:
        raise DatasetError(f"beacon_field: need at least one beacon, got {n_beacons!r}")
    side = spacing * math.sqrt(n_beacons)
    beacons = side * np.column_stack([_halton(n_beacons, 2), _halton(n_beacons, 3)])
    lanes = max(2, math.ceil(side / max_range))
    lanes += lanes % 2
    y = (np.arange(lanes) + 0.5) * side / lanes
    wp: list[tuple[float, float]] = []
    for i, yi in enumerate(y):
        xs = (0.0, side) if i % 2 == 0 else (side, 0.0)
        wp.extend([(xs[0], float(yi)), (xs[1], float(yi))])
    back = -min(spacing, 5.0)
    wp.extend([(back, float(y[-1])), (back, float(y[0])), (0.0, float(y[0]))])
    wp = wp[1:]  # the start is the first lane's first point
    return World(
        name=name
        or ("sim-beacons" if n_beacons == DEFAULT_BEACONS else f"sim-beacons-{n_beacons}"),
        landmarks=beacons,
        waypoints=np.array(wp),
        vehicle=Vehicle("unicycle", speed, max_steer=0.5, max_steer_rate=1.0, steer_gain=1.0),
        controller=WaypointFollower(at_waypoint=1.0, n_loops=1),
        sensor=SensorSpec("range", max_range, range_sigma, observe_every=observe_every),
        control_sigmas=control_sigmas,
        dt=dt,
        initial_pose=(0.0, float(y[0]), 0.0),
        source=f"range-only beacon field, {n_beacons} beacons (slamkit)",
    )


# --------------------------------------------------------------------------------------------
# registration

#: Number of beacons of the registered ``sim-beacons`` field.
DEFAULT_BEACONS = 16


def _register_world(
    name: str,
    description: str,
    size: str,
    world: Callable[[Path | None], World],
    *,
    source: str = "simulated (seeded; bit-identical for the same seed)",
    needs: tuple[str, ...] = (),
    how_to_get: str = "",
) -> None:
    """Register ``name``: ``world(data_dir)`` simulated with ``default_rng(seed)`` (seed 0 when
    none is given)."""

    def loader(data_dir: Path | None, seed: int | None) -> Log:
        s = 0 if seed is None else int(seed)
        return simulate(world(data_dir), np.random.default_rng(s), SimConfig(), seed=s)

    register(
        DatasetInfo(
            name=name,
            kind="simulated",
            description=description,
            size=size,
            source=source,
            loader=loader,
            needs=needs,
            how_to_get=how_to_get,
        )
    )


def _register_all() -> None:
    _register_world(
        "sim-floor",
        "the Hf SLAM paper's floor: Ackermann car on an 18-waypoint tour, range-bearing sensor "
        "(15 m), the paper's noise",
        "17 features, 18 waypoints, 16 × 17 m, 399 poses (dt 0.1 s)",
        lambda _d: floor_world(),
    )
    _register_world(
        "sim-large",
        "the Hf SLAM paper's large area ('Victoria Park' simulation): Ackermann car, "
        "range-bearing sensor (30 m), the paper's noise",
        "73 features, 79 waypoints, 250 × 300 m, 2548 poses (dt 0.1 s)",
        lambda _d: large_world(),
    )
    _register_world(
        "sim-pythonrobotics",
        "PythonRobotics FastSLAM set-up: unicycle circle, 8 landmarks, range-bearing (20 m); "
        "control_cov/meas_cov hold the true noise, meta the filter's",
        "8 landmarks, 501 poses (dt 0.1 s)",
        lambda _d: pythonrobotics_world(),
    )
    _register_world(
        "sim-webmap",
        "Tim Bailey's simulator on his example_webmap (2 loops, 30 m semicircular range-bearing "
        "sensor)",
        "35 landmarks, 17 waypoints, ~18000 poses (dt 0.025 s)",
        webmap_world,
        source=f"simulated on DATA_DIR/{BAILEY_WEBMAP_FILE}",
        needs=(BAILEY_WEBMAP_FILE,),
        how_to_get=_BAILEY_HOW_TO_GET,
    )
    _register_world(
        "sim-beacons",
        "range-only beacon field, unicycle lawn-mower tour (beacon_field(n) builds one of any "
        "size)",
        f"{DEFAULT_BEACONS} beacons, 60 × 60 m, 30 m range",
        lambda _d: beacon_field(DEFAULT_BEACONS),
    )


_register_all()

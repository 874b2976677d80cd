"""The simulated home with walls and a 2D lidar (``sim-home``), for topological SLAM.

Fuentes et al. (§5) train and test their HMMs in a Gazebo home: rooms joined by doors, a service
robot with wheel odometry and a Hokuyo lidar. This module builds a comparable world of our own
(Fuentes et al. print no floor plan): a 12 × 9 m flat with five rooms (living room A, kitchen B,
bedroom C, bathroom D, study E) off a 1.5 m corridor, 1 m doors, some furniture against the walls, a
unicycle robot and a 270° lidar (:mod:`slamkit.datasets.lidar`).

Routes are random walks over the rooms (Fuentes et al. §5.2: "around 100 sample runs ... with no
initial information and random routes"): the robot starts at a random place with a random heading
and drives the shortest path through the place graph (door approach points, door centres and
corridor points, so every leg is a straight line in free space) to a random next room, and so on.
Everything random comes from one generator, in order: the route, the control noise, the landmark
measurement noise (:func:`~slamkit.datasets.simulator.simulate`), the lidar noise.

The landmark sensor measures the door jambs (12 points) with line-of-sight occlusion by the walls,
so the metric estimators can also run on ``sim-home``. The scans travel beside the Log in a
:class:`~slamkit.scanlog.ScanLog`; :func:`scans_for` regenerates them for a registered
``sim-home`` Log from its ``meta`` (world, seed, route length), checking that the regenerated
truth is the Log's.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from slamkit.datasets.lidar import scan, segment_blocked
from slamkit.datasets.registry import DatasetInfo, register
from slamkit.datasets.simulator import SensorSpec, Vehicle, WaypointFollower, World, simulate
from slamkit.errors import DatasetError
from slamkit.geometry import FloatArray
from slamkit.scanlog import LidarSpec, ScanLog
from slamkit.types import Log

if TYPE_CHECKING:
    import networkx as nx

__all__ = [
    "HOME_DOORS",
    "HOME_PLACES",
    "HOME_ROOMS",
    "HOME_WALLS",
    "catastrophic_event",
    "home_graph",
    "home_lidar",
    "home_world",
    "load_home",
    "random_route",
    "scans_for",
]

WORLD_NAME = "sim-home"


def _box(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float, float, float]]:
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


#: Wall segments (x0, y0, x1, y1) [m]: outer walls, inner walls with door gaps, furniture.
HOME_WALLS: FloatArray = np.array(
    [
        # outer walls, 12 x 9 m
        (0.0, 0.0, 12.0, 0.0),
        (12.0, 0.0, 12.0, 9.0),
        (12.0, 9.0, 0.0, 9.0),
        (0.0, 9.0, 0.0, 0.0),
        # y = 4: A and B to the corridor (doors x 3-4 and 8.5-9.5)
        (0.0, 4.0, 3.0, 4.0),
        (4.0, 4.0, 8.5, 4.0),
        (9.5, 4.0, 12.0, 4.0),
        # x = 6: between A and B (door y 1.5-2.5)
        (6.0, 0.0, 6.0, 1.5),
        (6.0, 2.5, 6.0, 4.0),
        # y = 5.5: corridor to C, D, E (doors x 1-2, 6-7, 10-11)
        (0.0, 5.5, 1.0, 5.5),
        (2.0, 5.5, 6.0, 5.5),
        (7.0, 5.5, 10.0, 5.5),
        (11.0, 5.5, 12.0, 5.5),
        # x = 5 (C | D) and x = 8 (D | E)
        (5.0, 5.5, 5.0, 9.0),
        (8.0, 5.5, 8.0, 9.0),
        # furniture: sofa and shelf in A, counter and fridge in B, bed in C, bath in D, desk in E
        *_box(0.0, 0.6, 0.8, 2.6),
        *_box(3.5, 0.0, 5.0, 0.4),
        *_box(9.0, 0.0, 12.0, 0.6),
        *_box(11.3, 3.0, 12.0, 4.0),
        *_box(0.0, 7.2, 2.0, 9.0),
        *_box(5.0, 8.2, 6.8, 9.0),
        *_box(11.2, 6.5, 12.0, 8.5),
    ],
    dtype=float,
)

#: The door jambs (landmark ``i`` is row ``i``).
HOME_DOORS: FloatArray = np.array(
    [
        (3.0, 4.0),
        (4.0, 4.0),
        (8.5, 4.0),
        (9.5, 4.0),
        (6.0, 1.5),
        (6.0, 2.5),
        (1.0, 5.5),
        (2.0, 5.5),
        (6.0, 5.5),
        (7.0, 5.5),
        (10.0, 5.5),
        (11.0, 5.5),
    ],
    dtype=float,
)

#: Places of the route graph: name → (x, y), and the room each belongs to.
HOME_PLACES: dict[str, tuple[float, float]] = {
    "A": (2.5, 2.0),
    "A-sw": (1.6, 1.0),
    "A-se": (4.5, 1.3),
    "A-door": (3.5, 3.3),
    "AB-a": (5.3, 2.0),
    "AB-b": (6.7, 2.0),
    "B": (9.0, 2.0),
    "B-sw": (7.5, 1.1),
    "B-e": (10.5, 2.2),
    "B-door": (9.0, 3.3),
    "c-w": (0.6, 4.75),
    "c1": (1.5, 4.75),
    "c2": (3.5, 4.75),
    "c3": (6.5, 4.75),
    "c4": (9.0, 4.75),
    "c5": (10.5, 4.75),
    "c-e": (11.4, 4.75),
    "C-door": (1.5, 6.2),
    "C": (3.2, 7.0),
    "C-ne": (4.2, 8.3),
    "D-door": (6.5, 6.2),
    "D": (6.5, 7.3),
    "E-door": (10.5, 6.2),
    "E": (10.0, 7.3),
    "E-nw": (9.0, 8.3),
}
_EDGES = [
    ("A", "A-sw"),
    ("A", "A-se"),
    ("A", "A-door"),
    ("A", "AB-a"),
    ("A-se", "AB-a"),
    ("AB-a", "AB-b"),
    ("AB-b", "B"),
    ("AB-b", "B-sw"),
    ("B", "B-sw"),
    ("B", "B-e"),
    ("B", "B-door"),
    ("A-door", "c2"),
    ("B-door", "c4"),
    ("c-w", "c1"),
    ("c1", "c2"),
    ("c2", "c3"),
    ("c3", "c4"),
    ("c4", "c5"),
    ("c5", "c-e"),
    ("c1", "C-door"),
    ("C-door", "C"),
    ("C", "C-ne"),
    ("c3", "D-door"),
    ("D-door", "D"),
    ("c5", "E-door"),
    ("E-door", "E"),
    ("E", "E-nw"),
]
#: Room destinations of a random route (interior places of the five rooms and the corridor).
HOME_ROOMS: tuple[str, ...] = (
    "A",
    "A-sw",
    "A-se",
    "B",
    "B-sw",
    "B-e",
    "C",
    "C-ne",
    "D",
    "E",
    "E-nw",
    "c-w",
    "c3",
    "c-e",
)


def home_graph() -> nx.Graph:
    """The route graph: places as nodes (attribute ``pos``), straight free legs as edges weighted
    by their length. Every edge is checked against :data:`HOME_WALLS` (a leg that crossed a wall
    would be a bug in the plan)."""
    import networkx as nx  # at first use: a tenth of a second, for the route planning only

    g = nx.Graph()
    for name, pos in HOME_PLACES.items():
        g.add_node(name, pos=np.asarray(pos))
    a = np.array([HOME_PLACES[u] for u, _ in _EDGES])
    b = np.array([HOME_PLACES[v] for _, v in _EDGES])
    blocked = segment_blocked(a, b, HOME_WALLS)
    if blocked.any():
        i = int(np.argmax(blocked))
        raise DatasetError(f"{WORLD_NAME}: route leg {_EDGES[i]} crosses a wall")
    for (u, v), p, q in zip(_EDGES, a, b, strict=True):
        g.add_edge(u, v, weight=float(np.hypot(*(q - p))))
    return g


def home_lidar() -> LidarSpec:
    """The lidar of ``sim-home``: 108 beams over 270°, 6 m range, σ 2 cm (a Hokuyo-like sensor;
    Fuentes et al. use a Hokuyo with 720 readings, we use fewer to keep the simulation light)."""
    return LidarSpec(n_beams=108, fov=1.5 * math.pi, max_range=6.0, sigma=0.02)


@dataclass(frozen=True)
class Route:
    """A random route: the start pose and the waypoints (place positions) to follow."""

    start: tuple[float, float, float]
    waypoints: FloatArray
    places: tuple[str, ...]


def random_route(rng: np.random.Generator, n_rooms: int, start: str | None = None) -> Route:
    """A random walk over :data:`HOME_ROOMS`: a random start place (or ``start``) with a uniform
    random heading, then ``n_rooms`` random destinations (each different from the previous one),
    reached by shortest paths in :func:`home_graph`.

    Draws, in order: the start place index, the heading, then one destination index per room.
    """
    if n_rooms < 1:
        raise DatasetError(f"{WORLD_NAME}: a route needs n_rooms ≥ 1, got {n_rooms}")
    import networkx as nx

    g = home_graph()
    names = list(HOME_PLACES)
    first = int(rng.integers(len(names)))
    heading = float(rng.uniform(-math.pi, math.pi))
    here = start if start is not None else names[first]
    if here not in HOME_PLACES:
        raise DatasetError(f"{WORLD_NAME}: unknown start place {here!r}")
    places: list[str] = [here]
    for _ in range(n_rooms):
        choices = [r for r in HOME_ROOMS if r != here]
        dest = choices[int(rng.integers(len(choices)))]
        path = nx.shortest_path(g, here, dest, weight="weight")
        places.extend(path[1:])
        here = dest
    wp = np.array([HOME_PLACES[p] for p in places[1:]], dtype=float)
    x0, y0 = HOME_PLACES[places[0]]
    return Route(start=(x0, y0, heading), waypoints=wp, places=tuple(places))


def home_world(route: Route) -> World:
    """The ``sim-home`` world driving ``route``: unicycle at 0.3 m/s (yaw rate ≤ 1.2 rad/s),
    dt = 0.25 s, odometry noise σ_v = 0.03 m/s, σ_ω = 0.04 rad/s; door-jamb landmarks seen by a
    bearing-range sensor (5 m, σ 5 cm / 1°) every 4th pose."""
    return World(
        name=WORLD_NAME,
        landmarks=HOME_DOORS,
        waypoints=route.waypoints,
        vehicle=Vehicle("unicycle", 0.3, 1.2, 3.0, steer_gain=2.0),
        controller=WaypointFollower(at_waypoint=0.25, n_loops=1, max_steps=200_000),
        sensor=SensorSpec(
            "bearing-range", 5.0, 0.05, math.radians(1.0), fov=math.pi, observe_every=4
        ),
        control_sigmas=(0.03, 0.04),
        dt=0.25,
        initial_pose=route.start,
        initial_sigmas=(0.05, 0.05, 0.02),
        source="slamkit home floor plan (Fuentes et al. §5 setting: rooms, doors, 2D lidar)",
    )


def load_home(seed: int = 0, *, n_rooms: int = 6, start: str | None = None) -> ScanLog:
    """One ``sim-home`` run with scans: a random route of ``n_rooms`` destinations from
    ``default_rng(seed)`` (see the module docstring for the order of the draws).

    The door-jamb measurements hidden behind a wall (line of sight crossing a wall segment) are
    dropped, their count in ``meta["occluded_measurements"]``.
    """
    rng = np.random.default_rng(seed)
    route = random_route(rng, n_rooms, start)
    world = home_world(route)
    log = simulate(world, rng, seed=seed)
    meas = log.measurements
    assert log.truth is not None
    sensor_xy = log.truth.poses[meas.pose_index, :2]
    visible = ~segment_blocked(sensor_xy, HOME_DOORS[meas.landmark_id], HOME_WALLS)
    lidar = home_lidar()
    scans, _ = scan(log.truth.poses, HOME_WALLS, lidar, rng)
    meta: dict[str, Any] = dict(log.meta)
    meta.update(
        occluded_measurements=int((~visible).sum()),
        n_rooms=n_rooms,
        start_place=start,
        route=list(route.places),
        lidar={
            "n_beams": lidar.n_beams,
            "fov": lidar.fov,
            "max_range": lidar.max_range,
            "sigma": lidar.sigma,
        },
        scans="regenerate with slamkit.datasets.home.scans_for(log)",
    )
    log = log.replace(measurements=meas.select(visible), meta=meta)
    return ScanLog(log, scans, lidar.beam_angles, lidar, HOME_WALLS, route.places)


def scans_for(log: Log) -> ScanLog:
    """The scans of a ``sim-home`` Log, regenerated from its ``meta`` (seed, route length, start).

    The regenerated run must have the Log's times and true poses; the Log's own controls are kept
    (so a Log whose odometry was altered, e.g. by :func:`catastrophic_event`, keeps it).

    Raises
    ------
    DatasetError
        When the Log is not a ``sim-home`` run or the regenerated truth differs from its own.
    """
    meta = log.meta
    if meta.get("world") != WORLD_NAME or meta.get("seed") is None:
        raise DatasetError(
            f"{log.name}: scans can only be regenerated for a {WORLD_NAME} log with a seed in its "
            f"meta (world={meta.get('world')!r}, seed={meta.get('seed')!r})"
        )
    n_rooms = int(meta.get("n_rooms", 6))
    start = meta.get("start_place")
    run = load_home(int(meta["seed"]), n_rooms=n_rooms, start=start)
    same = run.log.num_poses == log.num_poses and np.array_equal(run.log.times, log.times)
    if same and log.truth is not None and run.log.truth is not None:
        same = bool(np.array_equal(run.log.truth.poses, log.truth.poses))
    if not same:
        raise DatasetError(
            f"{log.name}: regenerating seed {meta['seed']} (n_rooms={n_rooms}) does not give this "
            "log's times and truth; were they changed after loading?"
        )
    return dataclasses.replace(run, log=log)


def catastrophic_event(
    log: Log, start_step: int, n_steps: int, omega_error: float, speed_factor: float = 1.0
) -> Log:
    """The Log with its recorded odometry corrupted over ``n_steps`` steps from ``start_step``
    (Fuentes et al. §5.5.2, a catastrophic odometry event): ``ω`` reads ``omega_error`` [rad/s] too
    high and ``v`` reads ``speed_factor ×`` the recorded speed (a wheel slipping). The truth is
    unchanged; the event is recorded in ``meta["odometry_event"]``."""
    if log.motion.kind != "velocity":
        raise DatasetError(f"{log.name}: catastrophic_event needs (v, ω) controls")
    if not (0 <= start_step < log.num_steps and n_steps >= 1):
        raise DatasetError(
            f"{log.name}: event steps {start_step}..{start_step + n_steps} outside 0..{log.num_steps}"
        )
    u = np.array(log.controls)
    sl = slice(start_step, min(start_step + n_steps, log.num_steps))
    u[sl, 1] += omega_error
    u[sl, 0] *= speed_factor
    meta = dict(log.meta)
    meta["odometry_event"] = {
        "start_step": start_step,
        "n_steps": n_steps,
        "omega_error": omega_error,
        "speed_factor": speed_factor,
    }
    return log.replace(controls=u, meta=meta)


def _loader(data_dir: object, seed: int | None) -> Log:
    return load_home(0 if seed is None else seed).log


register(
    DatasetInfo(
        name=WORLD_NAME,
        kind="simulated",
        description="home with rooms, doors and a 270° lidar (Fuentes et al.'s setting); random "
        "route, door-jamb landmarks; scans via slamkit.datasets.home.scans_for(log)",
        size="12 × 9 m, 5 rooms + corridor, 12 door-jamb landmarks, ~6 rooms per route",
        source="simulated (slamkit floor plan)",
        loader=_loader,
    )
)

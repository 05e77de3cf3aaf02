"""What every scenario family shares: the common keys, the family registry, and helpers that
turn a family's layout into the initial World."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

import numpy as np
import shapely

from coord.config import option
from coord.errors import CoordError
from coord.sim.geometry import Polygon
from coord.sim.world import World

FAMILIES: dict[str, type[Common]] = {}
MAX_STEPS = 1_000_000   # t_max / dt: a longer episode is a mistake, not an experiment
# Sizes are bounded before anything is allocated: a scenario beyond these is a typo, not an
# experiment (a room or circle of 10 km, a 300-gon, a 1000 x 1000 start grid).
MAX_VALUE = 1e4         # every number of a scenario file, times aside [m, m/s, rad]
TIME_KEYS = ("dt", "t_max", "disturbance_window", "disturbance_duration", "events")
MAX_SIDES = 256         # vertices of a regular polygon
MAX_GRID = 1000         # start grid cells per side
MAX_EVENTS = 10_000     # disturbances per episode
MAX_ROBOTS = 2000       # robots per scenario (the proximity rows grow with their square)
F = TypeVar("F", bound=type)


def family(name: str) -> Callable[[F], F]:
    """Register a scenario family's dataclass under `name` (the file's `family` key).

    The class must have a `family: Literal[name]` field and a `build(rng) -> World` method;
    a name registered twice is an error."""
    def deco(cls: F) -> F:
        if name in FAMILIES:
            raise CoordError(f"scenario family {name!r} registered twice "
                             f"({FAMILIES[name].__module__} and {cls.__module__})")
        if not callable(getattr(cls, "build", None)):
            raise CoordError(f"scenario family {name!r} ({cls.__qualname__}) has no build(rng)")
        FAMILIES[name] = cls
        return cls
    return deco


@dataclass(frozen=True)
class Common:
    """Keys every scenario family has (paper Sec. IV-A/B)."""

    dt: float                 # integration step [s]
    t_max: float              # time budget T_max [s]
    sensing_radius: float     # r_sen [m]
    buffer: float             # buffer region b [m], eq. (9)
    tol_pos: float            # convergence tolerance on position [m] (paper 0.05)
    tol_ang: float            # convergence tolerance on orientation [rad] (paper 0.05)
    edge_points: str | float  # control points on edges: "none", "midpoints" or a spacing [m]
    # Acceleration limits of every robot ("none": no limit). The paper states none; its code
    # limits |dv| <= 10 m/s^2 dt and |d omega| <= 10 rad/s^2 dt after the speed limits.
    accel_max: float | Literal["none"]  # linear [m/s^2]
    alpha_max: float | Literal["none"]  # angular [rad/s^2]
    # The angular speed limit, where the paper states none. "rim": v_max / circumradius (a
    # rotation alone moves no vertex faster than v_max); a number: that limit for every robot
    # (the public code's parameter files: 1.5 rad/s).
    omega_max: float | Literal["rim"] = option("rim", kw_only=True)  # [rad/s]
    # Edge control points (`edge_points`) only on polygons with at most this many sides; "all":
    # on every polygon. The public code's regular polygons: 5 (its 6- and 7-gons carry their
    # vertices only).
    edge_points_sides_max: int | Literal["all"] = option("all", kw_only=True)

    def check(self) -> Iterator[tuple[str, str]]:
        yield from bounded(self)
        for name in ("dt", "t_max", "sensing_radius", "buffer", "tol_pos", "tol_ang"):
            if not getattr(self, name) > 0:
                yield name, f"must be positive, got {getattr(self, name)}"
        for name in ("accel_max", "alpha_max"):
            if getattr(self, name) != "none" and not getattr(self, name) > 0:
                yield name, f"must be positive or \"none\", got {getattr(self, name)}"
        if self.omega_max != "rim" and not self.omega_max > 0:
            yield "omega_max", f"must be positive or \"rim\", got {self.omega_max}"
        if self.edge_points_sides_max != "all" and not self.edge_points_sides_max >= 3:
            yield "edge_points_sides_max", (f"must be at least 3 or \"all\", got "
                                            f"{self.edge_points_sides_max}")
        if self.buffer >= self.sensing_radius:
            yield "buffer", (f"must be less than sensing_radius ({self.buffer:g} >= "
                             f"{self.sensing_radius:g}): a robot senses nothing beyond it")
        if self.dt > self.t_max:
            yield "dt", f"larger than t_max ({self.dt} > {self.t_max})"
        elif self.dt > 0 and self.t_max > 0 and not self.t_max / self.dt <= MAX_STEPS:
            yield "t_max", (f"t_max / dt = {self.t_max / self.dt:.3g} steps; at most "
                            f"{MAX_STEPS} (raise dt or lower t_max)")
        if isinstance(self.edge_points, str) and self.edge_points not in ("none", "midpoints"):
            yield "edge_points", f"must be 'none', 'midpoints' or a spacing, got {self.edge_points!r}"
        if isinstance(self.edge_points, float) and not self.edge_points > 0:
            yield "edge_points", f"spacing must be positive, got {self.edge_points}"

    @property
    def steps(self) -> int:
        return round(self.t_max / self.dt)

    def build(self, rng: np.random.Generator) -> World:
        """The initial world of one episode, every random draw from `rng`."""
        raise NotImplementedError


def _numbers(value: Any) -> Iterator[float]:
    if isinstance(value, (bool, str)):
        return
    if isinstance(value, (int, float)):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _numbers(v)
    elif isinstance(value, (tuple, list)):
        for v in value:
            yield from _numbers(v)


def bounded(obj: Any) -> Iterator[tuple[str, str]]:
    """Every number of a scenario's fields (nested ones too) finite and within +-MAX_VALUE,
    times aside (`TIME_KEYS`; `t_max / dt` is bounded by MAX_STEPS)."""
    for f in dataclasses.fields(obj):
        if f.name in TIME_KEYS:
            continue
        for v in _numbers(getattr(obj, f.name)):
            if not (math.isfinite(v) and abs(v) <= MAX_VALUE):
                yield f.name, f"{v!r} is not a finite number within +-{MAX_VALUE:g}"
                return


def at_most(obj: Any, name: str, limit: int, what: str) -> Iterator[tuple[str, str]]:
    """`name` (an int, or a tuple of ints) at most `limit`."""
    value = getattr(obj, name)
    if any(v > limit for v in (value if isinstance(value, tuple) else (value,))):
        yield name, f"at most {limit} {what}, got {value if not isinstance(value, tuple) else list(value)}"


def positive(obj: Any, *names: str) -> Iterator[tuple[str, str]]:
    for name in names:
        if not getattr(obj, name) > 0:
            yield name, f"must be positive, got {getattr(obj, name)}"


def overlapping(polygons: list[Polygon], poses: np.ndarray) -> bool:
    """Whether any two posed polygons touch or overlap (shapely)."""
    shapes = [p.to_shapely(q) for p, q in zip(polygons, poses)]
    a, b = shapely.STRtree(shapes).query(shapes, predicate="intersects")
    return bool(np.any(a != b))


def make_world(scenario: Common, polygons: list[Polygon], poses, targets, v_max) -> World:
    """The World of a family's polygons, poses and speed limits, with the common keys."""
    n = len(polygons)
    v_max = np.broadcast_to(np.asarray(v_max, float), (n,)).copy()
    if scenario.omega_max == "rim":  # rotation alone moves no vertex faster than v_max
        omega_max = v_max / np.array([p.circumradius for p in polygons])
    else:
        omega_max = np.full(n, float(scenario.omega_max))
    sides = scenario.edge_points_sides_max
    return World(polygons=polygons, poses=np.asarray(poses, float),
                 targets=np.asarray(targets, float), v_max=v_max, omega_max=omega_max,
                 sensing_radius=np.full(n, scenario.sensing_radius),
                 buffer=np.full(n, scenario.buffer), edge_points=scenario.edge_points,
                 edge_points_sides_max=None if sides == "all" else int(sides),
                 tol_pos=scenario.tol_pos, tol_ang=scenario.tol_ang, dt=scenario.dt,
                 accel_max=limit_value(scenario.accel_max), alpha_max=limit_value(scenario.alpha_max))


def limit_value(value: float | str) -> float:
    """A limit key's value: "none" is no limit (inf)."""
    return math.inf if value == "none" else float(value)


def grid_cells(grid: int, cell: float, n: int) -> np.ndarray:
    """The first n centres, row by row from the top, of a grid x grid grid of cell size `cell`
    centred on the origin."""
    centres = -grid * cell / 2 + cell * (np.arange(grid) + 0.5)
    return np.array([(x, -y) for y in centres for x in centres])[:n]

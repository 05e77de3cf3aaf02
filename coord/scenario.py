"""Scenario files (TOML) loaded into frozen dataclasses, and seeded builders of initial worlds.

A scenario file names its `family`; every other top-level key is a field of that family's
dataclass (all required, no silent defaults). `build(scenario, rng)` makes the initial World.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import shapely

from coord import config
from coord.errors import CoordError
from coord.geometry import Polygon, regular_polygon
from coord.world import World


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

    def check(self) -> Iterator[tuple[str, str]]:
        for name in ("dt", "t_max", "sensing_radius", "buffer", "tol_pos", "tol_ang"):
            if not getattr(self, name) > 0:
                yield name, f"must be positive, got {getattr(self, name)}"
        for name in ("accel_max", "alpha_max"):
            if getattr(self, name) != "none" and not getattr(self, name) > 0:
                yield name, f"must be positive or \"none\", got {getattr(self, name)}"
        if self.dt > self.t_max:
            yield "dt", f"larger than t_max ({self.dt} > {self.t_max})"
        if isinstance(self.edge_points, str) and self.edge_points not in ("none", "midpoints"):
            yield "edge_points", f"must be 'none', 'midpoints' or a spacing, got {self.edge_points!r}"
        if isinstance(self.edge_points, float) and not self.edge_points > 0:
            yield "edge_points", f"spacing must be positive, got {self.edge_points}"

    @property
    def steps(self) -> int:
        return round(self.t_max / self.dt)


@dataclass(frozen=True)
class Antipodal(Common):
    """Antipodal position switching of regular polygons (paper Sec. IV-B1, Table I)."""

    family: Literal["antipodal"]
    radius: float                     # circumradius r of every polygon [m]
    n_robots: int
    sides: tuple[int, ...]            # robot k has sides[k % len(sides)] vertices
    circle_radius: float              # starts on this circle about the origin [m]
    area: tuple[float, float]         # the area holding the targets [m] (for the density)
    v_max_range: tuple[float, float]  # v_max per robot ~ U(lo, hi) [m/s]

    def check(self) -> Iterator[tuple[str, str]]:
        yield from super().check()
        yield from _positive(self, "radius", "circle_radius")
        if self.n_robots < 1:
            yield "n_robots", f"must be at least 1, got {self.n_robots}"
        if not self.sides or min(self.sides) < 3:
            yield "sides", f"every polygon needs at least 3 sides, got {list(self.sides)}"
        if min(self.area) <= 0:
            yield "area", f"must be positive, got {list(self.area)}"
        lo, hi = self.v_max_range
        if not 0 < lo <= hi:
            yield "v_max_range", f"need 0 < lo <= hi, got {[lo, hi]}"
        if self.radius > 0 and self.n_robots >= 1 and self.sides and min(self.sides) >= 3:
            polygons, start, target = _antipodal_layout(self)
            for name, poses in (("start", start), ("target", target)):
                if _overlapping(polygons, poses):
                    yield "radius", f"{self.radius} m polygons overlap at their {name} poses"


@dataclass(frozen=True)
class DenseHexagons(Common):
    """Dense reconfiguration of regular hexagons (paper Sec. IV-B2, Table II).

    Targets: the `n_robots` points of a hexagonal lattice (centre spacing `spacing`) nearest the
    origin (for 19 robots: rows of 3, 4, 5, 4, 3). Starts: the first `n_robots` cells, row by
    row, of a `grid` x `grid` square grid of cell size `cell` centred on the origin, robots
    assigned to cells by a seeded uniform permutation.
    """

    family: Literal["dense_hexagons"]
    radius: float              # circumradius r [m]
    n_robots: int
    spacing: float             # target lattice centre spacing [m]
    grid: int                  # start grid cells per side
    cell: float                # start grid cell size [m]
    v_max: float               # [m/s]
    start_orientation: float   # [rad]
    target_orientation: float  # [rad]

    def check(self) -> Iterator[tuple[str, str]]:
        yield from super().check()
        yield from _positive(self, "radius", "spacing", "cell", "v_max")
        if self.n_robots < 1:
            yield "n_robots", f"must be at least 1, got {self.n_robots}"
        if self.grid < 1 or self.grid**2 < self.n_robots:
            yield "grid", f"{self.grid} x {self.grid} cells cannot hold {self.n_robots} robots"
        elif self.radius > 0 and self.n_robots >= 1 and self.cell > 0 and self.spacing > 0:
            polygons, cells, targets = _hex_layout(self)
            starts = np.column_stack([cells, np.full(len(cells), self.start_orientation)])
            for name, poses in (("start cells", starts), ("targets", targets)):
                if _overlapping(polygons, poses):
                    yield "radius", f"hexagons of radius {self.radius} m overlap at their {name}"

    @property
    def area(self) -> tuple[float, float]:
        side = self.grid * self.cell
        return side, side


@dataclass(frozen=True)
class AutoAssembly(Common):
    """Auto-assembly of irregular, mostly non-convex parts (paper Sec. IV-B3, Table III).

    `part` holds the [[part]] tables: `target` [x, y] of the part's reference point and
    `vertices` [[x, y], ...] relative to it. Starts: the first parts-many cells, row by row from
    the top, of a `grid` x `grid` grid over [-extent, extent]^2, assigned by a seeded uniform
    permutation (`start_assignment = "uniform"`, the paper's "random order"), or, as a dial of
    how mixed the starts are, part i in cell i followed by k seeded random transpositions
    (`start_assignment = k`; 0 keeps the listed order).
    """

    family: Literal["auto_assembly"]
    part: tuple[dict[str, Any], ...]
    grid: int
    extent: float              # [m]
    start_orientation: float   # [rad]
    target_orientation: float  # [rad]
    v_max: float               # [m/s]
    start_assignment: str | int  # "uniform", or k transpositions of the listed order

    def check(self) -> Iterator[tuple[str, str]]:
        yield from super().check()
        yield from _positive(self, "extent", "v_max")
        a = self.start_assignment
        if (isinstance(a, str) and a != "uniform") or (isinstance(a, int) and a < 0):
            yield "start_assignment", f"must be 'uniform' or a number of swaps >= 0, got {a!r}"
        for i, part in enumerate(self.part):
            if set(part) != {"target", "vertices"}:
                yield f"part[{i}]", f"needs exactly the keys target and vertices, got {sorted(part)}"
                return
            t = part["target"]
            if not (isinstance(t, list) and len(t) == 2 and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                    for v in t)):
                yield f"part[{i}].target", f"expected [x, y], got {t!r}"
                return
        if not self.part:
            yield "part", "needs at least one [[part]]"
        elif self.grid < 1 or self.grid**2 < len(self.part):
            yield "grid", f"{self.grid} x {self.grid} cells cannot hold {len(self.part)} parts"
        else:
            polygons, cells, targets = _assembly_layout(self)
            starts = np.column_stack([cells, np.full(len(cells), self.start_orientation)])
            for name, poses in (("start cells", starts), ("targets", targets)):
                if _overlapping(polygons, poses):
                    yield "part", f"parts overlap at their {name}"

    @property
    def polygons(self) -> list[Polygon]:
        return [Polygon.from_vertices(p["vertices"], field=f"part[{i}].vertices")
                for i, p in enumerate(self.part)]


Scenario = Antipodal | DenseHexagons | AutoAssembly
FAMILIES: dict[str, type] = {"antipodal": Antipodal, "dense_hexagons": DenseHexagons,
                             "auto_assembly": AutoAssembly}


def _positive(obj: Any, *names: str) -> Iterator[tuple[str, str]]:
    for name in names:
        if not getattr(obj, name) > 0:
            yield name, f"must be positive, got {getattr(obj, name)}"


def _overlapping(polygons: list[Polygon], poses: np.ndarray) -> bool:
    """Whether any two posed polygons touch or overlap (shapely)."""
    shapes = [p.to_shapely(q) for p, q in zip(polygons, poses)]
    a, b = shapely.STRtree(shapes).query(shapes, predicate="intersects")
    return bool(np.any(a != b))


def from_dict(data: dict[str, Any], *, file: str | None = None) -> Scenario:
    """Validate a scenario mapping (the parsed TOML) into its family's dataclass."""
    family = data.get("family")
    if family not in FAMILIES:
        raise CoordError(f"unknown family {family!r} (known: {', '.join(FAMILIES)})",
                         file=file, field="family")
    return config.build(FAMILIES[family], data, file=file)


def load(path: str | Path, overrides: dict[str, Any] | None = None, *,
         overrides_from: str | None = None) -> Scenario:
    """Load a scenario file, apply overrides (named `overrides_from` in errors, by default
    "<path> (--set)"), validate."""
    data = config.read_toml(path)
    scenario = from_dict(data, file=str(path))
    if overrides:
        scenario = config.build(type(scenario), overrides, base=scenario,
                                file=overrides_from or f"{path} (--set)")
    return scenario


def build(scenario: Scenario, rng: np.random.Generator) -> World:
    """The initial world of one episode, every random draw from `rng`."""
    if isinstance(scenario, Antipodal):
        return _antipodal(scenario, rng)
    if isinstance(scenario, AutoAssembly):
        return _auto_assembly(scenario, rng)
    return _dense_hexagons(scenario, rng)


def _world(scenario: Scenario, polygons: list[Polygon], poses, targets, v_max) -> World:
    n = len(polygons)
    v_max = np.broadcast_to(np.asarray(v_max, float), (n,)).copy()
    radius = np.array([p.circumradius for p in polygons])
    return World(polygons=polygons, poses=np.asarray(poses, float),
                 targets=np.asarray(targets, float), v_max=v_max,
                 omega_max=v_max / radius,  # rim-speed limit: rotation alone moves no vertex faster than v_max
                 sensing_radius=np.full(n, scenario.sensing_radius),
                 buffer=np.full(n, scenario.buffer), edge_points=scenario.edge_points,
                 tol_pos=scenario.tol_pos, tol_ang=scenario.tol_ang, dt=scenario.dt,
                 accel_max=_limit(scenario.accel_max), alpha_max=_limit(scenario.alpha_max))


def _limit(value: float | str) -> float:
    return math.inf if value == "none" else float(value)


def _antipodal_layout(s: Antipodal) -> tuple[list[Polygon], np.ndarray, np.ndarray]:
    """Polygons, start and target poses (deterministic)."""
    k = np.arange(s.n_robots)
    step = 2 * np.pi / s.n_robots
    polygons = [regular_polygon(s.sides[i % len(s.sides)], s.radius) for i in k]
    start = np.stack([s.circle_radius * np.cos(k * step), s.circle_radius * np.sin(k * step),
                      np.pi - k * step], axis=1)
    target = np.stack([-start[:, 0], -start[:, 1], k * step], axis=1)
    return polygons, start, target


def _antipodal(s: Antipodal, rng: np.random.Generator) -> World:
    polygons, start, target = _antipodal_layout(s)
    v_max = rng.uniform(*s.v_max_range, size=s.n_robots)
    return _world(s, polygons, start, target, v_max)


def hex_lattice(n: int, spacing: float) -> np.ndarray:
    """The n points of a hexagonal lattice nearest the origin, row by row from the top."""
    rings = int(np.ceil(np.sqrt(n))) + 2
    j, i = np.meshgrid(np.arange(-rings, rings + 1), np.arange(-rings, rings + 1))
    x = spacing * (i + 0.5 * j)
    y = spacing * (np.sqrt(3) / 2) * j
    pts = np.stack([x.ravel(), y.ravel()], axis=1)
    r = np.round(np.hypot(pts[:, 0], pts[:, 1]), 9)
    keep = pts[np.lexsort((pts[:, 0], -pts[:, 1], r))[:n]]
    return keep[np.lexsort((keep[:, 0], -np.round(keep[:, 1], 9)))]


def _hex_layout(s: DenseHexagons) -> tuple[list[Polygon], np.ndarray, np.ndarray]:
    """Hexagons, start cell centres (row by row from the top) and target poses."""
    polygons = [regular_polygon(6, s.radius) for _ in range(s.n_robots)]
    cells = _grid_cells(s.grid, s.cell, s.n_robots)
    targets = hex_lattice(s.n_robots, s.spacing)
    return polygons, cells, np.column_stack([targets, np.full(s.n_robots, s.target_orientation)])


def _dense_hexagons(s: DenseHexagons, rng: np.random.Generator) -> World:
    polygons, cells, target = _hex_layout(s)
    start_xy = cells[rng.permutation(s.n_robots)]
    start = np.column_stack([start_xy, np.full(s.n_robots, s.start_orientation)])
    return _world(s, polygons, start, target, s.v_max)


def _grid_cells(grid: int, cell: float, n: int) -> np.ndarray:
    """The first n centres, row by row from the top, of a grid x grid grid of cell size `cell`
    centred on the origin."""
    centres = -grid * cell / 2 + cell * (np.arange(grid) + 0.5)
    return np.array([(x, -y) for y in centres for x in centres])[:n]


def _assembly_layout(s: AutoAssembly) -> tuple[list[Polygon], np.ndarray, np.ndarray]:
    polygons = s.polygons
    cells = _grid_cells(s.grid, 2 * s.extent / s.grid, len(polygons))
    targets = np.array([[*p["target"], s.target_orientation] for p in s.part], dtype=float)
    return polygons, cells, targets


def _assignment(n: int, mode: str | int, rng: np.random.Generator) -> np.ndarray:
    """Cell of each part: a uniform permutation, or k random transpositions of the identity."""
    if mode == "uniform":
        return rng.permutation(n)
    order = np.arange(n)
    for _ in range(mode if n > 1 else 0):
        i, j = rng.choice(n, 2, replace=False)
        order[[i, j]] = order[[j, i]]
    return order


def _auto_assembly(s: AutoAssembly, rng: np.random.Generator) -> World:
    polygons, cells, target = _assembly_layout(s)
    start_xy = cells[_assignment(len(polygons), s.start_assignment, rng)]
    start = np.column_stack([start_xy, np.full(len(polygons), s.start_orientation)])
    return _world(s, polygons, start, target, s.v_max)

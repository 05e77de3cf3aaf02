"""Dense reconfiguration of regular hexagons (paper Sec. IV-B2, Table II)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np

from coord.sim.geometry import Polygon, regular_polygon
from coord.sim.scenarios.common import (
    MAX_GRID,
    MAX_ROBOTS,
    Common,
    at_most,
    family,
    grid_cells,
    make_world,
    overlapping,
    positive,
)
from coord.sim.world import World


@family("dense_hexagons")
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
        yield from at_most(self, "grid", MAX_GRID, "start grid cells per side")
        yield from positive(self, "radius", "spacing", "cell", "v_max")
        if not 1 <= self.n_robots <= MAX_ROBOTS:
            yield "n_robots", f"must be between 1 and {MAX_ROBOTS}, got {self.n_robots}"
            return
        if self.grid < 1 or self.grid**2 < self.n_robots:
            yield "grid", f"{self.grid} x {self.grid} cells cannot hold {self.n_robots} robots"
        elif self.radius > 0 and self.n_robots >= 1 and self.cell > 0 and self.spacing > 0:
            polygons, cells, targets = hex_layout(self)
            starts = np.column_stack([cells, np.full(len(cells), self.start_orientation)])
            for name, poses in (("start cells", starts), ("targets", targets)):
                if overlapping(polygons, poses):
                    yield "radius", f"hexagons of radius {self.radius} m overlap at their {name}"

    @property
    def area(self) -> tuple[float, float]:
        side = self.grid * self.cell
        return side, side

    def build(self, rng: np.random.Generator) -> World:
        """The initial world of one episode, every random draw from `rng`."""
        polygons, cells, target = hex_layout(self)
        start_xy = cells[rng.permutation(self.n_robots)]
        start = np.column_stack([start_xy, np.full(self.n_robots, self.start_orientation)])
        return make_world(self, polygons, start, target, self.v_max)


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


def hex_layout(s: DenseHexagons) -> tuple[list[Polygon], np.ndarray, np.ndarray]:
    """Hexagons, start cell centres (row by row from the top) and target poses."""
    polygons = [regular_polygon(6, s.radius) for _ in range(s.n_robots)]
    cells = grid_cells(s.grid, s.cell, s.n_robots)
    targets = hex_lattice(s.n_robots, s.spacing)
    return polygons, cells, np.column_stack([targets, np.full(s.n_robots, s.target_orientation)])

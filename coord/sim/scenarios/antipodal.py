"""Antipodal position switching of regular polygons (paper Sec. IV-B1, Table I)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np

from coord.sim.geometry import Polygon, regular_polygon
from coord.sim.scenarios.common import (
    MAX_ROBOTS,
    MAX_SIDES,
    Common,
    at_most,
    family,
    make_world,
    overlapping,
    positive,
)
from coord.sim.world import World


@family("antipodal")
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
        yield from positive(self, "radius", "circle_radius")
        if not 1 <= self.n_robots <= MAX_ROBOTS:
            yield "n_robots", f"must be between 1 and {MAX_ROBOTS}, got {self.n_robots}"
            return
        if not self.sides or min(self.sides) < 3:
            yield "sides", f"every polygon needs at least 3 sides, got {list(self.sides)}"
            return
        yield from at_most(self, "sides", MAX_SIDES, "sides per polygon")
        if min(self.area) <= 0:
            yield "area", f"must be positive, got {list(self.area)}"
        lo, hi = self.v_max_range
        if not 0 < lo <= hi:
            yield "v_max_range", f"need 0 < lo <= hi, got {[lo, hi]}"
        if self.radius > 0 and self.n_robots >= 1 and self.sides and min(self.sides) >= 3:
            polygons, start, target = antipodal_layout(self)
            for name, poses in (("start", start), ("target", target)):
                if overlapping(polygons, poses):
                    yield "radius", f"{self.radius} m polygons overlap at their {name} poses"

    def build(self, rng: np.random.Generator) -> World:
        """The initial world of one episode, every random draw from `rng`."""
        polygons, start, target = antipodal_layout(self)
        v_max = rng.uniform(*self.v_max_range, size=self.n_robots)
        return make_world(self, polygons, start, target, v_max)


def antipodal_layout(s: Antipodal) -> tuple[list[Polygon], np.ndarray, np.ndarray]:
    """Polygons, start and target poses (deterministic)."""
    k = np.arange(s.n_robots)
    step = 2 * np.pi / s.n_robots
    polygons = [regular_polygon(s.sides[i % len(s.sides)], s.radius) for i in k]
    start = np.stack([s.circle_radius * np.cos(k * step), s.circle_radius * np.sin(k * step),
                      np.pi - k * step], axis=1)
    target = np.stack([-start[:, 0], -start[:, 1], k * step], axis=1)
    return polygons, start, target

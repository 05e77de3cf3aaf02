"""Auto-assembly of irregular, mostly non-convex parts (paper Sec. IV-B3, Table III)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from coord.sim.geometry import Polygon
from coord.sim.scenarios.common import (
    MAX_GRID,
    Common,
    at_most,
    family,
    grid_cells,
    make_world,
    overlapping,
    positive,
)
from coord.sim.world import World


@family("auto_assembly")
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
        yield from at_most(self, "grid", MAX_GRID, "start grid cells per side")
        yield from positive(self, "extent", "v_max")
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
            polygons, cells, targets = assembly_layout(self)
            starts = np.column_stack([cells, np.full(len(cells), self.start_orientation)])
            for name, poses in (("start cells", starts), ("targets", targets)):
                if overlapping(polygons, poses):
                    yield "part", f"parts overlap at their {name}"

    @property
    def polygons(self) -> list[Polygon]:
        return [Polygon.from_vertices(p["vertices"], field=f"part[{i}].vertices")
                for i, p in enumerate(self.part)]

    def build(self, rng: np.random.Generator) -> World:
        """The initial world of one episode, every random draw from `rng`."""
        polygons, cells, target = assembly_layout(self)
        start_xy = cells[start_assignment(len(polygons), self.start_assignment, rng)]
        start = np.column_stack([start_xy, np.full(len(polygons), self.start_orientation)])
        return make_world(self, polygons, start, target, self.v_max)


def assembly_layout(s: AutoAssembly) -> tuple[list[Polygon], np.ndarray, np.ndarray]:
    polygons = s.polygons
    cells = grid_cells(s.grid, 2 * s.extent / s.grid, len(polygons))
    targets = np.array([[*p["target"], s.target_orientation] for p in s.part], dtype=float)
    return polygons, cells, targets


def start_assignment(n: int, mode: str | int, rng: np.random.Generator) -> np.ndarray:
    """Cell of each part: a uniform permutation, or k random transpositions of the identity."""
    if mode == "uniform":
        return rng.permutation(n)
    order = np.arange(n)
    for _ in range(mode if n > 1 else 0):
        i, j = rng.choice(n, 2, replace=False)
        order[[i, j]] = order[[j, i]]
    return order

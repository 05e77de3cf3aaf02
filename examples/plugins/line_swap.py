"""A scenario family plugin, `line_swap`: two rows of squares trade places across a gap.

Its scenario file is `line_swap_scenario.toml`; `line_swap.toml` runs VPFM on it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np

import coord
from coord.sim.geometry import regular_polygon
from coord.sim.scenarios.common import Common, make_world, overlapping, positive


@dataclass(frozen=True)
class LineSwap(Common):
    family: Literal["line_swap"]
    per_row: int      # squares in each row
    side: float       # circumradius of a square [m]
    spacing: float    # centre spacing within a row [m]
    gap: float        # distance between the rows [m]
    v_max: float      # [m/s]

    def check(self) -> Iterator[tuple[str, str]]:
        yield from super().check()
        yield from positive(self, "side", "spacing", "gap", "v_max")
        if not 1 <= self.per_row <= 100:
            yield "per_row", f"must lie in [1, 100], got {self.per_row}"
        elif self.side > 0 and self.spacing > 0:
            polygons, start, _ = self.layout()
            if overlapping(polygons, start):
                yield "spacing", "squares overlap in a row"

    def layout(self):
        x = (np.arange(self.per_row) - (self.per_row - 1) / 2) * self.spacing
        rows = [np.column_stack([x, np.full_like(x, y), np.zeros_like(x)])
                for y in (-self.gap / 2, self.gap / 2)]
        start = np.vstack(rows)
        target = np.vstack(rows[::-1])
        polygons = [regular_polygon(4, self.side) for _ in range(len(start))]
        return polygons, start, target

    def build(self, rng: np.random.Generator):
        polygons, start, target = self.layout()
        return make_world(self, polygons, start, target, self.v_max)


coord.register_family("line_swap")(LineSwap)

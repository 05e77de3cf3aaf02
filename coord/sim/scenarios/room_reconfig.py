"""Room reconfiguration in a small walled room (paper Sec. V, Table V, here in simulation).

Furniture rearranges itself from a structured layout (`start`) or a seeded random one
(`layout = "random"`: poses drawn uniformly inside the room, each at least `random_gap` from
the walls and from the pieces drawn before it) to the user-defined formation `targets`.
`assignment` says which piece takes which target: "index" gives piece i the i-th listed target;
"nearest" (our choice where the paper is silent: identical pieces are interchangeable) gives
each group of pieces with identical sizes its group's targets by the least total distance from
the start positions to the target positions (`scipy.optimize.linear_sum_assignment`), the
pieces of a size no other piece has keeping theirs. It takes no random draw, so a seed gives
the same layout and schedule under either rule.
`disturbances = "random"` adds a seeded schedule of push / pull / stop events
(`coord.sim.disturbances`); the `events` listed in the file are applied in either case.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import shapely

from coord.errors import CoordError
from coord.sim.disturbances import Disturbances, Event, event_problems, random_schedule
from coord.sim.scenarios.common import MAX_EVENTS, Common, at_most, family, make_world, positive
from coord.sim.scenarios.rooms import furniture, pose_problems, room_problems, room_walls
from coord.sim.world import World

_MAX_DRAWS = 10000  # random layout: draws per piece before giving up


@family("room_reconfig")
@dataclass(frozen=True)
class RoomReconfig(Common):
    """Room reconfiguration; see the module docstring and scenarios/room_reconfig.toml."""

    family: Literal["room_reconfig"]
    room: tuple[float, float, float, float]   # inner rectangle x_min, x_max, y_min, y_max [m]
    wall_thickness: float                     # [m]
    sizes: tuple[tuple[float, float], ...]    # width, height of every piece [m]
    start: tuple[tuple[float, float, float], ...]    # structured layout x, y, phi
    targets: tuple[tuple[float, float, float], ...]  # the user-defined formation x, y, phi
    layout: Literal["structured", "random"]
    random_gap: float                         # random layout: clearance to walls, pieces [m]
    assignment: Literal["index", "nearest"]   # which piece takes which target (docstring)
    v_max: float                              # [m/s]
    wall_buffer: float                        # b of the walls for the DS methods [m]
    disturbances: Literal["none", "random"]
    n_disturbances: int                       # random schedule: events per episode
    disturbance_window: tuple[float, float]   # ... start ~ U(lo, hi) [s]
    disturbance_duration: tuple[float, float]  # ... duration ~ U(lo, hi) [s]
    disturbance_speed: tuple[float, float]    # ... push / pull speed ~ U(lo, hi) [m/s]
    events: tuple[dict[str, Any], ...]        # listed events (kind, piece, t, duration, ...)

    def check(self) -> Iterator[tuple[str, str]]:
        yield from super().check()
        yield from positive(self, "v_max", "wall_buffer")
        yield from room_problems(self.room, self.wall_thickness)
        n = len(self.sizes)
        if not n or any(w <= 0 or h <= 0 for w, h in self.sizes):
            yield "sizes", "name at least one piece, every width and height positive"
            return
        for name in ("start", "targets"):
            if len(getattr(self, name)) != n:
                yield name, f"has {len(getattr(self, name))} poses for {n} pieces"
                return
        polygons = furniture(self.sizes)
        yield from pose_problems("start", polygons, np.array(self.start, float), self.room)
        yield from pose_problems("targets", polygons, np.array(self.targets, float), self.room)
        if self.random_gap < 0:
            yield "random_gap", f"must be non-negative, got {self.random_gap}"
        if self.n_disturbances < 0:
            yield "n_disturbances", f"must be non-negative, got {self.n_disturbances}"
        yield from at_most(self, "n_disturbances", MAX_EVENTS, "events")
        if len(self.events) > MAX_EVENTS:
            yield "events", f"at most {MAX_EVENTS} events, got {len(self.events)}"
        if self.layout == "random":
            x0, x1, y0, y1 = self.room
            for k, poly in enumerate(polygons):
                r = poly.circumradius + self.random_gap
                if not (x1 - x0 > 2 * r and y1 - y0 > 2 * r):
                    yield "random_gap", (f"piece {k} with random_gap {self.random_gap:g} m "
                                         f"does not fit in the room {list(self.room)}")
                    return
        for name in ("disturbance_window", "disturbance_duration", "disturbance_speed"):
            lo, hi = getattr(self, name)
            if lo < 0 or hi < lo:
                yield name, f"need 0 <= lo <= hi, got {[lo, hi]}"
        for k, event in enumerate(self.events):
            for key, problem in event_problems(event, n):
                yield f"events[{k}].{key}", problem

    def build(self, rng: np.random.Generator) -> World:
        """The initial world; draws: the random layout (if any), then the schedule."""
        polygons = furniture(self.sizes)
        start = (np.array(self.start, float) if self.layout == "structured"
                 else self.random_layout(polygons, rng))
        targets = np.array(self.targets, float)
        if self.assignment == "nearest":
            targets = nearest_targets(self.sizes, start, targets)
        world = make_world(self, polygons, start, targets, self.v_max)
        world.walls = room_walls(self.room, self.wall_thickness)
        world.workspace = tuple(self.room)
        world.wall_buffer = self.wall_buffer
        events = [Event(e["kind"], e["piece"], float(e["t"]), float(e["duration"]),
                        float(e.get("speed", 0.0)), float(e.get("angle", 0.0)))
                  for e in self.events]
        if self.disturbances == "random":
            events += random_schedule(rng, self.n_disturbances, len(polygons),
                                      self.disturbance_window, self.disturbance_duration,
                                      self.disturbance_speed)
        if events:
            x0, x1, y0, y1 = self.room
            world.processes = [Disturbances(sorted(events, key=lambda e: e.t),
                                            centre=np.array([(x0 + x1) / 2, (y0 + y1) / 2]))]
        return world

    def random_layout(self, polygons, rng: np.random.Generator) -> np.ndarray:
        """Seeded poses inside the room, each `random_gap` clear of walls and earlier pieces."""
        x0, x1, y0, y1 = self.room
        inner = shapely.box(x0, y0, x1, y1).buffer(-self.random_gap)
        placed: list[shapely.Polygon] = []
        poses = []
        for i, poly in enumerate(polygons):
            r = poly.circumradius + self.random_gap
            for _ in range(_MAX_DRAWS):
                q = np.array([rng.uniform(x0 + r, x1 - r), rng.uniform(y0 + r, y1 - r),
                              rng.uniform(-np.pi, np.pi)])
                shape = poly.to_shapely(q)
                if inner.contains(shape) and all(shape.distance(o) >= self.random_gap
                                                 for o in placed):
                    placed.append(shape)
                    poses.append(q)
                    break
            else:
                raise CoordError(f"no room for piece {i} after {_MAX_DRAWS} draws",
                                 field="random_gap")
        return np.array(poses)


def nearest_targets(sizes, start: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """`targets` permuted within each group of pieces of identical (width, height) so that the
    total distance from the start positions to the target positions is least."""
    from scipy.optimize import linear_sum_assignment  # here: importing scipy.optimize takes ~0.5 s

    groups: dict[tuple[float, float], list[int]] = {}
    for i, size in enumerate(sizes):
        groups.setdefault((float(size[0]), float(size[1])), []).append(i)
    out = targets.copy()
    for members in groups.values():
        idx = np.array(members)
        cost = np.linalg.norm(start[idx, None, :2] - targets[None, idx, :2], axis=2)
        rows, cols = linear_sum_assignment(cost)
        out[idx[rows]] = targets[idx[cols]]
    return out

"""Clearing the way for the user (paper Sec. IV-B4, Table IV; the wheelchair case of Table V).

A walled room; rectangular furniture that starts at its parking poses, which are its targets;
a non-reactive user (a disc) walking at constant speed on a straight line from one side of the
room to the other (start and goal y seeded uniform in `user_y`, the side seeded), stopping at
its goal. `attractors = "dynamic"` moves each piece's target aside while the user's path would
pass too close (`coord.sim.attractors`); "static" keeps the targets at the parking poses.
The run converges when the user is at its goal and every piece is back at its parking pose.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely

from coord.config import option
from coord.sim.attractors import AttractorConfig, DynamicAttractors, UserWalk
from coord.sim.scenarios.common import Common, family, make_world, positive
from coord.sim.scenarios.rooms import furniture, pose_problems, room_problems, room_walls
from coord.sim.world import UserDisc, World


@family("clear_way")
@dataclass(frozen=True)
class ClearWay(Common):
    """Clearing the way for a user; see the module docstring and scenarios/clear_way.toml."""

    family: Literal["clear_way"]
    room: tuple[float, float, float, float]  # inner rectangle x_min, x_max, y_min, y_max [m]
    wall_thickness: float                    # walls just outside the room [m]
    pieces: tuple[tuple[float, float, float, float, float], ...]  # width, height, x, y, phi
    v_max: float                             # [m/s]
    user_radius: float                       # [m]
    user_speed: float                        # [m/s]
    user_x: tuple[float, float]              # the two sides' x of the user's start / goal [m]
    user_y: tuple[float, float]              # start and goal y ~ U(lo, hi) [m]
    user_side: Literal["random", "left", "right"]  # where the user starts
    user_buffer: float                       # b of the user for the DS methods (9)-(12) [m]
    wall_buffer: float                       # b of the walls for the DS methods [m]
    attractors: Literal["static", "dynamic"]
    regroup_gamma: float                     # attractor thresholds (`coord.sim.attractors`)
    min_user_speed: float
    behind_cos: float
    avoid_gain: float
    avoid_margin: float
    wall_clearance: float
    avoid_side: Literal["offset", "room"]    # `AttractorConfig.side_rule`
    regroup_when: Literal["goal", "piece"]   # `AttractorConfig.regroup_when`
    # the user's start and goal [[x, y], [x, y]] in place of the seeded draws (e.g. the paper's
    # public code's, to run coord beside it on the same inputs); "drawn": the seeded draws
    user_path: tuple[tuple[float, float], tuple[float, float]] | Literal["drawn"] = option(
        "drawn")

    def check(self) -> Iterator[tuple[str, str]]:
        yield from super().check()
        yield from positive(self, "v_max", "user_radius", "user_speed", "user_buffer",
                            "wall_buffer", "regroup_gamma", "avoid_gain")
        yield from room_problems(self.room, self.wall_thickness)
        if not self.pieces:
            yield "pieces", "name at least one piece"
            return
        if any(w <= 0 or h <= 0 for w, h, *_ in self.pieces):
            yield "pieces", "every width and height must be positive"
            return
        x0, x1, y0, y1 = self.room
        r = self.user_radius
        for name, values, lo, hi in (("user_x", self.user_x, x0, x1),
                                     ("user_y", self.user_y, y0, y1)):
            if any(not lo + r <= v <= hi - r for v in values):
                yield name, (f"the user's path leaves the room: {list(values)} not within "
                             f"[{lo + r:g}, {hi - r:g}] (room {list(self.room)}, radius {r:g})")
        if self.user_path != "drawn" and any(
                not (x0 + r <= x <= x1 - r and y0 + r <= y <= y1 - r) for x, y in self.user_path):
            path = [list(p) for p in self.user_path]
            yield "user_path", (f"the user's path leaves the room: {path} (room "
                                f"{list(self.room)}, radius {r:g})")
        if self.user_y[0] > self.user_y[1]:
            yield "user_y", f"need lo <= hi, got {list(self.user_y)}"
        if abs(self.user_x[1] - self.user_x[0]) < 1e-9:
            yield "user_x", "the two sides must differ"
        if self.min_user_speed < 0 or self.avoid_margin < 0 or self.wall_clearance < 0:
            yield "min_user_speed", "min_user_speed, avoid_margin, wall_clearance must be >= 0"
        polygons, parking = self.layout()
        yield from pose_problems("pieces", polygons, parking, self.room)
        yield from self.end_problems(polygons, parking)

    def end_problems(self, polygons, parking) -> Iterator[tuple[str, str]]:
        """The user's start and goal discs (x in `user_x`, any y in `user_y`) must keep
        `user_buffer` from every parking pose: a piece whose parking pose lies in the buffer
        of the standing user is repelled from it for ever (the DS methods' (11)(12))."""
        for x in self.user_x:
            ends = shapely.LineString([(x, self.user_y[0]), (x, self.user_y[1] + 1e-9)])
            for k, (poly, pose) in enumerate(zip(polygons, parking)):
                gap = ends.distance(poly.to_shapely(pose)) - self.user_radius
                if gap < self.user_buffer:
                    yield "user_x", (f"the user's disc at x = {x:g}, y in {list(self.user_y)} "
                                     f"comes within {max(gap, 0.0):.3f} m of piece {k}'s "
                                     f"parking pose; it must keep user_buffer = "
                                     f"{self.user_buffer:g} m")
                    return

    def layout(self):
        polygons = furniture([(w, h) for w, h, *_ in self.pieces])
        return polygons, np.array([p[2:] for p in self.pieces], float)

    def attractor_config(self) -> AttractorConfig:
        return AttractorConfig(regroup_gamma=self.regroup_gamma, min_speed=self.min_user_speed,
                               behind_cos=self.behind_cos, gain=self.avoid_gain,
                               margin=self.avoid_margin, user_buffer=self.user_buffer,
                               wall_clearance=self.wall_clearance, side_rule=self.avoid_side,
                               regroup_when=self.regroup_when)

    def build(self, rng: np.random.Generator) -> World:
        """The initial world; draws (without a `user_path`): the side, then the start y, then
        the goal y."""
        polygons, parking = self.layout()
        if self.user_path == "drawn":
            left = rng.random() < 0.5 if self.user_side == "random" else self.user_side == "left"
            ys = rng.uniform(*self.user_y, size=2)
            xs = (min(self.user_x), max(self.user_x))
            if not left:
                xs = xs[::-1]
            start, goal = np.array([xs[0], ys[0]]), np.array([xs[1], ys[1]])
        else:
            start, goal = (np.array(p, float) for p in self.user_path)
        world = make_world(self, polygons, parking, parking.copy(), self.v_max)
        add_user(world, self, start, goal)
        return world


def add_user(world: World, s, start: np.ndarray, goal: np.ndarray) -> None:
    """Walls, the user and its processes (walk, attractors) for a family with room keys."""
    world.walls = room_walls(s.room, s.wall_thickness)
    world.workspace = tuple(s.room)
    world.wall_buffer, world.user_buffer = s.wall_buffer, s.user_buffer
    world.user = UserDisc(radius=s.user_radius, position=start.astype(float),
                          velocity=np.zeros(2))
    world.user_goal = np.asarray(goal, float)
    world.processes = [DynamicAttractors(world, s.attractor_config(),
                                         dynamic=s.attractors == "dynamic"),
                       UserWalk(world, goal, s.user_speed)]

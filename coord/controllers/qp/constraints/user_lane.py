"""`user_lane`: barrier rows that send a piece in the user's way sideways, early.

The `user` block's rows are one-step conditions on the user's disc: a piece straight ahead of
the user escapes along the normal from the disc, i.e. in the user's own direction, and is
herded in front of it until a wall or a corner traps it (then no safe command exists). This
block keeps pieces out of the user's lane instead: the strip of half-width R (the user's
radius) along its known constant velocity v_u, from its centre c to c + v_u tau, tau =
`look_ahead` (shortened to the user's goal when the world knows it). For control point p of
robot i (reference x_i) beside that stretch (its projection on the segment falls within it),
with e the unit normal of the lane on the side of x_i (a robot leaves the lane as a whole, to
the side its reference point is on; +left of v_u on the axis) and the lateral distance
d = (p - c) . e - R (negative inside the lane; the lane's side moves along itself, so its
normal velocity is 0):

    e . (v + omega x (p - x_i)) + s_lane >= -alpha (d - d_safe) / dt,

the `max_rows` nearest per robot. Points behind the user or beyond the stretch get no rows
(the `user` block keeps the disc itself). The rows have their own slack `s_lane` (the same
penalty as the other slacks), so a piece that cannot leave the lane in time relaxes only these
rows, never the `robots`, `walls` or `user` rows. No rows while the user stands still.
Our choice (the paper has no such block); opt-in: add "user_lane" to `constraints`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coord.controllers.qp.constraints import Barrier, Context, block
from coord.controllers.qp.constraints.barrier import BarrierConfig, barrier_rows

MIN_SPEED = 1e-6  # [m/s] a slower user stands still


@dataclass(frozen=True)
class UserLaneConfig(BarrierConfig):
    look_ahead: float = 2.0  # tau [s]: how far ahead along its path the lane reaches

    def check(self):
        yield from super().check()
        if not self.look_ahead > 0:
            yield "look_ahead", f"must be positive, got {self.look_ahead}"


def lane_rows(world, look_ahead: float) -> tuple[np.ndarray, ...]:
    """(robot, d, e, p) of every control point beside the lane's stretch (module docstring);
    empty without a walking user."""
    empty = (np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    user = world.user
    if user is None:
        return empty
    c, v = np.asarray(user.position, float), np.asarray(user.velocity, float)
    speed = float(np.hypot(*v))
    if speed < MIN_SPEED:
        return empty
    length = speed * look_ahead
    if world.user_goal is not None:
        length = min(length, float(np.hypot(*(np.asarray(world.user_goal, float) - c))))
    heading = v / speed
    left = np.array([-heading[1], heading[0]])
    pts, owner = world.control_world(), world.control_owner
    along = (pts - c) @ heading
    sign = np.where((world.poses[:, :2] - c) @ left >= 0.0, 1.0, -1.0)[owner]
    d = sign * ((pts - c) @ left) - user.radius
    keep = np.flatnonzero((along >= 0.0) & (along <= length)
                          & (d <= world.sensing_radius[owner]))
    return owner[keep], d[keep], sign[keep, None] * left, pts[keep]


@block("user_lane", UserLaneConfig)
class UserLane:
    slack = "s_lane"

    def __init__(self, cfg: UserLaneConfig) -> None:
        self.cfg = cfg

    def start(self, world) -> None:
        pass

    def rows(self, ctx: Context) -> Barrier:
        i, d, e, p = lane_rows(ctx.world, self.cfg.look_ahead)
        return barrier_rows(self.cfg, ctx, i, d, e, p, np.zeros((len(d), 2)), self.slack)

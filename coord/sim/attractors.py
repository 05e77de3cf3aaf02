"""Dynamic attractors that clear the way for the user (paper Sec. IV-B4, after ref. [24]).

Each piece's target (attractor) is in one of three explicit states, decided every step from
the user's position u, velocity v and the piece's current goal g (its parking pose p when
PARKED). With d = g - u, Gamma_u the buffered distance function (9) of the goal with respect
to the user's circle (buffer `user_buffer`), cos = v . d / (|v| |d|) and the sideways gap
gap = |v x d| / |v| - (half the piece's largest side + user radius + `margin`):

- PARKED  (goal = parking pose) whenever the user is slow (|v| < `min_speed`), far
  (Gamma_u > `regroup_gamma`) or past / heading away (cos < `behind_cos`); from any state the
  goal then jumps back to the parking pose;
- HOLDING (the goal stays where it is) while the user is near and approaching but its path
  passes the goal with gap >= 0;
- AVOIDING otherwise: the goal moves perpendicular to v, away from the user's line, at speed
  `gain` (v . d / |d|) / Gamma_u; the side is fixed at the first AVOIDING step of an
  approach; the goal is kept inside the workspace (inset by the piece's circumradius and
  `wall_clearance`).

Where the release is evaluated (`regroup_when`, our choice where the paper is silent): with
release(x) = Gamma_u(x) > `regroup_gamma` or cos(v, x - u) < `behind_cos`,

- "goal" (the public code): PARKED iff |v| < `min_speed` or release(g);
- "piece": PARKED iff |v| < `min_speed` or (release(g) and release(q)), q the piece's
  reference point (its pose's position). A goal then stays aside while the piece itself is
  still near and ahead of the user, instead of returning to a parking pose behind the user
  and drawing the piece back across the user's path. The reference point (not the piece's
  nearest point to the user) because it is the point the goal's own test uses (a target is a
  pose of that point), so the two tests compare alike, and it needs no geometry per step.

Which side, and how the workspace bounds the goal (`side_rule`, our choice where the paper is
silent): "offset" takes the side the goal is on and clamps the goal to the inset workspace
per coordinate (a path not parallel to a wall then lets the clamped goal slide along that
wall ahead of the user); "room" takes that side unless the inset workspace leaves it too
little room for gap >= 0 there while the other side has enough, and stops the goal where its
ray leaves the inset workspace (no sliding).

The paper names the behaviour, not the thresholds; the defaults follow the paper's public code
(GitHub Mikasatlx/VPFM-BioRob-EPFL): regroup beyond Gamma_u = 2, below 0.2 m/s, or behind at
cos < -0.15; gain 10. The public code also adds a side push averaged from nearby obstacles'
normals; here the workspace clamp stands in for it (our choice).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Literal

import numpy as np

from coord.sim.process import Process
from coord.sim.world import World


class State(IntEnum):
    PARKED = 0
    HOLDING = 1
    AVOIDING = 2


@dataclass(frozen=True)
class AttractorConfig:
    """Thresholds of the state machine (defaults: the paper's public code; module docstring)."""

    regroup_gamma: float = 2.0  # PARKED when Gamma_u at the goal exceeds this
    min_speed: float = 0.2      # PARKED when the user is slower [m/s]
    behind_cos: float = -0.15   # PARKED when cos(v, goal - user) is below this
    gain: float = 10.0          # AVOIDING speed gain
    margin: float = 0.15        # extra sideways clearance of the user's path [m]
    user_buffer: float = 0.25   # buffer b of the user's Gamma_u [m]
    wall_clearance: float = 0.15  # goals stay this far (plus circumradius) inside the room [m]
    beta: float = 0.01          # eq. (9)
    # "offset": the side the goal is on; the goal clamped to the room per coordinate (with a
    # slanted path the clamped goal then slides along the wall with the user). "room": that
    # side unless its room (to the inset walls) cannot give gap >= 0 while the other side's
    # can, then the other; the goal stops where its ray leaves the inset room.
    side_rule: Literal["offset", "room"] = "offset"
    # Where the far / behind release is tested (module docstring). "goal": PARKED iff
    # |v| < min_speed or release(goal); "piece": iff |v| < min_speed or (release(goal) and
    # release(piece's reference point)), release(x) = Gamma_u(x) > regroup_gamma or
    # cos(v, x - u) < behind_cos.
    regroup_when: Literal["goal", "piece"] = "goal"

    def __post_init__(self) -> None:
        if self.side_rule not in ("offset", "room"):
            raise ValueError(f"side_rule must be 'offset' or 'room', got {self.side_rule!r}")
        if self.regroup_when not in ("goal", "piece"):
            raise ValueError(f"regroup_when must be 'goal' or 'piece', got {self.regroup_when!r}")


def gamma_buffer(d: np.ndarray, b: float, beta: float) -> np.ndarray:
    """Buffered distance function, eq. (9) (the same as the DS controllers' `fields`; the
    simulator may not import controllers)."""
    d = np.maximum(d, 0.0)
    return np.where(d < b, beta * d + 1.0, d + (beta - 1.0) * b + 1.0)


class DynamicAttractors(Process):
    """Moves `world.targets` each step; parking poses are the targets at construction."""

    def __init__(self, world: World, cfg: AttractorConfig, dynamic: bool = True):
        self.cfg, self.dynamic = cfg, dynamic
        self.parking = world.targets.copy()
        self.state = np.full(world.n, State.PARKED, dtype=np.int64)
        self.side = np.zeros((world.n, 2))
        ext = np.array([np.ptp(p.vertices, axis=0).max() / 2 for p in world.polygons])
        self.half_side = ext
        self.inset = np.array([p.circumradius for p in world.polygons]) + cfg.wall_clearance
        self.displacement = 0.0
        self.avoid_steps = 0

    def update(self, goals: np.ndarray, u: np.ndarray, v: np.ndarray, radius: float, dt: float,
               workspace: tuple[float, float, float, float] | None,
               pieces: np.ndarray | None = None) -> np.ndarray:
        """One step of the state machine on goals (N, 2); returns the new goals and updates
        `state`. Pure in the user's track: tests drive it with hand-built tracks. `pieces`
        (N, 2), the pieces' reference points, is needed with `regroup_when = "piece"`."""
        cfg = self.cfg
        goals = np.array(goals, float)
        speed = float(np.hypot(*v))
        d = goals - u
        dist, gam = self._gamma(d, radius)
        if speed < cfg.min_speed:
            park = np.ones(len(goals), bool)
            cos = np.zeros(len(goals))
        else:
            cos = (d @ v) / (dist * speed)
            park = self._released(gam, cos)
            if cfg.regroup_when == "piece":
                dp = np.asarray(pieces, float)[:, :2] - u
                dist_p, gam_p = self._gamma(dp, radius)
                park &= self._released(gam_p, (dp @ v) / (dist_p * speed))
        vhat = v / max(speed, 1e-12)
        cross = vhat[0] * d[:, 1] - vhat[1] * d[:, 0]  # signed sideways offset of the goal
        gap = np.abs(cross) - (self.half_side + radius + cfg.margin)
        avoid = ~park & (gap < 0)
        new = avoid & (self.state != State.AVOIDING)
        perp = np.array([-vhat[1], vhat[0]])  # left of the user's heading
        sign = np.where(cross >= 0, 1.0, -1.0)
        room = cfg.side_rule == "room" and workspace is not None
        if room and new.any():
            need = self.half_side + radius + cfg.margin
            own = np.abs(cross) + self._reach(goals, sign[:, None] * perp, workspace)
            other = -np.abs(cross) + self._reach(goals, -sign[:, None] * perp, workspace)
            sign = np.where((own < need) & (other >= need), -sign, sign)
        self.side[new] = sign[new, None] * perp
        rate = cfg.gain * speed * np.maximum(cos, 0.0) / gam
        step = rate * dt
        if room:
            step = np.minimum(step, self._reach(goals, self.side, workspace))
        goals[avoid] += step[avoid, None] * self.side[avoid]
        goals[park] = self.parking[park, :2]
        if workspace is not None and not room:
            x0, x1, y0, y1 = workspace
            goals[:, 0] = np.clip(goals[:, 0], x0 + self.inset, x1 - self.inset)
            goals[:, 1] = np.clip(goals[:, 1], y0 + self.inset, y1 - self.inset)
            goals[park] = self.parking[park, :2]
        self.state = np.where(park, State.PARKED, np.where(avoid, State.AVOIDING, State.HOLDING))
        return goals

    def _gamma(self, d: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """(N,) distances and Gamma_u (9) of the offsets d = x - u (N, 2) from the user."""
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
        return dist, gamma_buffer(dist - radius, self.cfg.user_buffer, self.cfg.beta)

    def _released(self, gam: np.ndarray, cos: np.ndarray) -> np.ndarray:
        """(N,) release(x): far (Gamma_u above `regroup_gamma`) or behind the user (cos of
        v vs x - u below `behind_cos`)."""
        return (gam > self.cfg.regroup_gamma) | (cos < self.cfg.behind_cos)

    def _reach(self, goals: np.ndarray, direction: np.ndarray,
               workspace: tuple[float, float, float, float]) -> np.ndarray:
        """(N,) how far each goal can move along its unit `direction` (N, 2) and stay in the
        workspace inset by `inset` (0 when already outside)."""
        x0, x1, y0, y1 = workspace
        lo = np.stack([x0 + self.inset, y0 + self.inset], axis=1)
        hi = np.stack([x1 - self.inset, y1 - self.inset], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(direction > 1e-12, (hi - goals) / direction,
                         np.where(direction < -1e-12, (lo - goals) / direction, np.inf))
        return np.maximum(t.min(axis=1), 0.0)

    def before_command(self, world: World, t: float) -> None:
        dt = world.dt or 0.0
        if self.dynamic and world.user is not None:
            world.targets[:, :2] = self.update(world.targets[:, :2], world.user.position,
                                               world.user.velocity, world.user.radius, dt,
                                               world.workspace, world.poses[:, :2])
            self.avoid_steps += int((self.state == State.AVOIDING).sum())

    def after_step(self, world: World, t: float) -> None:
        moved = np.hypot(*(world.poses[:, :2] - self.parking[:, :2]).T)
        self.displacement = max(self.displacement, float(moved.max()))

    def done(self, world: World) -> bool:
        return bool(np.all(self.state == State.PARKED))

    def record(self) -> dict[str, Any]:
        return {"displacement_max_m": self.displacement}


class UserWalk(Process):
    """The user walks at constant speed on a straight line and stops at its goal."""

    def __init__(self, world: World, goal: np.ndarray, speed: float):
        self.goal, self.speed = np.asarray(goal, float), float(speed)
        self.arrived = False
        self._aim(world)

    def _aim(self, world: World) -> None:
        rest = self.goal - world.user.position
        dist = float(np.hypot(*rest))
        world.user.velocity = (self.speed * rest / dist) if dist > 1e-12 else np.zeros(2)
        self.arrived = dist <= 1e-12

    def after_step(self, world: World, t: float) -> None:
        user, dt = world.user, world.dt or 0.0
        rest = self.goal - user.position
        dist = float(np.hypot(*rest))
        if dist <= self.speed * dt:
            user.position = self.goal.copy()
        else:
            user.position = user.position + dt * user.velocity
        self._aim(world)

    def done(self, world: World) -> bool:
        return self.arrived

    def record(self) -> dict[str, Any]:
        return {"user_at_goal": self.arrived}

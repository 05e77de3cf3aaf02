"""Struct-of-arrays state of N omni-directional polygon robots and their kinematic integration."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coord.sim.geometry import Polygon, PolygonSet, control_points, transform_many, wrap_angle


def limit_speed(xi: np.ndarray, v_max: np.ndarray, omega_max: np.ndarray) -> np.ndarray:
    """(vx, vy, omega) rows with |(vx, vy)| scaled back to v_max and |omega| clipped."""
    out = np.array(xi, dtype=float)
    speed = np.hypot(out[:, 0], out[:, 1])
    out[:, :2] *= np.minimum(1.0, v_max / np.maximum(speed, 1e-300))[:, None]
    out[:, 2] = np.clip(out[:, 2], -omega_max, omega_max)
    return out


def limit_acceleration(xi: np.ndarray, previous: np.ndarray, dv_max: float,
                       domega_max: float) -> np.ndarray:
    """(vx, vy, omega) rows moved from `previous` by at most |dv| <= dv_max (the change of the
    linear velocity scaled back) and |d omega| <= domega_max (clipped)."""
    out = np.array(xi, dtype=float)
    dv = out[:, :2] - previous[:, :2]
    norm = np.hypot(dv[:, 0], dv[:, 1])
    fast = norm > dv_max  # rows within the limits are left bit for bit as they are
    out[fast, :2] = previous[fast, :2] + dv[fast] * (dv_max / norm[fast])[:, None]
    dw = out[:, 2] - previous[:, 2]
    spin = np.abs(dw) > domega_max
    out[spin, 2] = previous[spin, 2] + np.sign(dw[spin]) * domega_max
    return out


@dataclass
class UserDisc:
    """The user (paper Sec. III-A): a circle-shaped, dynamic, non-reactive obstacle whose
    external state every robot senses. The simulator, not a controller, moves it."""

    radius: float          # [m]
    position: np.ndarray   # (2,) world frame [m]
    velocity: np.ndarray   # (2,) world frame [m/s]


def limit_excess(command: np.ndarray, executed: np.ndarray) -> np.ndarray:
    """Per robot, how much the world's limits changed a command, relative to its size:
    |executed - command| / max(|command|, 1e-9) over the (vx, vy, omega) row."""
    change = np.linalg.norm(np.asarray(executed) - np.asarray(command), axis=1)
    return change / np.maximum(np.linalg.norm(command, axis=1), 1e-9)


@dataclass
class World:
    """State of the swarm. Velocities are world-frame (vx, vy, omega) of each reference point.

    Per-robot constants (limits, sensing radius, buffer) are arrays of shape (N,); control points
    of all robots are stacked in `control_body` (P, 2) with their robot in `control_owner` (P,).
    """

    polygons: list[Polygon]
    poses: np.ndarray            # (N, 3) x, y, phi
    targets: np.ndarray          # (N, 3) target x, y, phi
    v_max: np.ndarray            # (N,) linear speed limit [m/s]
    omega_max: np.ndarray        # (N,) angular speed limit [rad/s]
    sensing_radius: np.ndarray   # (N,) r_sen [m]
    buffer: np.ndarray           # (N,) b [m]
    tol_pos: float = 0.05        # a robot is converged within tol_pos [m] ...
    tol_ang: float = 0.05        # ... and tol_ang [rad] of its target (paper Sec. IV-A)
    edge_points: str | float = "none"
    velocities: np.ndarray = field(default=None)  # (N, 3)
    walls: list[tuple[Polygon, np.ndarray]] = field(default_factory=list)
    dt: float | None = None      # control period [s], set by the simulation
    accel_max: float = np.inf    # linear acceleration limit [m/s^2] (inf: none)
    alpha_max: float = np.inf    # angular acceleration limit [rad/s^2] (inf: none)
    user: UserDisc | None = None  # the user, moved by the simulator (obstacle len(walls))
    workspace: tuple[float, float, float, float] | None = None  # room x0, x1, y0, y1 [m]
    # What the DS methods take for an obstacle in (9)-(12) (`coord.controllers.ds.kernel`):
    # its buffer b_k [m] (None: the robots' largest buffer).
    wall_buffer: float | None = None
    user_buffer: float | None = None
    user_goal: np.ndarray | None = None  # (2,) where the user walks to (its d_hat in (11)(12))
    # what the simulator applies each step (`coord.sim.process`): the user's walk, moving
    # attractors, disturbances; controllers never call these
    processes: list = field(default_factory=list)

    def __post_init__(self) -> None:
        n = len(self.polygons)
        if self.velocities is None:
            self.velocities = np.zeros((n, 3))
        self.shapes = PolygonSet(self.polygons)
        cps = [control_points(p, self.edge_points) for p in self.polygons]
        self.control_body = np.concatenate(cps)
        self.control_owner = np.repeat(np.arange(n), [len(c) for c in cps])
        self.control_count = np.array([len(c) for c in cps])
        self.control_start = np.concatenate([[0], np.cumsum(self.control_count)])
        self.poses = self.poses.astype(float).copy()
        self.poses[:, 2] = wrap_angle(self.poses[:, 2])

    @property
    def n(self) -> int:
        return len(self.polygons)

    @property
    def n_obstacles(self) -> int:
        """Walls, then the user: obstacle j is wall j for j < len(walls), the user after."""
        return len(self.walls) + (self.user is not None)

    def control_world(self, poses: np.ndarray | None = None) -> np.ndarray:
        """Control points (P, 2) in the world frame."""
        return transform_many(self.control_body, self.control_owner,
                              self.poses if poses is None else poses)

    def control_targets(self) -> np.ndarray:
        """Attractors of the control points (P, 2): the points placed at their robot's target."""
        return self.control_world(self.targets)

    def target_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """Position error [m] and absolute wrapped orientation error [rad] per robot."""
        d = np.hypot(*(self.poses[:, :2] - self.targets[:, :2]).T)
        return d, np.abs(wrap_angle(self.poses[:, 2] - self.targets[:, 2]))

    def converged(self) -> np.ndarray:
        """(N,) robots within the position and orientation tolerances of their targets."""
        d, a = self.target_errors()
        return (d <= self.tol_pos) & (a <= self.tol_ang)

    def saturate(self, command: np.ndarray) -> np.ndarray:
        """Speed limits: linear speed beyond v_max scaled back to v_max, |omega| clipped."""
        return limit_speed(command, self.v_max, self.omega_max)

    def step(self, command: np.ndarray, dt: float, external: np.ndarray | None = None,
             hold: np.ndarray | None = None) -> np.ndarray:
        """Apply the command to all robots at once (Euler) after the speed limits and then the
        acceleration limits (relative to the current velocities); returns the distance moved.
        `last_limit_excess` (N,) keeps how much the limits changed each robot's command
        (`limit_excess`). Disturbances (applied by the simulator): `external` (N, 3) velocities
        added after the limits, `hold` (N,) robots held still; the velocities become the actual
        motion."""
        command = np.asarray(command, dtype=float)
        self.velocities = limit_acceleration(self.saturate(command), self.velocities,
                                             self.accel_max * dt, self.alpha_max * dt)
        self.last_limit_excess = limit_excess(command, self.velocities)
        if external is not None:
            self.velocities = self.velocities + external
        if hold is not None:
            self.velocities = np.where(np.asarray(hold, bool)[:, None], 0.0, self.velocities)
        delta = dt * self.velocities
        self.poses = self.poses + delta
        self.poses[:, 2] = wrap_angle(self.poses[:, 2])
        return np.hypot(delta[:, 0], delta[:, 1])

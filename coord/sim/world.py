"""Struct-of-arrays state of N omni-directional polygon robots and their kinematic integration."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from coord.sim.cache_key import inlined_sources, sources_stamp
from coord.sim.geometry import (
    Polygon,
    PolygonSet,
    control_points,
    transform_many,
    wrap,
    wrap_angle,
)

_NO_EXTERNAL, _NO_HOLD = np.zeros((0, 3)), np.zeros(0, np.bool_)


def limit_speed(xi: np.ndarray, v_max: np.ndarray, omega_max: np.ndarray) -> np.ndarray:
    """(vx, vy, omega) rows with |(vx, vy)| scaled back to v_max and |omega| clipped."""
    out = np.array(xi, dtype=float)
    _speed_rows(out, np.asarray(v_max, float), np.asarray(omega_max, float))
    return out


def limit_acceleration(xi: np.ndarray, previous: np.ndarray, dv_max: float,
                       domega_max: float) -> np.ndarray:
    """(vx, vy, omega) rows moved from `previous` by at most |dv| <= dv_max (the change of the
    linear velocity scaled back) and |d omega| <= domega_max (clipped)."""
    out = np.array(xi, dtype=float)
    _accel_rows(out, np.asarray(previous, float), float(dv_max), float(domega_max))
    return out


@numba.njit(cache=True, nogil=True)
def _speed_row(vx, vy, w, v_max, omega_max):  # pragma: no cover
    scale = min(1.0, v_max / max(math.hypot(vx, vy), 1e-300))
    return vx * scale, vy * scale, min(max(w, -omega_max), omega_max)


@numba.njit(cache=True, nogil=True)
def _accel_row(vx, vy, w, px, py, pw, dv_max, domega_max):  # pragma: no cover
    dx, dy = vx - px, vy - py
    norm = math.hypot(dx, dy)
    if norm > dv_max:  # rows within the limits are left bit for bit as they are
        f = dv_max / norm
        vx, vy = px + dx * f, py + dy * f
    dw = w - pw
    if abs(dw) > domega_max:
        w = pw + (1.0 if dw > 0.0 else -1.0) * domega_max
    return vx, vy, w


@numba.njit(cache=True, nogil=True)
def _speed_rows(xi, v_max, omega_max):  # pragma: no cover
    for i in range(xi.shape[0]):
        xi[i, 0], xi[i, 1], xi[i, 2] = _speed_row(xi[i, 0], xi[i, 1], xi[i, 2], v_max[i],
                                                  omega_max[i])


@numba.njit(cache=True, nogil=True)
def _accel_rows(xi, previous, dv_max, domega_max):  # pragma: no cover
    for i in range(xi.shape[0]):
        p = previous[i]
        xi[i, 0], xi[i, 1], xi[i, 2] = _accel_row(xi[i, 0], xi[i, 1], xi[i, 2], p[0], p[1],
                                                  p[2], dv_max, domega_max)


@numba.njit(nogil=True)  # compiled only into the stamped entry points below
def _target_errors(poses, targets):  # pragma: no cover
    n = poses.shape[0]
    d, a = np.empty(n), np.empty(n)
    for i in range(n):
        d[i] = math.hypot(poses[i, 0] - targets[i, 0], poses[i, 1] - targets[i, 1])
        a[i] = abs(wrap(poses[i, 2] - targets[i, 2]))
    return d, a


@numba.njit(nogil=True)  # compiled only into the stamped entry points below
def _integrate(command, velocities, poses, v_max, omega_max, dv_max, domega_max, external,
               hold, dt):  # pragma: no cover
    """`World.step` on all robots: the speed limits, then the acceleration limits, the
    limits' relative change of the command, disturbances, the Euler step. New arrays."""
    n = command.shape[0]
    vel, new, excess, moved = np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty(n)
    for i in range(n):
        cx, cy, cw = command[i, 0], command[i, 1], command[i, 2]
        vx, vy, w = _speed_row(cx, cy, cw, v_max[i], omega_max[i])
        vx, vy, w = _accel_row(vx, vy, w, velocities[i, 0], velocities[i, 1],
                               velocities[i, 2], dv_max, domega_max)
        ex, ey, ew = vx - cx, vy - cy, w - cw
        # how much the limits changed the command, relative to its size
        excess[i] = (math.sqrt((ex * ex + ey * ey) + ew * ew)
                     / max(math.sqrt((cx * cx + cy * cy) + cw * cw), 1e-9))
        if external.shape[0]:
            vx, vy, w = vx + external[i, 0], vy + external[i, 1], w + external[i, 2]
        if hold.shape[0] and hold[i]:
            vx, vy, w = 0.0, 0.0, 0.0
        vel[i, 0], vel[i, 1], vel[i, 2] = vx, vy, w
        dx, dy, dw = dt * vx, dt * vy, dt * w
        new[i, 0], new[i, 1], new[i, 2] = poses[i, 0] + dx, poses[i, 1] + dy, wrap(poses[i, 2] + dw)
        moved[i] = math.hypot(dx, dy)
    return vel, new, excess, moved


@dataclass
class UserDisc:
    """The user (paper Sec. III-A): a circle-shaped, dynamic, non-reactive obstacle whose
    external state every robot senses. The simulator, not a controller, moves it."""

    radius: float          # [m]
    position: np.ndarray   # (2,) world frame [m]
    velocity: np.ndarray   # (2,) world frame [m/s]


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
    edge_points_sides_max: int | None = None  # edge points only on polygons with <= this many sides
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
        most = self.edge_points_sides_max
        cps = [control_points(p, self.edge_points if most is None or len(p.vertices) <= most
                              else "none") for p in self.polygons]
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
        return _TARGET_ERRORS(self.poses, np.asarray(self.targets, float))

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
        `last_limit_excess` (N,) keeps how much the limits changed each robot's command:
        |executed - command| / max(|command|, 1e-9) over its (vx, vy, omega) row. Disturbances (applied by the simulator): `external` (N, 3) velocities
        added after the limits, `hold` (N,) robots held still; the velocities become the actual
        motion."""
        command = np.ascontiguousarray(command, dtype=float)
        ext = _NO_EXTERNAL if external is None else np.ascontiguousarray(external, float)
        held = _NO_HOLD if hold is None else np.ascontiguousarray(hold, np.bool_)
        self.velocities, self.poses, self.last_limit_excess, moved = _INTEGRATE(
            command, np.ascontiguousarray(self.velocities, float), self.poses, self.v_max,
            self.omega_max, self.accel_max * dt, self.alpha_max * dt, ext, held, dt)
        return moved


def _stamped_entries(stamp: str):
    """`_target_errors`' and `_integrate`'s cached entry points; their closures hold `stamp`,
    a hash of the sources they inline (`coord.sim.cache_key`), so an edit of any of them
    recompiles them."""

    @numba.njit(cache=True, nogil=True)
    def target_errors(poses, targets):  # pragma: no cover
        stamp  # noqa: B018 - a closure variable, so part of numba's cache key
        return _target_errors(poses, targets)

    @numba.njit(cache=True, nogil=True)
    def integrate(command, velocities, poses, v_max, omega_max, dv_max, domega_max, external,
                  hold, dt):  # pragma: no cover
        stamp  # noqa: B018 - a closure variable, so part of numba's cache key
        return _integrate(command, velocities, poses, v_max, omega_max, dv_max, domega_max,
                          external, hold, dt)

    return target_errors, integrate


_TARGET_ERRORS, _INTEGRATE = _stamped_entries(sources_stamp(inlined_sources(__name__)))

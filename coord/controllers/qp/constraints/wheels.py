"""`wheels`: the wheel speed limits of an omni-wheel base (3 or 4 wheels).

Wheel k sits at angle theta_k on a circle of radius R about the reference point (body frame)
and drives along the tangent (-sin theta_k, cos theta_k). With the robot's heading phi and the
command in the world frame, its rim speed is linear in (vx, vy, omega):

    u_k = -sin(theta_k + phi) vx + cos(theta_k + phi) vy + R omega,
    -u_max <= u_k <= u_max,   k = 1..n_wheels.

The example is a three-wheel base like the Omnibot of the paper's hardware (Sec. V; the paper
gives only its 0.3 m/s speed): wheels at 90, 210 and 330 deg. The numbers (R, u_max) are our
choice. In the direction of a wheel's drive the base reaches exactly u_max, so u_max must be
at least the scenario's v_max.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coord.controllers.qp.constraints import Context, Fixed, block
from coord.errors import CoordError


@dataclass(frozen=True)
class WheelsConfig:
    wheels: int = 3  # number of omni wheels (3 or 4)
    wheel_angles: tuple[float, ...] = ()  # theta_k [deg] in the body frame; () = evenly spaced
    # from 90 deg (3 wheels: 90, 210, 330; 4 wheels: 90, 180, 270, 360)
    base_radius: float = 0.15  # R: wheel distance from the reference point [m]
    wheel_speed_max: float = 1.0  # u_max: largest rim speed of a wheel [m/s]

    def check(self):
        if self.wheels not in (3, 4):
            yield "wheels", f"an omni-wheel base has 3 or 4 wheels, got {self.wheels}"
        if self.wheel_angles and len(self.wheel_angles) != self.wheels:
            yield "wheel_angles", (f"needs one angle per wheel ({self.wheels}), "
                                   f"got {len(self.wheel_angles)}")
        if not self.base_radius > 0:
            yield "base_radius", f"must be positive, got {self.base_radius}"
        if not self.wheel_speed_max > 0:
            yield "wheel_speed_max", f"must be positive, got {self.wheel_speed_max}"

    def angles(self) -> np.ndarray:
        deg = self.wheel_angles or tuple(90.0 + 360.0 * k / self.wheels
                                         for k in range(self.wheels))
        return np.radians(np.asarray(deg, float))

    def scenario_problems(self, scenario):
        """The scenario's largest v_max (key v_max, or the top of v_max_range) unreachable."""
        v = getattr(scenario, "v_max", None)
        if v is None and getattr(scenario, "v_max_range", None) is not None:
            v = max(scenario.v_max_range)
        problem = None if v is None else self.v_max_problem(float(v))
        if problem:
            yield "wheel_speed_max", problem

    def v_max_problem(self, v_max: float) -> str | None:
        """Why this base cannot reach the speed v_max (None if it can)."""
        if self.wheel_speed_max < v_max:
            return (f"wheel_speed_max {self.wheel_speed_max} m/s cannot reach the scenario's "
                    f"v_max {v_max} m/s (along a wheel's drive the base reaches u_max only)")
        return None


@block("wheels", WheelsConfig)
class Wheels:
    slack = None

    def __init__(self, cfg: WheelsConfig) -> None:
        self.cfg = cfg
        self.theta = cfg.angles()

    def start(self, world) -> None:
        problem = self.cfg.v_max_problem(float(np.max(world.v_max)))
        if problem:
            raise CoordError(problem, field="constraints.wheels.wheel_speed_max")

    def rows(self, ctx: Context) -> Fixed:
        world, lay, nv = ctx.world, ctx.layout, ctx.n_vars
        ang = self.theta[None, :] + world.poses[:, 2:3]  # (N, n_wheels)
        a = np.zeros((world.n, len(self.theta), nv))
        a[:, :, lay["vx"]] = -np.sin(ang)
        a[:, :, lay["vy"]] = np.cos(ang)
        a[:, :, lay["omega"]] = self.cfg.base_radius
        u = np.full(ang.shape, self.cfg.wheel_speed_max)
        return Fixed(a, -u, u)

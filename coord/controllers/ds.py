"""The step shared by the dynamical-system controllers (VPFM, VPF, DSM, Safe-HDSM).

sense neighbours -> per control point velocity and weight (`coord.ds_kernel`, eqs. 1-14)
-> rigid-body weighted least squares (15)-(18) -> speed limits. A method is a config whose
`switches()` set the kernel; `finish` is a hook for output stages.
"""

from __future__ import annotations

import numpy as np

from coord.controllers.base import Command
from coord.ds_kernel import Switches, point_velocities
from coord.fields import rigid_body_wls
from coord.proximity import sense
from coord.world import World, limit_speed


class DSController:
    """Base of the DS controllers; subclasses register themselves with their config."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.switches: Switches = cfg.switches()

    def reset(self, world: World, rng: np.random.Generator) -> None:
        self.attractors = world.control_targets()
        self.start(world)
        warm = self.command(world, 0.0)  # warm-up: loads kernels, builds solvers, untimed
        self.warmup_calls = [{**c, "warmup": True} for c in warm.info.solver_calls]
        self.start(world)

    def start(self, world: World) -> None:
        """Per-episode state of an output stage (none by default)."""

    def point_velocities(self, world: World, prox) -> tuple[np.ndarray, np.ndarray]:
        """Desired velocity and weight of every control point (1)-(14); records per robot in
        `self.repelled` whether a repulsion acts on one of its points (for output stages)."""
        xdot, weight, repelled = point_velocities(world, prox, self.attractors, self.switches)
        self.repelled = np.bincount(world.control_owner, repelled, world.n) > 0
        return xdot, weight

    def command(self, world: World, t: float) -> Command:
        prox = sense(world)
        xdot, weight = self.point_velocities(world, prox)  # (1)-(14)
        xi = rigid_body_wls(prox.points, world.control_owner, world.poses[:, :2],
                            xdot, weight, world.n)  # (15)-(18)
        return Command(self.finish(world, limit_speed(xi, world.v_max, world.omega_max)))

    def finish(self, world: World, xi: np.ndarray) -> np.ndarray:
        return xi

"""What the simulator (not a controller) applies to a world each step: the user's walk, moving
attractors, disturbances. A scenario family attaches its processes to `World.processes`; the
episode loop (`coord.sim.loop`) calls them in this order every step:

    before_command(world, t)  -> e.g. move the attractors (world.targets) from the user's state
    controller.command(world, t)
    disturbance(world, t)     -> external velocities (N, 3) and robots held still (N,), or None
    world.step(...)
    after_step(world, t + dt) -> e.g. walk the user
    done(world)               -> part of the convergence condition (with every robot converged)
    record()                  -> extra keys of the episode record
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coord.sim.world import World


class Process:
    """A no-op process; subclasses override what they need."""

    def before_command(self, world: World, t: float) -> None:
        """Update the world before the controller is called (attractors)."""

    def disturbance(self, world: World, t: float) -> tuple[np.ndarray | None, np.ndarray | None]:
        """External velocities (N, 3) added to the commanded motion and robots held still (N,)
        during the step starting at t, or None."""
        return None, None

    def after_step(self, world: World, t: float) -> None:
        """Update the world after the robots moved (the user's walk); t is the new time."""

    def done(self, world: World) -> bool:
        """Whether this process lets the episode converge now."""
        return True

    def record(self) -> dict[str, Any]:
        """Extra keys of the episode record."""
        return {}

"""What the simulator asks of a controller: the protocol, the command it returns and the
optional hooks the loop calls."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from coord.sim.world import World


@dataclass
class StepInfo:
    """What a controller reports about one step besides velocities (solver statuses, timings)."""

    solver_calls: list[dict[str, Any]] = field(default_factory=list)
    fallbacks: int = 0


@dataclass
class Command:
    """World-frame velocities (N, 3) = (vx, vy, omega) of every robot's reference point."""

    velocities: np.ndarray
    info: StepInfo = field(default_factory=StepInfo)


class Controller(Protocol):
    """A decentralized method: each robot uses only what it senses and what neighbours share."""

    name: str

    def reset(self, world: World, rng: np.random.Generator) -> None: ...

    def command(self, world: World, t: float) -> Command: ...


def release(controller: Controller) -> None:
    """End `controller`'s episode: its optional `close()` frees what `reset` started (solver
    processes)."""
    close = getattr(controller, "close", None)
    if close is not None:
        close()

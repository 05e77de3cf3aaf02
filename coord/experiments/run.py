"""One seeded episode of a method on a scenario: build the world, make and reset the
controller, simulate, score."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from coord.controllers import make_controller
from coord.experiments.provenance import platform_info
from coord.sim import scenarios
from coord.sim.loop import Episode, simulate
from coord.sim.protocol import release


def run_episode(scenario: scenarios.Scenario, method: str, seed: int,
                controller_overrides: dict[str, Any] | None = None, *,
                keep_trajectory: bool = False) -> Episode:
    """Run one seeded episode of `method` on `scenario`; the record's `wall_s` is the whole
    episode's wall time (world, controller and solvers built, the run)."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    world = scenarios.build(scenario, rng)
    controller = make_controller(method, controller_overrides)
    try:
        controller.reset(world, rng)
        episode = simulate(world, controller, scenario.dt, scenario.steps,
                           keep_trajectory=keep_trajectory)
    finally:
        release(controller)
    episode.record.update(method=method, seed=int(seed), n_robots=world.n,
                          platform=platform_info(),  # what its numbers depend on
                          wall_s=time.perf_counter() - t0)
    return episode

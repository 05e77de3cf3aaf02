"""One episode: the step loop, termination rules (paper Sec. IV-A) and per-step timing.

All robots are commanded from the same state and moved together (Euler). After each step,
an overlap found by FCL ends the run as a collision; the run converges when every robot is
within the tolerances of its target; a run not converged at T_max is a deadlock. The
controller's time is measured apart from the simulator's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from coord import metrics, scenario as scenarios
from coord.collision import CollisionWorld
from coord.controllers import make_controller
from coord.world import World


@dataclass
class Episode:
    """The record of one run, and optionally its trajectory of poses (T + 1, N, 3)."""

    record: dict[str, Any]
    world: World
    start: np.ndarray
    trajectory: np.ndarray | None = None


def run_episode(scenario: scenarios.Scenario, method: str, seed: int,
                controller_overrides: dict[str, Any] | None = None, *,
                keep_trajectory: bool = False) -> Episode:
    """Run one seeded episode of `method` on `scenario`."""
    rng = np.random.default_rng(seed)
    world = scenarios.build(scenario, rng)
    controller = make_controller(method, controller_overrides)
    controller.reset(world, rng)
    collisions = CollisionWorld(world.polygons)
    collisions.set_poses(world.poses)
    start = world.poses.copy()
    n, dt = world.n, scenario.dt
    path = np.zeros(n)
    arrival = np.full(n, -1, dtype=np.int64)
    ctrl_s: list[float] = []
    traj = [start.copy()] if keep_trajectory else None
    min_clear = collisions.min_distance()
    fallbacks = 0
    outcome, steps = "deadlock", 0
    for step in range(scenario.steps):
        t0 = time.perf_counter()
        cmd = controller.command(world, step * dt)
        ctrl_s.append(time.perf_counter() - t0)
        fallbacks += cmd.info.fallbacks
        path += world.step(cmd.velocities, dt)
        steps = step + 1
        if traj is not None:
            traj.append(world.poses.copy())
        collisions.set_poses(world.poses)
        if collisions.any_collision():
            outcome, min_clear = "collision", 0.0
            break
        min_clear = min(min_clear, collisions.min_distance())
        now = world.converged()
        arrival[(arrival < 0) & now] = step
        if now.all():
            outcome = "converged"
            break
    record = metrics.episode_metrics(
        outcome=outcome, steps=steps, dt=dt, converged_final=world.converged(),
        path_length=path, straight_distance=np.hypot(*(start[:, :2] - world.targets[:, :2]).T),
        first_arrival_step=arrival, controller_seconds=np.asarray(ctrl_s),
        min_clearance=min_clear)
    record["method"], record["seed"], record["n_robots"] = method, int(seed), n
    if fallbacks:
        record["fallbacks"] = fallbacks
    return Episode(record=record, world=world, start=start,
                   trajectory=None if traj is None else np.stack(traj))

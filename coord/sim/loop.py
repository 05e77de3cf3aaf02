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

from coord.controllers import Controller, make_controller
from coord.sim import record as records
from coord.sim import scenarios
from coord.sim.collision import TOUCH_TOL, CollisionWorld
from coord.sim.world import World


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
    episode = simulate(world, controller, scenario.dt, scenario.steps,
                       keep_trajectory=keep_trajectory)
    episode.record.update(method=method, seed=int(seed), n_robots=world.n)
    return episode


def simulate(world: World, controller: Controller, dt: float, steps: int, *,
             keep_trajectory: bool = False) -> Episode:
    """Step `world` under `controller` (already reset) until collision, convergence or
    `steps` steps (deadlock)."""
    collisions = CollisionWorld(world.polygons, walls=world.walls or None)
    collisions.set_poses(world.poses)
    start = world.poses.copy()
    path = np.zeros(world.n)
    arrival = np.full(world.n, -1, dtype=np.int64)
    ctrl_s: list[float] = []
    traj = [start.copy()] if keep_trajectory else None
    min_clear = collisions.min_distance()
    fallbacks = 0
    calls: list[dict[str, Any]] = list(getattr(controller, "warmup_calls", []))
    world.dt = dt
    outcome, done = "deadlock", 0
    excess: list[np.ndarray] = []  # per step, how much the world's limits changed each command
    for step in range(steps):
        t0 = time.perf_counter()
        cmd = controller.command(world, step * dt)
        ctrl_s.append(time.perf_counter() - t0)
        fallbacks += cmd.info.fallbacks
        calls.extend(cmd.info.solver_calls)
        path += world.step(cmd.velocities, dt)
        excess.append(world.last_limit_excess)
        done = step + 1
        if traj is not None:
            traj.append(world.poses.copy())
        collisions.set_poses(world.poses)
        clearance = collisions.min_distance()  # <= TOUCH_TOL exactly when any_collision()
        if clearance <= TOUCH_TOL:
            outcome, min_clear = "collision", 0.0
            break
        min_clear = min(min_clear, clearance)
        now = world.converged()
        arrival[(arrival < 0) & now] = step
        if now.all():
            outcome = "converged"
            break
    record = records.episode_metrics(
        outcome=outcome, steps=done, dt=dt, converged_final=world.converged(),
        path_length=path, straight_distance=np.hypot(*(start[:, :2] - world.targets[:, :2]).T),
        first_arrival_step=arrival, controller_seconds=np.asarray(ctrl_s),
        min_clearance=min_clear, limit_excess=np.asarray(excess))
    if calls:
        record["solver"] = records.solver_summary(calls)
    if calls or fallbacks:
        record["fallbacks"] = fallbacks
    return Episode(record=record, world=world, start=start,
                   trajectory=None if traj is None else np.stack(traj))

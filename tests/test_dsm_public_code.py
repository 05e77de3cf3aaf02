"""DSM as the public code runs it (preset public_code) at low density: a minimal reproduction
of its collisions and the term behind them.

Four polygons of Table I (r = 0.1) meet at the centre, all at 0.6 m/s. The emergency push works
on the point (the nearest control point's desired velocity leaves the neighbour at its v_max),
but the attraction f = x_hat - x (1) is a few m/s far from the goal: the modulated tangent
(lambda_e = 1 + 1/Gamma ~ 2) dominates every point's velocity, and the rigid-body fusion (17)
followed by the speed limit turns the point's separation into an approach. Clipping f to v_max
before the modulation (`saturate_attraction`) removes the collision of the four (and those at
Table II r = 0.1). With ten robots at Table I the output stage's 0.6 m/s clip (most robots
then share one speed) and the simultaneous update make them arrive together; the public code
moves its robots one after another, which breaks that symmetry.
"""

from __future__ import annotations

import numpy as np

from coord import presets
from coord.controllers import make_controller
from coord.sim import scenarios
from coord.sim.collision import CollisionWorld
from coord.sim.proximity import sense


def _run(extra: dict, n: int = 4):
    keys, scen = presets.expand("dsm", {"preset": "public_code", **extra})
    sc = scenarios.load("scenarios/antipodal.toml", {"radius": 0.1, "n_robots": n,
                                                     "v_max_range": [0.6, 0.6], **scen})
    rng = np.random.default_rng(1)
    world = scenarios.build(sc, rng)
    world.dt = sc.dt
    ctrl = make_controller("dsm", keys)
    ctrl.reset(world, rng)
    cw = CollisionWorld(world.polygons)
    last = None
    for k in range(sc.steps):
        prox = sense(world)
        xdot, _ = ctrl.point_velocities(world, prox)
        cmd = ctrl.command(world, k * sc.dt).velocities
        last = (world.poses.copy(), prox, xdot, cmd)
        world.step(cmd, sc.dt)
        cw.set_poses(world.poses)
        if cw.min_distance() <= 1e-9:
            return "collision", last
        if world.converged().all():
            return "converged", last
    return "deadlock", last


def test_dsm_collides_because_the_unsaturated_attraction_swamps_the_push_after_fusion():
    outcome, (poses, prox, xdot, cmd) = _run({})
    assert outcome == "collision"
    r = int(np.argmin(prox.distance))  # the nearest point of the last step before contact
    i, p, n = prox.robot[r], prox.point[r], prox.normal[r]
    o = prox.points[p] - poses[i, :2]
    fused = cmd[i, :2] + cmd[i, 2] * np.array([-o[1], o[0]])  # rigid velocity at that point
    assert xdot[p] @ n > 0.5  # the point itself is pushed away (emergency push: v_max 0.6)
    assert np.hypot(*xdot[p]) > 3.0  # ... inside a desired velocity of several m/s
    assert fused @ n < -0.1  # the fused, speed-limited robot drives the point into R_k
    assert _run({"emergency_gamma": None})[0] == "collision"  # not the push's absence
    assert _run({"saturate_attraction": True})[0] == "converged"  # f clipped to v_max (1)


def _table1(extra: dict, sequential: bool, seed: int = 0) -> str:
    """Table I at r = 0.1 under the preset; `sequential`: the robots move one after another,
    each from the state its predecessors left (as the public code's loop does), else all
    together (as this simulator does)."""
    from coord.sim.world import limit_acceleration, wrap_angle

    keys, scen = presets.expand("dsm", {"preset": "public_code", **extra})
    sc = scenarios.load("scenarios/antipodal.toml", {"radius": 0.1, **scen})
    rng = np.random.default_rng(seed)
    world = scenarios.build(sc, rng)
    world.dt = sc.dt
    ctrl = make_controller("dsm", keys)
    ctrl.reset(world, rng)
    cw = CollisionWorld(world.polygons)
    for k in range(sc.steps):
        if not sequential:
            world.step(ctrl.command(world, k * sc.dt).velocities, sc.dt)
        for i in range(world.n) if sequential else ():
            v = limit_acceleration(world.saturate(ctrl.command(world, k * sc.dt).velocities),
                                   world.velocities, world.accel_max * sc.dt,
                                   world.alpha_max * sc.dt)[i]
            world.velocities[i] = v
            world.poses[i] = world.poses[i] + sc.dt * v
            world.poses[i, 2] = wrap_angle(world.poses[i, 2])
        cw.set_poses(world.poses)
        if cw.min_distance() <= 1e-9:
            return "collision"
        if world.converged().all():
            return "converged"
    return "deadlock"


def test_at_table_one_the_simultaneous_update_and_the_output_clip_make_the_rest():
    """Ten robots meeting at the centre: even with f clipped, the output stage's 0.6 m/s clip
    gives most robots the same speed and they arrive together; moving them one after another
    (the public code's loop) or without the output filter, DSM converges."""
    clipped = {"saturate_attraction": True}
    assert _table1(clipped, sequential=False) == "collision"
    assert _table1(clipped, sequential=True) == "converged"
    assert _table1({**clipped, "code_output_filter": False}, sequential=False) == "converged"
    assert _table1({}, sequential=True) == "collision"  # f unclipped: collides either way

"""Termination rules (paper Sec. IV-A), simultaneous updates and speed limits of the sim loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coord.controllers.base import Command
from coord.sim.geometry import rectangle, regular_polygon
from coord.sim.loop import simulate
from coord.sim.world import World


class Constant:
    """A test controller: fixed world-frame velocities; records the poses it was shown."""

    name = "constant"

    def __init__(self, velocities):
        self.velocities = np.asarray(velocities, float)
        self.seen: list[np.ndarray] = []

    def reset(self, world, rng):
        pass

    def command(self, world, t):
        self.seen.append(world.poses.copy())
        return Command(self.velocities.copy())


def _world(polygons, poses, targets, v_max=1.0, omega_max=1.0, **limits):
    n = len(polygons)
    return World(polygons=polygons, poses=np.array(poses, float), targets=np.array(targets, float),
                 v_max=np.full(n, v_max), omega_max=np.full(n, omega_max),
                 sensing_radius=np.full(n, 2.0), buffer=np.full(n, 0.1), **limits)


def test_head_on_robots_collide_at_the_first_overlapping_step():
    sq = rectangle(1.0, 1.0)
    gap, v, dt = 0.95, 0.2, 0.1  # the gap closes at 2 v = 0.4 m/s: 0.04 m per step
    world = _world([sq, sq], [[-0.5 - gap / 2, 0, 0], [0.5 + gap / 2, 0, 0]],
                   [[5, 0, 0], [-5, 0, 0]])
    ep = simulate(world, Constant([[v, 0, 0], [-v, 0, 0]]), dt, 1000)
    assert ep.record["outcome"] == "collision"
    assert ep.record["steps"] == math.ceil(gap / (2 * v * dt) - 1e-9)
    assert ep.record["min_clearance_m"] == 0.0


def test_near_miss_is_not_a_collision():
    tri = regular_polygon(3, 0.5)
    # passing side by side 0.02 m apart never overlaps
    world = _world([tri, tri], [[-3, 0.52 + 0.25, 0], [3, -0.25, 0]], [[9, 0, 0], [-9, 0, 0]])
    ep = simulate(world, Constant([[0.5, 0, 0], [-0.5, 0, 0]]), 0.1, 100)
    assert ep.record["outcome"] == "deadlock"
    assert 0 < ep.record["min_clearance_m"] < 0.3


def test_converges_when_every_robot_is_within_both_tolerances():
    sq = rectangle(0.4, 0.4)
    world = _world([sq], [[0, 0, 0]], [[1.0, 0, 0.3]], v_max=1.0, omega_max=1.0)
    # 0.1 m/s and 0.03 rad/s: position reached (|err| <= 0.05) at t >= 9.5 s, angle at t >= 8.33 s
    ep = simulate(world, Constant([[0.1, 0, 0.03]]), 0.1, 2000)
    assert ep.record["outcome"] == "converged"
    assert ep.record["steps"] == 95
    assert ep.record["t_conv_s"] == pytest.approx(9.5)
    assert ep.record["robot_convergence"] == 1.0
    assert ep.record["dist_ratio"] == pytest.approx(0.95 / 1.0)


def test_orientation_alone_keeps_a_robot_unconverged():
    sq = rectangle(0.4, 0.4)
    world = _world([sq], [[0, 0, 0]], [[0.0, 0, 1.0]])
    ep = simulate(world, Constant([[0, 0, 0]]), 0.1, 50)  # at the position, wrong heading
    assert ep.record["outcome"] == "deadlock"
    assert ep.record["steps"] == 50
    assert ep.record["robot_convergence"] == 0.0
    assert ep.record["t_conv_s"] is None and ep.record["dist_ratio"] is None


def test_robots_move_together_from_the_same_state_and_speed_is_limited():
    sq = rectangle(0.2, 0.2)
    world = _world([sq, sq], [[0, 0, 0], [3, 0, 0]], [[9, 9, 0], [9, 9, 0]], v_max=0.5,
                   omega_max=0.2)
    ctrl = Constant([[3.0, 4.0, 1.0], [0.1, 0.0, -0.1]])
    simulate(world, ctrl, 0.1, 3)
    first, second = ctrl.seen[0], ctrl.seen[1]
    # robot 0 asked for 5 m/s: scaled back to 0.5 m/s along (0.6, 0.8); omega clipped to 0.2
    np.testing.assert_allclose(second[0], first[0] + 0.1 * np.array([0.3, 0.4, 0.2]))
    np.testing.assert_allclose(second[1], first[1] + 0.1 * np.array([0.1, 0.0, -0.1]))
    np.testing.assert_allclose(world.velocities[0], [0.3, 0.4, 0.2])


def test_acceleration_limits_bound_the_change_of_velocity_after_the_speed_limits():
    sq = rectangle(0.2, 0.2)
    world = _world([sq, sq], [[0, 0, 0], [3, 0, 0]], [[9, 9, 0], [9, 9, 0]], v_max=0.5,
                   omega_max=2.0, accel_max=2.0, alpha_max=3.0)
    ctrl = Constant([[3.0, 4.0, -2.0], [0.1, 0.0, 0.2]])
    simulate(world, ctrl, 0.1, 4)
    seen = ctrl.seen
    # robot 0: speed-limited to (0.3, 0.4), reached 0.2 m/s per step; omega -0.3 rad/s per step
    for k, (speed, omega) in enumerate([(0.2, -0.3), (0.4, -0.6), (0.5, -0.9)]):
        step = seen[k + 1][0] - seen[k][0]
        np.testing.assert_allclose(step, 0.1 * np.array([0.6 * speed, 0.8 * speed, omega]))
    # robot 1 asks for a change within the limits: applied exactly
    np.testing.assert_array_equal(world.velocities[1], [0.1, 0.0, 0.2])
    assert np.hypot(*world.velocities[0, :2]) <= 0.5 + 1e-12


def test_without_acceleration_limits_commands_pass_bit_for_bit():
    sq = rectangle(0.2, 0.2)
    world = _world([sq], [[0, 0, 0]], [[9, 9, 0]])
    cmd = np.array([[0.1234567891, -0.3, 0.7]])
    world.velocities = np.array([[0.3, 0.1, -0.2]])
    world.step(cmd, 0.05)
    np.testing.assert_array_equal(world.velocities, cmd)


def test_the_world_records_how_much_its_limits_changed_each_command():
    from coord.sim.geometry import regular_polygon
    from coord.sim.world import World

    w = World(polygons=[regular_polygon(4, 0.2)] * 2, poses=np.zeros((2, 3)) + [[0, 0, 0], [3, 0, 0]],
              targets=np.zeros((2, 3)), v_max=np.array([1.0, 1.0]), omega_max=np.array([2.0, 2.0]),
              sensing_radius=np.full(2, 2.0), buffer=np.full(2, 0.1), accel_max=10.0)
    w.step(np.array([[2.0, 0.0, 0.0], [0.3, 0.0, 0.0]]), 0.1)  # robot 0: speed limit
    np.testing.assert_allclose(w.last_limit_excess, [0.5, 0.0], atol=1e-15)
    w.step(np.array([[1.0, 0.0, 0.0], [-0.9, 0.0, 0.0]]), 0.1)  # robot 1: |dv| 1.2 > 1.0
    np.testing.assert_allclose(w.last_limit_excess, [0.0, 0.2 / 0.9], atol=1e-12)

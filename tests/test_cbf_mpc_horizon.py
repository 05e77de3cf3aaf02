"""CBF-MPC past its first step, through its commands: the barrier rows at k > 1 see the
neighbour where constant velocity puts it at step k (pose + k dt v)."""

from __future__ import annotations

import numpy as np
import pytest

from coord.controllers import make_controller
from coord.sim.geometry import rectangle
from coord.sim.world import World

H0 = 0.45  # the gap between the squares' facing sides [m]


def _first_command(speed: float, **cfg) -> np.ndarray:
    """Robot 0 sits on its target; robot 1, H0 ahead, last moved towards it at `speed`."""
    poses = np.array([[0.0, 0.0, 0.0], [0.4 + H0, 0.0, 0.0]])
    world = World(polygons=[rectangle(0.4, 0.4)] * 2, poses=poses, targets=poses.copy(),
                  v_max=np.full(2, 1.0), omega_max=np.full(2, 2.0),
                  sensing_radius=np.full(2, 2.0), buffer=np.full(2, 0.15))
    world.dt = 0.1
    ctrl = make_controller("cbf_mpc", {"w_dual": 0.0, **cfg})
    ctrl.reset(world, np.random.default_rng(0))
    world.velocities[1] = [-speed, 0.0, 0.0]
    cmd = ctrl.command(world, 0.0)
    assert cmd.info.solver_calls[0]["status"] == "SOLVED"
    return cmd.velocities[0]


def test_a_neighbour_predicted_inside_the_margin_at_step_6_makes_the_robot_back_off_now():
    """At 0.6 m/s the neighbour is predicted at gap 0.45 - 0.06 k: below the margin 0.1 at
    k = 6 (and below d_m + 0.8^k (H0 - d_m) from k = 3), so staying put is infeasible and
    the robot backs off at once; at step 1 alone (gap 0.39 >= 0.38) staying would do."""
    moving = _first_command(0.6)
    assert moving[0] < -0.03 and abs(moving[1]) < 1e-6
    still = _first_command(0.6, prediction="static")  # the same neighbour held in place
    assert abs(still[0]) < 1e-2
    assert abs(_first_command(0.6, cbf_steps=2)[0]) < 1e-2  # rows at k = 1, 2 only: all met


@pytest.mark.parametrize("speed", [0.0, 0.3])
def test_a_neighbour_that_stays_outside_the_barrier_leaves_the_robot_on_its_target(speed):
    """gap 0.45 - 0.1 speed k >= 0.1 + 0.8^k 0.35 for k = 1..6: nothing to avoid."""
    assert np.abs(_first_command(speed)).max() < 1e-2


def _approach(**cfg) -> float:
    """Robot 0 heads for a target 3 m ahead through a square resting 0.3 m in front of it."""
    poses = np.array([[0.0, 0.0, 0.0], [0.7, 0.0, 0.0]])
    targets = poses.copy()
    targets[0, 0] = 3.0
    world = World(polygons=[rectangle(0.4, 0.4)] * 2, poses=poses, targets=targets,
                  v_max=np.full(2, 1.0), omega_max=np.full(2, 2.0),
                  sensing_radius=np.full(2, 2.0), buffer=np.full(2, 0.15))
    world.dt = 0.1
    ctrl = make_controller("cbf_mpc", {"w_dual": 0.0, **cfg})
    ctrl.reset(world, np.random.default_rng(0))
    return float(ctrl.command(world, 0.0).velocities[0, 0])


def test_the_rows_at_later_steps_use_the_robots_own_later_states():
    """A barrier row at step 2 constrains x_2 (0.3 - 0.1 (u_0 + u_1) >= 0.1 + 0.64 w (0.2)):
    it slows the first step below what the step-1 row alone allows; all rows: the same."""
    one, two, six = (_approach(cbf_steps=k) for k in (1, 2, 6))
    assert _approach(barrier=False) == pytest.approx(1.0, abs=1e-4)
    assert one < 0.6 and two < one - 0.05 and six < one - 0.05

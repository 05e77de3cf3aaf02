"""DSM, VPF and Safe-HDSM on hand-built cases, and their shared implementation with VPFM."""

from __future__ import annotations

import numpy as np
import pytest

from coord.controllers import make_controller
from coord.controllers.ds.base import DSController
from coord.controllers.ds.kernel import point_velocities
from coord.errors import CoordError
from coord.sim.geometry import rectangle
from coord.sim.proximity import sense
from coord.sim.world import World


def _pair(gap: float, goal_x: float, neighbor_at_goal: bool = True, goal_y: float = 0.0) -> World:
    """Robot 0 (a square) left of a static square neighbour, heading to (goal_x, goal_y)."""
    sq = rectangle(0.4, 0.4)
    poses = np.array([[0.0, 0.0, 0.0], [0.4 + gap, 0.05, 0.0]])
    targets = np.array([[goal_x, goal_y, 0.0], poses[1] if neighbor_at_goal else [5.0, 5.0, 0.0]])
    return World(polygons=[sq, sq], poses=poses, targets=targets, v_max=np.full(2, 1.0),
                 omega_max=np.full(2, 1.0), sensing_radius=np.full(2, 2.0),
                 buffer=np.full(2, 0.15))


def _robot0_points(method: str, world: World, **opts):
    ctrl = make_controller(method, opts)
    ctrl.reset(world, np.random.default_rng(0))
    prox = sense(world)
    xdot, _, _ = point_velocities(world, prox, ctrl.attractors, ctrl.switches)
    f = ctrl.attractors - prox.points
    mine = world.control_owner == 0
    rows = prox.robot == 0
    # the normal of each of robot 0's points toward the neighbour
    normal = np.zeros((len(prox.points), 2))
    normal[prox.point[rows]] = prox.normal[rows]
    return xdot[mine], f[mine], normal[mine], prox.distance[rows]


def test_dsm_velocity_is_tangent_on_the_surface():
    world = _pair(1e-4, 3.0, goal_y=1.0)  # touching distance: Gamma ~ 1, lambda_n ~ 0
    xdot, _, n, d = _robot0_points("dsm", world)
    near = np.argmin(d)
    assert abs(xdot[near] @ n[near]) < 1e-3 * np.linalg.norm(xdot[near])
    assert np.linalg.norm(xdot[near]) > 0.1  # it still flows (around the neighbour)


def test_vpf_adds_only_a_normal_part_to_the_attraction():
    world = _pair(0.3, 3.0, neighbor_at_goal=False)
    xdot, f, n, _ = _robot0_points("vpf", world)
    dev = xdot - f
    cross = dev[:, 0] * n[:, 1] - dev[:, 1] * n[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)
    assert np.all(dev @ np.array([1.0, 0.0]) <= 1e-12) and np.abs(dev).max() > 1e-3


@pytest.mark.parametrize("goal_x,approaching", [(3.0, True), (-3.0, False)])
def test_safe_hdsm_repulsion_switches_on_only_when_approaching(goal_x, approaching):
    world = _pair(0.05, goal_x)
    safe, *_ = _robot0_points("safe_hdsm", world)
    dsm, *_ = _robot0_points("dsm", world)
    if approaching:
        assert np.abs(safe - dsm).max() > 0.1
        assert np.all((safe - dsm)[:, 0] <= 1e-12)  # pushed back, away from the neighbour
    else:
        np.testing.assert_array_equal(safe, dsm)


@pytest.mark.parametrize("goal_x", [3.0, -3.0, 0.02])
def test_safe_hdsm_code_safety_is_the_nearest_neighbours_regulated_push(goal_x):
    """safety = "public_code": 0.3 / ((range - 1)(Gamma - 1)) along the nearest neighbour's normal,
    approaching or not, within the receiver's range 1 + (d_goal - 0.05) r_sen / (r_sen + 1)
    (r_sen = 2); none at all 0.02 m from the goal, where the range is below 1."""
    world = _pair(0.05, goal_x)
    safe, *_ = _robot0_points("safe_hdsm", world, safety="public_code")
    dsm, _f, n, d = _robot0_points("dsm", world)
    d_goal = abs(goal_x)
    reach = 1 + (d_goal - 0.05) * 2 / 3 if d_goal < 3 else 3.0
    g = np.where(d < 0.15, 0.01 * d + 1, d - 0.99 * 0.15 + 1)  # (9)
    gain = np.where(g <= reach, 0.3 / ((reach - 1) * (g - 1)), 0.0) if reach > 1 else 0.0 * g
    np.testing.assert_allclose(safe - dsm, gain[:, None] * n, atol=1e-12)
    assert (np.abs(safe - dsm).max() > 0.05) == (goal_x != 0.02)


def test_converged_dsm_and_safe_hdsm_robots_are_static_and_non_reactive():
    world = _pair(0.05, 0.0)  # robot 0 at its goal, the neighbour moving at it
    world.targets[0] = world.poses[0]
    world.velocities[1] = [-0.5, 0.0, 0.0]
    for method in ("dsm", "safe_hdsm"):
        ctrl = make_controller(method)
        ctrl.reset(world, np.random.default_rng(0))
        assert np.all(ctrl.command(world, 0.0).velocities[0] == 0.0)
    vpfm = make_controller("vpfm")
    vpfm.reset(world, np.random.default_rng(0))
    assert np.abs(vpfm.command(world, 0.0).velocities[0]).max() > 1e-3  # VPFM stays reactive


def test_the_four_methods_share_one_kernel():
    """Each method is a setting of the same kernel: switching VPFM's pieces off gives VPF and
    DSM (with DSM set to VPFM's combination), step for step."""
    world = _pair(0.2, 3.0, neighbor_at_goal=False)
    world.velocities[1] = [0.1, -0.2, 0.3]

    def step(method, **opts):
        c = make_controller(method, opts)
        c.reset(world, np.random.default_rng(0))
        return c.command(world, 0.0).velocities

    for m in ("vpfm", "vpf", "dsm", "safe_hdsm"):
        assert isinstance(make_controller(m), DSController)
    np.testing.assert_array_equal(
        step("vpfm", repulsion=False), step("dsm", combine="linear", neighbor_velocity="full"))
    assert np.abs(step("vpf") - step("vpfm")).max() > 1e-6  # modulation matters here


@pytest.mark.parametrize("option", [{"neighbor_velocity": "approaching_normal"},
                                    {"neighbor_velocity": "public_code"}, {"radial_basis": True},
                                    {"no_tail_effect": True}])
def test_dsm_product_combination_rejects_the_per_neighbour_options(option):
    with pytest.raises(CoordError, match="combine"):
        make_controller("dsm", option)
    make_controller("dsm", {**option, "combine": "angle"})  # fine with a per-neighbour mean

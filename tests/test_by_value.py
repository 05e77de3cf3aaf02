"""Pinned by value against closed forms or brute force: DSM with several neighbours per point,
the public code's options, Safe-HDSM's gain and critical range, the makespan through the
simulator, and the solver summary's status counts."""

from __future__ import annotations

import numpy as np
import pytest

from coord.controllers import Command, make_controller
from coord.controllers.ds import fields
from coord.controllers.ds.kernel import point_velocities
from coord.sim.geometry import rectangle
from coord.sim.loop import simulate
from coord.sim.proximity import sense
from coord.sim.record import solver_summary
from coord.sim.world import World


def _world(poses, sizes, targets=None, v_max=1.0, buffer=0.15) -> World:
    poses = np.asarray(poses, float)
    n = len(poses)
    return World(polygons=[rectangle(*s) for s in sizes], poses=poses,
                 targets=poses.copy() if targets is None else np.asarray(targets, float),
                 v_max=np.full(n, v_max), omega_max=np.full(n, 5.0),
                 sensing_radius=np.full(n, 2.0), buffer=np.full(n, buffer))


def _gamma(d: float, b: float, beta: float) -> float:  # (9), written out
    return beta * d + 1.0 if d < b else d + (beta - 1.0) * b + 1.0


def _m(n: np.ndarray, lam_n: float, lam_e: float) -> np.ndarray:  # (4)(5), E = [n, e]
    e = np.array([-n[1], n[0]])
    return lam_n * np.outer(n, n) + lam_e * np.outer(e, e)


def test_dsm_product_of_weighted_modulations_with_three_neighbours_per_point():
    """v = M_1 M_2 M_3 f (rows in sensing order, applied last first), M_k with eigenvalues
    1 -+ w_k / Gamma_k and w_k = prod_{i != k} (Gamma_i - 1) / ((Gamma_k - 1) + (Gamma_i - 1))."""
    world = _world([[0, 0, 0], [0.7, 0.1, 0.3], [-0.2, 0.75, -0.4], [-0.6, -0.5, 0.2]],
                   [(0.4, 0.4), (0.3, 0.6), (0.5, 0.3), (0.4, 0.4)])
    ctrl = make_controller("dsm")
    prox = sense(world)
    attractors = prox.points + np.array([0.3, -0.2])
    xdot, _, _ = point_velocities(world, prox, attractors, ctrl.switches)
    checked = 0
    for p in np.flatnonzero(world.control_owner == 0):
        rows = np.flatnonzero(prox.point == p)
        assert len(rows) == 3
        g = np.array([_gamma(prox.distance[r], 0.15, 0.01) for r in rows])
        w = np.array([np.prod([(g[i] - 1) / ((g[k] - 1) + (g[i] - 1))
                               for i in range(3) if i != k]) for k in range(3)])
        v = np.array([0.3, -0.2])
        for k in reversed(range(3)):
            v = _m(prox.normal[rows[k]], 1 - w[k] / g[k], 1 + w[k] / g[k]) @ v
        np.testing.assert_allclose(xdot[p], v, rtol=1e-10, atol=1e-12)
        # the order and the weights matter here: a reversed product or unit weights differ
        rev = np.array([0.3, -0.2])
        for k in range(3):
            rev = _m(prox.normal[rows[k]], 1 - w[k] / g[k], 1 + w[k] / g[k]) @ rev
        checked += np.abs(rev - v).max() > 1e-6
    assert checked >= 4


@pytest.mark.parametrize("neighbour_v", [[-0.4, 0.1, 0.5], [0.4, -0.1, -0.5]])
def test_approaching_normal_neighbour_velocity_by_value(neighbour_v):
    """neighbor_velocity = "approaching_normal": u = max(u_k . n, 0) n with u_k = v_k +
    omega_k x (x - x_k) (3), then v = M (f - u) + u (2), eigenvalues 1 -+ 1/Gamma (6)."""
    world = _world([[0, 0, 0], [0.7, 0.2, 0.0]], [(0.4, 0.4), (0.4, 1.2)])
    world.velocities[1] = neighbour_v
    ctrl = make_controller("vpfm", {"neighbor_velocity": "approaching_normal",
                                    "repulsion": False})
    prox = sense(world)
    f = np.array([0.2, 0.1])
    xdot, _, _ = point_velocities(world, prox, prox.points + f, ctrl.switches)
    vx, vy, om = neighbour_v
    approaching = 0
    for p in np.flatnonzero(world.control_owner == 0):
        (r,) = np.flatnonzero(prox.point == p)
        n, x = prox.normal[r], prox.points[p]
        o = x - world.poses[1, :2]
        uk = np.array([vx - om * o[1], vy + om * o[0]])
        u = max(uk @ n, 0.0) * n
        approaching += uk @ n > 0
        g = _gamma(prox.distance[r], 0.15, 0.01)
        expected = _m(n, 1 - 1 / g, 1 + 1 / g) @ (f - u) + u
        np.testing.assert_allclose(xdot[p], expected, rtol=1e-10, atol=1e-12)
    assert approaching > 0 if neighbour_v[0] < 0 else approaching == 0


def test_code_output_filter_clips_then_blends_three_quarters_new():
    """code_output_filter: (vx, vy) scaled to |v| <= 0.6, omega clipped to 1.5, then
    0.75 new + 0.25 current velocity."""
    world = _world([[0, 0, 0], [5, 0, 0]], [(0.4, 0.4), (0.4, 0.4)],
                   targets=[[2.0, 1.0, 1.0], [5.0, 0.1, -0.2]], v_max=3.0)
    old = np.array([[0.1, -0.2, 0.3], [0.05, 0.0, -0.1]])
    raw = make_controller("vpfm")
    raw.reset(world, np.random.default_rng(0))
    world.velocities[:] = old
    xi = raw.command(world, 0.0).velocities
    speed = np.hypot(xi[:, 0], xi[:, 1])
    assert speed[0] > 0.6 and abs(xi[0, 2]) > 0.0 and speed[1] < 0.6  # one clipped, one not
    clipped = xi.copy()
    clipped[:, :2] *= np.minimum(1.0, 0.6 / speed)[:, None]
    clipped[:, 2] = np.clip(xi[:, 2], -1.5, 1.5)
    filt = make_controller("vpfm", {"code_output_filter": True})
    filt.reset(world, np.random.default_rng(0))
    world.velocities[:] = old
    np.testing.assert_allclose(filt.command(world, 0.0).velocities,
                               0.75 * clipped + 0.25 * old, rtol=1e-12, atol=1e-12)


def test_accel_in_output_limits_the_clipped_command_before_the_blend():
    """accel_in_output: clip, then the change from the current velocity within accel_max dt
    and alpha_max dt, then 0.75 new + 0.25 current: a step changes by at most 0.75 of the
    limits (without it the world would cap the blended change at the full limits)."""
    world = _world([[0, 0, 0], [5, 0, 0]], [(0.4, 0.4), (0.4, 0.4)],
                   targets=[[2.0, 1.0, 1.0], [5.0, 0.1, -0.2]], v_max=3.0)
    world.dt, world.accel_max, world.alpha_max = 0.05, 2.0, 4.0
    old = np.array([[0.1, -0.2, 0.3], [0.05, 0.0, -0.1]])
    plain = make_controller("vpfm", {"code_output_filter": True})
    plain.reset(world, np.random.default_rng(0))
    world.velocities[:] = old
    blended = plain.command(world, 0.0).velocities
    clipped = (blended - 0.25 * old) / 0.75
    limited = clipped.copy()
    dv = clipped[:, :2] - old[:, :2]
    norm = np.hypot(dv[:, 0], dv[:, 1])
    fast = norm > 0.1  # accel_max dt
    assert fast[0]  # the case the option changes
    limited[fast, :2] = old[fast, :2] + dv[fast] * (0.1 / norm[fast])[:, None]
    dw = clipped[:, 2] - old[:, 2]
    limited[:, 2] = old[:, 2] + np.clip(dw, -0.2, 0.2)  # alpha_max dt
    inner = make_controller("vpfm", {"code_output_filter": True, "accel_in_output": True})
    inner.reset(world, np.random.default_rng(0))
    world.velocities[:] = old
    np.testing.assert_allclose(inner.command(world, 0.0).velocities,
                               0.75 * limited + 0.25 * old, rtol=1e-12, atol=1e-12)


def test_accel_in_output_without_a_control_period_limits_nothing():
    """world.dt None (no simulation period yet, as in the controller's warm-up): the world's
    limits are undefined, so the output stage applies none, and the robot is not frozen at
    its current velocity."""
    world = _world([[0, 0, 0], [5, 0, 0]], [(0.4, 0.4), (0.4, 0.4)],
                   targets=[[2.0, 1.0, 1.0], [5.0, 0.1, -0.2]], v_max=3.0)
    world.accel_max, world.alpha_max = 2.0, 4.0
    assert world.dt is None
    out = []
    for extra in ({}, {"accel_in_output": True}):
        ctrl = make_controller("vpfm", {"code_output_filter": True, **extra})
        ctrl.reset(world, np.random.default_rng(0))
        out.append(ctrl.command(world, 0.0).velocities)
    assert np.abs(out[0]).max() > 0.1
    np.testing.assert_array_equal(out[1], out[0])


@pytest.mark.parametrize("offset,stopped", [(0.02, True), (0.04, False)])
def test_stop_tolerance_is_the_stop_rules_own(offset, stopped):
    """stop_tolerance = 0.03: a robot 0.04 m from its target (converged by the scenario's
    0.05 m) keeps moving, one 0.02 m away is stopped; nothing repels either."""
    world = _world([[offset, 0, 0], [6, 0, 0]], [(0.4, 0.4), (0.4, 0.4)],
                   targets=[[0.0, 0.0, 0.0], [6.0, 0.0, 0.0]])
    world.tol_pos = world.tol_ang = 0.05
    ctrl = make_controller("vpfm", {"stop_when_converged": True, "stop_tolerance": 0.03})
    ctrl.reset(world, np.random.default_rng(0))
    xi = ctrl.command(world, 0.0).velocities
    assert world.converged()[0]
    assert (np.abs(xi[0]).max() == 0.0) == stopped


@pytest.mark.parametrize("phi,target,stopped", [(0.04, 0.0, False), (0.02, 0.0, True),
                                                (-3.13, 3.14, True), (3.10, -3.14, False)])
def test_stop_tolerance_holds_for_the_wrapped_orientation_too(phi, target, stopped):
    """stop_tolerance = 0.03 rad on the orientation error wrapped to [-pi, pi): -3.13 vs
    3.14 is 0.013 rad apart (stopped), 3.10 vs -3.14 is 0.043 (moves on); at the position."""
    world = _world([[0, 0, phi], [6, 0, 0]], [(0.4, 0.4), (0.4, 0.4)],
                   targets=[[0.0, 0.0, target], [6.0, 0.0, 0.0]])
    ctrl = make_controller("vpfm", {"stop_when_converged": True, "stop_tolerance": 0.03})
    ctrl.reset(world, np.random.default_rng(0))
    assert world.converged()[0]  # within the scenario's 0.05 rad
    xi = ctrl.command(world, 0.0).velocities
    assert (np.abs(xi[0]).max() == 0.0) == stopped


def test_code_fusion_weights_drop_far_points_and_keep_uniform_robots():
    """w - 1 where w = r_sen / (Gamma - 1) > 1, else 0; a robot with none left weighs its
    points alike (1 each)."""
    from coord.controllers.ds.base import code_fusion_weights

    w = np.array([20.0, 1.5, 0.5, 1.0, 0.8, 0.3])
    owner = np.array([0, 0, 0, 1, 1, 2])
    np.testing.assert_array_equal(code_fusion_weights(w, owner, 3),
                                  [19.0, 0.5, 0.0, 1.0, 1.0, 1.0])


def test_fusion_with_one_weighted_point_is_the_minimum_norm_solution():
    """A robot with one control point of positive weight: (17) is rank-deficient and the
    fusion returns its minimum-norm least-squares solution (numpy's lstsq); with every point
    weighted, the plain solve."""
    rng = np.random.default_rng(3)
    points = rng.normal(size=(4, 2))
    owner = np.zeros(4, np.int64)
    ref = np.array([[0.2, -0.1]])
    vel = rng.normal(size=(4, 2))

    def lstsq(weight):
        rows = [np.array([[1, 0, -(p[1] - ref[0, 1])], [0, 1, p[0] - ref[0, 0]]]) * w
                for p, w in zip(points, weight)]
        return np.linalg.lstsq(np.vstack(rows), (vel * weight[:, None]).ravel(), rcond=None)[0]

    for weight in (np.array([0.0, 3.0, 0.0, 0.0]), np.array([1.0, 3.0, 0.5, 2.0])):
        xi = fields.rigid_body_wls(points, owner, ref, vel, weight, 1)
        np.testing.assert_allclose(xi[0], lstsq(weight), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("tiny", [1e-6, 1e-8, 1e-10])
def test_fusion_with_a_second_point_of_tiny_weight_is_the_least_squares_solution(tiny):
    """The public code's weights (w - 1) pass through small positive values: a robot with one
    heavy point, one of relative weight `tiny` and the rest zero has a unique least-squares
    solution (numpy's lstsq on W A, W b), which the normal equations H = A^T W^2 A (condition
    ~ tiny^-2) lose or call singular."""
    rng = np.random.default_rng(5)
    owner = np.zeros(4, np.int64)
    ref = np.zeros((1, 2))
    weight = np.array([1.0, tiny, 0.0, 0.0])
    for _ in range(20):
        points = rng.normal(size=(4, 2)) * 0.3
        vel = rng.normal(size=(4, 2))
        rows = np.vstack([np.array([[1, 0, -p[1]], [0, 1, p[0]]]) * w
                          for p, w in zip(points, weight)])
        want = np.linalg.lstsq(rows, (vel * weight[:, None]).ravel(), rcond=None)[0]
        xi = fields.rigid_body_wls(points, owner, ref, vel, weight, 1)
        np.testing.assert_allclose(xi[0], want, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("d_hat,expected", [(0.0, 1.1), (0.15, 1.1), (2.0, 1.3), (9.0, 1.3),
                                            (1.075, 1.2)])
def test_safe_hdsm_critical_gamma_range(d_hat, expected):
    """Gamma_crit from 1.1 within the buffer (0.15) of the goal to 1.3 beyond r_sen (2),
    linear in between: at d_hat = (0.15 + 2) / 2 it is 1.2."""
    assert fields.critical_gamma(d_hat, 0.15, 2.0, 1.1, 1.3) == pytest.approx(expected, abs=1e-12)


def test_safe_hdsm_safety_push_by_value():
    """xdot(Safe-HDSM) - xdot(DSM) = 1 / ((Gamma_crit - 1)(Gamma - 1)) n on the points that
    approach the neighbour inside Gamma_crit, and 0 elsewhere."""
    world = _world([[0, 0, 0], [0.5, 0.0, 0.0]], [(0.4, 0.4), (0.4, 0.4)],
                   targets=[[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]], buffer=0.15)
    safe, dsm = make_controller("safe_hdsm"), make_controller("dsm")
    prox = sense(world)
    att = world.control_targets()
    xs, _, _ = point_velocities(world, prox, att, safe.switches)
    xd, _, _ = point_velocities(world, prox, att, dsm.switches)
    g_crit = 1.1 + 0.2 * (1.0 - 0.15) / (2.0 - 0.15)  # robot 0 is 1 m from its goal
    pushed = 0
    for r in range(len(prox.point)):
        p, i = prox.point[r], prox.robot[r]
        n = prox.normal[r]
        g = _gamma(prox.distance[r], 0.15, 0.01)
        gc = g_crit if i == 0 else 1.1  # robot 1 sits on its goal
        push = 1 / ((gc - 1) * (g - 1)) if (g < gc and xd[p] @ n < 0) else 0.0
        pushed += push > 0
        np.testing.assert_allclose(xs[p] - xd[p], push * n, rtol=1e-9, atol=1e-12)
    assert pushed >= 2


def test_makespan_through_the_simulator_equals_a_brute_force_count():
    """Two robots out of each other's range translate straight to their targets: each step
    the gap d shrinks by min(d, v_max) dt; the makespan is (last first-arrival step + 1) dt."""
    dt, v_max, tol = 0.1, 0.5, 0.05
    gaps = [1.3, 2.2]
    world = _world([[0, 0, 0], [0, 10, 0]], [(0.4, 0.4), (0.4, 0.4)],
                   targets=[[gaps[0], 0, 0], [0, 10 + gaps[1], 0]], v_max=v_max)
    world.tol_pos = world.tol_ang = tol
    ctrl = make_controller("vpfm")
    ctrl.reset(world, np.random.default_rng(0))
    rec = simulate(world, ctrl, dt, 400).record
    arrival = []
    for d in gaps:
        k = 0
        while True:
            d -= min(d, v_max) * dt
            if d <= tol:
                break
            k += 1
        arrival.append(k)
    assert arrival[0] != arrival[1]
    assert rec["outcome"] == "converged"
    assert rec["makespan_s"] == pytest.approx((max(arrival) + 1) * dt)
    assert rec["t_conv_s"] == pytest.approx((max(arrival) + 1) * dt)


class _Script:
    """A test controller replaying velocities per step."""

    def __init__(self, plan: list[list[float]], dt: float):
        self.plan, self.dt = plan, dt

    def reset(self, world, rng) -> None:
        pass

    def command(self, world, t: float) -> Command:
        vx = self.plan[round(t / self.dt)]
        return Command(np.array([[v, 0.0, 0.0] for v in vx]))


def test_makespan_takes_each_robots_first_arrival():
    """Robot 0 arrives at step 2, leaves at step 3 and is back at step 5; robot 1 arrives at
    step 3: makespan (3 + 1) dt, t_conv 6 dt."""
    dt = 0.1
    world = _world([[0.7, 0, 0], [0.6, 10, 0]], [(0.4, 0.4), (0.4, 0.4)],
                   targets=[[1.0, 0, 0], [1.0, 10, 0]], v_max=2.0)
    plan = [[1, 1], [1, 1], [1, 1], [1, 1], [0, 0], [-1, 0]]
    rec = simulate(world, _Script(plan, dt), dt, 6).record
    assert rec["outcome"] == "converged"
    assert rec["t_conv_s"] == pytest.approx(6 * dt)
    assert rec["makespan_s"] == pytest.approx(4 * dt)


def test_solver_summary_counts_each_status():
    calls = [{"status": s, "build_s": b, "solve_s": t, "iterations": it, "slack": sl}
             for s, b, t, it, sl in [("SOLVED", 0.5, 1.0, 3, 0.0),
                                     ("MAX_ITER", 0.0, 5.0, 100, 0.2),
                                     ("SOLVED", 0.0, 2.0, 4, None),
                                     ("SOLVED_INACCURATE", 0.0, 3.0, None, 0.1),
                                     ("PRIMAL_INFEASIBLE", 0.25, 4.0, 7, 0.0)]]
    s = solver_summary(calls)
    assert s["statuses"] == {"SOLVED": 2, "MAX_ITER": 1, "SOLVED_INACCURATE": 1,
                             "PRIMAL_INFEASIBLE": 1}
    assert (s["calls"], s["failures"]) == (5, 2)
    assert s["build_s"] == pytest.approx(0.75)
    assert (s["solve_median_s"], s["solve_max_s"]) == (3.0, 5.0)
    assert s["solve_p95_s"] == pytest.approx(4.8)  # linear between 4 and 5 at 0.95 * 4
    assert s["iterations_median"] == 5.5 and s["slack_max"] == 0.2
    assert solver_summary([]) is None


@pytest.mark.parametrize("reciprocal", [False, True])
@pytest.mark.parametrize("v_k", [0.0, 0.3])
def test_vpfm_qp_safety_bound_by_value(reciprocal, v_k):
    """Robot 0 pulled hard towards a square 1.0 m ahead, faces parallel: the active rows give
    n . v >= n . v_k - alpha (d - d_safe) / dt with n = (-1, 0), i.e. vx = v_k + 0.5 (1.0 -
    0.02) / 0.1 by default; reciprocal: half the budget and no neighbour velocity."""
    world = _world([[0, 0, 0], [1.4, 0, 0]], [(0.4, 0.4), (0.4, 0.4)],
                   targets=[[30.0, 0, 0], [1.4, 0, 0]], v_max=50.0)
    world.dt = 0.1
    ctrl = make_controller("vpfm_qp", {"constraints": [
        {"name": "robots", "reciprocal": reciprocal}, "walls", "user"]})
    ctrl.reset(world, np.random.default_rng(0))
    world.velocities[1] = [v_k, 0.0, 0.0]
    xi = ctrl.command(world, 0.0).velocities[0]
    budget = 0.5 * (1.0 - 0.02) / 0.1
    expected = budget / 2 if reciprocal else v_k + budget
    np.testing.assert_allclose(xi, [expected, 0.0, 0.0], atol=1e-5)
    free = make_controller("vpfm_qp", {"constraints": []})
    free.reset(world, np.random.default_rng(0))
    assert free.command(world, 0.0).velocities[0, 0] > expected + 1.0  # the bound is active


def test_vpfm_qp_stops_short_of_a_wall_by_the_same_bound():
    """A wall ahead (static, zero velocity) and a vertex facing it (the robot turned 45 deg):
    the vertex's row gives vx - omega r_y = vx = alpha (d - d_safe) / dt."""
    world = _world([[0, 0, np.pi / 4]], [(0.4, 0.4)], targets=[[30.0, 0, np.pi / 4]],
                   v_max=50.0)
    world.walls = [(rectangle(0.5, 4.0), np.array([1.45, 0.0, 0.0]))]  # inner face at x = 1.2
    world.dt = 0.1
    ctrl = make_controller("vpfm_qp", {"constraints": ["robots", "walls", "user", "omega"]})
    ctrl.reset(world, np.random.default_rng(0))
    xi = ctrl.command(world, 0.0).velocities[0]
    d = 1.2 - 0.2 * np.sqrt(2)
    assert xi[0] == pytest.approx(0.5 * (d - 0.02) / 0.1, abs=1e-5)


def test_code_safety_push_from_the_nearest_neighbour_only_by_value():
    """safety = "public_code": from the nearest neighbour, approaching or not, a push
    0.3 / ((range - 1)(Gamma - 1)) along its normal while Gamma <= range, with range =
    1 + (d_goal - 0.05) r_sen / (r_sen + 1) for d_goal < r_sen + 1 (here d_goal = 1 m)."""
    world = _world([[0, 0, 0], [0.5, 0.0, 0.0], [0.0, 0.62, 0.0]],
                   [(0.4, 0.4), (0.4, 0.4), (0.4, 0.4)],
                   targets=[[-1.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.62, 0.0]])
    opts = {"combine": "angle", "neighbor_velocity": "public_code"}
    code = make_controller("safe_hdsm", {**opts, "safety": "public_code"})
    base = make_controller("dsm", opts)
    prox = sense(world)
    att = world.control_targets()
    xs, _, _ = point_velocities(world, prox, att, code.switches)
    xd, _, _ = point_velocities(world, prox, att, base.switches)
    rng = 1 + (1.0 - 0.05) * 2.0 / 3.0
    pushed = 0
    for p in np.flatnonzero(world.control_owner == 0):
        rows = np.flatnonzero(prox.point == p)
        r = rows[np.argmin(prox.distance[rows])]
        g = _gamma(prox.distance[r], 0.15, 0.01)
        push = 0.3 / ((rng - 1) * (g - 1)) if g <= rng else 0.0
        pushed += push > 0
        np.testing.assert_allclose(xs[p] - xd[p], push * prox.normal[r], rtol=1e-9, atol=1e-12)
    assert pushed >= 4  # robot 0 moves away from robot 1, the push acts anyway


@pytest.mark.parametrize("method", ["vpfm", "vpf", "dsm", "safe_hdsm", "vpfm_qp"])
@pytest.mark.parametrize("keys,field", [
    ({"stop_when_converged": True, "stop_tolerance": -1.0}, "stop_tolerance"),
    ({"stop_when_converged": True, "stop_tolerance": 0.0}, "stop_tolerance"),
])
def test_a_stop_tolerance_not_positive_is_refused(method, keys, field):
    from coord.errors import CoordError

    with pytest.raises(CoordError) as err:
        make_controller(method, keys)
    assert err.value.field == field


@pytest.mark.parametrize("keys,field", [
    ({"emergency_gamma": 1.01, "emergency_push": "public_code"}, "emergency_push"),  # combine product
    ({"emergency_gamma": 1.01, "emergency_push": "public_code", "combine": "angle",
      "modulation_cutoff": 1.005}, "emergency_push"),  # rows 1.005 <= Gamma < 1.01 unpushed
])
def test_the_code_push_needs_modulated_rows(keys, field):
    from coord.errors import CoordError

    with pytest.raises(CoordError) as err:
        make_controller("dsm", keys)
    assert err.value.field == field
    make_controller("dsm", {**keys, "combine": "angle", "modulation_cutoff": 1.5})

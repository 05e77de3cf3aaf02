"""CBF-MPC's receding horizon: each solve starts from the previous plan shifted by one step,
a failed solve falls back as `fallback` says (stop, or the tail of the last feasible plan), the
real-time iteration (`nlp_solver = "rti"`) is one full QP step from that guess, and a record
says whether a collision followed a failed solve."""

from __future__ import annotations

import numpy as np
import pytest

from coord.controllers import make_controller
from coord.controllers.base import Command, StepInfo
from coord.controllers.cbf_mpc import controller as cbf_controller
from coord.controllers.cbf_mpc.backends.base import Outcome
from coord.sim.geometry import rectangle
from coord.sim.loop import simulate
from coord.sim.world import World

FAST = {"horizon": 6, "cbf_steps": 3}
TIGHT = {"ipopt.tol": 1e-10, "ipopt.acceptable_iter": 0, "ipopt.max_iter": 1000}


def _robot_near_a_wall() -> World:
    """One 0.4 m square heading 2 m to the right past a block it senses."""
    return World(polygons=[rectangle(0.4, 0.4)], poses=np.array([[-1.0, 0.0, 0.0]]),
                 targets=np.array([[1.0, 0.3, 0.4]]), v_max=np.array([0.8]),
                 omega_max=np.array([2.0]), buffer=np.full(1, 0.1),
                 sensing_radius=np.full(1, 2.0), dt=0.1,
                 walls=[(rectangle(0.4, 0.4), np.array([0.0, -0.6, 0.0]))])


def _run(ctrl, world: World, steps: int) -> list[np.ndarray]:
    out = []
    for k in range(steps):
        cmd = ctrl.command(world, k * world.dt)
        out.append(cmd.velocities[0].copy())
        world.step(cmd.velocities, world.dt)
    return out


def test_each_guess_is_the_previous_plan_shifted_by_one_step():
    world = _robot_near_a_wall()
    ctrl = make_controller("cbf_mpc", FAST)
    ctrl.reset(world, np.random.default_rng(0))
    _run(ctrl, world, 1)
    prob, plan = ctrl.problems[0], ctrl.warm[0]["x"]
    ctrl.command(world, world.dt)
    guess = ctrl.last_args["x0"]
    np.testing.assert_array_equal(guess[prob.u_idx[:-1]], plan[prob.u_idx[1:]])
    np.testing.assert_array_equal(guess[prob.u_idx[-1]], plan[prob.u_idx[-1]])  # held


def _failing(monkeypatch) -> None:
    """Every solve from now on fails (as an IPOPT that hit its iteration cap)."""
    def fail(prob, attempts):
        out = Outcome(False, "MAX_ITER", "Maximum_Iterations_Exceeded", 3, None, None, None,
                      0.0)
        return {"out": out, "solve_s": 0.0, "cpu_s": 0.0, "iterations": 3, "attempts": 1}
    monkeypatch.setattr(cbf_controller, "run_attempts", fail)


@pytest.mark.parametrize("fallback", ["stop", "tail"])
def test_a_failed_solve_falls_back_as_configured(monkeypatch, fallback):
    world = _robot_near_a_wall()
    ctrl = make_controller("cbf_mpc", {**FAST, "fallback": fallback})
    ctrl.reset(world, np.random.default_rng(0))
    _run(ctrl, world, 2)
    plan = ctrl.warm[0]["x"][ctrl.problems[0].u_idx]  # the last feasible plan u_0..u_5
    _failing(monkeypatch)
    got = _run(ctrl, world, 7)
    if fallback == "stop":
        assert all(np.array_equal(u, np.zeros(3)) for u in got)
    else:  # u_1 .. u_5 of the last plan, then nothing left: stop
        np.testing.assert_array_equal(np.array(got[:5]), plan[1:])
        assert np.array_equal(got[5], np.zeros(3)) and np.array_equal(got[6], np.zeros(3))
    assert ctrl.cfg.fallback == fallback


def test_rti_takes_one_full_qp_step_which_solves_a_quadratic_problem():
    """Without neighbours the NLP is a QP (Euler dynamics, quadratic costs, the speed row
    inactive near the target): one full SQP step from any guess is its solution."""
    def near() -> World:
        w = _robot_near_a_wall()
        w.walls, w.poses = [], np.array([[0.9, 0.25, 0.3]])
        return w
    ref = make_controller("cbf_mpc", {**FAST, "solver_options": TIGHT})
    rti = make_controller("cbf_mpc", {**FAST, "nlp_solver": "rti"})
    for ctrl in (ref, rti):
        ctrl.reset(near(), np.random.default_rng(0))
    a, b = ref.command(near(), 0.0), rti.command(near(), 0.0)
    (call,) = b.info.solver_calls
    assert call["success"] and call["iterations"] == 1
    assert np.abs(a.velocities).max() > 0.2  # far from the guess (at rest) ...
    np.testing.assert_allclose(b.velocities, a.velocities, atol=1e-4)  # ... reached in one


def test_rti_near_obstacles_is_one_iteration_per_step():
    world = _robot_near_a_wall()
    ctrl = make_controller("cbf_mpc", {**FAST, "nlp_solver": "rti"})
    ctrl.reset(world, np.random.default_rng(0))
    calls = []
    for k in range(15):
        cmd = ctrl.command(world, k * world.dt)
        calls += cmd.info.solver_calls
        world.step(cmd.velocities, world.dt)
    assert all(c["iterations"] == 1 for c in calls)
    assert sum(c["success"] for c in calls) >= 12 and calls[-1]["slots"] >= 1


class _FailsThenCrashes:
    """Drives two squares into each other; robot `who` reports a failed solve at `step`."""

    def __init__(self, who: int, step: int):
        self.who, self.step, self.k = who, step, 0

    def reset(self, world, rng):
        pass

    def command(self, world, t):
        calls = [{"robot": i, "success": not (i == self.who and self.k == self.step),
                  "status": "SOLVED", "build_s": 0.0, "solve_s": 0.0, "iterations": 1}
                 for i in range(world.n)]
        self.k += 1
        return Command(np.array([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]),
                       StepInfo(solver_calls=calls))


@pytest.mark.parametrize("who, step, expected", [(0, 15, True), (1, 15, True),
                                                 (0, 3, False), (0, 99, None)])
def test_the_record_says_whether_a_collision_followed_a_failed_solve(who, step, expected):
    """The squares touch after 20 steps of 0.1 s (2 m closed): a failure at step 15 lies
    within the second before, one at step 3 does not, none at all adds no field."""
    world = World(polygons=[rectangle(0.4, 0.4)] * 2, poses=np.array([[-1.2, 0, 0.0], [1.2, 0, 0]]),
                  targets=np.array([[2.0, 0, 0.0], [-2.0, 0, 0]]), v_max=np.full(2, 1.0),
                  omega_max=np.full(2, 1.0), sensing_radius=np.full(2, 1.0),
                  buffer=np.full(2, 0.1))
    ep = simulate(world, _FailsThenCrashes(who, step), 0.1, 30)
    assert ep.record["outcome"] == "collision"
    assert ep.record.get("contact_after_failed_solve") is expected


def _exact_step_violation(ctrl, world: World, pose: np.ndarray, u0: np.ndarray,
                          w1: float) -> float:
    """The barrier at k = 1 in shapely's distance: d_m + gamma (omega_1 pos + neg) - h(x_1),
    h0 the distance now (pos, neg: h0 - d_m split at 0), the wall static."""
    cfg = ctrl.cfg
    wall = world.walls[0][0].to_shapely(world.walls[0][1])
    robot = world.polygons[0]
    h0 = robot.to_shapely(pose).distance(wall)
    d1 = robot.to_shapely(pose + world.dt * u0).distance(wall)
    e = h0 - cfg.margin
    return max(0.0, cfg.margin + cfg.gamma * (w1 * max(e, 0.0) + min(e, 0.0)) - d1)


def test_the_plan_check_measures_the_first_step_in_the_exact_distance():
    """`plan_check` scores a plan's first step against the barrier in the exact distance:
    checked against shapely on RTI plans and on plans steered into the wall."""
    world = _robot_near_a_wall()
    world.walls[0] = (world.walls[0][0], np.array([-0.6, -0.45, 0.0]))  # just below the path
    ctrl = make_controller("cbf_mpc", {**FAST, "nlp_solver": "rti", "plan_check": 1e9})
    ctrl.reset(world, np.random.default_rng(0))
    positive = 0
    for k in range(8):
        pose = world.poses[0].copy()
        _, ctx = ctrl._prepare(world, 0, {})  # what this step's solve sees
        cmd = ctrl.command(world, k * world.dt)
        (call,) = cmd.info.solver_calls
        prob, z = ctrl.problems[0], ctrl.warm[0]["x"].copy()
        w1 = float(z[prob.w_idx[0]])
        assert call["violation"] == pytest.approx(
            _exact_step_violation(ctrl, world, pose, cmd.velocities[0], w1), abs=1e-9)
        z[prob.u_idx[0]] = [0.0, -0.8, 0.0]  # straight down, into the wall, at v_max
        want = _exact_step_violation(ctrl, world, pose, z[prob.u_idx[0]], w1)
        assert ctrl._step_violation(0, z, ctx) == pytest.approx(want, abs=1e-9)
        positive += want > 0
        world.step(cmd.velocities, world.dt)
    assert positive >= 4  # the steered plans do break the barrier


def test_a_plan_failing_the_check_is_a_failed_solve_that_falls_back(monkeypatch):
    world = _robot_near_a_wall()
    ctrl = make_controller("cbf_mpc", {**FAST, "nlp_solver": "rti", "plan_check": 0.01,
                                       "fallback": "tail"})
    ctrl.reset(world, np.random.default_rng(0))
    _run(ctrl, world, 2)
    plan = ctrl.warm[0]["x"][ctrl.problems[0].u_idx]
    monkeypatch.setattr(type(ctrl), "_step_violation", lambda self, i, z, ctx: 0.02)
    cmd = ctrl.command(world, 0.2)
    (call,) = cmd.info.solver_calls
    assert call["status"] == "BARRIER_VIOLATED" and not call["success"]
    assert call["violation"] == 0.02 and call["fallback"] == "tail"
    np.testing.assert_array_equal(cmd.velocities[0], plan[1])
    monkeypatch.setattr(type(ctrl), "_step_violation", lambda self, i, z, ctx: 0.01)
    (call,) = ctrl.command(world, 0.3).info.solver_calls  # at the tolerance: taken
    assert call["success"] and call["status"] == "SOLVED"


def test_without_the_plan_check_no_violation_is_computed():
    world = _robot_near_a_wall()
    ctrl = make_controller("cbf_mpc", {**FAST, "nlp_solver": "rti"})
    ctrl.reset(world, np.random.default_rng(0))
    (call,) = ctrl.command(world, 0.0).info.solver_calls
    assert "violation" not in call


def test_the_record_keeps_the_largest_checked_violation_only_when_plans_were_checked():
    from coord.sim.record import solver_summary
    call = {"status": "SOLVED", "build_s": 0.0, "solve_s": 0.01, "iterations": 1}
    assert "violation_max" not in solver_summary([call, call])
    checked = [{**call, "violation": v} for v in (0.0, 0.03, 0.01)]
    assert solver_summary(checked)["violation_max"] == 0.03

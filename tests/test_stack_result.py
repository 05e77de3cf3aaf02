"""`solve_stack_result` (a stack's solutions as arrays) against `solve_stack`, every robot's own
cone bound reaching the solver, `restore_many`, and the opt-in `lean` profile."""

from __future__ import annotations

import numpy as np
import pytest

import solvers
from coord import cli
from coord.controllers import make_controller
from coord.diagnostics import bench
from coord.diagnostics.shipped import scenario_file
from coord.errors import CoordError
from coord.sim import scenarios
from solvers.clarabel_ import clarabel_settings
from solvers.stack import SharedCones, Stack, StackResult
from solvers.transform import restore_many


def _lattice(n: int = 50, grid: int = 8, seed: int = 3):
    sc = scenarios.load(scenario_file("dense_hexagons.toml"),
                        {"radius": 0.4, "n_robots": n, "grid": grid})
    world = scenarios.build(sc, np.random.default_rng(seed))
    world.dt = sc.dt
    return sc, world


def _same_result(a: StackResult, b: StackResult) -> None:
    assert np.array_equal(a.ok, b.ok) and a.status == b.status
    assert a.iterations == b.iterations
    assert np.array_equal(a.x[a.ok], b.x[b.ok]) and np.isnan(b.x[~b.ok]).all()


def test_solve_stack_result_is_solve_stack_bit_for_bit():
    """Two Clarabel solvers in lockstep on VPFM-QP's stacks (also with three structures and
    a failing robot): the arrays hold what the Solutions hold."""
    sc, world = _lattice()
    ctrl = make_controller("vpfm_qp")
    ctrl.reset(world, np.random.default_rng(0))
    plain, fast = solvers.make_solver("clarabel"), solvers.make_solver("clarabel")
    for k in range(6):
        stack = ctrl.stack(world, cone=True)
        for variant in range(3):
            if variant:  # robots 0-4 with omega fixed, 5 with no upper side
                stack.l, stack.u = stack.l.copy(), stack.u.copy()
                stack.l[:5, -1] = stack.u[:5, -1] = 0.0
                stack.u[5, -1] = np.inf
            if variant == 2:  # robot 7 infeasible: omega in [1, 0.5] ... as l > u
                stack.l[7, -1], stack.u[7, -1] = 1.0, 1.0
                stack.A = stack.A.copy()
                stack.A[7, -1] = 0.0
            want = StackResult.of(plain.solve_stack(stack), stack.n)
            got = fast.solve_stack_result(stack)
            _same_result(want, got)
            assert got.build_time_s[0] >= 0 and got.solve_time_s[0] > 0
            if variant == 2:
                assert not got.ok[7] and got.status[7] != "SOLVED" and got.ok[8]
        world.step(ctrl.command(world, k * sc.dt).velocities, sc.dt)


@pytest.mark.parametrize("shared", [True, False])
def test_every_problem_gets_its_own_cone_bound(shared):
    """min ||x - (3, 0)||^2 with ||x|| <= b_i, b_i differing across the stack: x_i = (b_i, 0)
    for each i, through every path (the joint block, per problem, as arrays)."""
    n_prob = 7
    bounds = np.linspace(0.2, 1.4, n_prob)
    P = np.broadcast_to(2.0 * np.eye(2), (n_prob, 2, 2)).copy()
    q = np.tile([-6.0, 0.0], (n_prob, 1))
    A = np.tile([[1.0, 0.0]], (n_prob, 1, 1))  # one loose row: x_0 >= -10
    lo, hi = np.full((n_prob, 1), -10.0), np.full((n_prob, 1), np.inf)
    cones = (SharedCones(((0, 1),), bounds[:, None]) if shared
             else [(solvers.SOC((0, 1), float(b)),) for b in bounds])
    stack = Stack(P, q, A, lo, hi, cones)
    assert [stack.cone(i)[0].bound for i in range(n_prob)] == bounds.tolist()
    want = np.column_stack([bounds, np.zeros(n_prob)])
    for _ in range(2):  # a new block solver, then the cached one updated
        s = solvers.make_solver("clarabel")
        got = [s.solve_stack(stack), s.solve_batch(stack.qps()),
               [s.solve(qp) for qp in stack.qps()]]
        for sols in got:
            assert np.allclose([x.x for x in sols], want, atol=1e-6)
        assert np.allclose(s.solve_stack_result(stack).x, want, atol=1e-6)


def test_vpfm_qp_hands_each_robot_its_own_speed_limit():
    _, world = _lattice(19, 5)
    world.v_max = np.linspace(0.2, 0.8, world.n)
    ctrl = make_controller("vpfm_qp")
    ctrl.reset(world, np.random.default_rng(0))
    stack = ctrl.stack(world, cone=True)
    assert [stack.cone(i)[0].bound for i in range(world.n)] == world.v_max.tolist()
    assert [qp.cones[0].bound for qp in stack.qps()] == world.v_max.tolist()


def test_restore_many_is_each_problems_product():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(30, 4))
    general = rng.normal(size=(30, 4, 4))
    diagonal = np.broadcast_to(solvers.diagonal(np.array([1.0, 1.0, 1.0, 1e-3])), (30, 4, 4))
    shared = np.broadcast_to(general[0], (30, 4, 4))  # one non-diagonal map, broadcast
    per_problem = diagonal.copy()
    per_problem[3, 0, 1] = 0.5  # diagonal but for one problem
    for T in (general, diagonal, shared, per_problem):  # the per-problem path the QPs take
        want = np.stack([solvers.transform.restore_x(T[i], x[i]) for i in range(len(x))])
        assert np.array_equal(restore_many(T, x), want)
    assert restore_many(None, x) is x


def test_lean_profile_leaves_out_refinement_only():
    default, lean = solvers.Settings.profile("default"), solvers.Settings.profile("lean")
    assert default.refine and not lean.refine
    assert lean == solvers.Settings(refine=False)
    assert clarabel_settings(default).iterative_refinement_enable
    assert not clarabel_settings(lean).iterative_refinement_enable
    _, world = _lattice()
    ctrl = make_controller("vpfm_qp")
    ctrl.reset(world, np.random.default_rng(0))
    stack = ctrl.stack(world, cone=True)
    a = solvers.make_solver("clarabel").solve_stack_result(stack)
    b = solvers.make_solver("clarabel", "lean").solve_stack_result(stack)
    assert a.ok.all() and b.ok.all()
    assert np.abs(a.x - b.x).max() < 1e-5
    assert make_controller("vpfm_qp", {"accuracy": "lean"}).cfg.accuracy == "lean"
    for solver in ("osqp", "cvxpy-clarabel"):  # no iterative refinement to turn off there
        with pytest.raises(CoordError, match="'lean' turns off Clarabel's iterative refinement"):
            make_controller("vpfm_qp", {"accuracy": "lean", "solver": solver})


def test_bench_set_reaches_the_timed_controller(capsys):
    with pytest.raises(CoordError, match="accuracy"):
        bench.run(["vpfm_qp"], 2, bench.select_cases(["antipodal_10"]), {"accuracy": "bogus"})
    assert cli.main(["bench", "--method", "vpfm_qp", "--case", "antipodal_10", "--steps", "2",
                     "--set", "accuracy=lean", "--json"]) == 0
    assert cli.main(["bench", "--method", "vpfm", "--case", "antipodal_10", "--steps", "2",
                     "--set", "accuracy=lean"]) == 2
    err = capsys.readouterr().err
    assert "--set" in err and "(for --method vpfm)" in err
    assert cli.main(["bench", "--blocks", "--case", "hexagons_19", "--steps", "2",
                     "--set", "accuracy=lean"]) == 2
    assert "--blocks times fixed variants" in capsys.readouterr().err


@pytest.mark.parametrize("bounds, match", [(np.ones((1, 1)), "1 cone entries for 7 problems"),
                                           (np.ones(7), r"bounds must be \(N, 1\)"),
                                           (np.ones((7, 2)), r"bounds must be \(N, 1\)")])
def test_stack_refuses_cone_bounds_of_the_wrong_shape(bounds, match):
    with pytest.raises(solvers.SolverInputError, match=match):
        Stack(np.stack([np.eye(3)] * 7), np.zeros((7, 3)), cones=SharedCones(((0, 1),), bounds))


@pytest.mark.parametrize("cone", ["soc", "kgon"])
def test_a_robot_whose_solve_fails_stops_and_is_counted(cone):
    """VPFM-QP's fallback: the failed robot is commanded to rest with slack 0 and counted;
    the others get the commands of the unbroken step."""
    sc = scenarios.load(scenario_file("antipodal.toml"), {"radius": 0.9})
    world = scenarios.build(sc, np.random.default_rng(0))
    world.dt = sc.dt
    ctrl = make_controller("vpfm_qp", {"cone": cone})
    ctrl.reset(world, np.random.default_rng(0))
    want = ctrl.command(world, 0.0)
    inner = ctrl.solver.solve_stack_result

    def failing_robot_3(stack):
        res = inner(stack)
        res.ok[3], res.x[3], res.status[3] = False, np.nan, "MAX_ITER"
        return res

    ctrl.solver.solve_stack_result = failing_robot_3
    got = ctrl.command(world, 0.0)
    assert got.info.fallbacks == 1 and want.info.fallbacks == 0
    assert np.array_equal(got.velocities[3], np.zeros(3)) and np.abs(want.velocities[3]).max() > 0
    assert got.info.solver_calls[3]["status"] == "MAX_ITER"
    assert got.info.solver_calls[3]["slack"] == 0.0
    others = np.arange(world.n) != 3
    assert np.array_equal(got.velocities[others], want.velocities[others])

"""CBF-MPC (duality-based CBFs between polytopes): dual distance vs FCL, obstacle avoidance
with and without the barrier, solver-failure fallback, config errors."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from coord.controllers import known, make_controller
from coord.controllers.cbf_mpc import nlp as cbf_mpc_nlp
from coord.controllers.cbf_mpc.dual import Piece, barrier_rows, dual_distance, dual_value
from coord.errors import CoordError
from coord.sim.collision import CollisionWorld
from coord.sim.geometry import Polygon, rectangle, regular_polygon
from coord.sim.loop import simulate
from coord.sim.world import World

FAST = {"horizon": 6, "cbf_steps": 3}  # a short horizon keeps the closed-loop tests quick


def random_convex(rng: np.random.Generator) -> Polygon:
    kind = rng.integers(3)
    if kind == 0:
        return regular_polygon(int(rng.integers(3, 9)), rng.uniform(0.2, 1.0),
                               rng.uniform(0, 2 * np.pi))
    if kind == 1:
        return rectangle(*rng.uniform(0.1, 1.5, 2))
    hull = shapely.MultiPoint(rng.uniform(-1, 1, (8, 2))).convex_hull
    return Polygon.from_vertices(np.asarray(hull.exterior.coords)[:-1])


def random_pairs(rng, want: int, separated: bool):
    """(polygon a, polygon b, poses (2, 3), FCL signed distance) for random pairs."""
    out = []
    while len(out) < want:
        a, b = random_convex(rng), random_convex(rng)
        poses = np.column_stack([rng.uniform(0, 2.5 if separated else 0.8, (2, 2)),
                                 rng.uniform(-np.pi, np.pi, 2)])
        cw = CollisionWorld([a, b])
        cw.set_poses(poses)
        d = cw.distance(0, 1)[0]
        if (d > 1e-4) == separated:
            out.append((a, b, poses, d))
    return out


def test_dual_distance_equals_fcl_distance_on_random_separated_pairs():
    for a, b, poses, d_fcl in random_pairs(np.random.default_rng(7), 80, separated=True):
        pa, pb = Piece.from_vertices(a.vertices), Piece.from_vertices(b.vertices)
        d, lam, mu = dual_distance(pa, poses[0], pb, poses[1])
        value, residual, norm = dual_value(pa, poses[0], pb, poses[1], lam, mu)
        assert d == pytest.approx(d_fcl, abs=1e-5)
        assert value == pytest.approx(d_fcl, abs=1e-5)  # dual objective of the duals found
        assert residual < 1e-9 and norm <= 1 + 1e-9  # A_w^T lam + G_w^T mu = 0, ||A^T lam|| <= 1
        assert lam.min() >= 0 and mu.min() >= 0


def test_overlapping_pairs_give_zero_distance_and_a_feasible_lower_bound():
    for a, b, poses, d_fcl in random_pairs(np.random.default_rng(8), 30, separated=False):
        pa, pb = Piece.from_vertices(a.vertices), Piece.from_vertices(b.vertices)
        d, lam, mu = dual_distance(pa, poses[0], pb, poses[1])
        value, residual, norm = dual_value(pa, poses[0], pb, poses[1], lam, mu)
        assert d == 0.0
        assert d_fcl - 1e-9 <= value <= 1e-12  # a separation along an axis: >= -depth
        assert residual < 1e-9 and norm == pytest.approx(1.0)


def test_symbolic_barrier_rows_match_the_numeric_dual_distance():
    import casadi as ca
    for a, b, poses, d_fcl in random_pairs(np.random.default_rng(9), 10, separated=True):
        pa, pb = Piece.from_vertices(a.vertices), Piece.from_vertices(b.vertices)
        _, lam, mu = dual_distance(pa, poses[0], pb, poses[1])
        hd, eq, nrm = barrier_rows(ca, ca.DM(lam), ca.DM(mu), pa.A, pa.b, ca.DM(pb.A),
                                   ca.DM(pb.b), ca.DM(poses[0]), ca.DM(poses[1]))
        assert float(hd) == pytest.approx(d_fcl, abs=1e-5)
        assert np.abs(np.asarray(ca.evalf(eq))).max() < 1e-9
        assert float(nrm) <= 1 + 1e-9


def _square_and_block(as_wall: bool) -> World:
    """A 0.4 m square whose straight path to its target crosses a 0.6 m block at the origin:
    the block is a wall, or a second robot whose target is its own pose."""
    sq, block = rectangle(0.4, 0.4), rectangle(0.6, 0.6)
    start, target, block_pose = [-2.0, 0.0, 0.0], [2.0, 0.1, 0.5], [0.0, 0.0, 0.3]
    kw = {"buffer": np.full(2 - as_wall, 0.1), "sensing_radius": np.full(2 - as_wall, 2.0),
          "dt": 0.1}  # the control period the steps below use
    if as_wall:
        return World(polygons=[sq], poses=np.array([start]), targets=np.array([target]),
                     v_max=np.array([0.8]), omega_max=np.array([2.0]),
                     walls=[(block, np.array(block_pose))], **kw)
    return World(polygons=[sq, block], poses=np.array([start, block_pose]),
                 targets=np.array([target, block_pose]), v_max=np.array([0.8, 0.8]),
                 omega_max=np.array([2.0, 2.0]), **kw)


@pytest.mark.parametrize("as_wall, warm", [(True, False), (False, False), (True, True)],
                         ids=["wall", "robot", "wall-warm-start"])
def test_barrier_keeps_the_robot_off_a_block_on_its_straight_path(as_wall, warm):
    ctrl = make_controller("cbf_mpc", {**FAST, "warm_start": warm})
    world = _square_and_block(as_wall)
    ctrl.reset(world, np.random.default_rng(0))
    ep = simulate(world, ctrl, 0.1, 90)
    assert ep.record["outcome"] == "converged"
    # a wall is predicted exactly: the margin holds; the block robot also moves (it predicts
    # the square at constant velocity, and the square it), so only a positive clearance
    assert ep.record["min_clearance_m"] > (0.9 * ctrl.cfg.margin if as_wall else 0.0)
    if as_wall:
        assert ep.record.get("fallbacks", 0) == 0


def test_warm_start_tries_the_previous_multipliers_first():
    ctrl = make_controller("cbf_mpc", {**FAST, "warm_start": True})
    world = _square_and_block(True)
    ctrl.reset(world, np.random.default_rng(0))
    world.dt = 0.1
    seen = []
    for k in range(5):
        cmd = ctrl.command(world, 0.1 * k)
        world.step(cmd.velocities, 0.1)
        seen += [c["attempts"][0] for c in cmd.info.solver_calls]
    assert seen[0] == "cold" and "warm" in seen[1:]  # no multipliers before the first solve


@pytest.mark.parametrize("as_wall", [True, False], ids=["wall", "robot"])
def test_without_the_barrier_the_same_case_collides(as_wall):
    ctrl = make_controller("cbf_mpc", {**FAST, "barrier": False})
    world = _square_and_block(as_wall)
    ctrl.reset(world, np.random.default_rng(0))
    assert simulate(world, ctrl, 0.1, 90).record["outcome"] == "collision"


def test_one_nlp_per_shape_built_once_and_reused():
    world = _square_and_block(as_wall=False)
    ctrl = make_controller("cbf_mpc", {**FAST, "w_rate": 0.123})  # a layout no other test has
    ctrl.reset(world, np.random.default_rng(0))
    assert ctrl.built == 2  # two shapes
    solvers = [p.solvers["cold"] for p in ctrl.problems]
    cached = len(cbf_mpc_nlp.PROBLEM_CACHE)
    for k in range(3):
        cmd = ctrl.command(world, 0.1 * k)
        world.step(cmd.velocities, 0.1)
        assert [c["robot"] for c in cmd.info.solver_calls] == [0, 1]
        assert all(c["success"] and c["iterations"] > 0 for c in cmd.info.solver_calls)
    assert len(cbf_mpc_nlp.PROBLEM_CACHE) == cached and [p.solvers["cold"] for p in ctrl.problems] == solvers
    ctrl.reset(world, np.random.default_rng(0))
    assert ctrl.built == 0  # the next episode reuses them


@pytest.mark.parametrize("options", [{"ipopt.max_iter": 1}, {"ipopt.linear_solver": "ma27"}],
                         ids=["max_iter", "hsl_missing"])
def test_failed_solves_brake_the_robot_and_the_run_goes_on(options):
    world = _square_and_block(as_wall=True)
    start = world.poses.copy()
    ctrl = make_controller("cbf_mpc", {**FAST, "solver_options": options})
    ctrl.reset(world, np.random.default_rng(0))
    cmd = ctrl.command(world, 0.0)
    (call,) = cmd.info.solver_calls
    assert call["robot"] == 0 and not call["success"] and call["status"] not in ("SOLVED", "SOLVED_INACCURATE")
    assert call["solve_s"] >= 0 and call["iterations"] >= 0
    assert cmd.info.fallbacks == 1
    np.testing.assert_array_equal(cmd.velocities, 0.0)
    ep = simulate(world, ctrl, 0.1, 5)
    assert ep.record["outcome"] == "deadlock" and ep.record["steps"] == 5
    assert ep.record["fallbacks"] == 5
    np.testing.assert_array_equal(world.poses, start)


@pytest.mark.parametrize("overrides, field", [
    ({"horizon": 0}, "horizon"),
    ({"cbf_steps": 12}, "cbf_steps"),
    ({"gamma": 1.5}, "gamma"),
    ({"margin": -0.1}, "margin"),
    ({"max_neighbors": -1}, "max_neighbors"),
    ({"w_pos": 0.0}, "w_pos"),
    ({"w_relax": -1.0}, "w_relax"),
    ({"plan_check": -1.0}, "plan_check"),
    ({"dt": 0.0}, "dt"),
    ({"nlp_solver": "no_such_nlp_solver"}, "nlp_solver"),
    ({"barrier": "yes"}, "barrier"),
    ({"dual_init": "zero"}, "dual_init"),
    ({"solver_options": 3}, "solver_options"),
    ({"no_such_key": 1}, "no_such_key"),
])
def test_config_errors_name_the_field(overrides, field):
    with pytest.raises(CoordError) as err:
        make_controller("cbf_mpc", overrides)
    assert err.value.field == field


@pytest.mark.parametrize("overrides", [{"solver_options": {"ipopt.no_such_option": 1}}])
def test_a_solver_that_cannot_be_built_is_a_coord_error(overrides):
    ctrl = make_controller("cbf_mpc", {**FAST, **overrides})
    with pytest.raises(CoordError) as err:
        ctrl.reset(_square_and_block(as_wall=True), np.random.default_rng(0))
    assert err.value.field == "nlp_solver"


def test_registered():
    assert "cbf_mpc" in known()


def test_non_convex_robot_gets_one_dual_set_per_piece_pair():
    ell = Polygon.from_vertices([(-0.3, -0.3), (0.3, -0.3), (0.3, -0.1), (-0.1, -0.1),
                                 (-0.1, 0.3), (-0.3, 0.3)])
    block = rectangle(0.5, 0.5)
    world = World(polygons=[ell, block], poses=np.array([[-2.0, 0.05, 0.0], [0.0, 0.0, 0.0]]),
                  targets=np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
                  v_max=np.array([0.8, 0.8]), omega_max=np.array([2.0, 2.0]),
                  sensing_radius=np.full(2, 2.0), buffer=np.full(2, 0.1))
    ctrl = make_controller("cbf_mpc", FAST)
    ctrl.reset(world, np.random.default_rng(0))
    assert [len(p) for p in ctrl.pieces] == [2, 1] and ctrl.p_max == 2
    assert ctrl.problems[0].npc == 2 and ctrl.problems[0].ns == 2  # 1 neighbour x 2 slots
    ep = simulate(world, ctrl, 0.1, 120)
    assert ep.record["outcome"] != "collision" and ep.record["min_clearance_m"] > 0
    assert ep.record["robot_convergence"] >= 0.5


@pytest.mark.parametrize("gap", [0.01, 0.03])
def test_the_relaxation_never_removes_the_barrier_inside_the_margin(gap):
    """A slow square (0.05 m/s) 0.01-0.03 m from a square predicted to come at it at 0.6 m/s:
    no input keeps the margin. The relaxation used to scale h0 - d_m < 0 too, so omega_k > 1
    brought the right side to 0 (lam = mu = 0 then satisfy the row) and the solve 'succeeded'
    with a plan touching the neighbour (planned distance 0). Now it either keeps the recovery
    bound d_m - gamma (d_m - h0) at step 1 or fails (and brakes)."""
    sq = rectangle(0.4, 0.4)
    world = World(polygons=[sq, sq], poses=np.array([[0.0, 0.0, 0.0], [-0.4 - gap, 0.0, 0.0]]),
                  targets=np.array([[-2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]),
                  v_max=np.array([0.05, 0.8]), omega_max=np.array([0.2, 2.0]),
                  sensing_radius=np.full(2, 2.0), buffer=np.full(2, 0.1))
    world.velocities = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0]])
    world.dt = 0.1
    ctrl = make_controller("cbf_mpc", FAST)
    ctrl.reset(world, np.random.default_rng(0))
    cmd = ctrl.command(world, 0.0)
    call = cmd.info.solver_calls[0]
    cfg = ctrl.cfg
    planned = dual_distance(ctrl.pieces[0][0], world.poses[0] + 0.1 * cmd.velocities[0],
                            ctrl.pieces[1][0], world.poses[1] + 0.1 * world.velocities[1])[0]
    if call["success"]:
        assert planned >= cfg.margin - cfg.gamma * (cfg.margin - gap) - 1e-4
    else:
        np.testing.assert_array_equal(cmd.velocities[0], 0.0)


def test_barrier_right_side_inside_the_margin_is_positive_for_any_omega():
    import casadi as ca
    w, h0 = ca.SX.sym("w"), 0.02
    pos, neg = cbf_mpc_nlp.rhs_terms(ca, ca.DM(h0), 0.1)
    rhs = ca.Function("rhs", [w], [0.1 + 0.8 * (w * pos + neg)])
    for omega in (0.0, 1.0, 1.6, 10.0):
        assert float(rhs(omega)) == pytest.approx(0.1 - 0.8 * 0.08)
    pos, neg = cbf_mpc_nlp.rhs_terms(ca, ca.DM(0.5), 0.1)  # outside: omega in [0, 1] relaxes to d_m
    assert float(ca.Function("r", [w], [0.1 + 0.8 * (w * pos + neg)])(0.0)) == pytest.approx(0.1)


def _squeezed(gap: float, speed: float) -> World:
    """A slow square (0.05 m/s) `gap` m from a square predicted to come at it at `speed`."""
    sq = rectangle(0.4, 0.4)
    world = World(polygons=[sq, sq], poses=np.array([[0.0, 0.0, 0.0], [-0.4 - gap, 0.0, 0.0]]),
                  targets=np.array([[-2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]),
                  v_max=np.array([0.05, 0.8]), omega_max=np.array([0.2, 2.0]),
                  sensing_radius=np.full(2, 2.0), buffer=np.full(2, 0.1))
    world.velocities = np.array([[0.0, 0.0, 0.0], [speed, 0.0, 0.0]])
    world.dt = 0.1
    return world


def test_soft_margin_keeps_a_squeezed_robot_solving_and_it_backs_off():
    """0.06 m apart (inside the 0.1 m margin), the neighbour closing at 0.15 m/s: no input
    meets the recovery rows, so the hard NLP fails (and brakes the robot, whose target lies
    toward the neighbour). With w_soft it stays feasible, reports how far it violated the rows,
    and backs off at full speed (a smaller violation than standing or advancing)."""
    world = _squeezed(0.06, 0.15)
    hard = make_controller("cbf_mpc", FAST)
    hard.reset(world, np.random.default_rng(0))
    assert not hard.command(world, 0.0).info.solver_calls[0]["success"]
    soft = make_controller("cbf_mpc", {**FAST, "w_soft": 1e3})
    soft.reset(world, np.random.default_rng(0))
    cmd = soft.command(world, 0.0)
    call = cmd.info.solver_calls[0]
    assert call["success"] and call["soft_violation"] > 1e-3
    assert cmd.velocities[0, 0] == pytest.approx(0.05, abs=2e-3)  # away, at v_max


@pytest.mark.parametrize("as_wall", [True, False], ids=["wall", "robot"])
def test_soft_margin_is_exact_where_the_hard_rows_can_be_met(as_wall):
    """The L1 penalty is exact: on the block case (always feasible) no row is violated, the
    first command equals the hard version's to the solver's tolerance, and the closed loops'
    positions stay together."""
    firsts, ends = [], []
    for w_soft in (0.0, 1e3):
        world = _square_and_block(as_wall)
        world.dt = 0.1
        ctrl = make_controller("cbf_mpc", {**FAST, "w_soft": w_soft})
        ctrl.reset(world, np.random.default_rng(0))
        for k in range(25):
            cmd = ctrl.command(world, 0.1 * k)
            assert all(c["success"] for c in cmd.info.solver_calls)
            assert max(c.get("soft_violation", 0.0) for c in cmd.info.solver_calls) < 1e-5
            if k == 0:
                firsts.append(cmd.velocities)
            world.step(cmd.velocities, 0.1)
        ends.append(world.poses)
    np.testing.assert_allclose(firsts[1], firsts[0], atol=2e-3)
    # positions stay within 1 cm; orientations (tracked with the weak w_ang) drift further
    np.testing.assert_allclose(ends[1][:, :2], ends[0][:, :2], atol=1e-2)


def test_the_euler_step_is_the_worlds_control_period():
    world = _square_and_block(as_wall=True)
    ctrl = make_controller("cbf_mpc", FAST)
    ctrl.reset(world, np.random.default_rng(0))
    world.dt = None
    with pytest.raises(CoordError, match="world.dt"):
        ctrl.command(world, 0.0)
    world.dt = 0.05
    ctrl.command(world, 0.0)
    assert ctrl.dt == 0.05
    with pytest.raises(CoordError, match="retired key: removed"):
        make_controller("cbf_mpc", {"dt": 0.1})

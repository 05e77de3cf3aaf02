"""VPFM-QP: equal to VPFM with constraints off, safe with them on, and failures handled."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from coord.controllers import make_controller
from coord.errors import CoordError
from coord.sim import scenarios
from coord.sim.collision import CollisionWorld
from coord.sim.loop import simulate
from coord.sim.proximity import point_pairs, sense
from coord.sim.world import World

OFF = {"constraints": []}


def _states(path: str, radius: float, seed: int, steps: int, every: int) -> list[World]:
    """World states along a VPFM episode (copies), for step-by-step comparisons."""
    sc = scenarios.load(path, {"radius": radius})
    rng = np.random.default_rng(seed)
    world = scenarios.build(sc, rng)
    ctrl = make_controller("vpfm")
    ctrl.reset(world, rng)
    out = []
    for k in range(steps):
        cmd = ctrl.command(world, k * sc.dt)
        if k % every == 0:
            out.append(_copy(world))
        world.step(cmd.velocities, sc.dt)
    return out


def _copy(w: World) -> World:
    return World(polygons=w.polygons, poses=w.poses.copy(), targets=w.targets.copy(),
                 v_max=w.v_max, omega_max=w.omega_max, sensing_radius=w.sensing_radius,
                 buffer=w.buffer, edge_points=w.edge_points, velocities=w.velocities.copy(),
                 tol_pos=w.tol_pos, tol_ang=w.tol_ang, dt=w.dt)


@pytest.mark.parametrize("solver,tol", [("lstsq", 1e-9), ("osqp", 1e-5), ("clarabel", 1e-5),
                                        ("cvxpy-clarabel", 1e-5), ("casadi-qpoases", 1e-5)])
def test_with_constraints_off_every_backend_reproduces_vpfm(solver, tol):
    states = _states("scenarios/dense_hexagons.toml", 0.4, 3, 60, 20 if "cvxpy" in solver else 6)
    for world in states:
        ref, qp = make_controller("vpfm"), make_controller("vpfm_qp", {**OFF, "solver": solver})
        for c in (ref, qp):
            c.reset(world, np.random.default_rng(0))
        a = ref.command(world, 0.0).velocities
        b = qp.command(world, 0.0)
        assert b.info.fallbacks == 0
        np.testing.assert_allclose(b.velocities, a, atol=tol, rtol=0)


def test_the_nearest_point_pair_of_each_neighbour_is_fcl_s():
    for world in _states("scenarios/antipodal.toml", 0.9, 2, 300, 30):
        i, k, d, p_i, p_k = point_pairs(sense(world))
        cw = CollisionWorld(world.polygons)
        cw.set_poses(world.poses)
        pairs = set(zip(i.tolist(), k.tolist()))
        assert pairs
        for a, b in pairs:
            sel = (i == a) & (k == b)
            j = np.flatnonzero(sel)[np.argmin(d[sel])]
            fd, _, _ = cw.distance(a, b)
            assert d[j] == pytest.approx(fd, abs=1e-7)
            assert np.linalg.norm(p_i[j] - p_k[j]) == pytest.approx(fd, abs=1e-7)
            assert world.polygons[a].to_shapely(world.poses[a]).exterior.distance(
                shapely.Point(p_i[j])) < 1e-7
            assert world.polygons[b].to_shapely(world.poses[b]).exterior.distance(
                shapely.Point(p_k[j])) < 1e-7


def test_safety_rows_prevent_the_collisions_of_modulation_alone():
    """Antipodal crossing at r = 0.3: VPFM without repulsion collides; the same attraction and
    modulation with the (reciprocal) barrier rows in the QP keeps every gap above zero."""
    sc = scenarios.load("scenarios/antipodal.toml", {"radius": 0.3, "t_max": 30.0})

    def run(method, opts):
        rng = np.random.default_rng(0)
        world = scenarios.build(sc, rng)
        ctrl = make_controller(method, opts)
        ctrl.reset(world, rng)
        return simulate(world, ctrl, sc.dt, sc.steps).record

    assert run("vpfm", {"repulsion": False})["outcome"] == "collision"
    rec = run("vpfm_qp", {"repulsion": False, "constraints": [
        {"name": "robots", "reciprocal": True}, "omega", "speed"]})
    assert rec["outcome"] != "collision"
    assert rec["min_clearance_m"] > 0.01
    assert rec["solver"]["failures"] == 0


@pytest.mark.parametrize("solver,cone", [("clarabel", "soc"), ("osqp", "kgon")])
def test_speed_limit_holds_inside_the_qp(solver, cone):
    world = _states("scenarios/antipodal.toml", 0.5, 1, 1, 1)[0]
    ctrl = make_controller("vpfm_qp", {"solver": solver, "cone": cone, "constraints": ["omega", "speed"]})
    ctrl.reset(world, np.random.default_rng(0))
    qps = ctrl.problems(world, cone=ctrl.uses_cone)
    import solvers

    sols = [ctrl.solver.solve(qp) for qp in qps]
    speed = np.array([np.hypot(*s.x[:2]) for s in sols])
    assert np.all(speed <= world.v_max * (1 + 1e-6))
    unconstrained = [solvers.make_solver("lstsq").solve(
        solvers.QP(qp.P, qp.q)) for qp in qps]
    assert any(np.hypot(*u.x[:2]) > v for u, v in zip(unconstrained, world.v_max))  # binding


def test_a_failing_solver_stops_the_robot_and_the_run_goes_on(monkeypatch):
    # lstsq cannot take rows: every QP comes back UNSUPPORTED -> every robot brakes. The
    # config refuses lstsq with constraints, so it runs here under another name.
    import solvers
    from solvers import registry

    with pytest.raises(CoordError, match="lstsq solves unconstrained problems only"):
        make_controller("vpfm_qp", {"solver": "lstsq"})
    monkeypatch.setitem(registry._REGISTRY, "rowless",
                        lambda s: solvers.make_solver("lstsq", s))
    sc = scenarios.load("scenarios/antipodal.toml", {"radius": 0.3, "t_max": 1.0})
    world = scenarios.build(sc, np.random.default_rng(0))
    ctrl = make_controller("vpfm_qp", {"solver": "rowless", "cone": "kgon"})
    ctrl.reset(world, np.random.default_rng(0))
    rec = simulate(world, ctrl, sc.dt, sc.steps).record
    assert rec["outcome"] == "deadlock" and rec["steps"] == sc.steps
    assert rec["fallbacks"] == world.n * sc.steps
    assert rec["solver"]["statuses"] == {"UNSUPPORTED": world.n * (sc.steps + 1)}
    np.testing.assert_array_equal(world.poses, scenarios.build(
        sc, np.random.default_rng(0)).poses)


def test_config_errors_name_the_key():
    with pytest.raises(CoordError, match="solver.*available: .*osqp"):
        make_controller("vpfm_qp", {"solver": "gurobi"})
    with pytest.raises(CoordError, match="cone"):
        make_controller("vpfm_qp", {"solver": "osqp", "cone": "soc"})
    with pytest.raises(CoordError, match="alpha"):
        make_controller("vpfm_qp", {"constraints": [{"name": "robots", "alpha": 0.0}]})


PLAIN = {"scale_slack": False, "whiten": False, "prune_rows": False}


@pytest.mark.parametrize("solver,profile,opts", [
    ("clarabel", "default", {}), ("osqp", "default", {}), ("osqp", "realtime", {}),
    ("osqp", "default", {"whiten_cond": 0.0}), ("clarabel", "default", {"prune_rows": False})])
def test_variable_maps_and_pruned_rows_leave_the_commands_unchanged(solver, profile, opts):
    """The slack as rho_1 s, whitened Hessians and safety rows implied by the speed limits
    left out: the same QP, so the same commands as the plain QP solved to high accuracy
    (the plain QP defeats OSQP: ~1900 ADMM iterations, many at max_iter)."""
    pruned = kept = 0
    for world in _states("scenarios/dense_hexagons.toml", 0.4, 3, 120, 15):
        cone = "soc" if solver == "clarabel" else "kgon"  # the form the back-end gets
        ref = make_controller("vpfm_qp", {**PLAIN, "accuracy": "high_accuracy", "cone": cone})
        qp = make_controller("vpfm_qp", {"solver": solver, "accuracy": profile, **opts})
        for c in (ref, qp):
            c.reset(world, np.random.default_rng(0))
        a, b = ref.command(world, 0.0), qp.command(world, 0.0)
        assert a.info.fallbacks == 0 and b.info.fallbacks == 0
        np.testing.assert_allclose(b.velocities, a.velocities, atol=1e-4, rtol=0)
        prox = sense(world)
        n_all = sum(len(r) for r in ref.barrier_rows(world, prox))
        n_kept = sum(len(r) for r in qp.barrier_rows(world, prox))
        pruned, kept = pruned + n_all - n_kept, kept + n_kept
    assert kept > 0 and (pruned > 0 or opts.get("prune_rows") is False)


def test_pruned_rows_are_exactly_those_every_command_within_the_limits_meets():
    """Dropped rows hold on the whole command set (||v|| <= v_max, |omega| <= omega_max,
    s >= 0), kept rows fail somewhere on it; the set's worst case for a linear row is on its
    boundary, sampled here at 2880 points (v on the circle, omega at +-omega_max, s = 0)."""
    ang = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
    dropped_n = kept_n = 0
    for world in _states("scenarios/dense_hexagons.toml", 0.4, 3, 400, 40):
        full = make_controller("vpfm_qp", {"prune_rows": False})
        full.reset(world, np.random.default_rng(0))
        pruned = make_controller("vpfm_qp")
        pruned.reset(world, np.random.default_rng(0))
        prox = sense(world)
        for i, (rows, kept) in enumerate(zip(full.barrier_rows(world, prox),
                                             pruned.barrier_rows(world, prox))):
            v, w = world.v_max[i], world.omega_max[i]
            xi = np.vstack([np.column_stack([v * np.cos(ang), v * np.sin(ang),
                                             np.full_like(ang, sign * w), np.zeros_like(ang)])
                            for sign in (-1, 1)])
            low = (xi @ rows[:, :4].T).min(0)  # each row's worst value over the set
            is_kept = (rows[:, None, :] == kept[None]).all(-1).any(1) if len(kept) else \
                np.zeros(len(rows), bool)
            assert (low[~is_kept] >= rows[~is_kept, 4] - 1e-9).all()
            assert (low[is_kept] < rows[is_kept, 4] + 1e-6).all()
            dropped_n += int((~is_kept).sum())
            kept_n += int(is_kept.sum())
    assert dropped_n > 0 and kept_n > 0  # both kinds occur along the episode

def test_the_code_fusion_weights_enter_the_qp_as_they_enter_vpfm():
    """fusion_weights = "public_code" (w - 1, zero beyond the sensing range) weighs the QP's least
    squares as it weighs VPFM's fusion: with no constraints the two agree, and differ from
    the paper's weights."""
    code = {"fusion_weights": "public_code"}
    differ = 0
    for world in _states("scenarios/dense_hexagons.toml", 0.4, 3, 60, 6):
        ref, qp = make_controller("vpfm", code), make_controller("vpfm_qp", {**OFF, **code,
                                                                             "solver": "lstsq"})
        paper = make_controller("vpfm")
        for c in (ref, qp, paper):
            c.reset(world, np.random.default_rng(0))
        a = ref.command(world, 0.0).velocities
        np.testing.assert_allclose(qp.command(world, 0.0).velocities, a, atol=1e-9, rtol=0)
        differ += not np.allclose(paper.command(world, 0.0).velocities, a, atol=1e-6)
    assert differ > 0

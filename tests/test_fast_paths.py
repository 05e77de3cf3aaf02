"""The exact speed-ups give what the plain paths give, bit for bit: sensing into reused row
buffers, VPFM-QP's nearest pair selection kernel (`robots.nearest_pairs`) and `solve_stack`
(`solvers.clarabel_stack`)."""

from __future__ import annotations

import numpy as np
import pytest

import solvers
from coord.controllers import make_controller
from coord.controllers.qp.constraints.barrier import nearest
from coord.controllers.qp.constraints.robots import nearest_pairs
from coord.diagnostics.shipped import scenario_file
from coord.sim import scenarios
from coord.sim.proximity import RowBuffers, point_pairs, sense
from solvers.stack import Stack


def _world(name: str, overrides: dict, seed: int = 3):
    sc = scenarios.load(scenario_file(name), overrides)
    world = scenarios.build(sc, np.random.default_rng(seed))
    world.dt = sc.dt
    return sc, world


def test_sensing_into_reused_buffers_gives_the_rows_of_a_fresh_sense():
    """Row counts that grow (the buffers are replaced, half again as large) and shrink (kept;
    only the sensed rows are read): every field equal to a fresh sense's."""
    buffers = RowBuffers()
    cases = [("antipodal.toml", {"radius": 0.9}), ("dense_hexagons.toml", {"radius": 0.4}),
             ("dense_hexagons.toml", {"radius": 0.4, "n_robots": 50, "grid": 8}),
             ("antipodal.toml", {"radius": 0.9}), ("clear_way.toml", {})]
    sizes = []
    for name, overrides in cases:
        _, world = _world(name, overrides)
        before = buffers.arrays[0]
        got, want = sense(world, buffers), sense(world)
        for field in ("points", "point", "robot", "neighbor", "distance", "closest", "normal"):
            assert np.array_equal(getattr(got, field), getattr(want, field)), (name, field)
        grew = len(buffers.arrays[0]) > len(before)
        assert grew == (before is not buffers.arrays[0])
        sizes.append((len(want.point), grew))
    assert [g for _, g in sizes] == [True, True, True, False, False]


@pytest.mark.parametrize("name,overrides", [
    ("dense_hexagons.toml", {"radius": 0.4, "n_robots": 50, "grid": 8}),
    ("clear_way.toml", {}),  # walls and the user: obstacle rows among the robot rows
])
@pytest.mark.parametrize("max_rows", [1, 5, 12])
def test_nearest_pairs_selects_what_nearest_selects_on_point_pairs(name, overrides, max_rows):
    sc, world = _world(name, overrides)
    ctrl = make_controller("vpfm")
    ctrl.reset(world, np.random.default_rng(0))
    for k in range(15):
        prox = sense(world)
        i, kk, d, p_i, p_k = point_pairs(prox)
        keep = nearest(i, d, world.n, max_rows)
        got = nearest_pairs(prox, max_rows)
        for want, have in zip((i[keep], kk[keep], d[keep], p_i[keep], p_k[keep]), got):
            assert np.array_equal(want, have), f"step {k}"
        world.step(ctrl.command(world, k * sc.dt).velocities, sc.dt)


def test_nearest_pairs_breaks_ties_in_point_pairs_order():
    """Every row is read twice with the same d: equal keys of one robot keep their order."""
    _, world = _world("dense_hexagons.toml", {"radius": 0.4})
    prox = sense(world)
    prox = type(prox)(**{**prox.__dict__, "distance": np.round(prox.distance, 1)})
    i, _, d, p_i, _ = point_pairs(prox)
    keep = nearest(i, d, world.n, 4)
    assert np.array_equal(nearest_pairs(prox, 4)[3], p_i[keep])


def _stack_of(qps: list) -> Stack:
    m = qps[0].m
    return Stack(np.stack([q.P for q in qps]), np.stack([q.q for q in qps]),
                 np.stack([q.A for q in qps]) if m else None,
                 np.stack([q.l for q in qps]) if m else None,
                 np.stack([q.u for q in qps]) if m else None, [q.cones for q in qps])


def _same(a: solvers.Solution, b: solvers.Solution) -> None:
    assert a.status == b.status and a.iterations == b.iterations
    assert np.array_equal(a.x, b.x) and np.array_equal(a.y, b.y)
    assert a.objective == pytest.approx(b.objective, rel=1e-12, abs=1e-12)


def test_solve_stack_equals_solve_batch_bit_for_bit():
    """Two solvers in lockstep on VPFM-QP's problems of a 50-robot lattice: one through
    solve_batch, one through solve_stack (cached block solvers updated), also with mixed
    structures (a row turned into an equality for some robots, a side made infinite)."""
    sc, world = _world("dense_hexagons.toml", {"radius": 0.4, "n_robots": 50, "grid": 8})
    ctrl = make_controller("vpfm_qp")
    ctrl.reset(world, np.random.default_rng(0))
    plain, fast = solvers.make_solver("clarabel"), solvers.make_solver("clarabel")
    hits = 0
    for k in range(12):
        stack = ctrl.stack(world, cone=True)
        for variant in range(2):
            if variant:  # three structures: robots 0-4 with omega fixed, 5 with no upper side
                stack.l, stack.u = stack.l.copy(), stack.u.copy()
                stack.l[:5, -1] = stack.u[:5, -1] = 0.0
                stack.u[5, -1] = np.inf
            want = plain.solve_batch(stack.qps())
            got = fast.solve_stack(stack)
            assert len(got) == len(want) == world.n
            for a, b in zip(want, got):
                _same(a, b)
            hits += sum(s.info.get("cache_hit", False) and s.info.get("batch_size", 1) > 1
                        for s in got)
        world.step(ctrl.command(world, k * sc.dt).velocities, sc.dt)
    assert hits > 0  # the fast path ran


def test_solve_stack_without_rows_and_the_default_loop():
    rng = np.random.default_rng(1)
    m = rng.normal(size=(6, 3, 3))
    P = m @ np.swapaxes(m, 1, 2) + np.eye(3)
    stack = Stack(P, rng.normal(size=(6, 3)), cones=[(solvers.SOC((0, 1), 0.3),)] * 6)
    for name in ("clarabel", "osqp" if "osqp" in solvers.available() else "clarabel"):
        s1, s2 = solvers.make_solver(name), solvers.make_solver(name)
        if name == "osqp":
            stack = Stack(P, stack.q)
        for _ in range(2):
            for a, b in zip(s1.solve_batch(stack.qps()), s2.solve_stack(stack)):
                _same(a, b)

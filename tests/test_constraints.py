"""Constraint blocks of VPFM-QP: the generic assembly against the hard-wired QP it replaced,
each block's rows against hand-derived cases, registration, and bad input."""

from __future__ import annotations

import math
import types
from dataclasses import dataclass

import numpy as np
import pytest
from vpfm_qp_frozen import FrozenVPFMQP, FrozenVPFMQPConfig

from coord import config
from coord.controllers import make_controller
from coord.controllers.qp import constraints
from coord.controllers.qp.assembly import assemble
from coord.errors import CoordError
from coord.sim import scenarios
from coord.sim.geometry import Polygon
from coord.sim.loop import simulate
from coord.sim.world import UserDisc, World

# (frozen vpfm_qp's keys, the same QP as blocks)
EQUIVALENT = [
    ({}, {}),
    ({"speed_limit": False, "omega_limit": False}, {"constraints": ["robots"]}),
    ({"safety": False}, {"constraints": ["omega", "speed"]}),
    ({"reciprocal": True, "alpha": 0.3, "max_rows": 5},
     {"constraints": [{"name": "robots", "reciprocal": True, "alpha": 0.3, "max_rows": 5},
                      "omega", "speed"]}),
    ({"solver": "osqp", "cone": "kgon"}, {"solver": "osqp", "cone": "kgon"}),
    ({"prune_rows": False, "scale_slack": False}, {"prune_rows": False, "scale_slack": False}),
]


@pytest.mark.parametrize("path,radius,steps", [("scenarios/dense_hexagons.toml", 0.4, 120),
                                               ("scenarios/antipodal.toml", 0.9, 80)])
@pytest.mark.parametrize("old,new", EQUIVALENT)
def test_blocks_give_bit_identical_commands_to_the_hard_wired_qp(path, radius, steps, old, new):
    """The QP before the blocks (a frozen copy kept in tests/vpfm_qp_frozen.py) and the
    assembled one, in lockstep on one seeded closed-loop episode: every command equal bit
    for bit (np.array_equal), every QP's arrays too."""
    if "osqp" in str(old) and "antipodal" in path:
        steps = 30
    sc = scenarios.load(path, {"radius": radius})
    rng = np.random.default_rng(7)
    world = scenarios.build(sc, rng)
    world.dt = sc.dt
    ref = FrozenVPFMQP(config.build(FrozenVPFMQPConfig, old))
    qp = make_controller("vpfm_qp", new)
    ref.reset(world, np.random.default_rng(0))
    qp.reset(world, np.random.default_rng(0))
    rows = 0
    for k in range(steps):
        pa = ref.problems(world, cone=ref.uses_cone)
        pb = qp.problems(world, cone=qp.uses_cone)
        for x, y in zip(pa, pb):
            assert np.array_equal(x.P, y.P) and np.array_equal(x.q, y.q)
            assert (x.A is None) == (y.A is None)
            if x.A is not None:
                assert np.array_equal(x.A, y.A) and np.array_equal(x.l, y.l)
                assert np.array_equal(x.u, y.u)
                rows += x.A.shape[0]
            assert x.cones == y.cones
        a, b = ref.command(world, k * sc.dt), qp.command(world, k * sc.dt)
        assert np.array_equal(a.velocities, b.velocities), f"step {k}"
        world.step(b.velocities, sc.dt)
    assert rows > 0 or new.get("constraints") == []


def test_the_default_blocks_and_their_variables():
    qp = make_controller("vpfm_qp")
    assert [b.name for b in qp.blocks] == ["robots", "omega", "speed"]
    assert qp.layout.names == ("vx", "vy", "omega", "s")
    assert make_controller("vpfm_qp", {"constraints": ["speed", "accel"]}).layout.names == (
        "vx", "vy", "omega")

"""Constraint blocks of VPFM-QP: the generic assembly against the hard-wired QP it replaced,
each block's rows against hand-derived cases, registration, and bad input."""

from __future__ import annotations

import math
import types
from dataclasses import dataclass

import numpy as np
import pytest

from coord.controllers import make_controller
from coord.controllers.qp import constraints
from coord.errors import CoordError
from coord.sim import scenarios
from coord.sim.geometry import Polygon
from coord.sim.loop import simulate
from coord.sim.world import UserDisc, World


# (frozen vpfm_qp's keys, the same QP as blocks)
def test_the_default_blocks_and_their_variables():
    qp = make_controller("vpfm_qp")
    assert [b.name for b in qp.blocks] == ["robots", "walls", "user", "omega", "speed"]
    assert qp.layout.names == ("vx", "vy", "omega", "s")
    assert make_controller("vpfm_qp", {"constraints": ["speed", "accel"]}).layout.names == (
        "vx", "vy", "omega")


# --- each block's rows against hand-derived cases -------------------------------------------

def _square_world(poses, velocities=None, **kw) -> World:
    """Unit squares (half side 0.5, vertices as control points) at the given poses."""
    n = len(poses)
    sq = Polygon(np.array([[0.5, -0.5], [0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5]]))
    w = World(polygons=[sq] * n, poses=np.array(poses, float), targets=np.array(poses, float),
              v_max=np.full(n, 1.0), omega_max=np.full(n, 2.0),
              sensing_radius=np.full(n, 2.0), buffer=np.full(n, 0.2),
              velocities=None if velocities is None else np.array(velocities, float), **kw)
    w.dt = 0.1
    return w


def _ctx(world, prox=None, names=("vx", "vy", "omega", "s"), cone=False, k=16):
    from coord.sim.proximity import sense
    lay = {n: i for i, n in enumerate(names)}
    return constraints.Context(world, sense(world) if prox is None else prox, lay, len(names),
                               cone, k)


def _block(name, **keys):
    return constraints.make_blocks([{"name": name, **keys}])[0]


def test_speed_rows_are_the_inscribed_kgon_or_one_cone():
    w = _square_world([[0, 0, 0]])
    out = _block("speed").rows(_ctx(w, k=4))
    c = math.cos(math.pi / 4)
    np.testing.assert_allclose(out.a[0], [[1, 0, 0, 0], [0, 1, 0, 0], [-1, 0, 0, 0],
                                          [0, -1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(out.hi[0], [c] * 4)
    assert (out.lo == -np.inf).all()
    cone = _block("speed").rows(_ctx(w, cone=True))
    assert cone.a.shape == (1, 0, 4) and cone.cones[0][0].rows == (0, 1)
    assert cone.cones[0][0].bound == 1.0


def test_omega_row_is_a_box_on_omega():
    w = _square_world([[0, 0, 0]])
    out = _block("omega").rows(_ctx(w))
    np.testing.assert_array_equal(out.a[0], [[0, 0, 1, 0]])
    assert out.lo[0, 0] == -2.0 and out.hi[0, 0] == 2.0


def test_accel_rows_centre_the_kgon_and_the_box_on_the_current_velocity():
    w = _square_world([[0, 0, 0]], velocities=[[0.2, -0.1, 0.5]], accel_max=2.0,
                      alpha_max=3.0)
    out = _block("accel").rows(_ctx(w, k=4))
    reach = 2.0 * 0.1 * math.cos(math.pi / 4)
    np.testing.assert_allclose(out.hi[0, :4], [reach + 0.2, reach - 0.1, reach - 0.2,
                                               reach + 0.1])
    np.testing.assert_allclose(out.a[0, 4], [0, 0, 1, 0])
    np.testing.assert_allclose([out.lo[0, 4], out.hi[0, 4]], [0.5 - 0.3, 0.5 + 0.3])
    none = _block("accel").rows(_ctx(_square_world([[0, 0, 0]])))  # no world limits: no rows
    assert none.a.shape[1] == 0


def test_wheel_rows_in_the_body_frame():
    """u_k = -sin(theta_k + phi) vx + cos(theta_k + phi) vy + R omega at heading phi = 90 deg."""
    w = _square_world([[0, 0, math.pi / 2]])
    out = _block("wheels", base_radius=0.2, wheel_speed_max=1.5).rows(_ctx(w))
    # wheel 0: theta + phi = 180 deg -> u = -vy + 0.2 omega
    np.testing.assert_allclose(out.a[0, 0], [0, -1, 0.2, 0], atol=1e-12)
    # wheel 1: 210 + 90 = 300 deg -> u = sin(60) vx + cos(300) vy + 0.2 omega
    np.testing.assert_allclose(out.a[0, 1], [math.sin(math.radians(60)), 0.5, 0.2, 0],
                               atol=1e-12)
    assert (out.hi == 1.5).all() and (out.lo == -1.5).all()
    four = _block("wheels", wheels=4, wheel_angles=[45.0, 135.0, 225.0, 315.0])
    assert four.rows(_ctx(_square_world([[0, 0, 0]]))).a.shape == (1, 4, 4)


def test_robot_rows_for_two_squares_one_metre_apart():
    """Gap 1 m along x, robot 1 approaching at 0.3 m/s: for robot 0, n = (-1, 0), the nearest
    pairs at its corners (0.5, +-0.5), n . v_1 = 0.3, lower bound 0.3 - 0.5 (1 - 0.02) / 0.1."""
    w = _square_world([[0, 0, 0], [2.0, 0, 0]], velocities=[[0, 0, 0], [-0.3, 0, 0]])
    out = _block("robots").rows(_ctx(w))
    mine = out.owner == 0
    a, lo = out.a[mine], out.lo[mine]
    np.testing.assert_allclose(a[0, [0, 1, 3]], [-1, 0, 1], atol=1e-12)
    assert abs(abs(a[0, 2]) - 0.5) < 1e-12  # n x r with r = (0.5, +-0.5)
    assert lo[0] == pytest.approx(0.3 - 0.5 * 0.98 / 0.1)
    theirs = out.lo[out.owner == 1]
    assert theirs[0] == pytest.approx(0.0 - 0.5 * 0.98 / 0.1)  # robot 0 is at rest
    recip = _block("robots", reciprocal=True).rows(_ctx(w))
    assert recip.lo[recip.owner == 0][0] == pytest.approx(-0.25 * 0.98 / 0.1)


def _obstacle_prox(world, d, normal, point=0, neighbor=1):
    """A hand-built Proximity with one obstacle row (the shared interface: neighbor >= n)."""
    pts = world.control_world()
    return types.SimpleNamespace(
        points=pts, point=np.array([point]), robot=np.array([0]),
        neighbor=np.array([neighbor]), distance=np.array([d]),
        closest=pts[[point]] - d * np.array([normal]), normal=np.array([normal], float),
        n_robots=world.n)


def test_wall_rows_from_obstacle_proximity_rows():
    wall = Polygon(np.array([[0, -2], [1, -2], [1, 2], [0, 2]], float))
    w = _square_world([[0, 0, 0]])
    w.walls = [(wall, np.array([1.3, 0.0, 0.0]))]
    prox = _obstacle_prox(w, 0.8, [-1.0, 0.0], point=0)  # vertex (0.5, -0.5), wall at x = 1.3
    out = _block("walls").rows(_ctx(w, prox))
    np.testing.assert_allclose(out.a[0], [-1, 0, -0.5, 1], atol=1e-12)  # n x r, r = (.5, -.5)
    assert out.lo[0] == pytest.approx(-0.5 * (0.8 - 0.02) / 0.1)
    # without obstacle rows (the sensing path before the shared interface): FCL, same row
    from coord.sim.proximity import sense
    fcl = _block("walls").rows(_ctx(w, sense(w)))
    assert fcl.lo[0] == pytest.approx(out.lo[0])
    np.testing.assert_allclose(fcl.a[0, [0, 1, 3]], [-1, 0, 1], atol=1e-9)


def test_user_rows_take_the_users_velocity():
    w = _square_world([[0, 0, 0]], user=None)
    w.user = UserDisc(radius=0.25, position=np.array([1.05, -0.5]),
                      velocity=np.array([-0.5, 0.1]))
    prox = _obstacle_prox(w, 0.3, [-1.0, 0.0], point=0, neighbor=1)  # obstacle 0 = the user
    out = _block("user").rows(_ctx(w, prox))
    assert out.lo[0] == pytest.approx(0.5 - 0.5 * (0.3 - 0.02) / 0.1)  # n . v_u = 0.5
    assert w.n_obstacles == 1
    w.user = None
    assert _block("user").rows(_ctx(w, prox)).a.shape[0] == 0


def test_workspace_rows_keep_every_control_point_inside_the_room():
    """Vertices r = (+-0.5, +-0.5) of a square at (0.2, 0.1) in [-1, 1] x [-1, 1.2]: per vertex
    and side, the row (n, n x r, 1) >= -alpha (gap - d_safe) / dt, n the side's inward normal."""
    w = _square_world([[0.2, 0.1, 0]], workspace=(-1.0, 1.0, -1.0, 1.2))
    out = _block("workspace", max_rows=16).rows(_ctx(w))
    expected = []
    for rx, ry in [(0.5, -0.5), (0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5)]:
        x, y = 0.2 + rx, 0.1 + ry
        for (nx, ny), gap in [((1, 0), x + 1.0), ((-1, 0), 1.0 - x), ((0, 1), y + 1.0),
                              ((0, -1), 1.2 - y)]:
            expected.append((nx, ny, ny * rx - nx * ry, 1.0, -0.5 * (gap - 0.02) / 0.1))
    got = np.column_stack([out.a, out.lo])
    np.testing.assert_allclose(np.array(sorted(map(tuple, got))), np.array(sorted(expected)),
                               atol=1e-12)
    assert out.lo[0] == max(out.lo)  # nearest first
    assert _block("workspace").rows(_ctx(_square_world([[0, 0, 0]]))).a.shape[0] == 0


def test_each_block_takes_only_its_own_rows_of_a_shared_proximity():
    """Rows after the interface: robot 0 vs robot 1, vs wall 0 (neighbor 2), vs the user
    (neighbor 3); each barrier block reads its own."""
    wall = Polygon(np.array([[0, -2], [1, -2], [1, 2], [0, 2]], float))
    w = _square_world([[0, 0, 0], [2.0, 0, 0]])
    w.walls = [(wall, np.array([-1.5, 0.0, 0.0]))]
    w.user = UserDisc(radius=0.2, position=np.array([0.0, 1.4]), velocity=np.array([0.0, -1.0]))
    pts = w.control_world()
    rows = [(0, 1, 1.0, [-1.0, 0.0]), (3, 2, 0.5, [1.0, 0.0]), (1, 3, 0.4, [0.0, -1.0])]
    prox = types.SimpleNamespace(
        points=pts, point=np.array([r[0] for r in rows]), robot=np.zeros(3, np.int64),
        neighbor=np.array([r[1] for r in rows]), distance=np.array([r[2] for r in rows]),
        normal=np.array([r[3] for r in rows]), n_robots=2,
        closest=pts[[r[0] for r in rows]] - np.array([r[2] for r in rows])[:, None]
        * np.array([r[3] for r in rows]))
    got = {name: _block(name).rows(_ctx(w, prox)) for name in ("robots", "walls", "user")}
    assert len(got["walls"].lo) == 1 and got["walls"].a[0, 0] == 1.0
    assert got["walls"].lo[0] == pytest.approx(-0.5 * 0.48 / 0.1)
    # the user's own row (nearest first), then each robot's exact pair with the disc
    from coord.sim.proximity import user_pairs
    assert len(got["user"].lo) == 1 + len(user_pairs(w)[0]) == 3
    assert got["user"].a[0, 1] == -1.0
    assert got["user"].lo[0] == pytest.approx(1.0 - 0.5 * 0.38 / 0.1)  # n . v_u = 1
    assert got["user"].lo[1] == pytest.approx(1.0 - 0.5 * (0.7 - 0.02) / 0.1)  # |p - c| - r
    assert set(got["robots"].owner) == {0, 1} and len(got["robots"].lo) == 2  # both ways


# --- registration, limits held inside the QP, bad input --------------------------------------

@dataclass(frozen=True)
class _SlowXConfig:
    vx_max: float = 0.05  # |vx| <= vx_max


@constraints.block("test_slow_x", _SlowXConfig)
class _SlowX:
    """|vx| <= vx_max: a block added by registration alone."""

    slack = None

    def __init__(self, cfg):
        self.cfg = cfg

    def start(self, world):
        pass

    def rows(self, ctx):
        n, nv = ctx.world.n, ctx.n_vars
        a = np.zeros((n, 1, nv))
        a[:, 0, ctx.layout["vx"]] = 1.0
        return constraints.Fixed(a, np.full((n, 1), -self.cfg.vx_max),
                                 np.full((n, 1), self.cfg.vx_max))


def test_a_block_added_by_registration_alone_shapes_the_commands():
    sc = scenarios.load("scenarios/dense_hexagons.toml", {"radius": 0.4, "t_max": 3.0})
    world = scenarios.build(sc, np.random.default_rng(1))
    ctrl = make_controller("vpfm_qp", {"constraints": [
        "robots", "omega", "speed", {"name": "test_slow_x", "vx_max": 0.02}]})
    ctrl.reset(world, np.random.default_rng(1))
    world.dt = sc.dt
    vx = []
    for k in range(20):
        cmd = ctrl.command(world, k * sc.dt)
        vx.append(np.abs(cmd.velocities[:, 0]).max())
        world.step(cmd.velocities, sc.dt)
    assert max(vx) <= 0.02 + 1e-7 and max(vx) > 0.019  # binding
    with pytest.raises(ValueError, match="already registered"):
        constraints.block("speed", _SlowXConfig)(_SlowX)


def _episode(method_opts, overrides, steps=None):
    sc = scenarios.load("scenarios/dense_hexagons.toml", {"radius": 0.4, "t_max": 8.0,
                                                         **overrides})
    rng = np.random.default_rng(3)
    world = scenarios.build(sc, rng)
    ctrl = make_controller("vpfm_qp", method_opts)
    ctrl.reset(world, rng)
    return simulate(world, ctrl, sc.dt, steps or sc.steps).record


LIMITS = {"accel_max": 10.0, "alpha_max": 10.0}


def test_accel_block_holds_the_worlds_acceleration_limits():
    plain = _episode({}, LIMITS)
    held = _episode({"constraints": ["robots", "omega", "speed", "accel"]}, LIMITS)
    assert plain["limit_interventions"] > 0.01 and plain["max_limit_excess"] > 0.1
    assert held["limit_interventions"] == 0.0 and held["max_limit_excess"] < 1e-6
    assert held["outcome"] != "collision"


def test_wheels_block_keeps_every_wheel_within_its_limit():
    opts = {"constraints": ["robots", "omega", "speed",
                            {"name": "wheels", "wheel_speed_max": 0.7, "base_radius": 0.3}]}
    sc = scenarios.load("scenarios/dense_hexagons.toml", {"radius": 0.4})
    rng = np.random.default_rng(3)
    world = scenarios.build(sc, rng)
    ctrl = make_controller("vpfm_qp", opts)
    ctrl.reset(world, rng)
    world.dt = sc.dt
    theta = np.radians([90.0, 210.0, 330.0])
    worst = 0.0
    for k in range(60):
        xi = ctrl.command(world, k * sc.dt).velocities
        ang = theta[None] + world.poses[:, 2:3]
        u = (-np.sin(ang) * xi[:, :1] + np.cos(ang) * xi[:, 1:2] + 0.3 * xi[:, 2:3])
        worst = max(worst, np.abs(u).max())
        world.step(xi, sc.dt)
    assert 0.69 < worst <= 0.7 * (1 + 1e-6)  # binding and held
    rec = _episode({"constraints": ["robots", "omega", "speed", "wheels", "accel"]}, LIMITS)
    assert rec["limit_interventions"] == 0.0


@pytest.mark.parametrize("entry,field,problem", [
    ("wheel", "constraints", "unknown block 'wheel'"),
    ({"name": "robots", "alpah": 0.3}, "constraints.robots.alpah", "unknown key"),
    ({"name": "wheels", "wheels": 5}, "constraints.wheels.wheels", "3 or 4 wheels"),
    ({"name": "wheels", "wheel_angles": [0.0]}, "constraints.wheels.wheel_angles", "one angle"),
    ({"alpha": 0.3}, "constraints", "needs name"),
])
def test_bad_blocks_are_one_error_naming_the_field(entry, field, problem):
    with pytest.raises(CoordError, match=problem) as err:
        make_controller("vpfm_qp", {"constraints": ["speed", entry]}, source="x.toml")
    assert err.value.field == field and err.value.file == "x.toml"
    with pytest.raises(CoordError, match="listed twice"):
        make_controller("vpfm_qp", {"constraints": ["speed", "speed"]})


def test_a_wheel_limit_below_the_scenarios_v_max_is_refused_before_running(tmp_path):
    from coord.experiments.sweep import load_experiment
    exp = tmp_path / "exp.toml"
    exp.write_text(f'name = "t"\nscenario = "{_scenario_path()}"\nmethods = ["vpfm_qp"]\n'
                   'runs = 1\nseed = 0\n[method_params.vpfm_qp]\n'
                   'constraints = ["speed", {name = "wheels", wheel_speed_max = 0.5}]\n')
    with pytest.raises(CoordError, match="cannot reach the scenario's v_max 0.6") as err:
        load_experiment(exp)
    assert err.value.file == str(exp)
    assert err.value.field == "method_params.vpfm_qp.constraints.wheels.wheel_speed_max"


def _scenario_path() -> str:
    from pathlib import Path
    return str(Path("scenarios/dense_hexagons.toml").resolve())


def test_bench_blocks_times_every_block_on_the_same_states(capsys):
    from coord import cli
    assert cli.main(["bench", "--blocks", "--case", "antipodal_10", "--steps", "2",
                     "--json"]) == 0
    import json
    rows = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    costs = {r["block"] for r in rows if "block_cost_s" in r}
    assert costs == {"robots", "omega", "speed", "accel", "wheels", "walls", "user",
                     "workspace", "user_lane"}
    assert next(r for r in rows if r["variant"] == "default")["vs_default"] == 1.0


def test_the_keys_from_before_the_blocks_are_refused_naming_their_replacement(capsys):
    """speed_limit / omega_limit / safety and the barrier keys were retired: a file or --set
    line that uses one gets one line saying what replaces it."""
    from coord import cli

    for key, value, words in (("speed_limit", False, "leave \"speed\" out of constraints"),
                              ("safety", False, "leave \"robots\""),
                              ("alpha", 0.3, "a key of each barrier block"),
                              ("reciprocal", True, "a key of the robots block")):
        with pytest.raises(CoordError, match="retired key") as err:
            make_controller("vpfm_qp", {key: value})
        assert err.value.field == key and words in err.value.problem
    assert cli.main(["run", "scenarios/antipodal.toml", "--method", "vpfm_qp", "--seed", "1",
                     "--set", "speed_limit=false"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "speed_limit" in err and "constraints" in err

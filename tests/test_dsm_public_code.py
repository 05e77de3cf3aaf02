"""DSM as the public code runs it (preset public_code) at low density, and the term that
decides its collisions: the form of the emergency push.

The public code (GitHub Mikasatlx/VPFM-BioRob-EPFL, its LASA library's "repulsive obstacle")
replaces, at a control point inside Gamma < 1.01 of a neighbour, that neighbour's modulated
velocity by a small radial push (5 ((1.01 / Gamma)^5 - 1.01), 0.18 m/s on the buffer) before
the neighbours are combined, so the point's desired velocity is a fraction of a m/s away from
the neighbour; with the fusion weights (14), large at the points next to a neighbour, the
fused robot moves that point out. A stronger-looking form, v_max along the normal added after
the combination (`emergency_push = "v_max"`), keeps the modulated attraction: far from the
goal f = x_hat - x (1) is a few m/s and the tangent stretch (lambda_e ~ 2) dominates, so the
fusion (17) and the 0.6 m/s limit turn the point's separation into an approach.

The smallest reproduction takes three robots (one squeezed between two, from a Table II
state): every pair of them converges even with the v_max form.
"""

from __future__ import annotations

import numpy as np

from coord import presets
from coord.controllers import make_controller
from coord.sim import scenarios
from coord.sim.collision import CollisionWorld
from coord.sim.proximity import sense


def _run(extra: dict, n: int = 4):
    keys, scen = presets.expand("dsm", {"preset": "public_code", **extra})
    sc = scenarios.load("scenarios/antipodal.toml", {"radius": 0.1, "n_robots": n,
                                                     "v_max_range": [0.6, 0.6], **scen})
    rng = np.random.default_rng(1)
    world = scenarios.build(sc, rng)
    world.dt = sc.dt
    ctrl = make_controller("dsm", keys)
    ctrl.reset(world, rng)
    cw = CollisionWorld(world.polygons)
    last = None
    for k in range(sc.steps):
        prox = sense(world)
        xdot, _ = ctrl.point_velocities(world, prox)
        cmd = ctrl.command(world, k * sc.dt).velocities
        last = (world.poses.copy(), prox, xdot, cmd)
        world.step(cmd, sc.dt)
        cw.set_poses(world.poses)
        if cw.min_distance() <= 1e-9:
            return "collision", last
        if world.converged().all():
            return "converged", last
    return "deadlock", last


# The mechanism below was measured under (9)'s Gamma (`distance = "buffer"`), before the
# preset took the code's; the outcomes hold under either.
BUFFER_GAMMA = {"distance": "buffer"}


def test_four_robots_converge_with_the_code_push_and_collide_with_the_v_max_form():
    assert _run({})[0] == "converged"
    assert _run({"emergency_push": "v_max"})[0] == "collision"
    assert _run(BUFFER_GAMMA)[0] == "converged"
    outcome, (poses, prox, xdot, cmd) = _run({"emergency_push": "v_max", **BUFFER_GAMMA})
    assert outcome == "collision"
    r = int(np.argmin(prox.distance))  # the nearest point of the last step before contact
    i, p, n = prox.robot[r], prox.point[r], prox.normal[r]
    o = prox.points[p] - poses[i, :2]
    fused = cmd[i, :2] + cmd[i, 2] * np.array([-o[1], o[0]])  # rigid velocity at that point
    assert xdot[p] @ n > 0.5  # the point itself is pushed away (v_max 0.6)
    assert np.hypot(*xdot[p]) > 3.0  # ... inside a desired velocity of several m/s
    assert fused @ n < -0.1  # the fused, speed-limited robot drives the point into R_k
    assert _run({"emergency_gamma": None})[0] == "collision"  # and without any push


def _table1(extra: dict, sequential: bool, seed: int = 0) -> str:
    """Table I at r = 0.1 under the preset; `sequential`: the robots move one after another,
    each from the state its predecessors left (as the public code's loop does), else all
    together (as this simulator does)."""
    from coord.sim.world import limit_acceleration, wrap_angle

    keys, scen = presets.expand("dsm", {"preset": "public_code", **extra})
    sc = scenarios.load("scenarios/antipodal.toml", {"radius": 0.1, **scen})
    rng = np.random.default_rng(seed)
    world = scenarios.build(sc, rng)
    world.dt = sc.dt
    ctrl = make_controller("dsm", keys)
    ctrl.reset(world, rng)
    cw = CollisionWorld(world.polygons)
    for k in range(sc.steps):
        if not sequential:
            world.step(ctrl.command(world, k * sc.dt).velocities, sc.dt)
        for i in range(world.n) if sequential else ():
            v = limit_acceleration(world.saturate(ctrl.command(world, k * sc.dt).velocities),
                                   world.velocities, world.accel_max * sc.dt,
                                   world.alpha_max * sc.dt)[i]
            world.velocities[i] = v
            world.poses[i] = world.poses[i] + sc.dt * v
            world.poses[i, 2] = wrap_angle(world.poses[i, 2])
        cw.set_poses(world.poses)
        if cw.min_distance() <= 1e-9:
            return "collision"
        if world.converged().all():
            return "converged"
    return "deadlock"


def test_at_table_one_ten_robots_converge_with_the_code_push_either_loop():
    """Ten robots meeting at the centre: with the code's push they converge whether moved
    together (this simulator) or one after another (the public code's loop); with the v_max
    form they collide."""
    assert _table1({}, sequential=False) == "converged"
    assert _table1({}, sequential=True) == "converged"
    assert _table1({"emergency_push": "v_max"}, sequential=False) == "collision"


# --- the minimal reproduction: three robots of Table II at r = 0.1 -------------------------
# Robots 8, 9 and 18 of Table II r = 0.1, seed 14, under the preset, 3 s in (step 60; robot 9
# squeezed between 8 and 18, all three moving toward targets 1-2 m away), rounded to 0.1 mm.
_SQUEEZE = {
    "poses": [[0.7530, 0.6096, -0.2448], [0.5697, 0.7457, 0.6954], [0.3706, 0.6511, 1.4909]],
    "velocities": [[-0.3312, -0.5000, -1.3986], [-0.2269, -0.5552, -0.9816],
                   [0.0673, -0.5961, 1.5000]],
    "targets": [[-1.0, 0.0, np.pi / 6], [0.0, 0.0, np.pi / 6], [1.0, -np.sqrt(3.0), np.pi / 6]],
}


def _squeeze(extra: dict, robots=(0, 1, 2), sequential: bool = False, steps: int = 400,
             control_points_only: bool = False):
    """Table II's hexagons (r = 0.1, b = 0.15, dt = 0.05, v_max 0.6) from `_SQUEEZE` (only
    `robots`): (outcome, step). `control_points_only`: a collision is a control point inside
    another robot (the public code's test), else any contact."""
    from coord.sim.geometry import regular_polygon
    from coord.sim.world import World, limit_acceleration, wrap_angle

    keys, scen = presets.expand("dsm", {"preset": "public_code", **extra})
    sel = list(robots)
    n = len(sel)
    world = World(polygons=[regular_polygon(6, 0.1)] * n,
                  poses=np.array(_SQUEEZE["poses"])[sel],
                  targets=np.array(_SQUEEZE["targets"])[sel], v_max=np.full(n, 0.6),
                  omega_max=np.full(n, 6.0), sensing_radius=np.full(n, 2.0),
                  buffer=np.full(n, 0.15), velocities=np.array(_SQUEEZE["velocities"])[sel],
                  accel_max=scen["accel_max"], alpha_max=scen["alpha_max"])
    dt = world.dt = 0.05
    ctrl = make_controller("dsm", presets.strip(keys))
    ctrl.reset(world, np.random.default_rng(0))
    cw = CollisionWorld(world.polygons)
    for k in range(steps):
        cmd = ctrl.command(world, k * dt).velocities
        if not sequential:
            world.step(cmd, dt)
        for i in range(n) if sequential else ():  # the public code's loop: one after another
            v = limit_acceleration(world.saturate(ctrl.command(world, k * dt).velocities),
                                   world.velocities, world.accel_max * dt,
                                   world.alpha_max * dt)[i]
            world.velocities[i] = v
            world.poses[i] = world.poses[i] + dt * v
            world.poses[i, 2] = wrap_angle(world.poses[i, 2])
        cw.set_poses(world.poses)
        hit = _control_point_inside(world) if control_points_only else cw.min_distance() <= 1e-9
        if hit:
            return "collision", k
        if world.converged().all():
            return "converged", k
    return "deadlock", steps


def _control_point_inside(world) -> bool:
    """Some control point strictly inside another (convex) robot: the public code's test."""
    pts = world.control_world()
    ea, eb = world.shapes.world_edges(world.poses)
    for i in range(world.n):
        own = pts[world.control_owner == i]
        for k in set(range(world.n)) - {i}:
            e, a = eb[k] - ea[k], own[:, None, :] - ea[k][None]
            cross = e[None, :, 0] * a[..., 1] - e[None, :, 1] * a[..., 0]
            if ((cross > 0).all(1) | (cross < 0).all(1)).any():
                return True
    return False


def _fusion_at_contact(extra: dict):
    """At the first step of `_SQUEEZE`: for robot 0's control point nearest robot 1, (|f| (1),
    the point's desired velocity (13) along the normal n away from robot 1, the fused
    robot's unlimited linear speed (17), the closing speed of the pair after the speed limit)."""
    from coord.controllers.ds.fields import rigid_body_wls
    from coord.sim.geometry import regular_polygon
    from coord.sim.world import World

    keys, scen = presets.expand("dsm", {"preset": "public_code", **extra})
    world = World(polygons=[regular_polygon(6, 0.1)] * 3, poses=np.array(_SQUEEZE["poses"]),
                  targets=np.array(_SQUEEZE["targets"]), v_max=np.full(3, 0.6),
                  omega_max=np.full(3, 6.0), sensing_radius=np.full(3, 2.0),
                  buffer=np.full(3, 0.15), velocities=np.array(_SQUEEZE["velocities"]),
                  accel_max=scen["accel_max"], alpha_max=scen["alpha_max"])
    world.dt = 0.05
    ctrl = make_controller("dsm", presets.strip(keys))
    ctrl.reset(world, np.random.default_rng(0))
    prox = sense(world)
    xdot, weight = ctrl.point_velocities(world, prox)
    cmd = ctrl.command(world, 0.0).velocities
    rows = np.flatnonzero((prox.robot == 0) & (prox.neighbor == 1))
    r = rows[np.argmin(prox.distance[rows])]
    p, n = prox.point[r], prox.normal[r]

    def at(i, x):
        o = x - world.poses[i, :2]
        return cmd[i, :2] + cmd[i, 2] * np.array([-o[1], o[0]])

    xi = rigid_body_wls(prox.points, world.control_owner, world.poses[:, :2], xdot, weight,
                        world.n)
    f = ctrl.attractors[p] - prox.points[p]
    closing = -(at(0, prox.points[p]) - at(1, prox.closest[r])) @ n
    return np.hypot(*f), xdot[p] @ n, np.hypot(*xi[0, :2]), closing


def test_three_robots_collide_only_under_the_v_max_form_of_the_push():
    """(a) Under the preset the squeezed three converge, in either loop; (b) with the v_max
    form (or no push at all) they collide within 0.25 s, and with the code's form turning off
    any one of the public code's other departures still converges: the push's form is the
    term; (c) two of the three alone converge even with the v_max form; (d) the public code's
    collision test (control points only) sees the contact within a step."""
    assert _squeeze({})[0] == "converged"
    assert _squeeze({}, sequential=True)[0] == "converged"
    outcome, step = _squeeze({"emergency_push": "v_max"})
    assert outcome == "collision" and step < 5
    assert _squeeze({"emergency_gamma": None})[0] == "collision"
    assert _squeeze({"emergency_push": "v_max"}, sequential=True)[0] == "collision"
    for other in ({"code_output_filter": False}, {"stop_when_converged": False},
                  {"modulation_cutoff": None}, {"radial_basis": False},
                  {"no_tail_effect": False}, {"neighbor_velocity": "none"},
                  {"combine": "linear"}, {"fusion_weights": "paper"},
                  {"accel_in_output": False}, {"stop_tolerance": None}):
        assert _squeeze(other)[0] == "converged", other
    for pair in ((0, 1), (1, 2), (0, 2)):
        assert _squeeze({"emergency_push": "v_max"}, robots=pair)[0] == "converged", pair
    assert _squeeze({"emergency_push": "v_max"}, control_points_only=True) in (
        ("collision", step), ("collision", step + 1))


def test_the_code_push_replaces_the_fast_modulated_attraction_at_the_point():
    """At robot 8's point nearest robot 9, f is ~1.9 m/s. With the code's push the point's
    desired velocity leaves 9 at ~0.5 m/s, the fused robot's speed is ~0.4 m/s and, after
    the output stage, the pair opens; with the v_max form the point leaves at ~1 m/s but inside a fused robot speed of
    ~3.6 m/s (f stretched by lambda_e ~ 2) that the 0.6 m/s limit scales by ~1/6, so the
    pair closes (under (9)'s Gamma)."""
    f, push, speed, closing = _fusion_at_contact(BUFFER_GAMMA)
    assert 1.5 < f < 2.5 and push > 0.3
    assert speed < 0.6 and closing < -0.05
    f, push, speed, closing = _fusion_at_contact({"emergency_push": "v_max", **BUFFER_GAMMA})
    assert push > 0.6 and speed > 3.0 and closing > 0.1


def test_the_code_push_sets_a_lone_neighbours_row_to_the_radial_push():
    """One static neighbour inside the buffer of a point: the point's desired velocity is
    5 ((1.01 / 1.001)^5 - 1.01) ~ 0.179 m/s along the radial direction from the
    neighbour's reference point (the code clamps Gamma to >= 1.001; ours is 1 + beta d on
    the buffer, <= 1.0015 here)."""
    from coord.controllers.ds.fields import emergency_speed
    from coord.sim.geometry import regular_polygon
    from coord.sim.world import World

    assert emergency_speed(1.0, 1.01) == emergency_speed(1.001, 1.01)
    assert abs(emergency_speed(1.001, 1.01) - 5 * ((1.01 / 1.001) ** 5 - 1.01)) < 1e-15
    assert abs(emergency_speed(1.01, 1.01) + 0.05) < 1e-12  # it changes sign near 1.008
    keys, _ = presets.expand("dsm", {"preset": "public_code"})
    world = World(polygons=[regular_polygon(4, 0.2)] * 2,
                  poses=np.array([[0.0, 0.0, 0.0], [0.4, 0.05, 0.0]]),
                  targets=np.array([[-3.0, 0.0, 0.0], [0.4, 0.05, 0.0]]),
                  v_max=np.full(2, 0.6), omega_max=np.full(2, 1.5),
                  sensing_radius=np.full(2, 2.0), buffer=np.full(2, 0.15))
    ctrl = make_controller("dsm", presets.strip(keys))
    ctrl.reset(world, np.random.default_rng(0))
    prox = sense(world)
    xdot, _ = ctrl.point_velocities(world, prox)
    rows = np.flatnonzero(prox.robot == 0)
    r = rows[np.argmin(prox.distance[rows])]
    assert prox.distance[r] < 0.15  # inside robot 1's buffer
    p = prox.point[r]
    radial = prox.points[p] - world.poses[1, :2]
    radial /= np.hypot(*radial)
    g = 1.0 + 0.01 * prox.distance[r]
    assert np.allclose(xdot[p], emergency_speed(g, 1.01) * radial, atol=1e-12)
    assert 0.17 < emergency_speed(g, 1.01) < 0.18

"""VPFM against a slow, literal reading of the paper (shapely distances, matrix forms, loops)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from coord.controllers import make_controller
from coord.controllers.ds import fields
from coord.controllers.ds.kernel import point_velocities
from coord.sim import scenarios
from coord.sim.geometry import Polygon, control_points, transform
from coord.sim.geometry import rectangle as geometry_rectangle
from coord.sim.proximity import sense
from coord.sim.world import World


def gamma_ref(d: float, b: float, beta: float) -> float:
    return beta * d + 1 if d < b else d + (beta - 1) * b + 1  # (9)


def vpfm_reference(world: World, beta: float = 0.01, c_n: float = 1.0, c_e: float = 1.0):
    """One VPFM step for every robot, written out equation by equation."""
    n = world.n
    shapes = [p.to_shapely(q) for p, q in zip(world.polygons, world.poses)]
    d_hat = np.linalg.norm(world.poses[:, :2] - world.targets[:, :2], axis=1)
    out = np.zeros((n, 3))
    for i in range(n):
        body = control_points(world.polygons[i], world.edge_points)
        xs = transform(body, world.poses[i])
        hats = transform(body, world.targets[i])
        r_sen = world.sensing_radius[i]
        nbrs = [k for k in range(n) if k != i and min(
            shapes[k].exterior.distance(shapely.Point(x)) for x in xs) <= r_sen]
        rows_a, rows_b, weights = [], [], []
        for x, xh in zip(xs, hats):
            f = -(x - xh)  # (1)
            v_atts, w_tildes, reps = [], [], []
            for k in nbrs:
                ext = shapes[k].exterior
                xmin = np.array(ext.interpolate(ext.project(shapely.Point(x))).coords[0])
                d = np.linalg.norm(x - xmin)
                nvec = (x - xmin) / d
                evec = np.array([-nvec[1], nvec[0]])
                g = gamma_ref(d, world.buffer[k], beta)
                E = np.column_stack([nvec, evec])  # (5)
                D = np.diag([1 - c_n / g, 1 + c_e / g])  # (6)
                M = E @ D @ np.linalg.inv(E)  # (4)
                vk, wk = world.velocities[k, :2], world.velocities[k, 2]
                rel = x - world.poses[k, :2]
                xdot_k = vk + wk * np.array([-rel[1], rel[0]])  # (3)
                v_atts.append(M @ (f - xdot_k) + xdot_k)  # (2)
                w_tildes.append(r_sen / (g - 1))  # (8)
                bk, rk = world.buffer[k], world.sensing_radius[k]
                gam = rk + 1 if d_hat[k] > bk else beta * bk + 1  # (11)
                delta = 1 if d_hat[k] > rk else (d_hat[k] / rk if d_hat[k] >= bk else bk / rk)
                reps.append(delta / (rk * (g - 1)) * nvec if g < gam else np.zeros(2))  # (10)
            if nbrs:
                w = np.array(w_tildes)
                v_avg = (w[:, None] * np.array(v_atts)).sum(0) / w.sum()  # (7)
                v_rep = reps[int(np.argmax([np.linalg.norm(v) for v in reps]))]
                weights.append(w.max())  # (14)
            else:
                v_avg, v_rep = f, np.zeros(2)
                weights.append(1.0)
            xdot = v_avg + v_rep  # (13)
            r = x - world.poses[i, :2]
            rows_a.append([[1, 0, -r[1]], [0, 1, r[0]]])  # (16)
            rows_b.append(xdot)
        A = np.concatenate(rows_a)
        b = np.concatenate(rows_b)
        W = np.diag(np.repeat(weights, 2))  # (18)
        xi = np.linalg.lstsq(W @ A, W @ b, rcond=None)[0]  # (17)
        speed = np.linalg.norm(xi[:2])
        if speed > world.v_max[i]:
            xi[:2] *= world.v_max[i] / speed
        xi[2] = np.clip(xi[2], -world.omega_max[i], world.omega_max[i])
        out[i] = xi
    return out


def _perturbed_world(path: str, radius: float | None, seed: int) -> World:
    s = scenarios.load(path, {} if radius is None else {"radius": radius})
    rng = np.random.default_rng(seed)
    w = scenarios.build(s, rng)
    # pull robots toward the middle so that many sense each other, without overlap
    for _ in range(200):
        trial = w.poses.copy()
        trial[:, :2] *= 0.97
        trial[:, 2] += rng.normal(0, 0.05, w.n)
        sh = [p.to_shapely(q) for p, q in zip(w.polygons, trial)]
        if any(sh[a].distance(sh[b]) < 0.02 for a in range(w.n) for b in range(a + 1, w.n)):
            break
        w.poses = trial
    w.velocities = rng.normal(0, 0.3, (w.n, 3))
    return w


@pytest.mark.parametrize("path,radius,seed,near_goal", [
    ("scenarios/antipodal.toml", 0.9, 3, False),
    ("scenarios/antipodal.toml", 0.5, 4, True),
    ("scenarios/dense_hexagons.toml", 0.4, 5, True),
    ("scenarios/dense_hexagons.toml", 0.1, 6, False),
])
def test_vpfm_step_matches_literal_reference(path, radius, seed, near_goal):
    world = _perturbed_world(path, radius, seed)
    if near_goal:  # all three branches of (11) and (12)
        world.targets[::3] = world.poses[::3] + [0.05, 0.05, 0.01]
        world.targets[1::3] = world.poses[1::3] + [0.6, 0.6, 0.1]
    ctrl = make_controller("vpfm")
    ctrl.reset(world, np.random.default_rng(0))
    got = ctrl.command(world, 0.0).velocities
    want = vpfm_reference(world)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-8)


def test_gamma_code_hand_values():
    """The public code's Gamma: 1 + (d - b) beyond the buffer, floored at 1.001 within it."""
    assert fields.gamma_code(0.45, 0.15) == pytest.approx(1.3)
    assert fields.gamma_code(0.1505, 0.15) == pytest.approx(1.0005)  # no floor beyond b
    assert fields.gamma_code(0.15, 0.15) == 1.001 and fields.gamma_code(0.02, 0.15) == 1.001


@pytest.mark.parametrize("method", ["dsm", "vpfm", "vpf"])
@pytest.mark.parametrize("gap", [0.05, 0.1, 0.151, 0.3])
def test_the_code_gamma_weighs_points_by_it(gap, method):
    """distance = "public_code": every row's Gamma is the code's, so a point's fusion weight
    (14) is the largest r_sen / (Gamma - 1) of its rows (8), from buffer and gap alone."""
    poses = np.array([[0.0, 0.0, 0.0], [0.4 + gap, 0.0, 0.0]])
    world = World(polygons=[geometry_rectangle(0.4, 0.4)] * 2, poses=poses, targets=poses.copy(),
                  v_max=np.full(2, 1.0), omega_max=np.full(2, 1.0),
                  sensing_radius=np.full(2, 2.0), buffer=np.full(2, 0.15))
    ctrl = make_controller(method, {"distance": "public_code"})
    prox = sense(world)
    _, weight, _ = point_velocities(world, prox, prox.points.copy(), ctrl.switches)
    g = np.maximum(prox.distance - 0.15 + 1.0, 1.0)
    g[g <= 1.0] = 1.001
    expected = np.zeros(len(prox.points))
    np.maximum.at(expected, prox.point, 2.0 / (g - 1.0))
    np.testing.assert_allclose(weight, np.where(expected > 0, expected, 1.0), rtol=1e-12)
    faces = np.isclose(prox.points[:, 0], 0.2) & (world.control_owner == 0)
    assert np.allclose(weight[faces], 2.0 / (max(gap - 0.15, 0.001)), rtol=1e-9)


def test_gamma_buffer_hand_values():
    assert fields.gamma_buffer(0.1, 0.3, 0.01) == pytest.approx(1.001)
    assert fields.gamma_buffer(0.3, 0.3, 0.01) == pytest.approx(1.003)  # continuous at d = b
    assert fields.gamma_buffer(1.3, 0.3, 0.01) == pytest.approx(2.003)


def test_eigenvalues_and_modulation_on_the_surface():
    lam_n, lam_e = fields.eigenvalues(1.0, 1.0, 1.0)
    assert (lam_n, lam_e) == (0.0, 2.0)
    # on the surface the normal part vanishes and the tangent part doubles (4)-(6)
    vx, vy = fields.modulate(0.3, -0.4, 1.0, 0.0, 0.0, 1.0, lam_n, lam_e)
    assert (vx, vy) == pytest.approx((0.0, -0.8))


def test_modulated_attraction_is_relative_to_the_neighbour():
    # a neighbour moving with the attraction leaves it unchanged whatever M is (2)
    vx, vy = fields.modulated_attraction(0.5, 0.2, 0.5, 0.2, 0.6, 0.8, -0.8, 0.6, 0.0, 2.0)
    assert (vx, vy) == pytest.approx((0.5, 0.2))


def test_repulsion_regulation_profiles():
    b, r = 0.3, 2.0
    assert fields.repulsion_range(0.5, b, r, 0.01) == 3.0  # far from its goal: whole range (11)
    assert fields.repulsion_range(0.2, b, r, 0.01) == pytest.approx(1.003)  # near: buffer only
    assert fields.repulsion_strength(3.0, b, r) == 1.0  # (12)
    assert fields.repulsion_strength(1.0, b, r) == 0.5
    assert fields.repulsion_strength(0.1, b, r) == pytest.approx(0.15)
    assert fields.repulsion_speed(1.5, 0.5, 2.0, 3.0) == pytest.approx(0.5)  # (10)
    assert fields.repulsion_speed(3.5, 0.5, 2.0, 3.0) == 0.0  # outside the range


def test_rigid_velocity_and_dynamic_weight():
    assert fields.rigid_velocity(1.0, 0.0, 2.0, 0.0, 0.5) == pytest.approx((0.0, 0.0))  # (3)
    assert fields.dynamic_weight(1.5, 2.0) == pytest.approx(4.0)  # (8)


def test_wls_recovers_a_rigid_motion_exactly():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(6, 2))
    xi = np.array([0.3, -0.2, 0.7])
    ref = np.array([[0.1, 0.2]])
    r = pts - ref[0]
    vel = xi[:2] + xi[2] * np.column_stack([-r[:, 1], r[:, 0]])  # (15)
    got = fields.rigid_body_wls(pts, np.zeros(6, np.int64), ref, vel, rng.uniform(0.1, 5, 6), 1)
    np.testing.assert_allclose(got[0], xi, atol=1e-12)


@pytest.mark.parametrize("option", [
    {"no_tail_effect": True}, {"modulation_cutoff": 1.5}, {"radial_basis": True},
    {"neighbor_velocity": "approaching_normal"}, {"neighbor_velocity": "public_code"}, {"combine": "angle"},
    {"repulsion_from": "nearest"}, {"code_output_filter": True}, {"repulsion": False},
])
def test_each_public_code_departure_is_a_switch_that_changes_the_step(option):
    world = _perturbed_world("scenarios/antipodal.toml", 0.9, 3)
    world.targets[::2] = world.poses[::2] + 0.1  # near their goals: weaker, shorter repulsion
    default, variant = make_controller("vpfm"), make_controller("vpfm", option)
    for c in (default, variant):
        c.reset(world, np.random.default_rng(0))
    a, b = default.command(world, 0.0).velocities, variant.command(world, 0.0).velocities
    assert np.all(np.isfinite(b))
    assert np.abs(a - b).max() > 1e-6


def _isolated_at_target(world: World) -> World:
    """Robot 0 moved, with its target, 20 m away from the others and put on its target."""
    world.targets[0, :2] += 20.0
    world.poses[0] = world.targets[0]
    return world


@pytest.mark.parametrize("method", ["vpfm", "vpf", "dsm", "safe_hdsm"])
def test_stop_when_converged_zeroes_only_converged_robots(method):
    """Robot 0, alone and 0.01 m from its target (within the tolerance), still moves without
    the stage and is stopped with it; the others are not."""
    world = _isolated_at_target(_perturbed_world("scenarios/dense_hexagons.toml", 0.1, 2))
    world.poses[0, 0] += 0.01
    velocities = []
    for stop in (False, True):
        ctrl = make_controller(method, {"stop_when_converged": stop})
        ctrl.reset(world, np.random.default_rng(0))
        velocities.append(ctrl.command(world, 0.0).velocities)
    free, stopped = velocities
    assert np.abs(free[0]).max() > 1e-3 and np.all(stopped[0] == 0.0)
    np.testing.assert_array_equal(free[1:], stopped[1:])


def test_vpfm_qp_inherits_the_stop_when_converged_stage():
    world = _isolated_at_target(_perturbed_world("scenarios/dense_hexagons.toml", 0.1, 2))
    ctrl = make_controller("vpfm_qp", {"stop_when_converged": True})
    ctrl.reset(world, np.random.default_rng(0))
    v = ctrl.command(world, 0.0).velocities
    assert not ctrl.repelled[0] and np.all(v[0] == 0.0) and np.abs(v[1:]).max() > 1e-3


def test_stop_when_converged_keeps_a_converged_robot_reactive_under_repulsion():
    """As the public code: a converged robot stops only while no repulsion acts on it. Robot 1
    (far from its own target, so repelling over the whole sensing range (11)) put 0.5 m from
    the converged robot 0 keeps it moving; 4 m away (beyond r_sen = 2 m) robot 0 stops."""
    world = _isolated_at_target(_perturbed_world("scenarios/dense_hexagons.toml", 0.1, 2))
    ctrl = make_controller("vpfm", {"stop_when_converged": True})
    ctrl.reset(world, np.random.default_rng(0))
    for gap, moving in ((0.5, True), (4.0, False)):
        world.poses[1] = world.targets[0] + np.array([gap, 0.0, 0.0])
        v = ctrl.command(world, 0.0).velocities
        assert ctrl.repelled[0] == moving
        assert (np.abs(v[0]).max() > 1e-3) == moving


def test_angle_combination_equals_the_linear_average_with_one_neighbour():
    w = _perturbed_world("scenarios/antipodal.toml", 0.3, 1)
    keep = [0, 1]
    w = World(polygons=[w.polygons[i] for i in keep], poses=w.poses[keep].copy(),
              targets=w.targets[keep], v_max=w.v_max[keep], omega_max=w.omega_max[keep],
              sensing_radius=np.full(2, 50.0), buffer=w.buffer[keep],
              edge_points=w.edge_points, velocities=w.velocities[keep])
    lin, ang = make_controller("vpfm"), make_controller("vpfm", {"combine": "angle"})
    for c in (lin, ang):
        c.reset(w, np.random.default_rng(0))
    np.testing.assert_allclose(ang.command(w, 0).velocities, lin.command(w, 0).velocities,
                               rtol=1e-9, atol=1e-12)


def test_unknown_option_and_bad_value_are_clear_errors():
    from coord.errors import CoordError
    with pytest.raises(CoordError, match="unknown key"):
        make_controller("vpfm", {"gain": 2.0})
    with pytest.raises(CoordError, match="beta"):
        make_controller("vpfm", {"beta": -1.0})
    with pytest.raises(CoordError, match="known: .*vpfm"):
        make_controller("vfpm")


def _offset_pair() -> World:
    """Robot 0 (a square) left of a tall static neighbour whose centre is higher: at robot 0's
    upper right corner the neighbour's normal (-1, 0) and its radial direction differ."""
    poses = np.array([[0.0, 0.0, 0.0], [0.7, 0.6, 0.0]])
    return World(polygons=[geometry_rectangle(0.4, 0.4), geometry_rectangle(0.4, 1.6)], poses=poses, targets=poses.copy(), v_max=np.full(2, 1.0),
                 omega_max=np.full(2, 1.0), sensing_radius=np.full(2, 2.0),
                 buffer=np.full(2, 0.15))


@pytest.mark.parametrize("along", ["tangent", "radial"])
def test_radial_basis_compresses_the_radial_direction_and_stretches_the_tangent(along):
    """The public code's E = [r, t]: r from R_k's reference point to x, t tangent to R_k's
    surface; a velocity along t is scaled by lambda_e, one along r by lambda_n (6)."""
    world = _offset_pair()
    ctrl = make_controller("vpfm", {"radial_basis": True, "repulsion": False})
    prox = sense(world)
    p = int(np.argmax((prox.points[:, 0] + prox.points[:, 1]) * (world.control_owner == 0)))
    row = int(np.flatnonzero(prox.point == p)[0])
    x, n = prox.points[p], prox.normal[row]
    r = (x - world.poses[1, :2]) / np.linalg.norm(x - world.poses[1, :2])
    assert abs(n @ r) < 0.8  # the two directions differ
    direction = np.array([-n[1], n[0]]) if along == "tangent" else r
    attractors = prox.points.copy()
    attractors[p] += 0.5 * direction
    xdot, _, _ = point_velocities(world, prox, attractors, ctrl.switches)
    g = fields.gamma_buffer(prox.distance[row], 0.15, 0.01)  # (9)
    lam_n, lam_e = fields.eigenvalues(g, 1.0, 1.0)  # (6)
    scale = lam_e if along == "tangent" else lam_n
    np.testing.assert_allclose(xdot[p], scale * 0.5 * direction, atol=1e-12)


def test_code_neighbor_velocity_is_the_faded_approaching_normal_plus_rotation():
    """neighbor_velocity="public_code": u = e^-(Gamma-1) (1.3 (v_k . n)^+ n + omega_k x (x - x_k,ref));
    with f = 0 (x at its attractor) the modulated attraction (2) is (I - M) u."""
    world = _offset_pair()
    world.velocities[1] = [-0.3, 0.1, 0.2]  # approaching robot 0 along its normal, turning
    ctrl = make_controller("vpfm", {"neighbor_velocity": "public_code", "repulsion": False})
    prox = sense(world)
    p = int(np.argmax((prox.points[:, 0] + prox.points[:, 1]) * (world.control_owner == 0)))
    row = int(np.flatnonzero(prox.point == p)[0])
    x, n = prox.points[p], prox.normal[row]
    g = fields.gamma_buffer(prox.distance[row], 0.15, 0.01)  # (9)
    o = x - world.poses[1, :2]
    u = np.exp(1 - g) * (1.3 * max(world.velocities[1, :2] @ n, 0) * n
                         + 0.2 * np.array([-o[1], o[0]]))
    e = np.array([-n[1], n[0]])
    lam_n, lam_e = fields.eigenvalues(g, 1.0, 1.0)  # (6)
    expected = (1 - lam_n) * (u @ n) * n + (1 - lam_e) * (u @ e) * e
    xdot, _, _ = point_velocities(world, prox, prox.points.copy(), ctrl.switches)
    np.testing.assert_allclose(xdot[p], expected, atol=1e-12)


def code_modulation_reference(world: World, prox, cutoff: float) -> np.ndarray:
    """The public code's modulated attraction at every control point, written out with
    matrices: u shared by the neighbours with Gamma < cutoff, E = [r t], lambda_n = 1 where the
    relative velocity's E-coordinate along r is positive, angle-space mean about f - u."""
    f = world.control_targets() - prox.points  # (1)
    out = f.copy()
    for p in range(len(prox.points)):
        rows = [r for r in np.flatnonzero(prox.point == p)
                if gamma_ref(prox.distance[r], world.buffer[prox.neighbor[r]], 0.01) < cutoff]
        if not rows:
            continue
        x = prox.points[p]
        g = np.array([gamma_ref(prox.distance[r], world.buffer[prox.neighbor[r]], 0.01)
                      for r in rows])  # (9)
        w = world.sensing_radius[prox.robot[rows[0]]] / (g - 1)  # (8)
        w = w / w.sum()
        u = np.zeros(2)
        for wj, gj, r in zip(w, g, rows):
            k, n = prox.neighbor[r], prox.normal[r]
            o = x - world.poses[k, :2]
            lin = 1.3 * max(world.velocities[k, :2] @ n, 0.0) * n
            u += wj * np.exp(1 - gj) * (lin + world.velocities[k, 2] * np.array([-o[1], o[0]]))
        rel = f[p] - u
        if not np.any(rel):
            out[p] = u  # no relative motion: the neighbours' velocity, as the library
            continue
        angle, mag = 0.0, 0.0
        for wj, gj, r in zip(w, g, rows):
            k, n = prox.neighbor[r], prox.normal[r]
            radial = (x - world.poses[k, :2]) / np.linalg.norm(x - world.poses[k, :2])
            E = np.column_stack([radial, [-n[1], n[0]]])
            coord = np.linalg.solve(E, rel)
            lam = np.array([1 - 1 / gj, 1 + 1 / gj])  # (6)
            if coord[0] > 0:
                lam[0] = 1.0  # no tail effect
            m = E @ (lam * coord)
            angle += wj * np.arctan2(rel[0] * m[1] - rel[1] * m[0], rel @ m)
            mag += wj * np.linalg.norm(m)
        c, s = np.cos(angle), np.sin(angle)
        out[p] = mag * np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]]) \
            / np.linalg.norm(rel) + u
    return out


@pytest.mark.parametrize("path,radius,seed,cutoff", [
    ("scenarios/dense_hexagons.toml", 0.4, 5, None),
    ("scenarios/antipodal.toml", 0.9, 3, 1.5),
    ("scenarios/auto_assembly.toml", None, 7, None),
    ("scenarios/auto_assembly.toml", None, 8, 1.5),
])
def test_code_modulation_matches_a_literal_reading_with_many_neighbours(path, radius, seed,
                                                                        cutoff):
    world = _perturbed_world(path, radius, seed)
    opts = {"radial_basis": True, "no_tail_effect": True, "neighbor_velocity": "public_code",
            "combine": "angle", "modulation_cutoff": cutoff, "repulsion": False}
    ctrl = make_controller("vpfm", opts)
    ctrl.reset(world, np.random.default_rng(0))
    prox = sense(world)
    assert np.bincount(prox.point).max() >= 2  # some point modulated by several neighbours
    xdot, _, _ = point_velocities(world, prox, ctrl.attractors, ctrl.switches)
    ref = code_modulation_reference(world, prox, np.inf if cutoff is None else cutoff)
    np.testing.assert_allclose(xdot, ref, atol=1e-10)


def _in_a_notch() -> World:
    """A small square in the notch of a U-shaped neighbour whose reference point lies in its
    right arm: above the notch floor the normal points up and the radial direction down."""
    u_shape = Polygon(np.array([[-0.6, -0.6], [0.6, -0.6], [0.6, 0.6], [0.2, 0.6], [0.2, -0.2],
                                [-0.2, -0.2], [-0.2, 0.6], [-0.6, 0.6]]) - [0.4, 0.3])
    poses = np.array([[0.0, -0.08, 0.0], [0.4, 0.3, 0.0]])
    targets = np.array([[0.3, 1.2, 0.4], [0.4, 0.3, 0.0]])
    w = World(polygons=[geometry_rectangle(0.08, 0.08), u_shape], poses=poses, targets=targets,
              v_max=np.full(2, 1.0), omega_max=np.full(2, 1.0), sensing_radius=np.full(2, 2.0),
              buffer=np.full(2, 0.15))
    w.velocities = np.array([[0.0, 0.0, 0.0], [0.1, 0.2, -0.3]])
    return w


def test_code_modulation_matches_the_literal_reading_where_radial_and_normal_oppose():
    world = _in_a_notch()
    ctrl = make_controller("vpfm", {"radial_basis": True, "no_tail_effect": True,
                                    "neighbor_velocity": "public_code", "combine": "angle",
                                    "repulsion": False})
    ctrl.reset(world, np.random.default_rng(0))
    prox = sense(world)
    rows = prox.robot == 0
    radial = prox.points[prox.point[rows]] - world.poses[1, :2]
    assert (np.sum(radial * prox.normal[rows], axis=1) < 0).any()  # r . n < 0 at some point
    xdot, _, _ = point_velocities(world, prox, ctrl.attractors, ctrl.switches)
    ref = code_modulation_reference(world, prox, np.inf)
    np.testing.assert_allclose(xdot, ref, atol=1e-10)

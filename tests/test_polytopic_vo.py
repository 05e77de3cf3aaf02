"""Polytopic VO (Huang et al., RA-L 2023): the VO against swept shapes in shapely, the velocity
choice against a brute-force reading of the rule, and closed-loop sanity episodes."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from coord.controllers import make_controller
from coord.controllers.vo_geometry import pair_vo
from coord.errors import CoordError
from coord.sim.geometry import Polygon, rectangle, regular_polygon, transform
from coord.sim.loop import simulate
from coord.sim.world import World

H, M = 2.0, 0.15  # horizon [s], margin [m]
L_SHAPE = Polygon.from_vertices([[0, 0], [0.6, 0], [0.6, 0.2], [0.2, 0.2], [0.2, 0.5], [0, 0.5]])


def _posed(poly: Polygon, pose) -> np.ndarray:
    return transform(poly.vertices, np.asarray(pose, float))


def _swept_min_distance(va, vb, w, horizon, steps=200):
    """min over t in [0, horizon] (fine steps) of the distance from A + w t to B (shapely)."""
    ts = np.linspace(0.0, horizon, steps + 1)
    coords = va[None, None] + w[:, None, None, :] * ts[None, :, None, None]
    moved = shapely.polygons(coords.reshape(-1, len(va), 2))
    d = shapely.distance(moved, shapely.Polygon(vb)).reshape(len(w), len(ts))
    return d.min(axis=1)


PAIRS = {  # A at the origin; B around it. "behind" straddles the +-pi cut of atan2.
    "pentagon-triangle": (regular_polygon(5, 0.4), [0, 0, 0.2], regular_polygon(3, 0.5), [1.2, 0.5, 1.0]),
    "behind": (rectangle(0.6, 0.3), [0, 0, 0.3], regular_polygon(6, 0.4), [-1.3, -0.05, 0.1]),
    "very close": (rectangle(1.0, 0.4), [0, 0, 0], rectangle(0.4, 1.0), [0.7 + 0.17, 0.1, 0]),
    "large apart": (regular_polygon(7, 0.9), [0, 0, 0.4], regular_polygon(4, 0.9), [0.3, -2.6, 0.7]),
}


@pytest.mark.parametrize("name", list(PAIRS))
def test_vo_is_exactly_the_set_of_relative_velocities_colliding_within_the_horizon(name):
    pa, qa, pb, qb = PAIRS[name]
    va, vb = _posed(pa, qa), _posed(pb, qb)
    assert shapely.Polygon(va).distance(shapely.Polygon(vb)) > M  # apart: a proper cone
    rng = np.random.default_rng(7)
    w = rng.uniform(-2.0, 2.0, (1000, 2))
    inside, times, cone = pair_vo(va, vb, w, H, M)
    dmin = _swept_min_distance(va, vb, w, H)
    oracle = dmin <= M
    assert 0.05 < oracle.mean() < 0.95  # the sample sees both sides
    off = inside != oracle
    # disagreement only in a thin band at the boundary (tangent rays, reach exactly H)
    assert off.mean() < 0.01 and np.all(np.abs(dmin[off] - M) < 0.01)
    np.testing.assert_array_equal(inside, times <= H)
    # at the collision time, A is exactly at the margin from B
    hit = np.flatnonzero(np.isfinite(times) & (times > 0))[:40]
    moved = shapely.polygons(va[None] + w[hit, None, :] * times[hit, None, None])
    np.testing.assert_allclose(shapely.distance(moved, shapely.Polygon(vb)), M, atol=1e-7)
    right, width = cone
    assert 0 < width < np.pi
    # everything outside the cone is free whatever the horizon
    rel = np.mod(np.arctan2(w[:, 1], w[:, 0]) - right, 2 * np.pi)
    assert not np.any(np.isfinite(times[rel > width + 1e-9]))


def test_cone_across_the_atan2_cut_and_nearly_pi_wide_when_close():
    pa, qa, pb, qb = PAIRS["behind"]
    va, vb = _posed(pa, qa), _posed(pb, qb)
    raw = np.arctan2(*(vb[None, :, ::-1] - va[:, None, ::-1]).reshape(-1, 2).T)
    assert raw.max() - raw.min() > np.pi  # the naive extreme angles wrap around
    right, width = pair_vo(va, vb, np.zeros((1, 2)), H, M)[2]
    assert np.mod(np.pi - right, 2 * np.pi) < width < np.pi / 2  # contains pi, narrow
    pa, qa, pb, qb = PAIRS["very close"]
    assert 0.8 * np.pi < pair_vo(_posed(pa, qa), _posed(pb, qb), np.zeros((1, 2)), H, M)[2][1] < np.pi


@pytest.mark.parametrize("gap", [0.05, -0.02])  # within the margin; overlapping
def test_within_the_margin_the_cone_is_the_approaching_half_plane(gap):
    va = _posed(rectangle(0.4, 0.4), [0, 0, 0])
    vb = _posed(regular_polygon(3, 0.3, np.pi), [0.2 + 0.3 + gap, 0.1, 0])  # vertex toward A
    w = np.random.default_rng(3).uniform(-1, 1, (400, 2))
    inside, times, cone = pair_vo(va, vb, w, H, M)
    assert cone is None
    if gap > 0:  # approaching (first-order distance decrease) is exactly what is blocked
        d0 = shapely.Polygon(va).distance(shapely.Polygon(vb))
        dd = _swept_min_distance(va, vb, w, 1e-4, steps=1) - d0
        sure = np.abs(dd) > 1e-7
        np.testing.assert_array_equal(inside[sure], (dd < 0)[sure])
    else:
        toward = w @ (vb.mean(0) - va.mean(0)) > 0  # overlapping: toward B's vertex centroid
        np.testing.assert_array_equal(inside, toward)
        assert np.all(times[inside] == 0) and np.all(np.isinf(times[~inside]))


def _world(polygons, poses, targets, velocities=None, v_max=0.5, r_sen=3.0):
    n = len(polygons)
    radius = np.array([p.circumradius for p in polygons])
    return World(polygons=polygons, poses=np.array(poses, float), targets=np.array(targets, float),
                 v_max=np.full(n, v_max), omega_max=v_max / radius,
                 sensing_radius=np.full(n, r_sen), buffer=np.full(n, 0.1),
                 velocities=None if velocities is None else np.array(velocities, float))


def test_single_robot_goes_straight_to_its_target():
    world = _world([regular_polygon(5, 0.3)], [[-1, 0.5, 0.0]], [[2.0, -1.0, 1.0]])
    ctrl = make_controller("polytopic_vo")
    ctrl.reset(world, np.random.default_rng(0))
    ep = simulate(world, ctrl, 0.1, 400, keep_trajectory=True)
    assert ep.record["outcome"] == "converged"
    assert ep.record["dist_ratio"] <= 1.0 + 1e-12  # no detour (it stops within tol_pos)
    xy = ep.trajectory[:, 0, :2] - [-1, 0.5]
    u = np.array([3.0, -1.5]) / np.hypot(3.0, -1.5)
    assert np.abs(xy[:, 0] * u[1] - xy[:, 1] * u[0]).max() < 1e-9  # on the line


@pytest.mark.parametrize("apex", ["vo", "rvo", "hrvo"])
def test_head_on_small_robots_pass_without_collision(apex):
    sq = rectangle(0.2, 0.2)
    world = _world([sq, sq], [[-2, 0, 0], [2, 0, 0]], [[2, 0, 0], [-2, 0, 0]])
    ctrl = make_controller("polytopic_vo", {"apex": apex})
    ctrl.reset(world, np.random.default_rng(0))
    ep = simulate(world, ctrl, 0.1, 600)
    assert ep.record["outcome"] == "converged"
    assert ep.record["min_clearance_m"] > 0.1


def _brute_force_choice(world, apex, box=0.5, step=0.05, weight=10.0):
    """The rule written out for robot 0 against robot 1: grid + clipped v_des, nearest free, else
    least penalty, from pair_vo's membership and collision times."""
    va, vb = world.velocities[0, :2], world.velocities[1, :2]
    err = world.targets[0, :2] - world.poses[0, :2]
    vdes = err * min(1.0, world.v_max[0] / np.hypot(*err))
    kmax = round(box / step)
    k = np.arange(-kmax, kmax + 1) * step
    grid = va + np.stack(np.meshgrid(k, k, indexing="ij"), -1).reshape(-1, 2)
    cand = np.vstack([np.clip(vdes, va - box, va + box), grid])
    cand = cand[np.hypot(*cand.T) <= world.v_max[0] * (1 + 1e-9)]
    p, s = (vb, 1.0) if apex == "vo" else ((va + vb) / 2, 2.0)
    polys = [_posed(world.polygons[i], world.poses[i]) for i in range(2)]
    blocked, times, _ = pair_vo(*polys, s * (cand - p), 10.0, M)
    d = cand - vdes
    cost = np.hypot(*d.T) + 1e-9 * (vdes[0] * d[:, 1] - vdes[1] * d[:, 0])  # ties: to the right
    if not blocked.all():
        return cand[~blocked][np.argmin(cost[~blocked])], vdes, False
    return cand[np.argmin(weight / times + cost)], vdes, True


@pytest.mark.parametrize("apex", ["vo", "rvo"])
@pytest.mark.parametrize("boxed_in", [False, True])
def test_chooses_the_free_candidate_nearest_the_desired_velocity(apex, boxed_in):
    a, b = regular_polygon(4, 0.3), regular_polygon(6, 0.35)
    gap = 0.1 if boxed_in else 0.9  # 0.1: within the margin, every candidate approaches
    world = _world([a, b], [[0, 0, 0.1], [0.3 + 0.35 + gap, 0.05, 0.4]], [[3, 0.2, 0], [-3, 0, 0]],
                   velocities=[[0.45, 0.0, 0.0], [-0.3, 0.05, 0.0]])
    overrides = {"apex": apex, "static_neighbor_vo": False}
    if boxed_in:  # a +-0.1 m/s box: every candidate is in the VO
        overrides["accel_max"] = 1.0
    ctrl = make_controller("polytopic_vo", overrides)
    ctrl.reset(world, np.random.default_rng(0))
    cmd = ctrl.command(world, 0.0)
    want, vdes, penalized = _brute_force_choice(world, apex, box=0.1 if boxed_in else 0.5)
    assert penalized == boxed_in and (cmd.info.fallbacks > 0) == boxed_in
    np.testing.assert_allclose(cmd.velocities[0, :2], want, atol=1e-12)
    assert np.hypot(*(cmd.velocities[0, :2] - vdes)) > 0.05  # v_des itself was in the VO


def test_desired_velocity_and_heading_without_neighbours():
    world = _world([rectangle(0.4, 0.2)], [[0, 0, 0]], [[0.2, 0.1, 2.0]], v_max=1.0)
    ctrl = make_controller("polytopic_vo", {"gain": 2.0, "omega_gain": 0.5})
    ctrl.reset(world, np.random.default_rng(0))
    v = ctrl.command(world, 0.0).velocities[0]
    np.testing.assert_allclose(v, [0.4, 0.2, min(1.0, world.omega_max[0])], atol=1e-12)


def test_rotation_sweep_adds_both_rotation_sweeps_to_the_margin():
    tri = regular_polygon(3, 0.5)
    world = _world([tri, tri], [[0, 0, 0], [1.3, 0.1, 0]], [[3, 0, 2.0], [-3, 0, -2.0]],
                   velocities=[[0.2, 0, 0], [-0.1, 0, 0.3]])
    omega = np.minimum(2.0, world.omega_max)  # both turn at omega_gain * 2 rad, clipped
    sweep = 0.5 * 0.1 * omega[0] + 0.5 * 0.1 * 0.3  # r |omega| dt, dt = 0.1 s
    runs = [({"rotation_sweep": True}), ({"safe_margin_m": M + sweep}), ({})]
    got = []
    for overrides in runs:
        ctrl = make_controller("polytopic_vo", overrides)
        ctrl.reset(world, np.random.default_rng(0))
        got.append(ctrl.command(world, 0.0).velocities[0])
    np.testing.assert_allclose(got[0], got[1], atol=1e-12)
    assert np.abs(got[0] - got[2]).max() > 1e-3


@pytest.mark.parametrize("overrides", [
    {"horizon_s": 0.0}, {"safe_margin_m": -0.1}, {"grid_step": 0}, {"accel_max": -1.0},
    {"gain": 0.0}, {"penalty_weight": -1.0}, {"apex": "orca"}, {"horizon": 2.0},
    {"rotation_sweep": "yes"},
])
def test_config_errors_raise_coord_error(overrides):
    with pytest.raises(CoordError):
        make_controller("polytopic_vo", overrides)


def test_non_convex_shapes_use_their_hull():
    va, vb = _posed(L_SHAPE, [0, 0, 0]), _posed(L_SHAPE, [1.2, 0.9, np.pi])
    w = np.random.default_rng(5).uniform(-1, 1, (300, 2))
    inside, _, _ = pair_vo(va, vb, w, H, M)
    hull = [np.asarray(shapely.Polygon(v).convex_hull.exterior.coords)[:-1] for v in (va, vb)]
    np.testing.assert_array_equal(inside, pair_vo(*hull, w, H, M)[0])
    assert np.all(inside[_swept_min_distance(va, vb, w, H) <= M - 0.01])  # conservative

"""Polytopic-VO's choice against a brute-force planner written from the definitions: the
candidate grid about v_A, the VO / RVO / HRVO apex, membership as "the ray w t, 0 <= t <= H,
comes within the margin of B (+) (-A)" (shapely distance), the free candidate nearest v_des."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from coord.controllers import make_controller
from coord.sim.geometry import regular_polygon, transform
from coord.sim.world import World

MARGIN, STEP, BOX = 0.15, 0.05, 0.5  # margin, grid step, accel 5 m/s^2 * dt 0.1 s


def _legs(md: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit right and left legs of the cone of MD (+) disc(MARGIN) seen from the origin."""
    c = md.mean(0)
    ref = math.atan2(c[1], c[0])
    rel = [(math.atan2(p[1], p[0]) - ref + math.pi) % (2 * math.pi) - math.pi for p in md]
    wid = [math.asin(min(1.0, MARGIN / np.hypot(*p))) for p in md]
    lo = min(r - w for r, w in zip(rel, wid)) + ref
    hi = max(r + w for r, w in zip(rel, wid)) + ref
    return np.array([math.cos(lo), math.sin(lo)]), np.array([math.cos(hi), math.sin(hi)])


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _apex(apex: str, va: np.ndarray, vb: np.ndarray, md: np.ndarray):
    """(p, s): w = s (v - p)."""
    if apex == "vo":
        return vb, 1.0
    mid = 0.5 * (va + vb)
    if apex == "rvo":
        return mid, 2.0
    right, left = _legs(md)
    if _cross(right + left, va - mid) <= 0:  # v_A right of the centre line: RVO's right leg
        d_rvo, d_vo = right, left           # meets VO's left leg
    else:
        d_rvo, d_vo = left, right
    # mid + a d_rvo = vb + b d_vo
    a = _cross(vb - mid, d_vo) / _cross(d_rvo, d_vo)
    return mid + a * d_rvo, 1.0


def _brute_choice(apex: str, shape_a, shape_b, va, vb, vdes, vmax, horizon):
    md = np.array([b - a for a in shape_a for b in shape_b])
    md_poly = shapely.MultiPoint(md).convex_hull
    p, s = _apex(apex, va, vb, md)
    k = int(BOX / STEP + 1e-9)
    grid = [va + STEP * np.array([i, j]) for i in range(-k, k + 1) for j in range(-k, k + 1)]
    cands = [np.clip(vdes, va - BOX, va + BOX), *grid]
    best, best_cost, clearance = None, np.inf, None
    for v in cands:
        if np.hypot(*v) > vmax * (1 + 1e-9):
            continue
        d = v - vdes
        cost = np.hypot(*d) + 1e-9 * _cross(vdes, d)
        if cost >= best_cost:
            continue
        w = s * (v - p)
        gap = shapely.LineString([(0, 0), tuple(w * horizon)]).distance(md_poly)
        if gap > MARGIN:
            best, best_cost, clearance = v, cost, gap
    return best, clearance


@pytest.mark.parametrize("horizon", [10.0, 1.0])  # 1 s: the truncation (and RVO's 2) matter
@pytest.mark.parametrize("apex", ["vo", "rvo", "hrvo"])
@pytest.mark.parametrize("case", range(3))
def test_polytopic_vo_picks_the_brute_force_velocity(apex, case, horizon):
    rng = np.random.default_rng(case)
    polys = [regular_polygon(4, 0.25), regular_polygon(3 + case, 0.3)]
    poses = np.array([[0.0, 0.0, rng.uniform(-1, 1)],
                      [1.6, rng.uniform(-0.4, 0.4), rng.uniform(-1, 1)]])
    targets = np.array([[4.0, 0.2, poses[0, 2]], [-3.0, 0.0, poses[1, 2]]])
    world = World(polygons=polys, poses=poses, targets=targets, v_max=np.full(2, 1.0),
                  omega_max=np.full(2, 1.0), sensing_radius=np.full(2, 2.0),
                  buffer=np.full(2, 0.15))
    world.velocities[:] = [[0.5, 0.05 * case, 0.0], [-0.4, 0.1, 0.0]]
    world.dt = 0.1
    ctrl = make_controller("polytopic_vo", {"apex": apex, "horizon_s": horizon})
    ctrl.reset(world, np.random.default_rng(0))
    world.velocities[:] = [[0.5, 0.05 * case, 0.0], [-0.4, 0.1, 0.0]]
    cmd = ctrl.command(world, 0.0)
    shape_a = transform(polys[0].vertices, poses[0])
    shape_b = transform(polys[1].vertices, poses[1])
    vdes = np.clip(targets[0, :2] - poses[0, :2], -np.inf, np.inf)
    vdes = vdes * min(1.0, 1.0 / np.hypot(*vdes))
    best, clearance = _brute_choice(apex, shape_a, shape_b, world.velocities[0, :2],
                                    world.velocities[1, :2], vdes, 1.0, horizon)
    assert best is not None and clearance > MARGIN + 1e-6  # not on a cone's boundary
    assert cmd.info.fallbacks == 0
    np.testing.assert_allclose(cmd.velocities[0, :2], best, atol=1e-9)
    if case == 0 and horizon > 1:  # the neighbour blocks the straight way: the choice is not v_des
        assert np.hypot(*(best - vdes)) > 0.05

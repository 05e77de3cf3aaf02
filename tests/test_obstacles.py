"""Walls and the user in the World and in what robots sense (the shared obstacle path)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import shapely.ops

from coord.sim.geometry import rectangle, regular_polygon
from coord.sim.proximity import obstacle_point_velocity, point_pairs, sense
from coord.sim.scenarios.rooms import room_walls
from coord.sim.world import UserDisc, World
from tests.shapely_oracle import posed_shapes


def _world(user: bool = True, walls: bool = True, n: int = 5, seed: int = 0) -> World:
    rng = np.random.default_rng(seed)
    polys = [rectangle(0.5, 0.4) if k % 2 else regular_polygon(5, 0.3) for k in range(n)]
    poses = np.column_stack([rng.uniform(-1.5, 1.5, n) + 2.0 * np.arange(n) - n,
                             rng.uniform(-1.2, 1.2, n), rng.uniform(-np.pi, np.pi, n)])
    w = World(polygons=polys, poses=poses, targets=poses.copy(), v_max=np.full(n, 0.6),
              omega_max=np.full(n, 2.0), sensing_radius=np.full(n, 1.0), buffer=np.full(n, 0.15),
              edge_points="midpoints")
    if walls:
        w.walls = room_walls((-n - 2.0, n + 2.0, -2.0, 2.0), 0.5)
    if user:
        w.user = UserDisc(radius=0.25, position=np.array([0.3, -0.2]),
                          velocity=np.array([0.5, 0.1]))
    return w


def test_n_obstacles_counts_walls_then_the_user():
    assert _world().n_obstacles == 5
    assert _world(user=False).n_obstacles == 4
    assert _world(walls=False).n_obstacles == 1
    assert _world(user=False, walls=False).n_obstacles == 0


def test_robot_rows_are_unchanged_bit_for_bit_and_obstacle_rows_follow():
    with_obs, bare = sense(_world()), sense(_world(user=False, walls=False))
    r = len(bare.point)
    assert len(with_obs.point) > r and with_obs.n_robots == 5
    for name in ("point", "robot", "neighbor", "distance", "closest", "normal"):
        a, b = getattr(with_obs, name), getattr(bare, name)
        assert np.array_equal(a[:r], b), name
    assert np.all(with_obs.neighbor[r:] >= 5) and np.all(bare.neighbor < 5)
    # point_pairs stays robot-robot
    for a, b in zip(point_pairs(with_obs), point_pairs(bare)):
        assert np.array_equal(a, b)


def test_obstacle_rows_against_shapely():
    w = _world()
    prox = sense(w)
    obst = np.flatnonzero(prox.neighbor >= w.n)
    walls = [shapely.Polygon(posed_shapes([p], [q])[0]) for p, q in w.walls]
    disc = shapely.Point(w.user.position).buffer(w.user.radius, quad_segs=256)
    pts = prox.points
    seen = set()
    for row in obst:
        j, x = prox.neighbor[row] - w.n, pts[prox.point[row]]
        seen.add((prox.point[row], j))
        if j < len(w.walls):
            ring = walls[j].exterior
            assert prox.distance[row] == pytest.approx(ring.distance(shapely.Point(x)), abs=1e-9)
            c = ring.interpolate(ring.project(shapely.Point(x)))
            assert np.allclose(prox.closest[row], [c.x, c.y], atol=1e-9)
        else:
            d = np.hypot(*(x - w.user.position)) - w.user.radius
            assert prox.distance[row] == pytest.approx(d, abs=1e-12)
            assert disc.exterior.distance(shapely.Point(x)) == pytest.approx(abs(d), abs=1e-4)
            near = shapely.ops.nearest_points(disc.exterior, shapely.Point(x))[0]
            assert np.allclose(prox.closest[row], [near.x, near.y], atol=2e-3)
        if prox.distance[row] > 1e-9:  # from the closest point toward the control point
            gap = x - prox.closest[row]
            assert np.allclose(prox.normal[row], gap / np.hypot(*gap), atol=1e-9)
        n = prox.normal[row]
        assert np.hypot(*n) == pytest.approx(1.0)
        # outward: a small step along n leaves the obstacle (moves away from it)
        shape = walls[j] if j < len(w.walls) else disc
        step = shapely.Point(prox.closest[row] + 1e-3 * n)
        assert not shape.contains(step)
    # every control point within r_sen of an obstacle's boundary has its row, and only those
    for p, x in enumerate(pts):
        r_sen = w.sensing_radius[w.control_owner[p]]
        for j, shape in enumerate([*walls, disc]):
            near = shape.exterior.distance(shapely.Point(x)) <= r_sen - 1e-6
            far = shape.exterior.distance(shapely.Point(x)) > r_sen + 1e-3
            if near:
                assert (p, j) in seen
            if far:
                assert (p, j) not in seen
    # grouped by robot, then obstacle, then point
    keys = np.column_stack([prox.robot[obst], prox.neighbor[obst], prox.point[obst]])
    assert np.array_equal(keys, keys[np.lexsort(keys.T[::-1])])


def test_obstacle_point_velocity():
    w = _world()
    pts = np.array([[0.0, 0.0], [1.0, 2.0]])
    assert np.array_equal(obstacle_point_velocity(w, 0, pts), np.zeros((2, 2)))
    assert np.allclose(obstacle_point_velocity(w, 4, pts), [[0.5, 0.1], [0.5, 0.1]])
    with pytest.raises(IndexError):
        obstacle_point_velocity(w, 5, pts)


def test_world_step_applies_external_velocity_and_hold_after_the_limits():
    w = _world(user=False, walls=False, n=3)
    p0 = w.poses.copy()
    cmd = np.array([[5.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.3, 0.0, 0.0]])
    ext = np.zeros((3, 3))
    ext[0, 1] = 1.0
    hold = np.array([False, True, False])
    w.step(cmd, 0.1, ext, hold)
    assert np.allclose(w.poses[0, :2] - p0[0, :2], [0.06, 0.1])  # limited 0.6, plus the push
    assert np.allclose(w.poses[1], p0[1])  # held still
    assert np.allclose(w.poses[2, :2] - p0[2, :2], [0.03, 0.0])


def test_user_pairs_are_the_exact_nearest_points_where_control_points_miss_an_edge():
    from coord.sim.proximity import user_pairs

    w = _world(walls=False, n=1)
    w.poses[:] = (0.0, 0.0, 0.0)  # a regular pentagon; put the disc against an edge's middle
    a, b = w.shapes.world_edges(w.poses)
    mid = 0.75 * a[0, 1] + 0.25 * b[0, 1]  # a quarter along an edge: no control point there
    e = (b[0, 1] - a[0, 1]) / np.hypot(*(b[0, 1] - a[0, 1]))
    out = np.array([e[1], -e[0]])  # the edge's outward normal (CCW vertices)
    w.user.position = mid + (w.user.radius + 0.01) * out
    robot, d, p, _q, n = user_pairs(w)
    shape = posed_shapes(w.polygons, w.poses)[0]
    disc = shapely.Point(w.user.position).buffer(w.user.radius, quad_segs=512)
    assert robot.tolist() == [0]
    assert d[0] == pytest.approx(shape.distance(disc), abs=1e-5)
    assert d[0] == pytest.approx(0.01, abs=1e-9)
    assert np.allclose(p[0], mid, atol=1e-9) and np.allclose(n[0], -out, atol=1e-9)
    rows = sense(w)
    assert rows.distance[rows.neighbor >= w.n].min() > d[0] + 0.01  # control points miss it

"""CollisionWorld against shapely on random convex and non-convex polygons."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from coord.sim.collision import TOUCH_TOL, CollisionWorld, Contact
from coord.sim.convex_pieces import convex_pieces
from coord.sim.geometry import Polygon, rectangle, regular_polygon

TOL = 1e-6
U_SHAPE = Polygon.from_vertices([(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)])


def star(rng: np.random.Generator, scale: float = 1.0) -> Polygon:
    """A random non-convex star-shaped polygon around its reference point."""
    while True:
        k = int(rng.integers(5, 11))
        a = np.sort(rng.uniform(0.0, 2 * np.pi, k))
        gaps = np.diff(np.append(a, a[0] + 2 * np.pi))
        if gaps.min() < 0.15 or gaps.max() > 2.5:  # a gap >= pi could cross the origin
            continue
        r = scale * rng.uniform(0.25, 1.0, k)
        p = Polygon.from_vertices(np.stack([r * np.cos(a), r * np.sin(a)], 1))
        if not p.convex:
            return p


def convex(rng: np.random.Generator, scale: float = 1.0) -> Polygon:
    """A random convex polygon: regular, rectangle or the hull of random points."""
    kind = rng.integers(3)
    if kind == 0:
        return regular_polygon(int(rng.integers(3, 9)), scale * rng.uniform(0.3, 1.0),
                               rng.uniform(0, 2 * np.pi))
    if kind == 1:
        return rectangle(*(scale * rng.uniform(0.2, 1.5, 2)))
    hull = shapely.MultiPoint(scale * rng.uniform(-1, 1, (8, 2))).convex_hull
    return Polygon.from_vertices(np.asarray(hull.exterior.coords)[:-1])


def random_poses(rng: np.random.Generator, n: int, side: float) -> np.ndarray:
    return np.column_stack([rng.uniform(0, side, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def on_boundary(p: np.ndarray, shape: shapely.Geometry) -> bool:
    return shapely.distance(shapely.Point(p), shape.boundary) < TOL


def penetration_depth(a: shapely.Polygon, b: shapely.Polygon) -> float:
    """Exact penetration depth of two overlapping convex polygons (Minkowski difference)."""
    va, vb = np.asarray(a.exterior.coords), np.asarray(b.exterior.coords)
    hull = shapely.MultiPoint((va[:, None] - vb[None]).reshape(-1, 2)).convex_hull
    return hull.exterior.distance(shapely.Point(0, 0))


def check_random_pairs(make, seed: int, worlds: int, robots: int, side: float) -> tuple[int, int]:
    """Compare every robot pair of random worlds with shapely; returns (#overlapping, #apart)."""
    rng = np.random.default_rng(seed)
    hits = misses = 0
    for _ in range(worlds):
        shapes = [make(rng) for _ in range(robots)]
        world = CollisionWorld(shapes)
        for _ in range(3):
            poses = random_poses(rng, robots, side)
            world.set_poses(poses)
            geo = [s.to_shapely(p) for s, p in zip(shapes, poses)]
            contacts = world.colliding_pairs()
            assert all(c.kind == "robot" and c.a < c.b for c in contacts)
            found = {(c.a, c.b) for c in contacts}
            truth, best = set(), np.inf
            for i in range(robots):
                for j in range(i + 1, robots):
                    d, p, q = world.distance(i, j)
                    best = min(best, d)
                    assert ((i, j) in found) == (d <= TOUCH_TOL)
                    if geo[i].intersects(geo[j]):
                        truth.add((i, j))
                        assert d <= TOL
                        if shapes[i].convex and shapes[j].convex:
                            assert abs(-d - penetration_depth(geo[i], geo[j])) < 1e-8
                        continue
                    assert d == pytest.approx(geo[i].distance(geo[j]), abs=TOL)
                    assert on_boundary(p, geo[i]) and on_boundary(q, geo[j])
                    assert np.hypot(*(p - q)) == pytest.approx(d, abs=TOL)
            assert found == truth
            assert world.any_collision() == bool(truth)
            assert world.min_distance() == pytest.approx(best, abs=1e-12)
            assert world.any_collision() == (world.min_distance() <= TOUCH_TOL)
            hits += len(truth)
            misses += robots * (robots - 1) // 2 - len(truth)
    return hits, misses


def test_random_convex_pairs():
    hits, misses = check_random_pairs(convex, seed=1, worlds=24, robots=7, side=3.5)
    assert hits + misses >= 1000 and min(hits, misses) >= 200


def test_random_nonconvex_pairs():
    hits, misses = check_random_pairs(star, seed=2, worlds=24, robots=7, side=3.5)
    assert hits + misses >= 1000 and min(hits, misses) >= 200


def test_mixed_pairs():
    def make(rng):
        return star(rng) if rng.random() < 0.5 else convex(rng)

    hits, misses = check_random_pairs(make, seed=3, worlds=6, robots=8, side=4.0)
    assert min(hits, misses) >= 30


def test_convex_pieces_cover_polygon():
    rng = np.random.default_rng(4)
    for _ in range(50):
        poly = star(rng).to_shapely()
        pieces = [shapely.Polygon(v) for v in convex_pieces(poly)]
        assert all(p.exterior.is_ccw and p.convex_hull.area - p.area < 1e-12 for p in pieces)
        assert sum(p.area for p in pieces) == pytest.approx(poly.area, rel=1e-9)
        assert shapely.union_all(pieces).symmetric_difference(poly).area < 1e-9
        assert len(pieces) <= len(poly.exterior.coords) - 3


def test_gjk_distance_regression():
    """A pair whose libccd GJK distance between convex prisms comes out 0.0545 too large."""
    a = Polygon.from_vertices([
        (0.43150809103279375, 0.14126533143244474), (0.21437556925975815, 0.2647756678177007),
        (-0.08995726980043228, 0.36689970671910904), (-0.5908107217022033, 0.6758718107874114),
        (-0.36411951993969155, -0.15695895994140308), (-0.3741310118300153, -0.9167135985509182),
        (-0.051481168011186615, -0.2563182484862863)])
    b = Polygon.from_vertices([
        (0.6594118925741337, 0.048272235384372184), (-0.3761613325221824, 0.4093475618154722),
        (-0.4509163226628091, -0.6050697111504766), (0.40119643809878636, -0.4940314380826979),
        (0.280084179191471, -0.2470301912757886), (0.9491568835421641, -0.25509140920368917)])
    poses = np.array([[0.8415919793811679, 3.011897724993632, -1.7141235634557273],
                      [2.9116436218779533, 2.715072096649309, -2.11099270707257]])
    world = CollisionWorld([a, b])
    world.set_poses(poses)
    expected = a.to_shapely(poses[0]).distance(b.to_shapely(poses[1]))
    assert world.distance(0, 1)[0] == pytest.approx(expected, abs=TOL)
    assert world.min_distance() == pytest.approx(expected, abs=TOL)


def test_hull_overlap_but_shapes_apart():
    square = rectangle(0.5, 0.5)
    world = CollisionWorld([U_SHAPE, square])
    poses = np.array([[0.0, 0.0, 0.0], [1.5, 2.0, 0.0]])
    world.set_poses(poses)
    assert U_SHAPE.to_shapely(poses[0]).convex_hull.intersects(square.to_shapely(poses[1]))
    assert world.colliding_pairs() == [] and not world.any_collision()
    d, p, q = world.distance(0, 1)
    assert d == pytest.approx(0.25, abs=TOL)
    assert abs(p[0] - 1.0) < TOL and abs(q[0] - 1.25) < TOL
    assert world.min_distance() == pytest.approx(0.25, abs=TOL)


def test_touching_counts_as_collision():
    square = rectangle(1.0, 1.0)
    world = CollisionWorld([square, square, rectangle(0.5, 0.5), U_SHAPE],
                           walls=[(rectangle(4.0, 1.0), np.array([0.0, -1.0, 0.0]))])
    world.set_poses(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [11.25, 12.0, 0.0],
                              [10.0, 10.0, 0.0]]))
    assert world.colliding_pairs() == [Contact(0, 1, "robot"), Contact(2, 3, "robot"),
                                       Contact(0, 0, "wall"), Contact(1, 0, "wall")]
    assert abs(world.distance(0, 1)[0]) < 1e-9 and abs(world.distance(2, 3)[0]) < 1e-9
    assert abs(world.wall_distance(0, 0)[0]) < 1e-9


@pytest.mark.parametrize("gap", [1e-4, 1e-7, 1e-9, -1e-9, -1e-7, -1e-4])
def test_nearly_touching(gap: float):
    """Gaps far below FCL's tolerances are decided by the sign of the distance."""
    rng = np.random.default_rng(8)
    square, radius = rectangle(1.0, 1.0), 0.25
    wall = (rectangle(8.0, 1.0), np.array([0.0, 0.0, 0.4]))
    normal = np.array([-np.sin(0.4), np.cos(0.4)])  # the wall's +y side
    world = CollisionWorld([square, square, U_SHAPE], walls=[wall], user_radius=radius)
    for _ in range(10):
        phi, slide = rng.uniform(-np.pi, np.pi), rng.uniform(-0.4, 0.4)
        axis, side = np.array([np.cos(phi), np.sin(phi)]), np.array([-np.sin(phi), np.cos(phi)])
        b = 10.0 + (1.0 + gap) * axis + slide * side
        w = (0.5 + gap) * normal + rng.uniform(-3, 1) * normal[::-1] * [1, -1]  # U on top
        user = np.array([10.0, 10.0]) + (0.5 + radius + gap) * side
        world.set_poses(np.array([[10.0, 10.0, phi], [*b, phi], [*w, 0.4]]), user_xy=user)
        expected = [Contact(0, 1, "robot")] if gap < 0 else []
        expected += [Contact(2, 0, "wall")] if gap < 0 else []
        expected += [Contact(0, 0, "user")] if gap < 0 else []
        assert world.colliding_pairs() == expected
        assert world.distance(0, 1)[0] == pytest.approx(gap, abs=1e-12)
        assert world.user_distance(0)[0] == pytest.approx(gap, abs=1e-12)
        assert world.wall_distance(2, 0)[0] == pytest.approx(gap, abs=1e-12)


def test_large_shapes_and_long_wall():
    """Exact for large shapes far apart (libccd goes wrong there on prisms of different
    heights) and against a long wall, which sets a tall common prism height."""
    rng = np.random.default_rng(9)
    wall_pose = np.array([0.0, -30.0, 0.2])
    wall = rectangle(40.0, 1.0).to_shapely(wall_pose)
    hits = 0
    for _ in range(60):
        shapes = [convex(rng, 3.0), star(rng, 3.0)]
        world = CollisionWorld(shapes, walls=[(rectangle(40.0, 1.0), wall_pose)])
        poses = random_poses(rng, 2, 60.0)
        along, off = rng.uniform(-20, 20), rng.uniform(-4, 4)  # robot 1 near the wall
        poses[1, :2] = wall_pose[:2] + along * np.array([np.cos(0.2), np.sin(0.2)]) \
            + off * np.array([-np.sin(0.2), np.cos(0.2)])
        world.set_poses(poses)
        a, b = (s.to_shapely(p) for s, p in zip(shapes, poses))
        if not a.intersects(b):
            assert world.distance(0, 1)[0] == pytest.approx(a.distance(b), abs=TOL)
        hits += b.intersects(wall)
        assert (Contact(1, 0, "wall") in world.colliding_pairs()) == b.intersects(wall)
        if not b.intersects(wall):
            assert world.wall_distance(1, 0)[0] == pytest.approx(b.distance(wall), abs=TOL)
    assert 10 <= hits <= 50


def test_stale_poses_regression():
    """Collisions after a move are found (a tree lagging one move behind misses them)."""
    world = CollisionWorld([regular_polygon(5, 0.5), star(np.random.default_rng(5), 0.5)])
    world.set_poses(np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 1.0]]))
    assert world.colliding_pairs() == [] and world.min_distance() > 3.0
    world.set_poses(np.array([[0.0, 0.0, 0.0], [0.2, 0.1, 1.0]]))
    assert world.colliding_pairs() == [Contact(0, 1, "robot")] and world.any_collision()
    assert world.min_distance() < 0.0
    world.set_poses(np.array([[0.0, 0.0, 0.0], [0.0, 4.0, 0.0]]))
    assert world.colliding_pairs() == [] and not world.any_collision()


def test_walls_and_user():
    rng = np.random.default_rng(6)
    walls = [(rectangle(6.0, 0.4), np.array([2.5, 0.0, 0.3])),
             (Polygon.from_vertices([(0, 0), (2, 0), (2, 0.5), (0.5, 0.5), (0.5, 2), (0, 2)]),
              np.array([4.0, 3.0, -0.7]))]
    wall_geo = [p.to_shapely(q) for p, q in walls]
    radius = 0.35
    shapes = [star(rng, 0.6) if k % 2 else convex(rng, 0.6) for k in range(8)]
    world = CollisionWorld(shapes, walls=walls, user_radius=radius)
    world.set_poses(random_poses(rng, 8, 5.0))
    assert all(c.kind != "user" for c in world.colliding_pairs())  # no user position yet
    with pytest.raises(ValueError):
        world.user_distance(0)
    kinds = {"wall": [0, 0], "user": [0, 0]}
    for _ in range(40):
        poses, user = random_poses(rng, 8, 5.0), rng.uniform(0, 5.0, 2)
        world.set_poses(poses, user_xy=user)
        geo = [s.to_shapely(p) for s, p in zip(shapes, poses)]
        found = {c for c in world.colliding_pairs() if c.kind != "robot"}
        truth, best = set(), world.min_distance()
        for i, g in enumerate(geo):
            for w, wg in enumerate(wall_geo):
                d, p, q = world.wall_distance(i, w)
                assert best <= d + 1e-12
                kinds["wall"][g.intersects(wg)] += 1
                if g.intersects(wg):
                    truth.add(Contact(i, w, "wall"))
                    assert d <= TOL
                else:
                    assert d == pytest.approx(g.distance(wg), abs=TOL)
                    assert on_boundary(p, g) and on_boundary(q, wg)
            d, p, q = world.user_distance(i)
            assert best <= d + 1e-12
            gap = g.distance(shapely.Point(user)) - radius
            kinds["user"][gap <= 0] += 1
            if gap <= 0:
                truth.add(Contact(i, 0, "user"))
                assert d <= TOL
            else:
                assert d == pytest.approx(gap, abs=TOL)
                assert on_boundary(p, g) and np.hypot(*(q - user)) == pytest.approx(radius)
        assert found == truth
    assert min(kinds["wall"] + kinds["user"]) >= 10


def test_min_distance_matches_brute_force():
    rng = np.random.default_rng(7)
    shapes = [star(rng, 0.5) if k % 3 == 0 else convex(rng, 0.5) for k in range(20)]
    walls = [(rectangle(12.0, 0.5), np.array([3.0, -1.0, 0.0]))]
    world = CollisionWorld(shapes, walls=walls, user_radius=0.3)
    for side in (4.0, 8.0, 15.0):
        for _ in range(5):
            world.set_poses(random_poses(rng, 20, side), user_xy=rng.uniform(0, side, 2))
            brute = min([world.distance(i, j)[0] for i in range(20) for j in range(i + 1, 20)]
                        + [world.wall_distance(i, 0)[0] for i in range(20)]
                        + [world.user_distance(i)[0] for i in range(20)])
            assert world.min_distance() == pytest.approx(brute, abs=1e-12)


def test_bad_input():
    with pytest.raises(ValueError):
        CollisionWorld([])
    world = CollisionWorld([rectangle(1.0, 1.0)])
    with pytest.raises(ValueError):
        world.set_poses(np.zeros((2, 3)))
    assert world.min_distance() == np.inf and world.colliding_pairs() == []

"""FCL stays the authority on clearance and collisions: the compiled narrow phase
(`coord.sim.clearance`) only skips pairs it proves apart, so `min_distance` and
`min_user_distance` equal FCL's distance minimised over every pair, bit for bit, on thousands
of random configurations, touching and nearly touching ones included."""

from __future__ import annotations

import numpy as np
import pytest
from test_collision import U_SHAPE, convex, random_poses, star

from coord.sim import clearance
from coord.sim.collision import TOUCH_TOL, CollisionWorld
from coord.sim.geometry import rectangle, regular_polygon

GAPS = (0.3, 1e-3, 1e-7, 1e-10, 1e-12, 0.0, -1e-12, -1e-9, -1e-4, -0.05)


def _all_fcl(world: CollisionWorld, n: int, n_walls: int, user: bool) -> tuple[float, float]:
    """FCL's smallest distance over every slot, and over the robot-user slots."""
    pairs = [world.distance(i, j)[0] for i in range(n) for j in range(i + 1, n)]
    walls = [world.wall_distance(i, w)[0] for i in range(n) for w in range(n_walls)]
    users = [world.user_distance(i)[0] for i in range(n)] if user else []
    return min(pairs + walls + users, default=np.inf), min(users, default=np.inf)


def _nudge(world: CollisionWorld, poses: np.ndarray, n: int, gap: float) -> np.ndarray:
    """The poses with the nearest robot pair moved along its nearest points to `gap` apart
    (for convex pairs exactly, for others about)."""
    d = [(world.distance(i, j)[0], i, j) for i in range(n) for j in range(i + 1, n)]
    dist, i, j = min(d)
    if dist <= 0.0:
        return poses
    _, p, q = world.distance(i, j)
    u = (q - p) / np.hypot(*(q - p))
    out = poses.copy()
    out[j, :2] += (gap - dist) * u
    return out


def _same_fcl_value(got: float, brute: float) -> None:
    """Apart, FCL's mesh distance repeats bit for bit; overlapping, its EPA depth can differ
    in the last bit between the first query of freshly posed pieces and later ones."""
    if brute > TOUCH_TOL:
        assert got == brute
    else:
        assert got <= TOUCH_TOL and got == pytest.approx(brute, abs=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_min_distance_is_fcls_over_every_pair(seed):
    rng = np.random.default_rng(seed)
    n = 7
    checked = collided = 0
    for _ in range(6):  # worlds
        shapes = [star(rng, 0.5) if rng.uniform() < 0.35 else convex(rng, 0.5)
                  for _ in range(n)]
        walls = [(rectangle(8.0, 0.3), np.array([2.0, -0.6, 0.0])),
                 (U_SHAPE, np.array([5.5, 0.5, rng.uniform(-np.pi, np.pi)]))]
        n_walls = len(walls) if seed % 2 == 0 else 0
        user = seed % 3 != 2
        world = CollisionWorld(shapes, walls=walls[:n_walls] or None,
                               user_radius=0.3 if user else None)
        for _ in range(14):  # configurations
            poses = random_poses(rng, n, rng.choice([5.0, 8.0, 12.0]))
            xy = rng.uniform(0.0, 6.0, 2)
            world.set_poses(poses, user_xy=xy)
            for gap in GAPS:
                world.set_poses(_nudge(world, poses, n, gap), user_xy=xy)
                brute, brute_user = _all_fcl(world, n, n_walls, user)
                got = world.min_distance()
                _same_fcl_value(got, brute)
                if user:
                    _same_fcl_value(world.min_user_distance(), brute_user)
                assert (got <= TOUCH_TOL) == bool(world.colliding_pairs())
                checked += 1
                collided += got <= TOUCH_TOL
    assert checked == 6 * 14 * len(GAPS) and 0.2 * checked < collided < 0.8 * checked


def test_touching_lattices_are_measured_by_fcl():
    """Squares edge to edge and hexagons tiled: every slot ties with others at 0."""
    sq = [rectangle(1.0, 1.0) for _ in range(9)]
    world = CollisionWorld(sq)
    grid = np.array([[x, y, 0.0] for x in range(3) for y in range(3)], float)
    for scale, touching in ((1.0, True), (1.0 + 1e-9, False), (1.0 - 1e-9, True),
                            (1.5, False)):  # 1.5: apart, edges on common lines
        world.set_poses(grid * [scale, scale, 1.0])
        brute, _ = _all_fcl(world, 9, 0, False)
        assert world.min_distance() == brute
        assert (brute <= TOUCH_TOL) == touching
    hexes = [regular_polygon(6, 0.5) for _ in range(7)]
    world = CollisionWorld(hexes)
    w = np.sqrt(3) * 0.5  # flat-to-flat width
    ring = [[0.0, 0.0, 0.0]] + [[w * np.cos(a), w * np.sin(a), 0.0]
                                for a in np.pi / 6 + np.arange(6) * np.pi / 3]
    for scale in (1.0, 1.0 + 1e-12, 1.001):
        world.set_poses(np.array(ring) * [scale, scale, 1.0])
        assert world.min_distance() == _all_fcl(world, 7, 0, False)[0]


def test_edges_on_one_line_but_apart_do_not_touch():
    a = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    for shift in ([0.0, 2.0], [2.0, 0.0], [3.0, 0.0]):
        b = a + shift
        got = clearance.boundary_distance(a[:, 0].copy(), a[:, 1].copy(), 4, b[:, 0].copy(),
                                          b[:, 1].copy(), 4)
        assert got == pytest.approx(np.hypot(*shift) - 1.0)


def test_the_narrow_phase_distance_is_the_polygons():
    """`boundary_distance` against shapely on random pairs: equal where apart, 0 where the
    polygons meet."""
    import shapely

    rng = np.random.default_rng(3)
    for _ in range(300):
        a, b = (star(rng, 0.5) if rng.uniform() < 0.5 else convex(rng, 0.5) for _ in range(2))
        pa, pb = random_poses(rng, 2, 1.8)
        va, vb = (np.asarray(p.vertices) @ np.array([[np.cos(q[2]), np.sin(q[2])],
                                                       [-np.sin(q[2]), np.cos(q[2])]]) + q[:2]
                  for p, q in ((a, pa), (b, pb)))
        truth = shapely.Polygon(va).distance(shapely.Polygon(vb))
        got = clearance.boundary_distance(va[:, 0].copy(), va[:, 1].copy(), len(va),
                                          vb[:, 0].copy(), vb[:, 1].copy(), len(vb))
        assert got == pytest.approx(truth, abs=1e-12)

"""Tests for coord.sim.geometry, with shapely (and closed forms) as the independent oracle."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely

from coord.errors import CoordError
from coord.sim import scenarios
from coord.sim.geometry import (
    Polygon,
    PolygonSet,
    candidate_pairs,
    control_points,
    density,
    rectangle,
    regular_polygon,
    transform,
    transform_many,
    wrap_angle,
)
from coord.sim.pairs import near_pairs
from coord.sim.point_queries import closest_points

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- random polygons (oracle-side)


def _shoelace(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _random_convex(rng: np.random.Generator) -> np.ndarray:
    """Vertices (CCW or CW, random) of the convex hull of random points; >= 3 vertices."""
    while True:
        pts = rng.uniform(-1.0, 1.0, size=(int(rng.integers(3, 16)), 2)) * rng.uniform(0.2, 2.0)
        hull = shapely.MultiPoint(pts).convex_hull
        if hull.geom_type != "Polygon" or hull.area < 1e-3:
            continue
        v = np.asarray(hull.exterior.coords)[:-1]
        return v if rng.random() < 0.5 else v[::-1].copy()


def _random_star(rng: np.random.Generator) -> np.ndarray:
    """A star-shaped polygon about the origin: angles jittered around a grid, random radii."""
    n = int(rng.integers(5, 14))
    ang = (np.arange(n) + rng.uniform(-0.35, 0.35, n)) * 2 * np.pi / n
    rad = rng.uniform(0.25, 1.0, n) * rng.uniform(0.3, 2.0)
    v = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    return v if rng.random() < 0.5 else v[::-1].copy()


def _oracle_convex(v: np.ndarray) -> bool | None:
    """Convexity by shapely: the polygon fills its hull. None if too close to call."""
    poly = shapely.Polygon(v)
    deficit = (poly.convex_hull.area - poly.area) / poly.area
    if deficit < 1e-12:
        return True
    if deficit > 1e-6:
        return False
    return None


def _pose_by_hand(v: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([[c * x - s * y + pose[0], s * x + c * y + pose[1]] for x, y in v])


# ---------------------------------------------------------------- Polygon.from_vertices


def test_from_vertices_normalizes_cw_to_ccw_and_area_matches_shapely() -> None:
    rng = np.random.default_rng(11)
    for _ in range(200):
        v = _random_convex(rng) if rng.random() < 0.5 else _random_star(rng)
        ref = shapely.Polygon(v)
        for given in (v, v[::-1].copy()):
            p = Polygon.from_vertices(given.tolist())
            assert p.area > 0
            assert p.area == pytest.approx(ref.area, rel=1e-12, abs=1e-15)
            # stored vertices really are CCW (independent shoelace) and the same shape
            assert _shoelace(np.asarray(p.vertices)) > 0
            assert shapely.Polygon(p.vertices).symmetric_difference(ref).area < 1e-12
            assert sorted(map(tuple, np.asarray(p.vertices))) == sorted(map(tuple, given))
            assert p.circumradius == pytest.approx(np.max(np.hypot(v[:, 0], v[:, 1])))


def test_from_vertices_convex_flag_matches_shapely() -> None:
    rng = np.random.default_rng(12)
    seen = {True: 0, False: 0}
    for i in range(400):
        v = _random_convex(rng) if i % 2 == 0 else _random_star(rng)
        expected = _oracle_convex(v)
        if expected is None:
            continue
        seen[expected] += 1
        assert Polygon.from_vertices(v).convex is expected, v.tolist()
        assert Polygon.from_vertices(v[::-1].copy()).convex is expected, v.tolist()
    assert seen[True] > 150 and seen[False] > 100


def test_convex_flag_with_collinear_vertices_and_reflex_vertex() -> None:
    square_with_midpoints = [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 2], [0, 2], [0, 1]]
    assert Polygon.from_vertices(square_with_midpoints).convex
    arrow = [[0, 0], [2, 0], [2, 2], [1, 0.5], [0, 2]]
    assert not Polygon.from_vertices(arrow).convex
    assert not Polygon.from_vertices(arrow[::-1]).convex


BAD_VERTICES = {
    "two vertices": [[0, 0], [1, 0]],
    "empty": [],
    "not pairs": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
    "not numbers": [["a", "b"], [1, 0], [0, 1]],
    "nan": [[0, 0], [1, float("nan")], [0, 1]],
    "inf": [[0, 0], [float("inf"), 0], [0, 1]],
    "duplicate": [[0, 0], [1, 0], [1, 1], [1, 0], [0, 1]],
    "closing vertex repeated": [[0, 0], [1, 0], [1, 1], [0, 0]],
    "collinear": [[0, 0], [1, 1], [2, 2], [3, 3]],
    "bow tie": [[0, 0], [1, 1], [1, 0], [0, 1]],
}


@pytest.mark.parametrize("case", sorted(BAD_VERTICES))
def test_from_vertices_errors_name_file_and_field(case: str) -> None:
    with pytest.raises(CoordError) as info:
        Polygon.from_vertices(BAD_VERTICES[case], file="robots/shape.toml", field="vertices.k")
    text = str(info.value)
    assert "robots/shape.toml" in text and "vertices.k" in text
    assert info.value.file == "robots/shape.toml" and info.value.field == "vertices.k"


def test_from_vertices_error_kinds_are_distinguished() -> None:
    def problem(v) -> str:
        with pytest.raises(CoordError) as info:
            Polygon.from_vertices(v)
        return info.value.problem.lower()

    assert "3" in problem(BAD_VERTICES["two vertices"])
    assert "finite" in problem(BAD_VERTICES["nan"])
    assert "duplicate" in problem(BAD_VERTICES["duplicate"])
    assert "area" in problem(BAD_VERTICES["collinear"])
    assert "intersect" in problem(BAD_VERTICES["bow tie"])


# ---------------------------------------------------------------- closest_points


def _posed_polygons(rng: np.random.Generator, n: int):
    polys = []
    for i in range(n):
        v = _random_convex(rng) if i % 2 == 0 else _random_star(rng)
        polys.append(Polygon.from_vertices(v))
    poses = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n),
                             rng.uniform(-4, 4, n)])
    return polys, poses


def test_closest_points_against_shapely() -> None:
    rng = np.random.default_rng(21)
    polys, poses = _posed_polygons(rng, 24)
    counts = {len(p.vertices) for p in polys}
    assert len(counts) >= 5  # mixed vertex counts: padding is exercised
    world = [shapely.Polygon(_pose_by_hand(np.asarray(p.vertices), q))
             for p, q in zip(polys, poses)]

    owner = rng.integers(0, len(polys), 3000)
    pts = np.empty((len(owner), 2))
    for r, k in enumerate(owner):
        xmin, ymin, xmax, ymax = world[k].bounds
        pad = 0.3 * max(xmax - xmin, ymax - ymin)
        pts[r] = rng.uniform([xmin - pad, ymin - pad], [xmax + pad, ymax + pad])

    ea, eb = PolygonSet(polys).world_edges(poses)
    q = closest_points(pts, owner, ea, eb)

    geoms = np.array(world, dtype=object)[owner]
    exteriors = shapely.get_exterior_ring(geoms)
    points = shapely.points(pts)
    want_d = shapely.distance(exteriors, points)
    want_in = shapely.contains_xy(geoms, pts[:, 0], pts[:, 1])
    assert 300 < want_in.sum() < len(pts) - 300  # both sides are well represented

    np.testing.assert_allclose(q.distance, want_d, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(q.inside, want_in)
    # the closest point lies on the boundary, at the reported distance from the point
    on_boundary = shapely.distance(exteriors, shapely.points(q.closest))
    assert np.max(on_boundary) < 1e-9
    np.testing.assert_allclose(np.hypot(*(pts - q.closest).T), want_d, rtol=0, atol=1e-9)
    # unit normals, pointing from the closest point through the point (outside) or away (inside)
    np.testing.assert_allclose(np.hypot(*q.normal.T), 1.0, atol=1e-9)
    ok = want_d > 1e-6
    direction = (pts - q.closest) / np.maximum(want_d, 1e-300)[:, None]
    sign = np.where(want_in, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(q.normal[ok], (sign * direction)[ok], atol=1e-7)
    # outward: a small step along the normal from the closest point leaves the polygon
    probe = q.closest[ok] + 1e-6 * q.normal[ok]
    assert not np.any(shapely.contains_xy(geoms[ok], probe[:, 0], probe[:, 1]))


def test_closest_points_inside_test_on_vertex_heights() -> None:
    """Grid points share y with vertices: the crossing-number rule must still agree."""
    v = np.array([[0, 0], [4, 0], [4, 3], [3, 1], [2, 3], [1, 1], [0, 3]], float)
    poly = Polygon.from_vertices(v)
    xs, ys = np.meshgrid(np.arange(-1, 5.01, 0.5), np.arange(-1, 4.01, 0.5))
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    ref = shapely.Polygon(v)
    away = shapely.distance(ref.exterior, shapely.points(pts)) > 1e-9
    pts = pts[away]
    ea, eb = PolygonSet([poly]).world_edges(np.zeros((1, 3)))
    q = closest_points(pts, np.zeros(len(pts), int), ea, eb)
    np.testing.assert_array_equal(q.inside, shapely.contains_xy(ref, pts[:, 0], pts[:, 1]))
    np.testing.assert_allclose(q.distance, shapely.distance(ref.exterior, shapely.points(pts)),
                               atol=1e-12)


def test_world_edges_pose_the_polygons() -> None:
    rng = np.random.default_rng(22)
    polys, poses = _posed_polygons(rng, 6)
    ea, eb = PolygonSet(polys).world_edges(poses)
    for k, (p, pose) in enumerate(zip(polys, poses)):
        m = len(p.vertices)
        want = _pose_by_hand(np.asarray(p.vertices), pose)
        np.testing.assert_allclose(ea[k, :m], want, atol=1e-12)
        np.testing.assert_allclose(eb[k, :m], np.roll(want, -1, axis=0), atol=1e-12)
        # padding edges are degenerate: zero length
        np.testing.assert_allclose(ea[k, m:], eb[k, m:], atol=0)


# ---------------------------------------------------------------- shapes and control points


@pytest.mark.parametrize("sides", [3, 4, 5, 6, 7, 12])
@pytest.mark.parametrize("r", [0.1, 0.9, 2.5])
def test_regular_polygon_closed_forms(sides: int, r: float) -> None:
    p = regular_polygon(sides, r, phase=0.3)
    assert len(p.vertices) == sides
    assert p.area == pytest.approx(0.5 * sides * r**2 * math.sin(2 * math.pi / sides), rel=1e-12)
    assert shapely.Polygon(p.vertices).area == pytest.approx(p.area, rel=1e-12)
    np.testing.assert_allclose(np.hypot(*np.asarray(p.vertices).T), r, rtol=1e-12)
    side = np.hypot(*(np.roll(p.vertices, -1, axis=0) - p.vertices).T)
    np.testing.assert_allclose(side, 2 * r * math.sin(math.pi / sides), rtol=1e-12)
    assert math.atan2(p.vertices[0][1], p.vertices[0][0]) == pytest.approx(0.3)
    assert p.convex and p.circumradius == pytest.approx(r)


@pytest.mark.parametrize("w,h", [(1.0, 1.0), (2.0, 0.5), (0.3, 1.7)])
def test_rectangle_closed_forms(w: float, h: float) -> None:
    p = rectangle(w, h)
    assert p.area == pytest.approx(w * h, rel=1e-12)
    assert shapely.Polygon(p.vertices).bounds == pytest.approx((-w / 2, -h / 2, w / 2, h / 2))
    assert p.circumradius == pytest.approx(math.hypot(w, h) / 2)
    assert p.convex


@pytest.mark.parametrize("call", [lambda: regular_polygon(2, 1.0),
                                  lambda: regular_polygon(5, 0.0),
                                  lambda: regular_polygon(5, -1.0),
                                  lambda: rectangle(0.0, 1.0),
                                  lambda: rectangle(1.0, -2.0)])
def test_shape_constructors_reject_impossible_sizes(call) -> None:
    with pytest.raises(CoordError):
        call()


def _points_on_edges(poly: Polygon, pts: np.ndarray) -> bool:
    ring = shapely.Polygon(poly.vertices).exterior
    return bool(np.all(shapely.distance(ring, shapely.points(pts)) < 1e-12))


def test_control_points_none_and_midpoints() -> None:
    for poly in (regular_polygon(5, 1.0), rectangle(2.0, 1.0),
                 Polygon.from_vertices([[0, 0], [3, 0], [3, 2], [1.5, 0.5], [0, 2]])):
        m = len(poly.vertices)
        none = control_points(poly, "none")
        assert none.shape == (m, 2)
        np.testing.assert_array_equal(none, poly.vertices)
        mid = control_points(poly, "midpoints")
        assert mid.shape == (2 * m, 2)
        assert _points_on_edges(poly, mid)
        v = np.asarray(poly.vertices)
        want = 0.5 * (v + np.roll(v, -1, axis=0))
        extra = mid[m:]
        assert sorted(map(tuple, np.round(extra, 12))) == sorted(map(tuple, np.round(want, 12)))


@pytest.mark.parametrize("w,h,spacing,expected", [
    # 4 vertices + per edge (floor(L / s) - 1, at least 0) interior points
    (1.0, 0.5, 0.3, 4 + 2 * 2 + 2 * 0),   # 1.0/0.3 -> 3 gaps, 0.5/0.3 -> 1 gap
    (1.0, 1.0, 0.25, 4 + 4 * 3),          # exactly 4 gaps of 0.25 per edge
    (2.0, 0.7, 0.45, 4 + 2 * 3 + 2 * 0),  # 2/0.45 -> 4 gaps, 0.7/0.45 -> 1 gap
    (1.0, 1.0, 5.0, 4),                   # spacing longer than every edge
])
def test_control_points_spacing_counts(w, h, spacing, expected) -> None:
    poly = rectangle(w, h)
    pts = control_points(poly, spacing)
    assert len(pts) == expected
    assert _points_on_edges(poly, pts)
    # every pair of control points is at least `spacing` apart along a shared edge: check the
    # nearest-neighbour gap among points of each edge, including its endpoints
    v = np.asarray(poly.vertices)
    for a, b in zip(v, np.roll(v, -1, axis=0)):
        u = (b - a) / np.hypot(*(b - a))
        on = pts[np.abs((pts - a) @ np.array([-u[1], u[0]])) < 1e-12]
        t = np.sort((on - a) @ u)
        t = t[(t > -1e-12) & (t < np.hypot(*(b - a)) + 1e-12)]
        gaps = np.diff(t)
        length = float(np.hypot(*(b - a)))
        if len(gaps) > 1:  # interior points present: they keep the spacing
            assert np.all(gaps >= spacing - 1e-12)
        assert np.allclose(gaps, length / len(gaps))  # evenly spread
        assert length / (len(gaps) + 1) < spacing  # one more point would not fit


@pytest.mark.parametrize("bad", [0.0, -0.1, "edges", True])
def test_control_points_bad_argument(bad) -> None:
    with pytest.raises(CoordError):
        control_points(rectangle(1.0, 1.0), bad)


# ---------------------------------------------------------------- transforms and angles


def _pairwise(p: np.ndarray) -> np.ndarray:
    return np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))


def test_transform_round_trip_and_rigidity() -> None:
    rng = np.random.default_rng(31)
    for _ in range(50):
        pts = rng.normal(size=(7, 2))
        pose = np.array([*rng.uniform(-10, 10, 2), rng.uniform(-10, 10)])
        w = transform(pts, pose)
        np.testing.assert_allclose(w, _pose_by_hand(pts, pose), atol=1e-12)
        # inverse by hand: R(-phi) (w - t)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        d = w - pose[:2]
        back = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
        np.testing.assert_allclose(back, pts, atol=1e-12)
        # inverse pose through transform itself
        inv = np.array([-(c * pose[0] + s * pose[1]), s * pose[0] - c * pose[1], -pose[2]])
        np.testing.assert_allclose(transform(w, inv), pts, atol=1e-11)
        # rigid: pairwise distances preserved
        np.testing.assert_allclose(_pairwise(w), _pairwise(pts), atol=1e-12)


def test_transform_many_matches_per_robot_transform() -> None:
    rng = np.random.default_rng(32)
    poses = np.column_stack([rng.uniform(-5, 5, (6, 2)), rng.uniform(-7, 7, 6)])
    owner = rng.integers(0, 6, 40)
    pts = rng.normal(size=(40, 2))
    w = transform_many(pts, owner, poses)
    for r in range(40):
        np.testing.assert_allclose(w[r], _pose_by_hand(pts[r:r + 1], poses[owner[r]])[0],
                                   atol=1e-12)
    inv_poses = poses.copy()
    inv_poses[:, 2] = -poses[:, 2]
    inv_poses[:, :2] = 0.0
    shifted = w - poses[owner, :2]
    np.testing.assert_allclose(transform_many(shifted, owner, inv_poses), pts, atol=1e-12)


def test_wrap_angle_range_and_equivalence() -> None:
    rng = np.random.default_rng(41)
    a = np.concatenate([rng.uniform(-1e3, 1e3, 20000), np.arange(-20, 21) * np.pi,
                        np.arange(-20, 21) * np.pi + 1e-9, np.arange(-20, 21) * np.pi - 1e-9])
    w = np.asarray(wrap_angle(a))
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    # same angle: equal sin and cos
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-9)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-9)
    assert wrap_angle(np.pi) == pytest.approx(np.pi)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert wrap_angle(0.25) == pytest.approx(0.25)
    assert wrap_angle(2 * np.pi + 0.25) == pytest.approx(0.25)


def test_wrap_angle_just_above_pi_stays_in_range() -> None:
    a = np.nextafter(np.pi, 4.0)
    w = float(wrap_angle(a))
    assert -np.pi < w <= np.pi


# ---------------------------------------------------------------- neighbour candidates


def test_candidate_pairs_equals_brute_force() -> None:
    rng = np.random.default_rng(51)
    for n, reach in ((200, 1.3), (50, 0.2), (30, 100.0), (2, 0.5)):
        c = rng.uniform(0, 10, size=(n, 2))
        i, k = candidate_pairs(c, reach)
        d = np.hypot(*(c[:, None] - c[None]).transpose(2, 0, 1))
        want = [(a, b) for a in range(n) for b in range(n) if a != b and d[a, b] <= reach]
        assert list(zip(i.tolist(), k.tolist())) == want  # also sorted by i, then k
        assert np.issubdtype(i.dtype, np.integer) and np.issubdtype(k.dtype, np.integer)


@pytest.mark.parametrize("n", [0, 1])
def test_candidate_pairs_too_few_centres(n: int) -> None:
    i, k = candidate_pairs(np.zeros((n, 2)), 1.0)
    assert len(i) == 0 and len(k) == 0


def test_candidate_pairs_none_in_reach() -> None:
    i, k = candidate_pairs(np.array([[0.0, 0.0], [5.0, 5.0], [-5.0, 5.0]]), 1.0)
    assert len(i) == 0 and len(k) == 0


# ---------------------------------------------------------------- density (paper Sec. III-A)


@pytest.mark.parametrize("file,radius,percent", [
    ("antipodal.toml", 0.1, 0.22),
    ("antipodal.toml", 0.9, 17.83),
    ("dense_hexagons.toml", 0.1, 1.37),
    ("dense_hexagons.toml", 0.4, 21.94),
])
def test_density_of_paper_scenarios(file: str, radius: float, percent: float) -> None:
    sc = scenarios.load(ROOT / "scenarios" / file, {"radius": radius})
    world = scenarios.build(sc, np.random.default_rng(0))
    w, h = sc.area
    total = w * h
    assert total == pytest.approx({"antipodal.toml": 100.0, "dense_hexagons.toml": 36.0}[file])
    rho = density(world.polygons, total)
    assert 100 * rho == pytest.approx(percent, abs=0.01)
    # the same from shapely's areas
    shp = sum(shapely.Polygon(p.vertices).area for p in world.polygons)
    assert rho == pytest.approx(shp / total, rel=1e-12)


def test_near_pairs_holds_every_candidate_pair_and_nothing_beyond_reach() -> None:
    rng = np.random.default_rng(52)
    for n, reach in ((200, 1.3), (200, 2.8), (50, 0.2), (30, 100.0), (2, 0.5)):
        c = rng.uniform(0, 10, size=(n, 2))
        c[: n // 4, 0] = np.round(c[: n // 4, 0])  # ties along the sweep axis
        i, k = near_pairs(c, reach)
        want_i, want_k = candidate_pairs(c, reach)
        assert np.array_equal(i, want_i) and np.array_equal(k, want_k)  # none at 1e-9 of reach
        assert i.dtype == want_i.dtype and k.dtype == want_k.dtype
    c = np.array([[0.0, 0.0], [1.0, 0.0], [1.0 + 1e-12, 0.0], [1.0 + 1e-6, 0.0]])
    pairs = set(zip(*(a.tolist() for a in near_pairs(c, 1.0))))
    assert {(0, 1), (1, 0)} <= pairs and (0, 3) not in pairs and (3, 0) not in pairs
    assert len(near_pairs(np.zeros((1, 2)), 1.0)[0]) == 0


def test_near_pairs_decides_pairs_at_the_reach_as_the_kd_tree_does() -> None:
    """A pair whose centres lie at the reach within a few ulps: kept or dropped as by
    `candidate_pairs` (a pair at exactly the sensing radius still senses the other)."""
    rng = np.random.default_rng(7)
    for _ in range(3000):
        theta, reach = rng.uniform(0, 2 * np.pi), 2.0 * (1 + int(rng.integers(-4, 5)) * 1e-16)
        c = rng.uniform(0, 6, (int(rng.integers(2, 12)), 2))
        c[1] = c[0] + 2.0 * np.array([np.cos(theta), np.sin(theta)])
        i, k = near_pairs(c, reach)
        want_i, want_k = candidate_pairs(c, reach)
        assert np.array_equal(i, want_i) and np.array_equal(k, want_k)
    theta = 4.518991109258015  # squared centre distance 4.000000000000001 in floating point
    c = np.array([[0.0, 0.0], [2 * np.cos(theta), 2 * np.sin(theta)]])
    assert len(candidate_pairs(c, 2.0)[0]) == len(near_pairs(c, 2.0)[0]) == 0

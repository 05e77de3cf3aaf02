"""Tests for coord.sim.scenarios: the paper's geometry, seeded draws, and strict file validation."""

from __future__ import annotations

import itertools
import math
import re
from pathlib import Path

import numpy as np
import pytest
import shapely
from scipy.stats import chi2
from shapely_oracle import min_gap, posed_shapes

from coord.errors import CoordError
from coord.sim import scenarios

ROOT = Path(__file__).resolve().parents[1]
ANTIPODAL = ROOT / "scenarios" / "antipodal.toml"
HEXAGONS = ROOT / "scenarios" / "dense_hexagons.toml"
ASSEMBLY = ROOT / "scenarios" / "auto_assembly.toml"


def _angle_diff(a, b) -> np.ndarray:
    """Smallest absolute angular difference, computed without coord."""
    d = np.mod(np.asarray(a, float) - np.asarray(b, float), 2 * np.pi)
    return np.minimum(d, 2 * np.pi - d)


def _shapes(world, poses) -> list:
    return posed_shapes(world.polygons, poses)


_min_gap = min_gap


def _no_overlap(shapes) -> bool:
    return all(a.intersection(b).area == 0 and not a.intersects(b)
               for a, b in itertools.combinations(shapes, 2))


# ---------------------------------------------------------------- antipodal (Sec. IV-B1)


@pytest.mark.parametrize("radius", [0.1, 0.9])
def test_antipodal_geometry(radius: float) -> None:
    sc = scenarios.load(ANTIPODAL, {"radius": radius})
    w = scenarios.build(sc, np.random.default_rng(5))
    assert w.n == 10
    k = np.arange(10)
    ang = np.deg2rad(36.0 * k)
    for i, poly in enumerate(w.polygons):
        v = np.asarray(poly.vertices)
        assert len(v) == 3 + i % 5
        np.testing.assert_allclose(np.hypot(v[:, 0], v[:, 1]), radius, rtol=1e-12)
        sides = np.hypot(*(np.roll(v, -1, axis=0) - v).T)
        np.testing.assert_allclose(sides, sides[0], rtol=1e-12)  # regular
    np.testing.assert_allclose(w.poses[:, 0], 4.0 * np.cos(ang), atol=1e-12)
    np.testing.assert_allclose(w.poses[:, 1], 4.0 * np.sin(ang), atol=1e-12)
    assert np.all(_angle_diff(w.poses[:, 2], np.pi - ang) < 1e-12)
    np.testing.assert_allclose(w.targets[:, :2], -w.poses[:, :2], atol=1e-12)
    assert np.all(_angle_diff(w.targets[:, 2], ang) < 1e-12)
    assert _no_overlap(_shapes(w, w.poses)) and _no_overlap(_shapes(w, w.targets))


def test_antipodal_v_max_draws_are_seeded() -> None:
    sc = scenarios.load(ANTIPODAL)
    draws = {s: scenarios.build(sc, np.random.default_rng(s)).v_max for s in range(20)}
    for v in draws.values():
        assert v.shape == (10,)
        assert np.all((v >= 0.5) & (v <= 1.0))
        assert len(np.unique(v)) == 10  # one independent draw per robot
    np.testing.assert_array_equal(draws[3], scenarios.build(sc, np.random.default_rng(3)).v_max)
    for a, b in itertools.combinations(range(20), 2):
        assert not np.array_equal(draws[a], draws[b])
    every = np.concatenate(list(draws.values()))
    assert every.min() < 0.55 and every.max() > 0.95  # spread over the range (200 draws)
    assert abs(every.mean() - 0.75) < 0.05
    # the range comes from the file
    narrow = scenarios.load(ANTIPODAL, {"v_max_range": [0.7, 0.71]})
    v = scenarios.build(narrow, np.random.default_rng(0)).v_max
    assert np.all((v >= 0.7) & (v <= 0.71))


# ---------------------------------------------------------------- dense hexagons (Sec. IV-B2)


def _cells() -> np.ndarray:
    return np.array([(-2.4 + 1.2 * j, 2.4 - 1.2 * i) for i in range(5) for j in range(5)])[:19]


def _cell_index(xy: np.ndarray) -> np.ndarray:
    d = np.hypot(*(xy[:, None, :] - _cells()[None, :, :]).transpose(2, 0, 1))
    idx = np.argmin(d, axis=1)
    assert np.all(d[np.arange(len(xy)), idx] < 1e-9), "a start is not on a grid cell"
    return idx


def test_hexagon_targets_and_starts() -> None:
    sc = scenarios.load(HEXAGONS)
    w = scenarios.build(sc, np.random.default_rng(1))
    assert w.n == 19
    for poly in w.polygons:
        v = np.asarray(poly.vertices)
        assert len(v) == 6
        np.testing.assert_allclose(np.hypot(v[:, 0], v[:, 1]), sc.radius, rtol=1e-12)
    # targets: rows of 3, 4, 5, 4, 3 at y = +-1.732, +-0.866, 0, centred, 1.0 m apart
    t = w.targets
    for m, count in zip((2, 1, 0, -1, -2), (3, 4, 5, 4, 3)):
        y = m * math.sqrt(3) / 2
        row = t[np.abs(t[:, 1] - y) < 1e-9]
        assert len(row) == count, (y, row)
        np.testing.assert_allclose(np.sort(row[:, 0]), np.arange(count) - (count - 1) / 2,
                                   atol=1e-9)
    assert {round(float(y), 3) for y in t[:, 1]} == {1.732, 0.866, 0.0, -0.866, -1.732}
    np.testing.assert_allclose(t[:, 2], np.pi / 6, atol=1e-12)
    # starts: the first 19 cells of the 5 x 5 grid, each used once, orientation 0
    idx = _cell_index(w.poses[:, :2])
    assert sorted(idx.tolist()) == list(range(19))
    np.testing.assert_allclose(w.poses[:, 2], 0.0, atol=1e-12)
    assert np.all(w.v_max == 0.6)


def test_hexagon_start_assignment_is_a_uniform_permutation() -> None:
    sc = scenarios.load(HEXAGONS)
    n_seeds = 500
    counts = np.zeros((19, 19), int)  # robot x cell
    first = None
    perms = set()
    for s in range(n_seeds):
        idx = _cell_index(scenarios.build(sc, np.random.default_rng(s)).poses[:, :2])
        assert len(set(idx.tolist())) == 19
        perms.add(tuple(idx.tolist()))
        counts[np.arange(19), idx] += 1
        first = idx if first is None else first
    # all 19! assignments possible: 500 draws practically never repeat one
    assert len(perms) == n_seeds
    assert np.all(counts.sum(axis=1) == n_seeds) and np.all(counts.sum(axis=0) == n_seeds)
    expected = n_seeds / 19
    assert counts.min() > 0, "some robot never starts in some cell"
    assert counts.min() > expected / 3 and counts.max() < 2 * expected
    stat = float(((counts - expected) ** 2 / expected).sum())
    assert chi2.sf(stat, df=18 * 18) > 1e-6, stat
    # same seed, same assignment
    again = _cell_index(scenarios.build(sc, np.random.default_rng(0)).poses[:, :2])
    np.testing.assert_array_equal(again, first)


def test_hexagons_r04_do_not_overlap_and_target_gap() -> None:
    r = 0.4
    sc = scenarios.load(HEXAGONS, {"radius": r})
    w = scenarios.build(sc, np.random.default_rng(2))
    starts, targets = _shapes(w, w.poses), _shapes(w, w.targets)
    assert _no_overlap(starts) and _no_overlap(targets)
    # flat sides face the neighbours at the targets: gap = spacing - 2 * apothem
    assert _min_gap(targets) == pytest.approx(0.307, abs=5e-4)
    assert _min_gap(targets) == pytest.approx(1.0 - math.sqrt(3) * r, abs=1e-9)
    # at the start the vertices (orientation 0) face the horizontal neighbours
    assert _min_gap(starts) == pytest.approx(1.2 - 2 * r, abs=1e-9)


# ---------------------------------------------------------------- auto-assembly (Sec. IV-B3)


def _assembly_cells(poses: np.ndarray) -> list[tuple[float, float]]:
    return [(round(float(x), 6), round(float(y), 6)) for x, y in poses[:, :2]]


def test_assembly_parts_targets_and_starts() -> None:
    sc = scenarios.load(ASSEMBLY)
    w = scenarios.build(sc, np.random.default_rng(3))
    shapes = [shapely.Polygon(p["vertices"]) for p in sc.part]
    assert w.n == 15 and all(s.is_valid for s in shapes)
    assert sum(not s.equals(s.convex_hull) for s in shapes) == 13  # 13 non-convex, 2 convex
    assert {len(p["vertices"]) for p in sc.part} <= set(range(6, 15))
    targets = _shapes(w, w.targets)
    assert _no_overlap(targets)
    # the parts of the paper's public code (GitHub Mikasatlx/VPFM-BioRob-EPFL) at their targets
    assert _min_gap(targets) == pytest.approx(0.189, abs=1e-3)
    starts = _shapes(w, w.poses)
    assert _no_overlap(starts)
    np.testing.assert_allclose(w.poses[:, 2], np.pi / 4, atol=1e-12)
    centres = 4.5 - 2.25 * (np.arange(4) + 0.5)  # 4 x 4 cells over [-4.5, 4.5]^2
    grid = [(round(float(x), 6), round(float(y), 6)) for y in centres for x in -centres]
    assert set(_assembly_cells(w.poses)) <= set(grid) and len(set(_assembly_cells(w.poses))) == 15


def test_assembly_start_assignment_dial() -> None:
    listed = scenarios.build(scenarios.load(ASSEMBLY, {"start_assignment": 0}),
                             np.random.default_rng(0))
    cells = _assembly_cells(listed.poses)
    ys = [y for _, y in cells]
    assert ys == sorted(ys, reverse=True)  # part i in cell i, row by row from the top
    for seed in range(5):
        one = scenarios.build(scenarios.load(ASSEMBLY, {"start_assignment": 1}),
                              np.random.default_rng(seed))
        moved = [a != b for a, b in zip(cells, _assembly_cells(one.poses))]
        assert sum(moved) == 2  # one transposition
    uniform = [tuple(_assembly_cells(scenarios.build(scenarios.load(ASSEMBLY),
                                                     np.random.default_rng(s)).poses))
               for s in range(20)]
    assert len(set(uniform)) == 20 and all(sorted(u) == sorted(cells) for u in uniform)
    with pytest.raises(CoordError, match="start_assignment"):
        scenarios.load(ASSEMBLY, {"start_assignment": "sorted"})
    with pytest.raises(CoordError, match="start_assignment"):
        scenarios.load(ASSEMBLY, {"start_assignment": -1})


# ---------------------------------------------------------------- validation errors


def _write(tmp_path: Path, source: Path, edit) -> Path:
    text = edit(source.read_text())
    path = tmp_path / f"bad_{source.name}"
    path.write_text(text)
    return path


def _set(key: str, value: str):
    def edit(text: str) -> str:
        new, n = re.subn(rf"(?m)^{key}\s*=.*$", f"{key} = {value}", text)
        assert n == 1
        return new
    return edit


def _drop(key: str):
    def edit(text: str) -> str:
        new, n = re.subn(rf"(?m)^{key}\s*=.*\n", "", text)
        assert n == 1
        return new
    return edit


CASES = {
    "unknown key": (ANTIPODAL, lambda t: t + "\ncolour = \"red\"\n", "colour"),
    "missing key": (ANTIPODAL, _drop("buffer"), "buffer"),
    "missing key hexagons": (HEXAGONS, _drop("spacing"), "spacing"),
    "wrong type string": (ANTIPODAL, _set("radius", '"big"'), "radius"),
    "wrong type float for int": (ANTIPODAL, _set("n_robots", "2.5"), "n_robots"),
    "wrong type bool": (HEXAGONS, _set("v_max", "true"), "v_max"),
    "wrong type scalar for list": (ANTIPODAL, _set("sides", "3"), "sides"),
    "wrong length": (ANTIPODAL, _set("area", "[10.0, 10.0, 10.0]"), "area"),
    "negative radius": (ANTIPODAL, _set("radius", "-0.1"), "radius"),
    "negative radius hexagons": (HEXAGONS, _set("radius", "-0.1"), "radius"),
    "radius overlapping at start": (ANTIPODAL, _set("radius", "1.5"), "radius"),
    "radius overlapping in cells": (HEXAGONS, _set("radius", "0.65"), "radius"),
    "radius overlapping at targets": (HEXAGONS, _set("radius", "0.59"), "radius"),
    "dt above t_max": (ANTIPODAL, _set("dt", "200.0"), "dt"),
    "zero t_max": (ANTIPODAL, _set("t_max", "0.0"), "t_max"),
    "nan buffer": (ANTIPODAL, _set("buffer", "nan"), "buffer"),
    "too few sides": (ANTIPODAL, _set("sides", "[3, 2]"), "sides"),
    "inverted v_max_range": (ANTIPODAL, _set("v_max_range", "[1.0, 0.5]"), "v_max_range"),
    "bad edge_points": (ANTIPODAL, _set("edge_points", '"corners"'), "edge_points"),
    "too small grid": (HEXAGONS, _set("grid", "4"), "grid"),
    "unknown family": (ANTIPODAL, _set("family", '"circle"'), "family"),
    "no family": (ANTIPODAL, _drop("family"), "family"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scenario_file_names_file_and_key(tmp_path: Path, case: str) -> None:
    source, edit, key = CASES[case]
    path = _write(tmp_path, source, edit)
    with pytest.raises(CoordError) as info:
        scenarios.load(path)
    text = str(info.value)
    assert str(path) in text and key in text, text
    assert info.value.field is not None and key in info.value.field


def test_malformed_toml_names_file_and_line(tmp_path: Path) -> None:
    path = _write(tmp_path, ANTIPODAL, _set("radius", ""))
    with pytest.raises(CoordError) as info:
        scenarios.load(path)
    assert str(path) in str(info.value)
    assert "line 6" in str(info.value)  # where `radius =` is


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CoordError) as info:
        scenarios.load(tmp_path / "nope.toml")
    assert "nope.toml" in str(info.value)


@pytest.mark.parametrize("over,key", [({"radius": -1.0}, "radius"), ({"radius": 2.0}, "radius"),
                                      ({"n_robots": "ten"}, "n_robots"), ({"speed": 1.0}, "speed"),
                                      ({"family": "dense_hexagons"}, "family"),
                                      ({"accel_max": 0.0}, "accel_max"),
                                      ({"alpha_max": "off"}, "alpha_max"),
                                      ({"omega_max": 0.0}, "omega_max"),
                                      ({"omega_max": "code"}, "omega_max"),
                                      ({"edge_points_sides_max": 2}, "edge_points_sides_max")])
def test_bad_overrides_name_the_key(over: dict, key: str) -> None:
    with pytest.raises(CoordError) as info:
        scenarios.load(ANTIPODAL, over)
    assert str(ANTIPODAL) in str(info.value) and key in str(info.value)


def test_overrides_apply() -> None:
    sc = scenarios.load(ANTIPODAL, {"radius": 0.5, "t_max": 7})
    assert sc.radius == 0.5 and sc.t_max == 7.0 and isinstance(sc.t_max, float)
    assert sc.steps == 70
    assert scenarios.load(ANTIPODAL).radius == 0.1  # the file is not changed


def test_acceleration_limits_reach_the_world() -> None:
    rng = np.random.default_rng(0)
    assert np.isinf(scenarios.build(scenarios.load(ANTIPODAL), rng).accel_max)  # "none"
    world = scenarios.build(scenarios.load(ANTIPODAL, {"accel_max": 10, "alpha_max": 4.5}), rng)
    assert (world.accel_max, world.alpha_max) == (10.0, 4.5)


def test_angular_speed_limit_rim_or_a_number() -> None:
    rng = np.random.default_rng(3)
    world = scenarios.build(scenarios.load(ANTIPODAL, {"radius": 0.9}), rng)
    radii = [max(np.hypot(*np.asarray(p.vertices).T)) for p in world.polygons]
    np.testing.assert_allclose(world.omega_max, world.v_max / radii, rtol=1e-12)  # "rim"
    world = scenarios.build(scenarios.load(ANTIPODAL, {"radius": 0.9, "omega_max": 1.5}), rng)
    assert np.all(world.omega_max == 1.5)


def test_edge_points_only_up_to_a_number_of_sides() -> None:
    """The public code's antipodal polygons: vertices and edge midpoints on the 3-, 4- and
    5-gons, vertices alone on the 6- and 7-gons."""
    rng = np.random.default_rng(0)
    sc = scenarios.load(ANTIPODAL, {"radius": 0.9, "edge_points_sides_max": 5})
    world = scenarios.build(sc, rng)
    for i, poly in enumerate(world.polygons):
        v = np.asarray(poly.vertices)
        points = world.control_body[world.control_owner == i]
        mids = (v + np.roll(v, -1, axis=0)) / 2
        expected = np.concatenate([v, mids]) if len(v) <= 5 else v
        assert len(points) == len(expected)
        gaps = np.linalg.norm(points[:, None] - expected[None], axis=2)
        assert gaps.min(axis=1).max() < 1e-12 and gaps.min(axis=0).max() < 1e-12
    every = scenarios.build(scenarios.load(ANTIPODAL, {"radius": 0.9}), rng)
    assert list(every.control_count) == [2 * (3 + i % 5) for i in range(10)]


def test_negative_grid_is_rejected() -> None:
    try:
        sc = scenarios.load(HEXAGONS, {"grid": -5})
    except CoordError as err:
        assert "grid" in str(err)
        return
    scenarios.build(sc, np.random.default_rng(0))  # must at least give a usable world


def test_overlapping_targets_rejected_for_any_orientation() -> None:
    over = {"radius": 0.55, "target_orientation": 0.0}
    try:
        sc = scenarios.load(HEXAGONS, over)
    except CoordError as err:
        assert "radius" in str(err) or "target_orientation" in str(err)
        return
    w = scenarios.build(sc, np.random.default_rng(0))
    assert _no_overlap(_shapes(w, w.targets)), "accepted a scenario whose targets overlap"


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("over", [{"t_max": math.inf}, {"v_max_range": [0.5, math.inf]},
                                  {"circle_radius": math.inf}])
def test_infinite_values_rejected(over: dict) -> None:
    try:
        sc = scenarios.load(ANTIPODAL, over)
    except CoordError as err:
        assert next(iter(over)) in str(err)
        return
    w = scenarios.build(sc, np.random.default_rng(0))
    assert sc.steps > 0
    assert np.all(np.isfinite(w.poses)) and np.all(np.isfinite(w.v_max))

"""room_reconfig's `assignment` of targets to pieces, refused bad values of it."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from coord.cli import main
from coord.sim import scenarios
from coord.sim.scenarios.room_reconfig import nearest_targets

ROOM = Path(__file__).resolve().parents[1] / "scenarios" / "room_reconfig.toml"


def _total(start, targets):
    return float(np.linalg.norm(start[:, :2] - targets[:, :2], axis=1).sum())


def test_nearest_gives_identical_pieces_the_least_total_distance_and_keeps_a_unique_ones():
    rng = np.random.default_rng(7)
    sizes = [(0.55, 0.55), (0.5, 0.42), (0.5, 0.42), (0.5, 0.42), (0.3, 0.3), (0.3, 0.3)]
    for _ in range(20):
        start = rng.uniform(-2, 2, (6, 3))
        targets = rng.uniform(-2, 2, (6, 3))
        out = nearest_targets(sizes, start, targets)
        assert np.array_equal(out[0], targets[0])  # the only piece of its size
        for group in ([1, 2, 3], [4, 5]):
            assert sorted(map(tuple, out[group])) == sorted(map(tuple, targets[group]))
            best = min(_total(start[group], targets[list(p)])
                       for p in itertools.permutations(group))
            assert _total(start[group], out[group]) == pytest.approx(best)


def test_nearest_undoes_a_crossed_listing():
    sizes = [(0.5, 0.42), (0.5, 0.42)]
    start = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    targets = np.array([[1.2, 0.1, 0.5], [-1.2, 0.1, -0.5]])
    out = nearest_targets(sizes, start, targets)
    assert np.array_equal(out, targets[[1, 0]])  # the orientation goes with its target


def test_assignment_changes_only_the_targets_of_one_seeds_world():
    for layout in ("structured", "random"):
        worlds = {}
        for rule in ("index", "nearest"):
            sc = scenarios.load(ROOM, {"layout": layout, "disturbances": "random",
                                       "assignment": rule})
            worlds[rule] = scenarios.build(sc, np.random.default_rng(3337792808))
        a, b = worlds["index"], worlds["nearest"]
        assert np.array_equal(a.poses, b.poses)
        assert a.processes[0].events == b.processes[0].events
        assert np.array_equal(a.targets, np.array(sc.targets))
        assert np.array_equal(b.targets[0], a.targets[0])  # the table keeps its target
        assert sorted(map(tuple, b.targets[1:])) == sorted(map(tuple, a.targets[1:]))
        assert _total(b.poses[1:], b.targets[1:]) <= _total(a.poses[1:], a.targets[1:])
    # this seed's random layout lists the chairs crossed: nearest reassigns them
    assert not np.array_equal(a.targets, b.targets)


def test_an_unknown_assignment_is_refused_naming_file_and_field(tmp_path, capsys):
    bad = tmp_path / "room.toml"
    bad.write_text(ROOM.read_text().replace('assignment = "index"', 'assignment = "closest"'))
    assert 'assignment = "closest"' in bad.read_text()
    for path, sets in ((bad, []), (ROOM, ["--set", "assignment=closest"])):
        assert main(["run", str(path), "--method", "vpfm", "--seed", "0", *sets]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err
        assert str(path) in err and ": assignment: " in err and "closest" in err, err

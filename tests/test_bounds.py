"""Every size is bounded before anything is allocated: a hostile value gets one clean error
line naming the file and the key, at once."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_cli import _assert_user_error, call

from coord.errors import CoordError
from coord.sim import scenarios

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"
CASES = {  # scenario file, overrides, the key the error must name
    "sides": ("antipodal", {"sides": [1_000_000_000]}, "sides"),
    "sides_300": ("antipodal", {"sides": [300]}, "sides"),
    "hex_grid": ("dense_hexagons", {"grid": 100_000}, "grid"),
    "assembly_grid": ("auto_assembly", {"grid": 5000}, "grid"),
    "disturbances": ("room_reconfig", {"disturbances": "random", "n_disturbances": 10**9},
                     "n_disturbances"),
    "wall": ("clear_way", {"wall_thickness": 1e300}, "wall_thickness"),
    "room": ("room_reconfig", {"room": [-1e9, 1e9, -1.5, 1.5]}, "room"),
    "random_gap": ("room_reconfig", {"layout": "random", "random_gap": 100.0}, "random_gap"),
    "circle": ("antipodal", {"circle_radius": 1e300}, "circle_radius"),
    "speed": ("antipodal", {"v_max_range": [1e300, 1e300]}, "v_max_range"),
    "user_speed": ("clear_way", {"user_speed": float("inf")}, "user_speed"),
    "buffer_huge": ("antipodal", {"buffer": 1e300}, "buffer"),
    "buffer_beyond_sensing": ("antipodal", {"buffer": 3.0, "sensing_radius": 2.0}, "buffer"),
    "event_without_t": ("room_reconfig", {"events": [{"kind": "push", "piece": 0,
                                                      "duration": 1.0}]}, "events[0]"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_hostile_scenario_value_is_refused_before_allocation(case):
    name, overrides, key = CASES[case]
    with pytest.raises(CoordError) as err:
        scenarios.load(SCEN / f"{name}.toml", overrides)
    assert err.value.field.startswith(key) and err.value.file is not None, err.value


def test_the_bounds_admit_every_shipped_scenario_file():
    for path in sorted(SCEN.glob("*.toml")):
        scenarios.load(path, {})


@pytest.mark.parametrize("argv", [
    ["run", "scenarios/antipodal.toml", "--method", "vpfm_qp", "--seed", "1", "--set",
     'constraints=[{name="robots", max_rows=1000000000}]'],
    ["run", "scenarios/antipodal.toml", "--method", "vpfm_qp", "--seed", "1", "--set",
     "kgon_sides=1000000000"],
    ["sweep", "scenarios/examples/first.toml", "--runs", "1000000000"],
])
def test_hostile_block_and_run_counts_are_one_error_line(capsys, monkeypatch, tmp_path, argv):
    monkeypatch.chdir(ROOT)
    rc, out, err = call([*argv, *(["--db", str(tmp_path / "r.db")] if argv[0] == "sweep"
                                  else [])], capsys)
    _assert_user_error(rc, out, err)


@pytest.mark.parametrize("extra", [["--plot", "nowhere/x.png"], ["--plot", "x.txt"],
                                   ["--animate", "x.png"]])
def test_a_bad_output_path_is_refused_before_the_episode_runs(capsys, monkeypatch, tmp_path,
                                                             extra):
    monkeypatch.chdir(tmp_path)
    from coord.experiments import run

    monkeypatch.setattr(run, "simulate", lambda *a, **k: pytest.fail("the episode ran"))
    rc, out, err = call(["run", str(SCEN / "antipodal.toml"), "--method", "vpfm", "--seed", "1",
                         *extra], capsys)
    _assert_user_error(rc, out, err)
    assert extra[0] in err


def test_jobs_with_the_serial_executor_is_refused(capsys, tmp_path):
    rc, out, err = call(["sweep", str(ROOT / "scenarios/examples/first.toml"), "--executor",
                         "serial", "--jobs", "2", "--db", str(tmp_path / "r.db")], capsys)
    _assert_user_error(rc, out, err)
    assert "--jobs" in err


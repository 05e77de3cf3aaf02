"""Tests for the `coord` command line, called in-process through coord.cli.main."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from shapely_oracle import min_gap, posed_shapes

from coord import cli
from coord.experiments.store.results import ResultStore
from coord.sim import scenarios
from coord.sim.record import TIMING_KEYS as TIMING

ROOT = Path(__file__).resolve().parents[1]
ANTIPODAL = str(ROOT / "scenarios" / "antipodal.toml")

KEYS = ("outcome", "robot_convergence", "t_conv_s", "dist_ratio", "tpi_s", "steps",
        "min_clearance_m")


def call(argv: list[str], capsys) -> tuple[object, str, str]:
    """(exit status or the escaped exception, stdout, stderr)."""
    try:
        rc: object = cli.main(argv)
    except BaseException as exc:  # noqa: BLE001 - an escaping exception is a failure to report
        rc = f"raised {type(exc).__name__}: {exc}"
    out, err = capsys.readouterr()
    return rc, out, err


def record(capsys, *extra: str, seed: int = 1) -> dict:
    rc, out, err = call(["run", ANTIPODAL, "--method", "vpfm", "--seed", str(seed), "--json",
                         *extra], capsys)
    assert rc == 0, err
    lines = [ln for ln in out.splitlines() if ln.strip()]
    return json.loads(lines[-1])


def untimed(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in TIMING}


def initial_gap(overrides: dict) -> float:
    """Smallest gap between the start polygons, by shapely."""
    sc = scenarios.load(ANTIPODAL, overrides)
    w = scenarios.build(sc, np.random.default_rng(0))
    return min_gap(posed_shapes(w.polygons, w.poses))


def check_record(rec: dict, t_max: float, dt: float = 0.1) -> None:
    for key in KEYS:
        assert key in rec, key
    assert rec["outcome"] in ("converged", "collision", "deadlock")
    assert 0.0 <= rec["robot_convergence"] <= 1.0
    assert isinstance(rec["steps"], int) and 1 <= rec["steps"] <= round(t_max / dt)
    assert isinstance(rec["tpi_s"], float) and rec["tpi_s"] > 0
    assert rec["min_clearance_m"] is not None and rec["min_clearance_m"] >= 0
    if rec["outcome"] == "converged":
        assert rec["robot_convergence"] == 1.0
        assert rec["t_conv_s"] == pytest.approx(rec["steps"] * dt)
        # every robot crosses the 8 m diameter at no more than 1 m/s
        assert rec["t_conv_s"] >= (8.0 - 0.05) / 1.0
        # a path is no shorter than the straight line (up to the position tolerance)
        assert rec["dist_ratio"] >= (8.0 - 0.05) / 8.0
        assert rec["min_clearance_m"] > 0
    else:
        assert rec["t_conv_s"] is None and rec["dist_ratio"] is None
    if rec["outcome"] == "deadlock":
        assert rec["steps"] == round(t_max / dt)
        assert rec["robot_convergence"] < 1.0
    if rec["outcome"] == "collision":
        assert rec["min_clearance_m"] == 0.0


# ---------------------------------------------------------------- run


def test_run_json_short_episode(capsys) -> None:
    rec = record(capsys, "--set", "t_max=5")
    check_record(rec, 5.0)
    # robots start 8 m from their targets and move at most 1 m/s: nothing converges in 5 s
    assert rec["outcome"] == "deadlock" and rec["robot_convergence"] == 0.0
    assert rec["steps"] == 50
    assert rec["min_clearance_m"] <= initial_gap({}) + 1e-9


def test_run_full_episode_converges_for_small_polygons(capsys) -> None:
    recs = []
    for seed in (1, 2, 3):
        rec = record(capsys, seed=seed)
        check_record(rec, 120.0)
        recs.append(rec)
        if rec["outcome"] == "converged":
            break
    assert any(r["outcome"] == "converged" for r in recs)  # paper Table I: r = 0.1 succeeds


def test_run_same_seed_same_record(capsys) -> None:
    a = record(capsys, "--set", "t_max=5")
    b = record(capsys, "--set", "t_max=5")
    assert untimed(a) == untimed(b)
    assert a["seed"] == 1
    c = record(capsys, "--set", "t_max=5", seed=2)
    assert untimed(c) != untimed(a)  # v_max draws differ


def test_run_set_changes_the_run(capsys) -> None:
    small = record(capsys, "--set", "t_max=5")
    big = record(capsys, "--set", "t_max=5", "--set", "radius=0.5")
    check_record(big, 5.0)
    assert untimed(big) != untimed(small)
    assert big["min_clearance_m"] <= initial_gap({"radius": 0.5}) + 1e-9
    shorter = record(capsys, "--set", "t_max=2")
    assert shorter["steps"] == 20


def test_run_plot_writes_png(tmp_path: Path, capsys) -> None:
    fig = tmp_path / "episode.png"
    rc, out, err = call(["run", ANTIPODAL, "--method", "vpfm", "--seed", "3", "--set", "t_max=2",
                         "--plot", str(fig)], capsys)
    assert rc == 0, err
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert fig.stat().st_size > 1000
    assert "vpfm seed 3" in out and "deadlock" in out  # the human-readable line


# ---------------------------------------------------------------- user errors


def _experiment(tmp_path: Path, body: str) -> str:
    path = tmp_path / "exp.toml"
    path.write_text(body)
    return str(path)


GOOD_EXP = f'''name = "t"
scenario = "{ANTIPODAL}"
methods = ["vpfm"]
runs = 2
seed = 3
[grid]
t_max = [1.0]
'''


def _run(*extra: str) -> list[str]:
    return ["run", ANTIPODAL, "--method", "vpfm", "--seed", "1", *extra]


def _bad_file(tmp: Path) -> str:
    path = tmp / "bad.toml"
    path.write_text("family = \"antipodal\"\nradius = \n")
    return str(path)


def _latin1_file(tmp: Path) -> str:
    path = tmp / "latin1.toml"
    path.write_bytes(Path(ANTIPODAL).read_bytes() + "# caf\u00e9\n".encode("latin-1"))
    return str(path)


def _a_file(tmp: Path) -> str:
    path = tmp / "notes.txt"
    path.write_text("a file, not a directory\n")
    return str(path)


def _one_row_db(tmp: Path) -> str:
    path = tmp / "one.db"
    with ResultStore(path) as store:
        store.put("t", "t", "k", "vpfm", {}, {}, 0, 1, {"outcome": "deadlock"})
    return str(path)


def _exp(body: str, *extra: str):
    """A sweep of an experiment file with `body`, into a db in the test's tmp dir."""
    def argv(tmp: Path) -> list[str]:
        path = tmp / "exp_case.toml"
        path.write_text(body)
        return ["sweep", str(path), "--db", str(tmp / "res.db"), *extra]
    return argv


ERROR_CASES = {
    "unknown method": lambda t: ["run", ANTIPODAL, "--method", "nope", "--seed", "1"],
    "unknown --set key": lambda t: _run("--set", "colour=1"),
    "bad --set type": lambda t: _run("--set", "radius=abc"),
    "bad --set int": lambda t: _run("--set", "n_robots=2.5"),
    "bad controller --set type": lambda t: _run("--set", "repulsion=3"),
    "--set without =": lambda t: _run("--set", "radius"),
    "impossible --set": lambda t: _run("--set", "radius=-1"),
    "missing file": lambda t: ["run", str(t / "none.toml"), "--method", "vpfm", "--seed", "1"],
    "directory": lambda t: ["run", str(t), "--method", "vpfm", "--seed", "1"],
    "malformed file": lambda t: ["run", _bad_file(t), "--method", "vpfm", "--seed", "1"],
    "missing --seed": lambda t: ["run", ANTIPODAL, "--method", "vpfm"],
    "bad --seed": lambda t: ["run", ANTIPODAL, "--method", "vpfm", "--seed", "one"],
    "no command": lambda t: [],
    "unknown command": lambda t: ["fly"],
    "sweep missing file": lambda t: ["sweep", str(t / "none.toml"), "--db", str(t / "r.db")],
    "sweep malformed": lambda t: ["sweep", _bad_file(t), "--db", str(t / "r.db")],
    "sweep runs 0": _exp(GOOD_EXP.replace("runs = 2", "runs = 0")),
    "sweep unknown key": _exp("colour = 1\n" + GOOD_EXP),
    "sweep missing key": _exp(GOOD_EXP.replace("seed = 3\n", "")),
    "sweep unknown method": _exp(GOOD_EXP.replace('["vpfm"]', '["nope"]')),
    "sweep bad grid value": _exp(GOOD_EXP + "radius = [-1.0]\n"),
    "sweep grid not a list": _exp(GOOD_EXP + "radius = 0.1\n"),
    "sweep unknown grid key": _exp(GOOD_EXP + "colour = [1]\n"),
    "sweep missing scenario": _exp(GOOD_EXP.replace(ANTIPODAL, "nowhere.toml")),
    "sweep bad method param": _exp(GOOD_EXP + "[method_params.vpfm]\nc_n = \"x\"\n"),
    "sweep --runs 0": _exp(GOOD_EXP, "--runs", "0"),
    "sweep --jobs 0": _exp(GOOD_EXP, "--jobs", "0"),
    "table unknown experiment on empty db":
        lambda t: ["table", "--db", str(t / "res.db"), "--experiment", "nope"],
    "non-UTF-8 file": lambda t: ["run", _latin1_file(t), "--method", "vpfm", "--seed", "1"],
    "huge t_max": lambda t: _run("--set", "t_max=1e308"),
    "tiny dt": lambda t: _run("--set", "dt=1e-300"),
    "huge n_robots": lambda t: _run("--set", "n_robots=100000000"),
    "tiny edge point spacing": lambda t: _run("--set", "edge_points=1e-9"),
    "lstsq with constraints": lambda t: ["run", ANTIPODAL, "--method", "vpfm_qp", "--seed", "1",
                                         "--set", "solver=lstsq"],
    "sweep duplicate methods": _exp(GOOD_EXP.replace('["vpfm"]', '["vpfm", "vpfm"]')),
    "sweep duplicate grid values": _exp(GOOD_EXP.replace("t_max = [1.0]", "t_max = [1.0, 1.0]")),
    "sweep tiny edge point spacing in the grid": _exp(GOOD_EXP + "edge_points = [1e-9]\n"),
    "sweep bad --episode-timeout": _exp(GOOD_EXP, "--episode-timeout", "0"),
    "sweep --address without ray": _exp(GOOD_EXP, "--address", "127.0.0.1:6379"),
    "bench --steps 0": lambda t: ["bench", "--steps", "0"],
    "table --out an existing file": lambda t: ["table", "--db", _one_row_db(t), "--out",
                                               _a_file(t)],
    "table on a missing db": lambda t: ["table", "--db", str(t / "typo" / "x.db")],
}


def _assert_user_error(rc, out: str, err: str) -> None:
    assert rc == 2, (rc, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Traceback" not in out


@pytest.mark.parametrize("case", sorted(ERROR_CASES))
def test_user_errors_exit_2_with_one_line(tmp_path: Path, capsys, case: str) -> None:
    argv = ERROR_CASES[case](tmp_path)
    rc, out, err = call(argv, capsys)
    _assert_user_error(rc, out, err)
    assert err.startswith("coord: error: ")


def test_error_messages_say_what_is_wrong(tmp_path: Path, capsys) -> None:
    expect = {"unknown method": "nope", "unknown --set key": "colour",
              "bad --set type": "radius", "missing file": "none.toml",
              "malformed file": "bad.toml", "sweep runs 0": "runs",
              "sweep bad grid value": "radius", "impossible --set": "radius",
              "table unknown experiment on empty db": "no such results database",
              "non-UTF-8 file": "UTF-8", "huge t_max": "t_max", "tiny dt": "t_max",
              "huge n_robots": "n_robots", "tiny edge point spacing": "edge_points",
              "lstsq with constraints": "solver", "sweep duplicate methods": "vpfm",
              "sweep tiny edge point spacing in the grid": "edge_points",
              "table --out an existing file": "notes.txt", "bench --steps 0": "steps"}
    for case, word in expect.items():
        _, _, err = call(ERROR_CASES[case](tmp_path), capsys)
        assert word in err, (case, err)


def test_table_unknown_experiment_with_other_results(tmp_path: Path, capsys) -> None:
    db = tmp_path / "res.db"
    rec = {"outcome": "deadlock", "robot_convergence": 0.0, "t_conv_s": None, "dist_ratio": None,
           "tpi_s": 1e-4, "tpi_std_s": 1e-5, "steps": 10, "min_clearance_m": 0.5,
           "makespan_s": None}
    with ResultStore(db) as store:
        store.put("other", "other", "k0", "vpfm", {"radius": 0.1}, {}, 0, 1, rec)
    rc, out, err = call(["table", "--db", str(db), "--experiment", "nope"], capsys)
    _assert_user_error(rc, out, err)
    assert "nope" in err and "other" in err
    rc, out, err = call(["table", "--db", str(db)], capsys)
    assert rc == 0 and "other" in out


def test_table_on_empty_db_is_an_error(tmp_path: Path, capsys) -> None:
    rc, out, err = call(["table", "--db", str(tmp_path / "empty.db")], capsys)
    _assert_user_error(rc, out, err)


def test_negative_seed_is_a_user_error(capsys) -> None:
    rc, out, err = call(["run", ANTIPODAL, "--method", "vpfm", "--seed", "-1", "--set",
                         "t_max=1"], capsys)
    _assert_user_error(rc, out, err)


def test_infinite_t_max_is_a_user_error(capsys) -> None:
    rc, out, err = call(["run", ANTIPODAL, "--method", "vpfm", "--seed", "1", "--set",
                         "t_max=inf"], capsys)
    _assert_user_error(rc, out, err)


def test_sweep_negative_seed_is_a_user_error(tmp_path: Path, capsys) -> None:
    path = _experiment(tmp_path, GOOD_EXP.replace("seed = 3", "seed = -1"))
    rc, out, err = call(["sweep", path, "--db", str(tmp_path / "r.db"), "--no-table"], capsys)
    _assert_user_error(rc, out, err)


def test_sweep_bad_grid_value_names_the_experiment_file(tmp_path: Path, capsys) -> None:
    argv = ERROR_CASES["sweep bad grid value"](tmp_path)
    rc, out, err = call(argv, capsys)
    _assert_user_error(rc, out, err)
    assert argv[1] in err and "grid" in err and "(--set)" not in err


def test_bench_runs_the_named_cases_and_reports_solver_times(capsys) -> None:
    rc, out, err = call(["bench", "--case", "antipodal_10", "--method", "vpfm", "--method",
                         "cbf_mpc", "--steps", "2", "--json"], capsys)
    assert rc == 0, err
    rows = [json.loads(ln) for ln in out.splitlines() if ln.strip()]
    assert [(r["case"], r["method"]) for r in rows] == [("antipodal_10", "vpfm"),
                                                        ("antipodal_10", "cbf_mpc")]
    assert "solve_median_s" not in rows[0]  # VPFM calls no solver
    assert 0 < rows[1]["solve_median_s"] <= rows[1]["tpi_median_s"]
    # the share of each solver process's time (CBF-MPC solves on COORD_NLP_WORKERS processes)
    assert rows[1]["workers"] >= 1 and 0 < rows[1]["solve_share"] <= 1.0


def test_bench_unknown_case_is_one_line_naming_it(capsys) -> None:
    rc, _, err = call(["bench", "--case", "lattice_7"], capsys)
    assert rc == 2 and "lattice_7" in err and "antipodal_10" in err and len(err.splitlines()) == 1


def test_bench_compares_with_the_paper_code_only_the_methods_it_has(capsys) -> None:
    rc, out, err = call(["bench", "--case", "antipodal_10", "--method", "vpfm", "--method",
                         "polytopic_vo", "--steps", "2", "--json"], capsys)
    assert rc == 0, err
    rows = [json.loads(ln) for ln in out.splitlines() if ln.strip()]
    assert "speedup_vs_paper_code" in rows[0] and "speedup_vs_paper_code" not in rows[1]


def test_a_reader_that_leaves_early_ends_the_cli_quietly(monkeypatch, capsys) -> None:
    """`coord methods --json | head -c 10`: a write into the closed pipe ends the CLI with exit
    141, stdout pointed at /dev/null (so the flush at exit raises nothing) and no traceback."""
    def closed_pipe(args):
        raise BrokenPipeError(32, "Broken pipe")

    redirected = []
    monkeypatch.setattr(cli, "_cmd_methods", closed_pipe)
    monkeypatch.setattr(cli.os, "dup2", lambda fd, fd2: redirected.append(fd2))
    monkeypatch.setattr(cli.sys, "stdout", type("Out", (), {"fileno": lambda self: 1})())
    assert cli.main(["methods", "--json"]) == 141
    assert redirected == [1] and capsys.readouterr().err == ""

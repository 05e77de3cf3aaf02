"""Tests for `coord sweep`: storage, resume after a stop or a kill, parallel runs, seeds."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
from shapely_oracle import min_gap, posed_shapes

from coord import cli
from coord.controllers import base as controllers
from coord.controllers.base import Command
from coord.experiments.provenance import platform_info
from coord.experiments.run import run_episode
from coord.experiments.store.results import ResultStore
from coord.experiments.sweep import run_seed
from coord.sim import scenarios
from coord.sim.record import TIMING_KEYS

ROOT = Path(__file__).resolve().parents[1]
ANTIPODAL = ROOT / "scenarios" / "antipodal.toml"
TIMING = TIMING_KEYS
VOLATILE = (*TIMING, "created_at", "versions", "git_rev")


def write_experiment(tmp_path: Path, *, name: str = "tiny", runs: int = 6, seed: int = 11,
                     radius: str = "[0.1]", t_max: str = "[3.0]",
                     methods: str = '["vpfm"]', grid: str = "") -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'''name = "{name}"
description = "a tiny test sweep"
scenario = "{ANTIPODAL}"
methods = {methods}
runs = {runs}
seed = {seed}

[grid]
radius = {radius}
t_max = {t_max}
{grid}
''')
    return str(path)


# robots too slow to reach their targets in t_max: an episode runs every step (for timeouts)
CRAWL = "v_max_range = [[0.02, 0.02]]"


def sweep(capsys, exp: str, db: Path, *extra: str) -> str:
    rc = cli.main(["sweep", exp, "--db", str(db), "--no-table", *extra])
    _out, err = capsys.readouterr()
    assert rc == 0, err
    return err


def rows(db: Path, experiment: str | None = None) -> list[dict]:
    with ResultStore(db) as store:
        return store.records(experiment)


def untimed(row: dict) -> dict:
    out = {k: v for k, v in row.items() if k not in VOLATILE}
    out["record"] = {k: v for k, v in row["record"].items() if k not in TIMING}
    return out


def key(row: dict) -> tuple:
    return row["experiment"], row["method"], tuple(sorted(row["params"].items())), row["run"]


def raw_count(db: Path) -> tuple[int, int]:
    """(rows, distinct keys), straight from SQLite."""
    conn = sqlite3.connect(str(db))
    try:
        n = conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
        k = conn.execute("SELECT COUNT(*) FROM (SELECT DISTINCT experiment, method, params, run "
                         "FROM episodes)").fetchone()[0]
    finally:
        conn.close()
    return n, k


# ---------------------------------------------------------------- store and resume


def test_sweep_stores_every_episode_and_resumes(tmp_path: Path, capsys) -> None:
    exp = write_experiment(tmp_path)
    db = tmp_path / "res.db"

    err = sweep(capsys, exp, db)
    assert "6 episodes run, 0 already stored" in err
    first = rows(db)
    assert [r["run"] for r in first] == list(range(6))
    for r in first:
        assert r["experiment"] == "tiny" and r["method"] == "vpfm"
        assert r["params"] == {"radius": 0.1, "t_max": 3.0}
        assert r["seed"] == run_seed(11, r["run"])
        # 3 s at <= 1 m/s cannot cover the 8 m to the antipode
        assert r["outcome"] == "deadlock" and r["steps"] == 30
        assert r["robot_convergence"] == 0.0 and r["record"]["outcome"] == r["outcome"]
        assert r["tpi_s"] == r["record"]["tpi_s"] and r["tpi_s"] > 0
    assert len({r["seed"] for r in first}) == 6

    err = sweep(capsys, exp, db)
    assert "0 episodes run, 6 already stored" in err
    assert rows(db) == first  # nothing re-run or rewritten (timings and created_at included)

    err = sweep(capsys, exp, db, "--runs", "8")
    assert "2 episodes run, 6 already stored" in err
    after = rows(db)
    assert [r["run"] for r in after] == list(range(8))
    assert after[:6] == first
    assert [r["seed"] for r in after[6:]] == [run_seed(11, 6), run_seed(11, 7)]
    assert raw_count(db) == (8, 8)

    # the table afterwards reports the stored experiment
    assert cli.main(["table", "--db", str(db)]) == 0
    assert "tiny" in capsys.readouterr().out


def test_stored_records_reproduce_with_the_stored_seed(tmp_path: Path, capsys) -> None:
    exp = write_experiment(tmp_path, runs=3)
    db = tmp_path / "res.db"
    sweep(capsys, exp, db)
    for r in rows(db):
        sc = scenarios.load(ANTIPODAL, r["params"])
        again = {**run_episode(sc, "vpfm", r["seed"]).record, "platform": platform_info()}
        assert {k: v for k, v in again.items() if k not in TIMING} == \
            {k: v for k, v in r["record"].items() if k not in TIMING}


@pytest.mark.parametrize("jobs", ["1", "2"])  # the serial and the process executor
def test_killed_sweep_resumes_without_loss_or_duplicates(tmp_path: Path, capsys,
                                                         jobs: str) -> None:
    runs = 30
    exp = write_experiment(tmp_path, name="killme", runs=runs, t_max="[6.0]")
    db = tmp_path / "kill.db"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "coord.cli", "sweep", exp, "--db", str(db),
                             "--jobs", jobs, "--no-table"], cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    stored = 0
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if db.exists():
                try:
                    conn = sqlite3.connect(str(db), timeout=1.0)
                    try:
                        stored = conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
                    finally:
                        conn.close()
                except sqlite3.OperationalError:
                    stored = 0  # the schema is not there yet
                if stored >= 2:
                    break
            time.sleep(0.005)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL

    before = rows(db)
    n_before = len(before)
    assert 2 <= n_before < runs
    assert raw_count(db) == (n_before, n_before)

    err = sweep(capsys, exp, db)
    assert f"{runs - n_before} episodes run, {n_before} already stored" in err
    after = rows(db)
    assert raw_count(db) == (runs, runs)
    assert sorted(r["run"] for r in after) == list(range(runs))
    assert len({key(r) for r in after}) == runs
    by_run = {r["run"]: r for r in after}
    for r in before:  # rows stored before the kill are kept as they were
        assert by_run[r["run"]] == r
    for r in after:
        assert r["seed"] == run_seed(11, r["run"])


def test_parallel_sweep_gives_the_serial_records(tmp_path: Path, capsys) -> None:
    exp = write_experiment(tmp_path, runs=3, radius="[0.1, 0.2]")
    serial, parallel = tmp_path / "serial.db", tmp_path / "parallel.db"
    sweep(capsys, exp, serial)
    err = sweep(capsys, exp, parallel, "--jobs", "2")
    assert "6 episodes run, 0 already stored" in err
    a, b = rows(serial), rows(parallel)
    assert len(a) == len(b) == 6
    assert [key(r) for r in a] == [key(r) for r in b]
    assert [untimed(r) for r in a] == [untimed(r) for r in b]
    # the radius really differs between grid points
    assert {r["params"]["radius"] for r in a} == {0.1, 0.2}
    # resuming the parallel store runs nothing
    assert "0 episodes run, 6 already stored" in sweep(capsys, exp, parallel, "--jobs", "2")


# ---------------------------------------------------------------- common random numbers


@dataclass(frozen=True)
class _StillConfig:
    pass


class _Still:
    """A test controller that commands zero velocity and remembers the worlds it was given."""

    name = "still"
    seen: ClassVar[list] = []

    def __init__(self, cfg: _StillConfig):
        self.cfg = cfg

    def reset(self, world, rng) -> None:
        _Still.seen.append(world.v_max.copy())

    def command(self, world, t: float) -> Command:
        return Command(np.zeros((world.n, 3)))


def _start_gap(radius: float) -> float:
    w = scenarios.build(scenarios.load(ANTIPODAL, {"radius": radius}), np.random.default_rng(0))
    return min_gap(posed_shapes(w.polygons, w.poses))


def test_seeds_are_shared_across_methods_and_grid_points(tmp_path: Path, capsys,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(controllers._REGISTRY, "still", (_Still, _StillConfig))
    monkeypatch.setattr(_Still, "seen", [])
    exp = write_experiment(tmp_path, runs=4, seed=5, radius="[0.1, 0.3]",
                           methods='["vpfm", "still"]')
    db = tmp_path / "res.db"
    err = sweep(capsys, exp, db)
    assert "16 episodes run, 0 already stored" in err
    got = rows(db)
    assert len(got) == 16
    assert {(r["method"], r["params"]["radius"]) for r in got} == \
        {(m, rad) for m in ("vpfm", "still") for rad in (0.1, 0.3)}
    for run in range(4):
        seeds = {r["seed"] for r in got if r["run"] == run}
        assert seeds == {run_seed(5, run)}
    assert len({run_seed(5, run) for run in range(4)}) == 4
    # the same seed gives the same initial draws to every method and grid point: the still
    # controller saw, for each run, the v_max that scenario.build draws from that seed
    draws = [tuple(scenarios.build(scenarios.load(ANTIPODAL),
                                   np.random.default_rng(run_seed(5, r))).v_max) for r in range(4)]
    assert sorted(tuple(v) for v in _Still.seen) == sorted(draws * 2)  # each run, both radii
    # robots that never move keep their start clearance (FCL in the sim vs shapely here)
    for r in got:
        if r["method"] == "still":
            assert r["outcome"] == "deadlock" and r["robot_convergence"] == 0.0
            assert r["min_clearance_m"] == pytest.approx(_start_gap(r["params"]["radius"]),
                                                         abs=1e-6)


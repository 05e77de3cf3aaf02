"""Sweeps that cannot lie: each test here reproduces a defect of the name-keyed store (resume
ignoring changes, no timeout, orphaned workers, misread store errors, duplicated work) through
the command line only, so it runs against any version of the code."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from test_sweep import ANTIPODAL, rows, write_experiment

from coord import cli
from coord.controllers import base as controllers
from coord.controllers.base import Command
from coord.experiments.store import results as store_module
from coord.experiments.sweep import run_seed

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


@dataclass(frozen=True)
class _StallConfig:
    block_alarm: bool = False  # also block SIGALRM (a stall the watchdog cannot interrupt)
    fail: bool = False         # raise instead of stalling


class _Stall:
    """A test controller that never returns from its first command (or raises)."""

    name = "stall"

    def __init__(self, cfg: _StallConfig):
        self.cfg = cfg

    def reset(self, world, rng) -> None:
        pass

    def command(self, world, t: float) -> Command:
        if self.cfg.fail:
            raise RuntimeError("planted failure")
        if self.cfg.block_alarm:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
        time.sleep(3600)
        return Command(np.zeros((world.n, 3)))


@pytest.fixture
def stall(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(controllers._REGISTRY, "stall", (_Stall, _StallConfig))


# ---------------------------------------------------------------- resume and grouping


def test_a_changed_seed_runs_new_episodes(tmp_path: Path, capsys) -> None:
    db = tmp_path / "r.db"
    exp = write_experiment(tmp_path, runs=2, seed=1)
    assert "2 episodes run, 0 already stored" in run_cli(capsys, "sweep", exp, "--db", str(db),
                                                         "--no-table")[2]
    exp = write_experiment(tmp_path, runs=2, seed=99)
    rc, _, err = run_cli(capsys, "sweep", exp, "--db", str(db), "--no-table")
    assert rc == 0 and "2 episodes run, 0 already stored" in err, err
    seeds = {r["seed"] for r in rows(db)}
    assert {run_seed(99, 0), run_seed(99, 1)} <= seeds


def test_an_edited_scenario_file_is_never_pooled(tmp_path: Path, capsys) -> None:
    scenario = tmp_path / "antipodal.toml"
    scenario.write_text(Path(ANTIPODAL).read_text())
    exp = tmp_path / "e.toml"
    exp.write_text(f'name = "e"\nscenario = "{scenario}"\nmethods = ["vpfm"]\nruns = 2\n'
                   'seed = 1\n[grid]\nt_max = [2.0]\n')
    db = tmp_path / "r.db"
    run_cli(capsys, "sweep", str(exp), "--db", str(db), "--no-table")
    scenario.write_text(scenario.read_text().replace("n_robots = 10", "n_robots = 4"))
    rc, out, err = run_cli(capsys, "sweep", str(exp), "--db", str(db))
    assert rc == 0 and "2 episodes run, 0 already stored" in err, err
    lines = [ln for ln in out.splitlines() if ln.startswith("| ") and "VPFM" in ln]
    assert len(lines) == 2, out  # one row per setting, 2 runs each, never one row of 4
    assert all("| 2 |" in ln for ln in lines) and "n_robots=4" in out and "n_robots=10" in out


# ---------------------------------------------------------------- timeouts and failures


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_stalling_controller_times_out_and_the_sweep_finishes(tmp_path: Path, capsys, stall,
                                                                jobs: str) -> None:
    exp = write_experiment(tmp_path, runs=2, methods='["vpfm", "stall"]')
    db = tmp_path / "r.db"
    t0 = time.monotonic()
    rc, out, err = run_cli(capsys, "sweep", exp, "--db", str(db), "--jobs", jobs,
                           "--episode-timeout", "0.5")
    assert time.monotonic() - t0 < 60
    assert rc == 1 and "2 failed or timed out" in err, err
    got = {(r["method"], r["run"]): r for r in rows(db)}
    assert len(got) == 4
    for run in range(2):
        assert got["stall", run]["outcome"] == "timeout" and "0.5 s" in got["stall", run]["error"]
        assert got["vpfm", run]["outcome"] == "deadlock"  # unchanged semantics
    assert "Timeout" in out and "| stall | 0 | 2 |" in out
    rc, _, err = run_cli(capsys, "sweep", exp, "--db", str(db), "--no-table")
    assert "0 episodes run, 4 already stored" in err  # a timeout is not retried silently


def test_a_stall_the_watchdog_cannot_interrupt_is_killed(tmp_path: Path, capsys, stall,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    from coord.experiments.executors import local

    monkeypatch.setattr(local, "GRACE_S", 0.5)
    exp = write_experiment(tmp_path, runs=1, methods='["stall"]')
    Path(exp).write_text(Path(exp).read_text() + "[method_params.stall]\nblock_alarm = true\n")
    db = tmp_path / "r.db"
    rc, _, err = run_cli(capsys, "sweep", exp, "--db", str(db), "--executor", "process",
                         "--episode-timeout", "0.5", "--no-table")
    assert rc == 1, err
    (row,) = rows(db)
    assert row["outcome"] == "timeout" and "killed" in row["error"]


def test_a_failing_episode_is_stored_with_its_error(tmp_path: Path, capsys, stall) -> None:
    exp = write_experiment(tmp_path, runs=3, methods='["stall"]')
    Path(exp).write_text(Path(exp).read_text() + "[method_params.stall]\nfail = true\n")
    db = tmp_path / "r.db"
    rc, out, err = run_cli(capsys, "sweep", exp, "--db", str(db))
    assert rc == 1 and "planted failure" in err
    assert all(r["outcome"] == "failed" and "planted failure" in r["error"] for r in rows(db))
    assert "| stall | 0, 3 failed |" in out
    assert "0 episodes run, 3 already stored" in run_cli(capsys, "sweep", exp, "--db", str(db),
                                                         "--no-table")[2]
    rc, _, err = run_cli(capsys, "sweep", exp, "--db", str(db), "--no-table", "--retry-failed")
    assert "3 episodes run, 0 already stored" in err and len(rows(db)) == 3


# ---------------------------------------------------------------- process hygiene


def _children(pid: int) -> set[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True,
                         text=True, check=False).stdout
    return {int(x) for x in out.split()}


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_end_with_their_driver(tmp_path: Path, sig: int) -> None:
    exp = write_experiment(tmp_path, runs=400, t_max="[20.0]")  # far more than a second's work
    db = tmp_path / "r.db"
    proc = subprocess.Popen([sys.executable, "-m", "coord.cli", "sweep", exp, "--db", str(db),
                             "--jobs", "2", "--no-table"], env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        workers: set[int] = set()
        while time.monotonic() < deadline and len(workers) < 2 and proc.poll() is None:
            workers = _children(proc.pid)
            time.sleep(0.1)
        assert len(workers) >= 2, "no workers seen"
        time.sleep(1.0)
        assert proc.poll() is None, "the sweep ended before the signal"
        os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    if sig == signal.SIGTERM:
        assert proc.returncode == 130 and "interrupted" in err and "rerun to resume" in err, err
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "workers outlived the driver"


# ---------------------------------------------------------------- the store


def test_a_read_only_database_is_refused_before_any_episode(tmp_path: Path, capsys,
                                                           monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    exp = write_experiment(tmp_path, runs=1)
    db = tmp_path / "r.db"
    run_cli(capsys, "sweep", exp, "--db", str(db), "--no-table")
    real = sqlite3.connect

    def read_only(path, *args, **kwargs):  # chmod does not stop root: open it read-only
        if str(path) == str(db):
            return real(f"file:{path}?mode=ro", *args, uri=True, **kwargs)
        return real(path, *args, **kwargs)

    monkeypatch.setattr(store_module.sqlite3, "connect", read_only)
    t0 = time.monotonic()
    rc, _, err = run_cli(capsys, "sweep", exp, "--db", str(db), "--runs", "4", "--no-table")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "writable" in err, err
    assert time.monotonic() - t0 < 10 and "episodes run" not in err


def test_a_busy_database_loses_no_result(tmp_path: Path, capsys,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    exp = write_experiment(tmp_path, runs=1)
    db = tmp_path / "r.db"
    run_cli(capsys, "sweep", exp, "--db", str(db), "--no-table")
    real = sqlite3.connect

    def impatient(path, *args, **kwargs):  # a short lock wait stands in for a long lock
        kwargs["timeout"] = 0.2
        return real(path, *args, **kwargs)

    holder = real(str(db), isolation_level=None, check_same_thread=False)
    holder.execute("BEGIN IMMEDIATE")  # another process holds the write lock for 2 s
    timer = threading.Timer(2.0, holder.execute, args=("COMMIT",))
    timer.start()
    monkeypatch.setattr(store_module.sqlite3, "connect", impatient)
    try:
        rc, _, err = run_cli(capsys, "sweep", exp, "--db", str(db), "--runs", "3", "--no-table")
    finally:
        timer.join()
        holder.close()
    assert rc == 0, err
    assert sorted(r["run"] for r in rows(db)) == [0, 1, 2]


def test_two_sweeps_on_one_database_share_the_work(tmp_path: Path) -> None:
    exp = write_experiment(tmp_path, runs=16, t_max="[8.0]")
    db = tmp_path / "r.db"
    argv = [sys.executable, "-m", "coord.cli", "sweep", exp, "--db", str(db), "--no-table"]
    procs = [subprocess.Popen(argv, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    errs = [p.communicate(timeout=300)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), errs
    ran = [int(e.split(" episodes run")[0].split()[-1]) for e in errs]
    assert sum(ran) == 16, errs
    assert sorted(r["run"] for r in rows(db)) == list(range(16))


# ---------------------------------------------------------------- inputs


def test_table_on_a_missing_database_creates_nothing(tmp_path: Path, capsys) -> None:
    rc, _, err = run_cli(capsys, "table", "--db", str(tmp_path / "typo" / "x.db"))
    assert rc == 2 and "x.db" in err
    assert not (tmp_path / "typo").exists()


def test_a_polygon_error_in_a_part_names_the_file(tmp_path: Path, capsys) -> None:
    text = (Path(ANTIPODAL).parent / "auto_assembly.toml").read_text()
    bad = tmp_path / "parts.toml"
    first = text.index("vertices = [[")
    end = text.index("\n", first)
    bad.write_text(text[:first] + "vertices = [[0.0, 0.0], [0.1, 0.0]]" + text[end:])
    rc, _, err = run_cli(capsys, "run", str(bad), "--method", "vpfm", "--seed", "1")
    assert rc == 2 and "parts.toml" in err and "part[0]" in err, err


@dataclass(frozen=True)
class _MarkConfig:
    path: str = ""


class _Mark:
    """A test controller that notes each episode it starts in a file, then stands still."""

    name = "mark"

    def __init__(self, cfg: _MarkConfig):
        self.cfg = cfg

    def reset(self, world, rng) -> None:
        with open(self.cfg.path, "a") as fh:
            fh.write("started\n")

    def command(self, world, t: float) -> Command:
        time.sleep(0.02)
        return Command(np.zeros((world.n, 3)))


def test_a_fatal_store_error_cancels_the_queued_work(tmp_path: Path, capsys,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    from coord.errors import CoordError
    from coord.experiments.store.results import ResultStore

    monkeypatch.setitem(controllers._REGISTRY, "mark", (_Mark, _MarkConfig))
    marks = tmp_path / "started.txt"
    exp = write_experiment(tmp_path, runs=16, methods='["mark"]', t_max="[1.0]")
    Path(exp).write_text(Path(exp).read_text() + f'[method_params.mark]\npath = "{marks}"\n')
    db = tmp_path / "r.db"
    real_put, calls = ResultStore.put, []

    def failing_put(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise CoordError("disk I/O error (planted)", file=str(db))
        return real_put(self, *args, **kwargs)

    monkeypatch.setattr(ResultStore, "put", failing_put)
    rc, _, err = run_cli(capsys, "sweep", exp, "--db", str(db), "--jobs", "2", "--no-table")
    assert rc == 2 and "planted" in err
    assert len(rows(db)) == 1
    started = marks.read_text().count("started")  # the warm-up's one-step episode included
    assert started <= 6, f"{started} of 16 episodes started after the store failed"

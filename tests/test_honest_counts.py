"""Outcomes and counts say what happened: an episode whose every solve failed is marked, two
sweeps sharing episodes both end complete, and a table says when it pooled several seeds."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest
from test_sweep import rows, write_experiment

from coord import cli
from coord.controllers import base as controllers
from coord.sim.protocol import Command, StepInfo

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


@dataclass(frozen=True)
class _FailingConfig:
    pass


class _Failing:
    """A controller whose every solve fails; its fallback holds every robot still."""

    name = "failing"

    def __init__(self, cfg: _FailingConfig):
        self.cfg = cfg

    def reset(self, world, rng) -> None:
        pass

    def command(self, world, t: float) -> Command:
        calls = [{"status": "NUMERICAL_ERROR", "build_s": 0.0, "solve_s": 1e-5,
                  "iterations": 3} for _ in range(world.n)]
        return Command(np.zeros((world.n, 3)), StepInfo(solver_calls=calls, fallbacks=world.n))


def test_an_episode_whose_every_solve_failed_is_said_and_counted(tmp_path, capsys,
                                                                 monkeypatch):
    monkeypatch.setitem(controllers._REGISTRY, "failing", (_Failing, _FailingConfig))
    exp = write_experiment(tmp_path, runs=2, methods='["vpfm", "failing"]', t_max="[1.0]")
    db = tmp_path / "r.db"
    assert cli.main(["sweep", exp, "--db", str(db)]) == 0
    out, err = capsys.readouterr()
    assert "2 in which every solver call failed" in err
    assert "| failing | 2, 2 unsolved |" in out and "| VPFM | 2 |" in out


def test_a_table_says_when_it_pools_several_seeds_per_run(tmp_path, capsys):
    db = tmp_path / "r.db"
    for seed in (1, 99):
        exp = write_experiment(tmp_path, runs=2, seed=seed)
        assert cli.main(["sweep", exp, "--db", str(db), "--no-table"]) == 0
    capsys.readouterr()
    assert cli.main(["table", "--db", str(db)]) == 0
    assert "| VPFM | 4, 4 pooled from several seeds per run |" in capsys.readouterr().out


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_two_sweeps_sharing_episodes_both_end_complete(tmp_path, jobs):
    runs = 10
    files = [write_experiment(tmp_path, name=name, runs=runs, t_max="[2.0]")
             for name in ("first", "second")]
    db = tmp_path / "shared.db"
    procs = [subprocess.Popen([sys.executable, "-m", "coord.cli", "sweep", f, "--db", str(db),
                               "--no-table", "--jobs", jobs], env=ENV, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for f in files]
    outs = [p.communicate(timeout=240) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    by_exp = {}
    for r in rows(db):
        by_exp.setdefault(r["experiment"], set()).add(r["run"])
    assert by_exp == {"first": set(range(runs)), "second": set(range(runs))}
    assert len({r["key"] for r in rows(db)}) == runs  # each episode run once

"""CBF-MPC's parallel solves (`cbf_mpc.pool`): the same commands and solver calls as solving
the robots in turn, and the worker count from COORD_NLP_WORKERS."""

from __future__ import annotations

import numpy as np
import pytest

from coord.controllers import make_controller
from coord.controllers.cbf_mpc import pool
from coord.errors import CoordError
from coord.sim.geometry import rectangle
from coord.sim.world import World

FAST = {"horizon": 6, "cbf_steps": 3}
SAME = ("status", "return_status", "success", "iterations", "attempts", "slots", "slack")


def _crossing(n: int = 4) -> World:
    """`n` squares on a circle of radius 0.5 m (0.2-0.3 m gaps), each heading for the
    opposite point: the barrier rows bind from the first step."""
    a = 2 * np.pi * np.arange(n) / n
    c = 0.5 * np.column_stack([np.cos(a), np.sin(a)])
    w = World(polygons=[rectangle(0.3, 0.3)] * n, poses=np.column_stack([c, np.zeros(n)]),
              targets=np.column_stack([-c, np.zeros(n)]), v_max=np.full(n, 0.8),
              omega_max=np.full(n, 2.0), sensing_radius=np.full(n, 2.0),
              buffer=np.full(n, 0.1))
    w.dt = 0.1
    return w


def _episode(monkeypatch, workers: str, options: dict, steps: int = 6):
    monkeypatch.setenv(pool.ENV, workers)
    world = _crossing()
    ctrl = make_controller("cbf_mpc", {**FAST, **options})
    ctrl.reset(world, np.random.default_rng(0))
    used = ctrl.workers
    commands, calls = [], []
    for k in range(steps):
        cmd = ctrl.command(world, k * world.dt)
        commands.append(cmd.velocities.copy())
        calls += cmd.info.solver_calls
        world.step(cmd.velocities, world.dt)
    ctrl.close()
    return used, np.array(commands), calls


@pytest.mark.parametrize("options", [{}, {"warm_start": True}], ids=["cold", "warm"])
def test_parallel_solves_give_the_serial_commands_bit_for_bit(monkeypatch, options):
    n1, serial, calls1 = _episode(monkeypatch, "1", options)
    n2, parallel, calls2 = _episode(monkeypatch, "2", options)
    assert (n1, n2) == (1, 2)
    assert np.abs(serial).max() > 0.05  # the robots move: a real comparison
    np.testing.assert_array_equal(parallel, serial)
    assert [c["robot"] for c in calls2] == [c["robot"] for c in calls1]
    for a, b in zip(calls1, calls2):
        assert {k: a[k] for k in SAME} == {k: b[k] for k in SAME}


def test_worker_count_from_the_environment(monkeypatch):
    monkeypatch.setenv(pool.ENV, "3")
    assert pool.worker_count(10) == 3
    assert pool.worker_count(2) == 2  # at most one per robot
    monkeypatch.setattr(pool.mp, "current_process", lambda: type("P", (), {"daemon": True}))
    assert pool.worker_count(10) == 1  # a daemonic process may not start solver processes
    monkeypatch.undo()
    monkeypatch.setenv(pool.ENV, "auto")
    monkeypatch.setattr(pool.mp, "parent_process", lambda: object())  # an executor's worker
    assert pool.worker_count(10) == 1
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv(pool.ENV, bad)
        with pytest.raises(CoordError, match=pool.ENV):
            pool.worker_count(10)


def test_closing_mid_step_stops_the_solver_processes(monkeypatch):
    monkeypatch.setenv(pool.ENV, "2")
    world = _crossing()
    ctrl = make_controller("cbf_mpc", FAST)
    ctrl.reset(world, np.random.default_rng(0))
    procs = list(ctrl.pool.procs)
    assert len(procs) == 2 and all(p.is_alive() for p in procs)
    for i in range(world.n):  # a step abandoned before its results are read (a timeout)
        ctrl.pool.submit(i, ctrl._prepare(world, i, {})[0])
    ctrl.close()
    assert ctrl.workers == 1 and not any(p.is_alive() for p in procs)


def test_solver_processes_exit_when_the_controller_process_is_killed(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "owner.py"
    script.write_text("import sys, time\nfrom coord.controllers.cbf_mpc.pool import SolvePool\n"
                      "p = SolvePool([None, None], 2)\n"
                      "print(' '.join(str(q.pid) for q in p.procs), flush=True)\n"
                      "time.sleep(60)\n")
    owner = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    children = [int(pid) for pid in owner.stdout.readline().split()]
    assert len(children) == 2
    owner.send_signal(signal.SIGKILL)
    owner.wait()

    def alive(pid: int) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        with open(f"/proc/{pid}/stat") as f:  # a zombie awaiting its reaper counts as gone
            return f.read().split(")")[-1].split()[0] != "Z"

    deadline = time.monotonic() + 10.0
    while any(alive(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = [pid for pid in children if alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, "solver processes outlived their controller"


def test_a_solver_process_that_died_idle_gives_a_clear_error():
    p = pool.SolvePool([None], 1)
    p.procs[0].kill()
    p.procs[0].join()
    with pytest.raises(RuntimeError, match="solver process died before solving robot 0"):
        p.submit(0, [])
        p.results()
    p.close()


def test_a_ray_worker_solves_the_robots_in_turn(monkeypatch):
    import importlib
    import sys

    monkeypatch.setenv(pool.ENV, "auto")
    monkeypatch.delitem(sys.modules, "coord.experiments.executors.ray_worker", raising=False)
    importlib.import_module("coord.experiments.executors.ray_worker")  # what a Ray worker imports first
    assert pool.worker_count(10) == 1

"""Two code trees timed step by step on the same closed loop (what whole `coord bench` runs,
whose medians swing by tens of percent on this machine, cannot resolve).

    OPENBLAS_NUM_THREADS=1 python benchmarks/lockstep_bench.py OLD_TREE NEW_TREE \
        [--case lattice_200] [--method vpfm_qp] [--steps 200] [--turn 10]

Each tree (a directory holding `coord/`, e.g. `git archive REV | tar -x -C DIR`) runs in a
process of its own the bench's closed loop of `--case` (`coord.diagnostics.bench`: seed 0, one
warm-up call, the world stepped, the scenario's processes run) under `--method` with its
default config. The two take turns of `--turn` steps, which one goes first alternating, so
both meet the same machine within a fraction of a second; both see the same states as long as
their commands agree, which every turn checks (the first commands of its last step). Printed:
each tree's median ms per step and the median over the steps of NEW's time / OLD's time on
that step. Run it with one tree on both sides to see the harness's own spread.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

WORKER = r"""
import json, sys, time
import numpy as np
from coord.controllers import make_controller
from coord.diagnostics import bench
from coord.sim import scenarios
case = {c.name: c for c in bench.CASES}[sys.argv[1]]
try:  # where the tree ships its scenario files
    from coord.diagnostics.shipped import scenario_file
    path = scenario_file(case.scenario)
except ImportError:
    path = bench.SCENARIOS / case.scenario
sc = scenarios.load(path, case.overrides)
rng = np.random.default_rng(0)
world = scenarios.build(sc, rng)
ctrl = make_controller(sys.argv[2])
ctrl.reset(world, rng)
try:
    from coord.sim.heap import keep_heap  # as bench._closed_loop, where the tree has it
    keep_heap()
except ImportError:
    pass
ctrl.command(world, 0.0)
world.dt, k = sc.dt, 0
print("ready", flush=True)
for line in sys.stdin:
    times = []
    for _ in range(int(line)):
        for proc in world.processes:
            proc.before_command(world, k * sc.dt)
        t0 = time.perf_counter()
        cmd = ctrl.command(world, k * sc.dt)
        times.append(time.perf_counter() - t0)
        world.step(cmd.velocities, sc.dt)
        for proc in world.processes:
            proc.after_step(world, (k + 1) * sc.dt)
        k += 1
    print(json.dumps([times, cmd.velocities[:3].ravel().tolist()]), flush=True)
"""


def start(tree: str, case: str, method: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": tree, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-c", WORKER, case, method], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=env, cwd=tree)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return proc


def turn(proc: subprocess.Popen, steps: int) -> tuple[list[float], list[float]]:
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdin.write(f"{steps}\n")
    proc.stdin.flush()
    times, command = json.loads(proc.stdout.readline())
    return times, command


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--case", default="lattice_200")
    ap.add_argument("--method", default="vpfm_qp")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--turn", type=int, default=10)
    a = ap.parse_args()
    old, new = (start(tree, a.case, a.method) for tree in (a.old, a.new))
    t_old: list[float] = []
    t_new: list[float] = []
    equal = True
    for i in range(a.steps // a.turn):
        got = {}
        for proc in ((old, new) if i % 2 == 0 else (new, old)):
            got[proc.pid] = turn(proc, a.turn)
        t_old += got[old.pid][0]
        t_new += got[new.pid][0]
        equal &= got[old.pid][1] == got[new.pid][1]
    for proc in (old, new):
        assert proc.stdin is not None
        proc.stdin.close()
        proc.wait()
    ratio = statistics.median(n / o for n, o in zip(t_new, t_old))
    print(f"{a.case} {a.method}: old median {1e3 * statistics.median(t_old):.3f} ms, new median "
          f"{1e3 * statistics.median(t_new):.3f} ms, median new/old per step {ratio:.3f} over "
          f"{len(t_old)} steps; commands equal at every turn: {equal}")


if __name__ == "__main__":
    main()

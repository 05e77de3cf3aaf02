"""`coord.sim.heap.keep_heap`: glibc's M_TOP_PAD set once per process, by every closed loop."""

from __future__ import annotations

import platform

import numpy as np
import pytest

from coord.controllers import make_controller
from coord.harness import bench
from coord.sim import heap, loop, scenarios


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_keep_heap_is_taken_by_glibc_and_idempotent():
    assert heap.keep_heap() is True
    assert heap.keep_heap() is True


def test_episodes_and_the_bench_keep_the_heap(monkeypatch):
    calls = []
    monkeypatch.setattr(loop, "keep_heap", lambda: calls.append("loop") or True)
    monkeypatch.setattr(bench, "keep_heap", lambda: calls.append("bench") or True)
    sc = scenarios.load(bench.SCENARIOS / "antipodal.toml", {"radius": 0.9})
    rng = np.random.default_rng(0)
    world = scenarios.build(sc, rng)
    ctrl = make_controller("vpfm")
    ctrl.reset(world, rng)
    loop.simulate(world, ctrl, sc.dt, 2)
    bench.time_case(bench.CASES[0], "vpfm", steps=2)
    assert calls == ["loop", "bench"]

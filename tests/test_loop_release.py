"""`run_episode` ends every controller's episode with its `close()` (CBF-MPC's solver
processes), also when the episode raises."""

from __future__ import annotations

from pathlib import Path

import pytest

from coord.controllers import make_controller
from coord.experiments import run as loop
from coord.sim import scenarios

ROOT = Path(__file__).resolve().parents[1]


class Counting:
    """A real controller whose `close` calls are counted; `fail_at` makes `command` raise."""

    def __init__(self, fail: bool = False) -> None:
        self.inner, self.fail, self.closed = make_controller("vpfm"), fail, 0

    def reset(self, world, rng):
        self.inner.reset(world, rng)

    def command(self, world, t):
        if self.fail:
            raise RuntimeError("broken controller")
        return self.inner.command(world, t)

    def close(self) -> None:
        self.closed += 1


@pytest.mark.parametrize("fail", [False, True])
def test_run_episode_closes_the_controller(monkeypatch, fail):
    made: list[Counting] = []
    monkeypatch.setattr(loop, "make_controller", lambda *a, **k: made.append(Counting(fail))
                        or made[-1])
    sc = scenarios.load(ROOT / "scenarios" / "antipodal.toml", {"radius": 0.1, "t_max": 0.5})
    if fail:
        with pytest.raises(RuntimeError, match="broken controller"):
            loop.run_episode(sc, "vpfm", 0)
    else:
        assert loop.run_episode(sc, "vpfm", 0).record["steps"] > 0
    assert [c.closed for c in made] == [1]

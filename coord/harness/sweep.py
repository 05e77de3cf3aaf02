"""Monte-Carlo sweeps: experiment files, seeded episodes, executors and resumable storage.

An experiment file names a scenario file, the methods, a grid of scenario keys, the number of
runs and a base seed. Run r of every (method, grid point) gets the same integer seed, drawn
from `SeedSequence(seed, spawn_key=(r,))`, so methods meet the same initial conditions (common
random numbers, a paired comparison). Each finished episode is committed to the store at once;
a sweep skips the keys already stored, so a killed sweep resumes with nothing lost or doubled.
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from coord import config, presets
from coord.controllers import base as controllers
from coord.errors import CoordError
from coord.harness.store import ResultStore, canonical_params
from coord.sim import scenarios
from coord.sim.loop import run_episode


@dataclass(frozen=True)
class Experiment:
    """A parsed experiment file (paths resolved relative to it)."""

    name: str                          # store key; a paper table id ("table1") gets its numbers
    scenario: str                      # scenario file, relative to the experiment file
    methods: tuple[str, ...]
    runs: int
    seed: int
    grid: dict[str, list[Any]] = field(default_factory=dict)      # scenario key -> values
    method_params: dict[str, dict[str, Any]] = field(default_factory=dict)  # method -> config
    description: str = ""

    def check(self) -> Iterator[tuple[str, str]]:
        if self.runs < 1:
            yield "runs", f"must be at least 1, got {self.runs}"
        if self.seed < 0:
            yield "seed", f"must be a non-negative integer, got {self.seed}"
        if not self.methods:
            yield "methods", "name at least one method"
        for key, values in self.grid.items():
            if not isinstance(values, list) or not values:
                yield f"grid.{key}", "must be a non-empty list of values"
        for method in self.method_params:
            if method not in self.methods:
                yield f"method_params.{method}", f"{method!r} is not in methods"


@dataclass(frozen=True)
class Job:
    """One episode to run: everything a worker process needs, and the store key."""

    scenario_path: str
    overrides: dict[str, Any]
    method: str
    method_params: dict[str, Any]
    run: int
    seed: int

    @property
    def params(self) -> dict[str, Any]:
        return {**self.overrides, **{f"{self.method}.{k}": v for k, v in self.method_params.items()}}


def load_experiment(path: str | Path) -> tuple[Experiment, Path]:
    """Parse and validate an experiment file; returns it and its scenario path."""
    data = config.read_toml(path)
    exp = config.build(Experiment, data, file=str(path))
    scenario_path = (Path(path).parent / exp.scenario).resolve()
    for method in exp.methods:
        params, scen = presets.expand(method, exp.method_params.get(method), file=str(path),
                                      field=f"method_params.{method}.preset")
        try:
            cfg = controllers.make_controller(method, params, source=str(path)).cfg
        except CoordError as err:
            raise CoordError(err.problem, file=str(path),
                             field=f"methods: {err.field}" if err.field else "methods") from None
        for point in grid_points(exp):
            # every grid point must be a valid scenario (with the preset's scenario keys)
            sc = scenarios.load(scenario_path, {**scen, **point},
                                overrides_from=f"{path} [grid]")
            for key, problem in getattr(cfg, "check_scenario", lambda _: ())(sc):
                raise CoordError(problem, file=str(path), field=f"method_params.{method}.{key}")
    return exp, scenario_path


def grid_points(exp: Experiment) -> list[dict[str, Any]]:
    keys = sorted(exp.grid)
    return [dict(zip(keys, values)) for values in itertools.product(*(exp.grid[k] for k in keys))]


def run_seed(base_seed: int, run: int) -> int:
    """The integer seed of run `run` (the same for every method and grid point)."""
    return int(np.random.SeedSequence(base_seed, spawn_key=(run,)).generate_state(1)[0])


def jobs(exp: Experiment, scenario_path: Path, runs: int | None = None) -> list[Job]:
    """Every episode of the experiment, presets expanded (stored parameters are explicit; a
    grid key wins over a preset's scenario key)."""
    n = exp.runs if runs is None else runs
    out = []
    for method in exp.methods:
        params, scen = presets.expand(method, exp.method_params.get(method, {}))
        out += [Job(str(scenario_path), {**scen, **point}, method, params, r,
                    run_seed(exp.seed, r)) for point in grid_points(exp) for r in range(n)]
    return out


def execute(job: Job) -> dict[str, Any]:
    """Run one job (in this process or a worker)."""
    scenario = scenarios.load(job.scenario_path, job.overrides)
    return run_episode(scenario, job.method, job.seed, job.method_params).record


def sweep(path: str | Path, store: ResultStore, *, runs: int | None = None, jobs_n: int = 1,
          progress: bool = True) -> tuple[int, int, list[str]]:
    """Run every job of the experiment not yet in `store`; returns (done before, run now,
    errors). An episode that raises is reported, not stored, and retried by the next sweep."""
    exp, scenario_path = load_experiment(path)
    todo_all = jobs(exp, scenario_path, runs)
    done = store.done_keys(exp.name)
    todo = [j for j in todo_all if (j.method, canonical_params(j.params), j.run) not in done]
    errors: list[str] = []
    bar = tqdm(total=len(todo), desc=exp.name, disable=not progress or not todo,
               file=sys.stderr, unit="ep")

    def finish(job: Job, record: dict[str, Any] | None, exc: BaseException | None) -> None:
        if exc is not None:
            errors.append(f"{job.method} {job.params} run {job.run}: {type(exc).__name__}: {exc}")
        else:
            store.put(exp.name, job.method, job.params, job.run, job.seed, record)
        bar.update(1)

    if jobs_n <= 1:
        for job in todo:
            try:
                finish(job, execute(job), None)
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as exc:  # noqa: BLE001 - one broken episode must not end the sweep
                finish(job, None, exc)
    else:
        with ProcessPoolExecutor(max_workers=jobs_n) as pool:
            futures = {pool.submit(execute, job): job for job in todo}
            for fut in as_completed(futures):
                exc = fut.exception()
                finish(futures[fut], None if exc else fut.result(), exc)
    bar.close()
    return len(todo_all) - len(todo), len(todo), errors

"""Monte-Carlo sweeps: experiment files, seeded episodes, content-keyed resumable storage.

An experiment file names a scenario file, the methods, a grid of scenario keys, the number of
runs and a base seed; `name` is its identity and `table` the paper table it is compared with.
Run r of every (method, grid point) gets the same integer seed, drawn from
`SeedSequence(seed, spawn_key=(r,))`, so methods meet the same initial conditions (common
random numbers, a paired comparison). Every job is resolved (`episodes.Resolver`) and keyed by
its content; a sweep runs only the keys not yet stored (an episode stored for another
experiment is linked, not run again), claims each before running it, and commits each result
as it arrives, so a killed sweep resumes with nothing lost or doubled and a changed file means
new episodes. Failed and timed-out episodes are stored with their error and not retried unless
asked (`retry_failed`).
"""

from __future__ import annotations

import dataclasses
import itertools
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from coord import config, presets
from coord.controllers import base as controllers
from coord.errors import CoordError
from coord.experiments import plugins
from coord.experiments.episodes import Job, Resolver, Task
from coord.experiments.executors import task as tasks
from coord.experiments.executors.local import SerialExecutor
from coord.experiments.store.results import ResultStore
from coord.experiments.store.rows import canonical_params
from coord.sim import scenarios
from coord.sim.record import every_solve_failed

MAX_RUNS = 100_000
WAIT_POLL_S = 0.5  # how often a sweep looks for episodes another sweep is running
NO_RESULT = (tasks.FAILED, tasks.TIMEOUT)


@dataclass(frozen=True)
class Experiment:
    """A parsed experiment file (paths resolved relative to it)."""

    name: str                          # the experiment's identity (unique per file)
    scenario: str                      # scenario file, relative to the experiment file
    methods: tuple[str, ...]
    runs: int
    seed: int
    grid: dict[str, list[Any]] = field(default_factory=dict)      # scenario key -> values
    method_params: dict[str, dict[str, Any]] = field(default_factory=dict)  # method -> config
    description: str = ""
    table: str = ""                    # the paper table ("table1") it is compared with;
    # empty: the name is the table (files that predate the key)
    plugins: tuple[str, ...] = ()      # modules to import first (`coord.experiments.plugins`)

    @property
    def table_id(self) -> str:
        return self.table or self.name

    def check(self) -> Iterator[tuple[str, str]]:
        for key in ("name", "table"):  # both become file names (tables, figures)
            value = getattr(self, key)
            problem = config.file_name_problem(value) if value or key == "name" else None
            if problem:
                yield key, problem
        if self.runs < 1:
            yield "runs", f"must be at least 1, got {self.runs}"
        if self.seed < 0:
            yield "seed", f"must be a non-negative integer, got {self.seed}"
        if not self.methods:
            yield "methods", "name at least one method"
        dup = sorted({m for m in self.methods if self.methods.count(m) > 1})
        if dup:
            yield "methods", f"lists {', '.join(dup)} more than once"
        if self.runs > MAX_RUNS:
            yield "runs", f"at most {MAX_RUNS}, got {self.runs}"
        for key, values in self.grid.items():
            if not isinstance(values, list) or not values:
                yield f"grid.{key}", "must be a non-empty list of values"
            elif len({canonical_params({"v": v}) for v in values}) < len(values):
                yield f"grid.{key}", f"lists a value more than once: {values}"
        for method in self.method_params:
            if method not in self.methods:
                yield f"method_params.{method}", f"{method!r} is not in methods"


def load_experiment(path: str | Path) -> tuple[Experiment, Path]:
    """Parse and validate an experiment file; returns it and its scenario path (relative
    paths and plugins are found from the file's folder)."""
    data = config.read_toml(path)
    if isinstance(data.get("plugins"), list):  # imported first: they may register methods
        plugins.load(data["plugins"], Path(path).parent, file=str(path))
    exp = config.build(Experiment, data, file=str(path))
    return exp, validate(exp, Path(path).parent, str(path))


def prepare(exp: Experiment) -> tuple[Experiment, Path]:
    """An `Experiment` built in Python, checked as a file's would be (paths and plugins
    relative to the working directory); returns it (fields coerced) and its scenario path."""
    source = f"Experiment {getattr(exp, 'name', '')!r}"
    plugins.load(list(exp.plugins), Path.cwd(), file=source)
    exp = config.build(Experiment, dataclasses.asdict(exp), file=source)
    return exp, validate(exp, Path.cwd(), source)


def validate(exp: Experiment, base: Path, path: str) -> Path:
    """Every method, preset and grid point of `exp` valid and buildable; its scenario path."""
    scenario_path = (base / exp.scenario).resolve()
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
    for point in grid_points(exp):
        # ... and its world buildable
        sc = scenarios.load(scenario_path, point, overrides_from=f"{path} [grid]")
        try:
            scenarios.build(sc, np.random.default_rng(0))
        except CoordError as err:
            raise CoordError(err.problem, file=f"{path} [grid] {point}" if point else
                             str(scenario_path), field=err.field) from None
    return scenario_path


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
        out += [Job(exp.name, exp.table_id, str(scenario_path), {**scen, **point}, method,
                    params, r, run_seed(exp.seed, r), plugins.loaded(exp.plugins))
                for point in grid_points(exp) for r in range(n)]
    return out


@dataclass
class SweepResult:
    """What one sweep of one experiment did."""

    stored: int = 0             # episodes found stored for this experiment
    run: int = 0                # episodes run now
    linked: int = 0             # stored for another experiment, now for this one too
    elsewhere: int = 0          # claimed by another live sweep (waited for, then linked)
    unsolved: int = 0           # run now, every solver call failed (`every_solve_failed`)
    failures: list[str] = field(default_factory=list)  # failed or timed-out episodes now

    def summary(self) -> str:
        text = f"{self.run} episodes run, {self.stored} already stored"
        if self.linked:
            text += f", {self.linked} taken from other experiments"
        if self.elsewhere:
            text += f", {self.elsewhere} waited for while another sweep ran them"
        if self.unsolved:
            text += (f", {self.unsolved} in which every solver call failed (their outcome "
                     "is the fallback's; the tables count them as unsolved)")
        if self.failures:
            text += f", {len(self.failures)} failed or timed out"
        return text


def sweep(experiment: str | Path | Experiment, store: ResultStore, *, runs: int | None = None,
          executor: tasks.Executor | None = None, progress: bool = True,
          retry_failed: bool = False, timeout: float | None = tasks.DEFAULT_TIMEOUT_S
          ) -> SweepResult:
    """Run every episode of the experiment (a file, or an `Experiment`) whose key is not
    stored for it (module docstring)."""
    exp, scenario_path = (prepare(experiment) if isinstance(experiment, Experiment)
                          else load_experiment(experiment))
    executor = executor or SerialExecutor(timeout=timeout)
    resolver = Resolver()
    pairs = [(job, resolver.resolve(job)) for job in jobs(exp, scenario_path, runs)]
    if retry_failed:
        mine = {r["key"] for r in store.records(exp.name) if r["outcome"] in NO_RESULT}
        store.delete(exp.name, mine)
    index = store.index()
    result = SweepResult()
    todo: dict[str, tuple[Job, Task]] = {}
    for job, task in pairs:
        where = index.get(task.key, set())
        if exp.name in where:
            result.stored += 1
        elif where:
            result.linked += store.link(exp.name, exp.table_id, task.key, job.params, job.run)
        else:
            todo.setdefault(task.key, (job, task))
    if todo and hasattr(executor, "prepare"):
        executor.prepare()  # e.g. start a local Ray now that there is work for it
    if todo and getattr(executor, "warm", False):
        tasks.warm_up([t for _, t in todo.values()], timeout,
                      in_process=getattr(executor, "warm_in_process", False))
    stale_after = 2 * (timeout or tasks.DEFAULT_TIMEOUT_S) + 600.0
    pending, waited = dict(todo), set()

    def claimed(waiting: dict[str, tuple[Job, Task]]) -> Iterator[Task]:
        for key, (job, task) in pending.items():
            state = store.claim(key, stale_after)
            if state == "claimed":
                yield task
            elif state == "stored":  # by another sweep, since this one started
                result.linked += store.link(exp.name, exp.table_id, key, job.params, job.run)
                bar.update(1)
            else:  # another live sweep runs it: wait for its row (or its claim to lapse)
                waiting[key] = (job, task)
                if key not in waited:
                    waited.add(key)
                    result.elsewhere += 1

    bar = tqdm(total=len(todo), desc=exp.name, disable=not progress or not todo,
               file=sys.stderr, unit="ep")
    try:
        while pending:
            waiting: dict[str, tuple[Job, Task]] = {}
            for task, record in executor.run(claimed(waiting)):
                job = todo[task.key][0]
                store.put(exp.name, exp.table_id, task.key, job.method, job.params,
                          task.settings, job.run, job.seed, record)
                result.run += 1
                if record.get("outcome") in NO_RESULT:
                    result.failures.append(f"{exp.name}: {job.method} {job.params} run "
                                           f"{job.run}: {record['outcome']}: "
                                           f"{record.get('error')}")
                elif every_solve_failed(record):
                    result.unsolved += 1
                bar.update(1)
            pending = waiting
            if pending:
                time.sleep(WAIT_POLL_S)
    finally:
        bar.close()
        store.release_claims()
    return result



"""coord's Python API (re-exported by `import coord`); the command line is a thin caller of it.

    sc = coord.load_scenario("scenarios/antipodal.toml", radius=0.3, n_robots=6)
    ep = coord.run_episode(sc, "vpfm_qp", seed=1, constraints=["robots", "omega", "speed"])
    exp = coord.Experiment(name="mine", scenario="scenarios/antipodal.toml",
                           methods=["vpfm", "vpf"], runs=20, seed=1, grid={"radius": [0.3]})
    coord.sweep(exp, db="mine.db", jobs=2)
    df = coord.results("mine.db")

Keys resolve in one place (`split_keys`): explicit scenario keys win over a preset's scenario
keys, which win over the scenario's own values; controller keys win over the preset's.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from coord import config, presets
from coord.controllers import base as controllers
from coord.errors import CoordError
from coord.experiments import plugins as plugin_modules
from coord.experiments.executors import task as tasks
from coord.experiments.sweep import Experiment, SweepResult
from coord.sim import scenarios

if TYPE_CHECKING:
    import pandas

    from coord.experiments.run import Episode

DEFAULT_DB = "results/results.db"


def load_scenario(path: str | Path, **keys: Any) -> Any:
    """A scenario file with `keys` (its keys as keywords) applied and validated."""
    return scenarios.load(path, keys, overrides_from=f"{path} (keywords)")


def split_keys(method: str, scenario: Any, keys: dict[str, Any], *, source: str
               ) -> tuple[Any, dict[str, Any]]:
    """`keys` split into `scenario` with its keys applied (a preset's scenario keys under the
    explicit ones) and `method`'s controller keys (a preset expanded; unknown keys refused)."""
    scen_keys = set(config.field_names(type(scenario)))
    ctrl_keys = controllers.config_keys(method) | {presets.PRESET_KEY}
    scen, ctrl = {}, {}
    for key, value in keys.items():
        if key in scen_keys:
            scen[key] = value
        elif key in ctrl_keys:
            ctrl[key] = value
        else:
            raise CoordError(f"unknown key {key!r}: not a scenario key "
                             f"({', '.join(sorted(scen_keys))}) nor a {method} key "
                             f"({', '.join(sorted(ctrl_keys))})", field=source)
    ctrl, preset_scen = presets.expand(method, ctrl, file=source)  # explicit keys win
    merged = {**preset_scen, **scen}
    if merged:
        scenario = config.build(type(scenario), merged, base=scenario, file=source)
    return scenario, ctrl


def run_episode(scenario: Any, method: str, seed: int = 0, *, keep_trajectory: bool = False,
                plugins: tuple[str, ...] | list[str] = (), source: str = "keywords",
                **keys: Any) -> Episode:
    """One seeded episode of `method`: `keys` are its controller keys (and scenario keys,
    applied over `scenario`); `plugins` are imported first. `ep.record` is the record `coord
    run --json` prints."""
    from coord.experiments.run import run_episode as run

    plugin_modules.load(list(plugins), Path.cwd(), file=source)
    controllers.config_class(method)  # an unknown method: a clear error before anything
    scenario, ctrl = split_keys(method, scenario, keys, source=source)
    cfg = controllers.make_controller(method, ctrl, source=source).cfg  # validated first
    for key, problem in getattr(cfg, "check_scenario", lambda sc: ())(scenario):
        raise CoordError(problem, field=f"{source}: {key}")
    return run(scenario, method, seed, ctrl, keep_trajectory=keep_trajectory)


def sweep(experiment: str | Path | Experiment, db: str | Path = DEFAULT_DB, *, jobs: int = 1,
          executor: str | None = None, runs: int | None = None,
          timeout: float = tasks.DEFAULT_TIMEOUT_S, retry_failed: bool = False,
          address: str | None = None, keep_warm: float = 0.0, progress: bool = True
          ) -> SweepResult:
    """Run an experiment (a file or an `Experiment`) into the store `db`: the episodes not
    stored yet, on `executor` ("serial", "process", "ray"; default: process for jobs > 1)."""
    from coord.experiments.executors import registry
    from coord.experiments.store.results import ResultStore
    from coord.experiments.sweep import sweep as run_sweep

    if not isinstance(experiment, (str, Path, Experiment)):
        raise CoordError(f"an experiment file or coord.Experiment, got "
                         f"{type(experiment).__name__}", field="experiment")
    name = executor or ("process" if jobs > 1 else "serial")
    runner = registry.make_executor(name, jobs=jobs, timeout=timeout, address=address,
                                    keep_warm=keep_warm)
    with registry.session(runner), ResultStore(db, writable=True) as store:
        return run_sweep(experiment, store, runs=runs, executor=runner, timeout=timeout,
                         retry_failed=retry_failed, progress=progress)


def results(db: str | Path = DEFAULT_DB) -> pandas.DataFrame:
    """The store's episodes as one tidy row each: experiment, table, method, key, run, seed,
    the experiment's parameters (columns ``param.<key>``) and the record's fields (nested
    ones as ``solver.calls``, ``platform.class``, ...)."""
    import pandas as pd

    from coord.experiments.store.results import ResultStore

    with ResultStore(db, create=False) as store:
        rows = store.records()
    flat = [{"experiment": r["experiment"], "table": r["table_id"], "method": r["method"],
             "key": r["key"], "run": r["run"], "seed": r["seed"],
             "git_rev": r["git_rev"], "created_at": r["created_at"],
             **{f"param.{k}": _cell(v) for k, v in r["params"].items()},
             **{k: v for k, v in r["record"].items() if k not in ("seed", "method")}}
            for r in rows]
    return pd.json_normalize(flat, sep=".") if flat else pd.DataFrame(
        columns=["experiment", "table", "method", "key", "run", "seed", "outcome"])


def _cell(value: Any) -> Any:
    """A parameter value as one cell (lists and tables as their canonical JSON)."""
    if isinstance(value, (list, dict)):
        return json.dumps(value, sort_keys=True)
    return value


register_controller = controllers.register
register_family = scenarios.family


def register_block(name: str, config_cls: type) -> Any:
    """Class decorator: a VPFM-QP constraint block by `name` with its config dataclass."""
    from coord.controllers.qp.constraints import block

    return block(name, config_cls)


"""Episodes: what one run of a sweep is, how it resolves, and its content key.

`resolve(job)` is the one place where an experiment's job becomes the objects that run it: the
scenario dataclass after the grid overrides (and anything a scenario loader expands), the
method, and its controller config after the experiment's overrides (and anything
`make_controller` expands, such as presets). The episode key and the execution both use it,
so whatever the resolution does is keyed.

The key is the SHA-256 of the canonical JSON of ``{"format": RECORD_FORMAT, "seed": seed,
"settings": {"scenario": its fields, "method": name, "config": its fields, "plugins": the
sources of the plugins it uses, if any}}``, where a field declared with `config.option` is left
out while it sits at its neutral value. So a new option whose default keeps the old behaviour
leaves every stored key as it was, and an episode at any other value of it is keyed apart;
a field added without `option` is keyed at every value (stored episodes then run again: never
a stale reuse). The stored settings hold every field. The key covers the inputs, not the
code: a behaviour change without a new setting needs a new RECORD_FORMAT (or a new results
file). File paths and experiment names are not keyed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

from coord import config
from coord.controllers import base as controllers
from coord.experiments.plugins import Plugin, owner
from coord.sim import scenarios

RECORD_FORMAT = 2  # 1: the legacy store (keyed by experiment name and params); 2: content keys


@dataclass(frozen=True)
class Job:
    """One episode of an experiment, before resolution."""

    experiment: str                 # the experiment's name (its identity)
    table: str                      # the paper table it is compared with
    scenario_path: str
    overrides: dict[str, Any]       # the grid point (scenario keys)
    method: str
    method_params: dict[str, Any]   # the experiment's controller overrides
    run: int
    seed: int
    plugins: tuple[Plugin, ...] = ()  # the experiment's (imported before it runs)

    @property
    def params(self) -> dict[str, Any]:
        """The legacy parameter dict: grid keys and ``method.key`` controller overrides."""
        return {**self.overrides, **{f"{self.method}.{k}": v for k, v in self.method_params.items()}}


@dataclass(frozen=True)
class Task:
    """A resolved episode: what an executor's worker runs (no file is read there)."""

    key: str
    scenario: Any                   # the scenario dataclass
    method: str
    method_params: dict[str, Any]
    config: dict[str, Any]          # the resolved controller config (checked in the worker)
    seed: int
    settings: dict[str, Any] = field(repr=False, default_factory=dict)
    plugins: tuple[Plugin, ...] = ()


def canonical_json(obj: Any) -> str:
    """Sorted keys, compact separators, tuples as lists."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False,
                      default=_plain)


def _plain(obj: Any) -> Any:
    if hasattr(obj, "item"):  # numpy scalars
        return obj.item()
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def resolved_config(method: str, overrides: dict[str, Any], *, source: str | None = None
                    ) -> dict[str, Any]:
    """Every field of `method`'s config after `overrides`, as `make_controller` builds it."""
    controller = controllers.make_controller(method, overrides, source=source)
    return config.as_dict(controller.cfg)


class Resolver:
    """`resolve` with the scenario files and controller configs of a sweep read once."""

    def __init__(self) -> None:
        self._scenarios: dict[tuple[str, str], Any] = {}
        self._configs: dict[tuple[str, str], dict[str, Any]] = {}

    def resolve(self, job: Job) -> Task:
        skey = (job.scenario_path, canonical_json(job.overrides))
        if skey not in self._scenarios:
            self._scenarios[skey] = scenarios.load(job.scenario_path, job.overrides)
        ckey = (job.method, canonical_json(job.method_params))
        if ckey not in self._configs:
            self._configs[ckey] = resolved_config(job.method, job.method_params)
        scenario, cfg = self._scenarios[skey], self._configs[ckey]
        settings = {"scenario": config.as_dict(scenario), "method": job.method, "config": cfg}
        used = plugin_digests(job.method, scenario, cfg, job.plugins)
        if used:  # only then: episodes of no plugin keep their keys
            settings["plugins"] = used
        keyed = {**settings,
                 "scenario": without_neutral(settings["scenario"], type(scenario)),
                 "config": without_neutral(cfg, controllers.config_class(job.method))}
        return Task(episode_key(keyed, job.seed), scenario, job.method, job.method_params,
                    cfg, job.seed, settings, job.plugins)


def without_neutral(values: dict[str, Any], cls: type) -> dict[str, Any]:
    """`values` (a config's or scenario's fields) without the fields declared with
    `config.option` that sit at their neutral value: what the episode key covers."""
    neutral = config.neutral_values(cls)
    return {k: v for k, v in values.items()
            if k not in neutral or canonical_json(v) != canonical_json(neutral[k])}


def plugin_digests(method: str, scenario: Any, cfg: dict[str, Any],
                   plugins: tuple[Plugin, ...]) -> dict[str, str]:
    """The source digests of the plugins defining this episode's method, config class, QP
    blocks or scenario family (module -> digest)."""
    if not plugins:
        return {}
    from coord.controllers.qp import constraints

    parts: list[Any] = [controllers.controller_class(method), controllers.config_class(method),
                        scenario]
    for entry in cfg.get("constraints") or ():
        name = entry if isinstance(entry, str) else entry.get("name")
        if name in constraints.known():
            parts.append(constraints.block_class(name))
    owners = {p for part in parts if (p := owner(part, plugins)) is not None}
    return {p.module: p.digest for p in sorted(owners, key=lambda p: p.module)}


def resolve(job: Job) -> Task:
    """The resolved episode of `job` (its key, scenario, method and config)."""
    return Resolver().resolve(job)


def episode_key(settings: dict[str, Any], seed: int) -> str:
    """The content key of an episode with these resolved settings and this seed."""
    payload = canonical_json({"format": RECORD_FORMAT, "seed": int(seed), "settings": settings})
    return hashlib.sha256(payload.encode()).hexdigest()

"""Scenario files (TOML) loaded into frozen dataclasses, and seeded builders of initial worlds.

A scenario file names its `family`; every other top-level key is a field of that family's
dataclass (all required, no silent defaults). Each family is one module of this package that
registers its dataclass with `@family(name)`; `build(scenario, rng)` dispatches to the
family's `build`. A new family is a new module here: every module is imported on first use.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path
from typing import Any

import numpy as np

from coord import config
from coord.errors import CoordError
from coord.sim.scenarios.common import FAMILIES, Common, family
from coord.sim.world import World

Scenario = Common  # any registered family's dataclass

__all__ = ["FAMILIES", "Scenario", "build", "family", "from_dict", "load"]

for _module in pkgutil.iter_modules(__path__):
    if _module.name != "common":
        importlib.import_module(f"{__name__}.{_module.name}")


def from_dict(data: dict[str, Any], *, file: str | None = None) -> Scenario:
    """Validate a scenario mapping (the parsed TOML) into its family's dataclass."""
    family_name = data.get("family")
    if family_name not in FAMILIES:
        raise CoordError(f"unknown family {family_name!r} (known: {', '.join(FAMILIES)})",
                         file=file, field="family")
    return config.build(FAMILIES[family_name], data, file=file)


def load(path: str | Path, overrides: dict[str, Any] | None = None, *,
         overrides_from: str | None = None) -> Scenario:
    """Load a scenario file, apply overrides (named `overrides_from` in errors, by default
    "<path> (--set)"), validate."""
    data = config.read_toml(path)
    scenario = from_dict(data, file=str(path))
    if overrides:
        scenario = config.build(type(scenario), overrides, base=scenario,
                                file=overrides_from or f"{path} (--set)")
    return scenario


def build(scenario: Scenario, rng: np.random.Generator) -> World:
    """The initial world of one episode, every random draw from `rng`, by the scenario's family."""
    cls = FAMILIES.get(getattr(scenario, "family", None))
    if cls is None or not isinstance(scenario, cls):
        raise CoordError(f"no registered family builds a {type(scenario).__qualname__}",
                         field="family")
    return scenario.build(rng)

"""coord: decentralized coordination of polygon-shaped robot swarms (VPFM and baselines).

The Python API (`coord.api`), loaded on first use so that `import coord` stays light:
`load_scenario`, `run_episode`, `Experiment`, `sweep`, `results`, `register_controller`,
`register_block`, `register_family`, `Command`, `StepInfo`, `CoordError`.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

_API = {"load_scenario": "coord.api", "run_episode": "coord.api", "sweep": "coord.api",
        "results": "coord.api", "register_controller": "coord.api",
        "register_block": "coord.api", "register_family": "coord.api",
        "Experiment": "coord.experiments.sweep", "Command": "coord.sim.protocol",
        "StepInfo": "coord.sim.protocol", "CoordError": "coord.errors"}
__all__ = ["Command", "CoordError", "Experiment", "StepInfo", "load_scenario", "register_block",
           "register_controller", "register_family", "results", "run_episode", "sweep"]


def __getattr__(name: str) -> Any:
    if name not in _API:
        raise AttributeError(f"module 'coord' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(_API[name]), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])

"""NLP back-ends of CBF-MPC, chosen by the config key `nlp_solver`.

A back-end is a class in its own module of this package, registered by name with
`@register("name")`; every module here is imported on first use, so a new back-end is one
file plus a name. Each builds the casadi solver(s) of one `cbf_mpc.nlp` problem and maps its
native return status to the shared solver statuses (`solvers.Status` names).
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from typing import Any

from coord.controllers.cbf_mpc.backends.base import Backend, Outcome

__all__ = ["Backend", "Outcome", "available", "make", "names", "register"]

_REGISTRY: dict[str, type[Backend]] = {}
_LOADED = False


def register(name: str) -> Callable[[type[Backend]], type[Backend]]:
    """Class decorator: make an NLP back-end available by `name`; duplicates are refused."""
    def deco(cls: type[Backend]) -> type[Backend]:
        if name in _REGISTRY:
            raise ValueError(f"NLP back-end {name!r} is already registered")
        _REGISTRY[name] = cls
        cls.name = name
        return cls
    return deco


def _load() -> None:
    global _LOADED
    if not _LOADED:
        _LOADED = True
        for mod in pkgutil.iter_modules(__path__):
            if mod.name != "base":
                importlib.import_module(f"{__name__}.{mod.name}")


def names() -> list[str]:
    """Every registered back-end, installed or not."""
    _load()
    return sorted(_REGISTRY)


def available() -> list[str]:
    """The registered back-ends whose casadi plugins are built into this casadi."""
    return [n for n in names() if _REGISTRY[n].installed()]


def problem(name: str) -> str | None:
    """None if `name` can be used here, else one line saying why not."""
    if name not in names():
        return f"unknown NLP back-end {name!r} (available: {', '.join(available())})"
    if not _REGISTRY[name].installed():
        return (f"NLP back-end {name!r} is not built into this casadi (needs the plugins "
                f"{', '.join(_REGISTRY[name].plugins())}; available: {', '.join(available())})")
    return None


def make(name: str, options: dict[str, Any] | None = None) -> Backend:
    """The back-end `name` with extra native options merged over its defaults."""
    why = problem(name)
    if why:
        from coord.errors import CoordError
        raise CoordError(why, field="nlp_solver")
    return _REGISTRY[name](dict(options or {}))

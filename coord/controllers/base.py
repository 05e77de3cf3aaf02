"""The controller protocol, the command a controller returns, and the registry of methods."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from coord import config, presets
from coord.errors import CoordError
from coord.sim.protocol import Command, Controller, StepInfo, release  # noqa: F401 - re-exported

_REGISTRY: dict[str, tuple[Callable[..., Controller], type]] = {}
_RETIRED: dict[str, dict[str, str]] = {}  # method -> retired key -> what replaces it


def register(name: str, config_cls: type, *, retired: dict[str, str] | None = None
             ) -> Callable[[type], type]:
    """Class decorator: make a controller available by `name`; duplicates are refused.
    `retired` names keys the method once had and what replaces each (a file that still uses
    one gets that in one line)."""
    def deco(cls: type) -> type:
        if name in _REGISTRY:
            raise ValueError(f"controller {name!r} is already registered")
        _REGISTRY[name] = (cls, config_cls)
        if retired:
            _RETIRED[name] = dict(retired)
        cls.name = name
        return cls
    return deco


def known() -> list[str]:
    return sorted(_REGISTRY)


def config_class(name: str) -> type:
    return _lookup(name)[1]


def config_keys(name: str) -> set[str]:
    """Every key the method's config takes (its retired keys too, which are refused with
    their replacement)."""
    return set(config.field_names(config_class(name))) | set(_RETIRED.get(name, ()))


def controller_class(name: str) -> type:
    return _lookup(name)[0]


def _lookup(name: str) -> tuple[Callable[..., Controller], type]:
    if name not in _REGISTRY:
        raise CoordError(f"unknown method {name!r} (known: {', '.join(known())})", field="method")
    return _REGISTRY[name]


def make_controller(name: str, overrides: dict[str, Any] | None = None,
                    *, source: str | None = None) -> Controller:
    """A controller by name, its config dataclass built from defaults plus `overrides` (a
    `preset` among them expanded into its controller keys, the explicit ones winning; its
    scenario keys are the caller's: `coord.presets.expand`)."""
    cls, cfg_cls = _lookup(name)
    keys, _ = presets.expand(name, overrides, file=source)
    keys = presets.strip(keys)
    for key in keys:
        if key in _RETIRED.get(name, {}):
            raise CoordError(f"retired key: {_RETIRED[name][key]}", file=source, field=key)
    cfg = config.build(cfg_cls, keys, file=source, base=cfg_cls())
    return cls(cfg)

"""The controller protocol, the command a controller returns, and the registry of methods."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from coord import config, presets
from coord.errors import CoordError
from coord.sim.protocol import Command, Controller, StepInfo, release  # noqa: F401 - re-exported

_REGISTRY: dict[str, tuple[Callable[..., Controller], type]] = {}
_TRANSLATE: dict[str, Callable[..., dict[str, Any]]] = {}
_LEGACY: dict[str, tuple[str, ...]] = {}


def register(name: str, config_cls: type, translate: Callable[..., dict[str, Any]] | None = None,
             legacy: tuple[str, ...] = ()) -> Callable[[type], type]:
    """Class decorator: make a controller available by `name`; duplicates are refused.
    `translate(keys, file=...)` maps the keys `legacy` a method once had to its current ones."""
    def deco(cls: type) -> type:
        if name in _REGISTRY:
            raise ValueError(f"controller {name!r} is already registered")
        _REGISTRY[name] = (cls, config_cls)
        if translate is not None:
            _TRANSLATE[name] = translate
            _LEGACY[name] = legacy
        cls.name = name
        return cls
    return deco


def renamed(old_to_new: dict[str, str]) -> Callable[..., dict[str, Any]]:
    """A `translate` for keys that were renamed (an old key beside its new name is an error)."""
    def translate(keys: dict[str, Any], file: str | None = None) -> dict[str, Any]:
        out = dict(keys)
        for old, new in old_to_new.items():
            if old in out:
                if new in out:
                    raise CoordError(f"give {new} (the older name {old} means the same), "
                                     "not both", file=file, field=old)
                out[new] = out.pop(old)
        return out
    return translate


def known() -> list[str]:
    return sorted(_REGISTRY)


def config_class(name: str) -> type:
    return _lookup(name)[1]


def config_keys(name: str) -> set[str]:
    """Every key the method's config takes, its older (translated) keys included."""
    return set(config.field_names(config_class(name))) | set(_LEGACY.get(name, ()))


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
    if name in _TRANSLATE:
        keys = _TRANSLATE[name](keys, file=source)
    cfg = config.build(cfg_cls, keys, file=source, base=cfg_cls())
    return cls(cfg)
